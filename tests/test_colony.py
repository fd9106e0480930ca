"""Invariants of the vectorised ABC phases (employed, onlooker, scout) on plain objectives."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabc import colony

D = 4
S = 10
LO = -5.0 * jnp.ones(D)
HI = 5.0 * jnp.ones(D)


def sphere(x):
    return jnp.sum((x - 1.0) ** 2, -1)


def _quadratic():
    a = np.random.default_rng(0).normal(size=(D, D))
    q = jnp.asarray(a @ a.T + 0.5 * np.eye(D), jnp.float32)

    def f(x):
        return jnp.einsum("si,ij,sj->s", x - 0.3, q, x - 0.3)

    return f


OBJECTIVES = {"sphere": sphere, "quadratic": _quadratic()}


def _state(key, f=sphere):
    return colony.init(key, f, LO, HI, S)


def _np(state):
    return jax.tree_util.tree_map(np.asarray, state)


# --------------------------------------------------------------------------------------------
# Init
# --------------------------------------------------------------------------------------------


def test_init_uniform_in_bounds(key):
    st = _np(_state(key))
    assert st.sources.shape == (S, D) and st.costs.shape == (S,)
    assert np.all(st.sources >= -5) and np.all(st.sources <= 5)
    np.testing.assert_allclose(st.costs, np.sum((st.sources - 1) ** 2, -1), rtol=1e-6)
    np.testing.assert_array_equal(st.trials, 0)
    assert st.best_cost == st.costs.min()
    np.testing.assert_array_equal(st.best_x, st.sources[np.argmin(st.costs)])
    assert int(st.evaluations) == S


def test_init_x0_is_clipped(key):
    x0 = np.linspace(-9, 9, S * D).reshape(S, D).astype(np.float32)
    st = _np(colony.init(key, sphere, LO, HI, S, x0=x0))
    np.testing.assert_array_equal(st.sources, np.clip(x0, -5, 5))


# --------------------------------------------------------------------------------------------
# Partner selection and the Eq. (3) move
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("s", [2, 3, 10])
def test_neighbour_partner_never_self_for_every_offset(s):
    sources = jnp.arange(s * D, dtype=jnp.float32).reshape(s, D)
    base = jnp.arange(s)
    seen = set()
    # u[1] values that land in every offset bucket, both bucket edges, and the top of [0, 1].
    u1_values = [0.0, 1.0 - 1e-7, 1.0]
    u1_values += [(j + f) / (s - 1) for j in range(s - 1) for f in (0.0, 0.5, 0.999)]
    for u1 in u1_values:
        u = jnp.stack([jnp.full(s, 0.3), jnp.full(s, u1, jnp.float32), jnp.full(s, 0.9)])
        _, _, partner = colony._neighbour(u, sources, base, LO - 100, HI + 100)
        partner = np.asarray(partner)
        assert np.all(partner != np.asarray(base))
        assert np.all((partner >= 0) & (partner < s))
        seen |= {int(o) for o in (partner - np.asarray(base)) % s}
    # Every offset 1..S-1 can occur (the partner is uniform over the other sources).
    assert seen == set(range(1, s))


def test_neighbour_partner_never_self_random(key):
    s = 7
    sources = jax.random.normal(key, (s, D))
    f = jax.jit(lambda k, b: colony._neighbour(jax.random.uniform(k, (3, b.shape[0])),
                                              sources, b, LO, HI)[2])
    counts = np.zeros((s, s), int)
    for i in range(20):
        k = jax.random.fold_in(key, i)
        base = jax.random.randint(jax.random.fold_in(k, 1), (500,), 0, s)
        p = np.asarray(f(k, base))
        b = np.asarray(base)
        np.add.at(counts, (b, p), 1)
    assert np.all(np.diag(counts) == 0)
    off = counts.sum(0) - np.diag(counts)
    assert np.all(off > 0)


def test_neighbour_move_is_eq3():
    s = 4
    sources = jnp.asarray(np.arange(s * D, dtype=np.float32).reshape(s, D) / 10)
    base = jnp.array([0, 1, 2, 3])
    # dims: floor(u0 * D); offset: 1 + floor(u1 * (s - 1)); phi = 2 u2 - 1.
    u = jnp.array([[0.0, 0.3, 0.6, 0.99], [0.0, 0.4, 0.7, 0.1], [1.0, 0.25, 0.5, 0.0]],
                  jnp.float32)
    cand, dims, partner = colony._neighbour(u, sources, base, LO, HI)
    np.testing.assert_array_equal(np.asarray(dims), [0, 1, 2, 3])
    np.testing.assert_array_equal(np.asarray(partner), [1, 3, 1, 0])
    x = np.asarray(sources)
    want = x.copy()
    phis = [1.0, -0.5, 0.0, -1.0]
    for n, (i, j, k, phi) in enumerate(zip([0, 1, 2, 3], [0, 1, 2, 3], [1, 3, 1, 0], phis,
                                           strict=True)):
        want[n, j] = x[i, j] + phi * (x[i, j] - x[k, j])
    np.testing.assert_allclose(np.asarray(cand), want, rtol=1e-6, atol=1e-7)


def test_neighbour_clips_to_bounds():
    sources = jnp.array([[4.9, 0.0], [-4.9, 0.0]])
    u = jnp.array([[0.0, 0.0], [0.0, 0.0], [0.9999, 0.9999]])  # phi ~ +1, dim 0
    cand, _, _ = colony._neighbour(u, sources, jnp.array([0, 1]), -5 * jnp.ones(2),
                                   5 * jnp.ones(2))
    np.testing.assert_allclose(np.asarray(cand)[:, 0], [5.0, -5.0])


# --------------------------------------------------------------------------------------------
# Employed / onlooker: one coordinate, greedy selection, trials
# --------------------------------------------------------------------------------------------


def _changed_coords(a, b):
    return np.sum(a != b, -1)


@pytest.mark.parametrize("name", list(OBJECTIVES))
def test_employed_phase_invariants(key, name):
    f = OBJECTIVES[name]
    st = _state(key, f)
    st = st._replace(trials=jnp.arange(S, dtype=jnp.int32))
    changed_any = 0
    for i in range(15):
        old = _np(st)
        st = colony.employed(st, jax.random.fold_in(key, i), f, LO, HI)
        new = _np(st)
        n = _changed_coords(old.sources, new.sources)
        assert np.all(n <= 1)
        moved = n == 1
        changed_any += moved.sum()
        # Greedy: never worse, and strictly better exactly where it moved.
        assert np.all(new.costs <= old.costs)
        assert np.all(new.costs[moved] < old.costs[moved])
        np.testing.assert_array_equal(new.costs[~moved], old.costs[~moved])
        # The stored costs are the objective's values of the stored sources.
        np.testing.assert_allclose(new.costs, np.asarray(f(jnp.asarray(new.sources))),
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(new.trials[moved], 0)
        np.testing.assert_array_equal(new.trials[~moved], old.trials[~moved] + 1)
        assert int(new.evaluations) == int(old.evaluations) + S
        assert new.best_cost <= old.best_cost
        assert new.best_cost == pytest.approx(min(old.best_cost, new.costs.min()))
    assert changed_any > 0


def test_employed_candidates_differ_in_one_coordinate(key):
    """Recording the candidates via the objective: each differs from its source in <= 1 dim."""
    st = _state(key)
    seen = []

    def f(x):
        jax.debug.callback(lambda v: seen.append(np.asarray(v)), x)
        return sphere(x)

    colony.employed(st, jax.random.fold_in(key, 5), f, LO, HI)
    jax.effects_barrier()
    assert len(seen) == 1
    n = _changed_coords(seen[0], np.asarray(st.sources))
    assert np.all(n <= 1) and np.sum(n == 1) >= S - 1


def _roulette_np(fit, u):
    cdf = np.cumsum(np.asarray(fit, np.float64))
    return np.minimum(np.searchsorted(cdf, np.asarray(u, np.float64) * cdf[-1], side="right"),
                      len(fit) - 1)


@pytest.mark.parametrize("name", list(OBJECTIVES))
def test_onlooker_phase_invariants(key, name):
    f = OBJECTIVES[name]
    st = _state(key, f)
    st = st._replace(trials=jnp.arange(S, dtype=jnp.int32) * 3)
    improved_any = 0
    for i in range(15):
        old = _np(st)
        k = jax.random.fold_in(key, 100 + i)
        st = colony.onlooker(st, k, f, LO, HI)
        new = _np(st)
        n = _changed_coords(old.sources, new.sources)
        assert np.all(n <= 1)
        moved = n == 1
        improved_any += moved.sum()
        assert np.all(new.costs <= old.costs)
        assert np.all(new.costs[moved] < old.costs[moved])
        np.testing.assert_allclose(new.costs, np.asarray(f(jnp.asarray(new.sources))),
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(new.trials[moved], 0)
        delta = new.trials[~moved] - old.trials[~moved]
        assert np.all(delta >= 0)
        # Failed onlookers: the counter grows by the number of onlookers that chose the source.
        u = np.asarray(jax.random.uniform(k, (4, S), jnp.float32))[3]
        fit = np.where(old.costs >= 0, 1 / (1 + old.costs), 1 + np.abs(old.costs))
        chosen = np.bincount(_roulette_np(fit, u), minlength=S)
        np.testing.assert_array_equal(delta, chosen[~moved])
        assert np.all(chosen[moved] >= 1)  # only chosen sources can move
        assert int(new.evaluations) == int(old.evaluations) + S
        assert new.best_cost <= old.best_cost
    assert improved_any > 0


# --------------------------------------------------------------------------------------------
# Scout
# --------------------------------------------------------------------------------------------


def _hand_state(key, trials):
    st = _state(key)
    return st._replace(trials=jnp.asarray(trials, jnp.int32))


def test_scout_replaces_only_the_most_tried_source_over_limit(key):
    trials = [3, 9, 12, 0, 5, 11, 2, 2, 1, 7]
    st = _hand_state(key, trials)
    new = _np(colony.scout(st, jax.random.fold_in(key, 1), sphere, LO, HI, limit=10))
    old = _np(st)
    i = 2
    rest = np.arange(S) != i
    np.testing.assert_array_equal(new.sources[rest], old.sources[rest])
    np.testing.assert_array_equal(new.costs[rest], old.costs[rest])
    np.testing.assert_array_equal(new.trials[rest], old.trials[rest])
    assert np.any(new.sources[i] != old.sources[i])
    assert np.all((new.sources[i] >= -5) & (new.sources[i] <= 5))
    assert new.trials[i] == 0
    assert new.costs[i] == pytest.approx(float(np.sum((new.sources[i] - 1) ** 2)), rel=1e-6)
    assert int(new.evaluations) == int(old.evaluations) + 1
    assert new.best_cost <= old.best_cost


@pytest.mark.parametrize("limit", [12, 13, 50])
def test_scout_does_nothing_at_or_below_limit(key, limit):
    trials = [3, 9, 12, 0, 5, 11, 2, 2, 1, 7]
    st = _hand_state(key, trials)
    new = _np(colony.scout(st, jax.random.fold_in(key, 1), sphere, LO, HI, limit=limit))
    old = _np(st)
    for a, b in zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(old),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_scout_uses_sampler(key):
    st = _hand_state(key, [0, 0, 0, 0, 40, 0, 0, 0, 0, 0])
    target = jnp.array([1.0, 2.0, 3.0, 99.0])
    new = _np(colony.scout(st, key, sphere, LO, HI, limit=5, sampler=lambda k, st: target))
    np.testing.assert_array_equal(new.sources[4], [1.0, 2.0, 3.0, 5.0])  # clipped
    assert new.costs[4] == pytest.approx(0 + 1 + 4 + 16)


# --------------------------------------------------------------------------------------------
# run / minimize
# --------------------------------------------------------------------------------------------


def test_run_history_monotone_and_best_is_min_seen(key):
    seen = []

    def f(x):
        jax.debug.callback(lambda v: seen.append(np.asarray(v)), sphere(x))
        return sphere(x)

    st = colony.init(key, f, LO, HI, S)
    st, hist = colony.run(st, jax.random.fold_in(key, 1), f, LO, HI, iterations=30, limit=5)
    jax.effects_barrier()
    hist = np.asarray(hist)
    assert hist.shape == (30,)
    assert np.all(np.diff(hist) <= 0)
    all_costs = np.concatenate([c.reshape(-1) for c in seen])
    assert float(st.best_cost) == pytest.approx(float(all_costs.min()), rel=1e-6)
    assert hist[-1] == float(st.best_cost)
    assert float(sphere(st.best_x[None])[0]) == pytest.approx(float(st.best_cost), rel=1e-5)
    # 1 init + 30 * (employed, onlooker, scout) objective calls.
    assert len(seen) == 1 + 3 * 30
    assert S + 2 * S * 30 <= int(st.evaluations) <= S + 2 * S * 30 + 30


def test_nan_costs_are_treated_as_inf(key):
    def f(x):
        c = sphere(x)
        return jnp.where(x[:, 0] > 0, jnp.nan, c)  # the true optimum x0 = 1 is "NaN"

    r = colony.minimize(f, LO, HI, key, num_sources=S, iterations=60)
    st = _np(r.state)
    assert not np.any(np.isnan(st.costs))
    assert np.all(np.isinf(st.costs[st.sources[:, 0] > 0]))
    assert np.isfinite(float(r.cost))
    assert float(r.x[0]) <= 0
    assert not np.any(np.isnan(np.asarray(r.history)))
    # Best feasible: x0 = 0 boundary, other coordinates -> 1; cost -> 1.
    assert float(r.cost) < 1.5


def test_all_nan_objective_falls_back_to_uniform_roulette(key):
    st = colony.init(key, lambda x: jnp.full(x.shape[0], jnp.nan), LO, HI, S)
    assert np.all(np.isinf(np.asarray(st.costs)))
    st2 = colony.onlooker(st, key, lambda x: jnp.full(x.shape[0], jnp.nan), LO, HI)
    assert np.all(np.asarray(st2.trials) >= 0) and int(np.asarray(st2.trials).sum()) == S


def test_fitness_eq4_hand_values():
    got = np.asarray(colony.fitness(jnp.array([0.0, 3.0, -2.0, 1.0, -0.5, jnp.inf, jnp.nan])))
    np.testing.assert_allclose(got, [1.0, 0.25, 3.0, 0.5, 1.5, 0.0, 0.0], rtol=1e-7)


def test_roulette_frequencies(key):
    fit = jnp.array([1.0, 0.25, 3.0, 0.0, 0.75])
    n = 200_000
    idx = np.asarray(colony.roulette(fit, jax.random.uniform(key, (n,))))
    counts = np.bincount(idx, minlength=5)
    p = np.asarray(fit) / float(jnp.sum(fit))
    assert counts[3] == 0  # zero fitness is never chosen
    expected = n * p
    nz = expected > 0
    chi2 = np.sum((counts[nz] - expected[nz]) ** 2 / expected[nz])
    assert chi2 < 20.0  # 3 degrees of freedom; p ~ 2e-4
    np.testing.assert_allclose(counts / n, p, atol=0.005)


def test_roulette_all_zero_is_uniform(key):
    idx = np.asarray(colony.roulette(jnp.zeros(4), jax.random.uniform(key, (40_000,))))
    np.testing.assert_allclose(np.bincount(idx, minlength=4) / 40_000, 0.25, atol=0.02)


def test_minimize_sphere_3d(key):
    lo, hi = -5 * jnp.ones(3), 5 * jnp.ones(3)
    r = jax.jit(lambda k: colony.minimize(sphere, lo, hi, k, iterations=300))(key)
    assert float(r.cost) < 1e-3
    np.testing.assert_allclose(np.asarray(r.x), 1.0, atol=0.05)
    assert r.history.shape == (300,)
    assert np.all(np.diff(np.asarray(r.history)) <= 0)


def test_minimize_validates_arguments(key):
    with pytest.raises(ValueError, match="num_sources"):
        colony.minimize(sphere, LO, HI, key, num_sources=1)
    with pytest.raises(ValueError, match="lower/upper"):
        colony.minimize(sphere, LO, HI[:2], key)


def test_minimize_traces_once(key):
    lo, hi = -5 * jnp.ones(3), 5 * jnp.ones(3)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def go(k):
        return colony.minimize(sphere, lo, hi, k, num_sources=8, iterations=20).cost

    a = go(key)
    b = go(jax.random.key(1))
    c = go(jax.random.key(2))
    assert np.isfinite([float(a), float(b), float(c)]).all()
    assert len({float(a), float(b), float(c)}) > 1  # different keys, different runs


# --------------------------------------------------------------------------------------------
# The ask/tell strategy
# --------------------------------------------------------------------------------------------


ES = colony.ABC(num_sources=S, num_dims=D)


@jax.jit
def _es_round(key, state, params):
    ask = ES.ask(key, state, params)
    fit = colony.evaluate(sphere, ask, state)
    return ask, fit, ES.tell(ask, fit, state, params)


def _es_state(key, limit=10_000):
    params = ES.default_params(LO, HI, limit=limit)
    x0 = ES.initial(key, params)
    return ES.init(key, sphere(x0), x0, params), params


def test_strategy_employed_round_is_greedy_per_source(key):
    st, params = _es_state(key)
    ask, fit, new = _np(_es_round(jax.random.fold_in(key, 1), st, params))
    st = _np(st)
    assert int(st.phase) == 0 and int(new.phase) == 1
    np.testing.assert_array_equal(ask.parent, np.arange(S))  # one move per source
    # Each candidate differs from its parent in exactly one coordinate, inside the bounds.
    diff = ask.x != st.sources[ask.parent]
    assert np.all(diff.sum(1) <= 1) and np.all(diff[np.arange(S), ask.dims] | ~diff.any(1))
    c = np.sum((ask.x.astype(np.float64) - 1.0) ** 2, -1)
    better = c < st.costs
    np.testing.assert_allclose(new.costs, np.where(better, c, st.costs), rtol=1e-6)
    np.testing.assert_array_equal(new.trials, np.where(better, 0, st.trials + 1))
    assert int(new.evaluations) == int(st.evaluations) + S  # no scout after employed
    assert float(new.best_cost) == pytest.approx(min(st.best_cost, new.costs.min()))


def test_strategy_onlooker_round_and_scout(key):
    st, params = _es_state(key, limit=0)
    st = st._replace(phase=jnp.asarray(1, jnp.int32), trials=jnp.arange(S, dtype=jnp.int32))
    ask, fit, new = _np(_es_round(jax.random.fold_in(key, 2), st, params))
    st = _np(st)
    c = np.sum((ask.x.astype(np.float64) - 1.0) ** 2, -1)
    best = np.full(S, np.inf)
    tries = np.zeros(S, int)
    for b in range(S):  # sequential reference of the per-source selection
        best[ask.parent[b]] = min(best[ask.parent[b]], c[b])
        tries[ask.parent[b]] += 1
    better = best < st.costs
    trials = np.where(better, 0, st.trials + tries)
    costs = np.where(better, best, st.costs)
    i = int(np.argmax(trials))  # the scout (limit 0) replaces the most-tried source
    assert trials[i] > 0
    np.testing.assert_array_equal(new.sources[i], ask.scout)
    assert new.trials[i] == 0
    keep = np.arange(S) != i
    np.testing.assert_allclose(new.costs[keep], costs[keep], rtol=1e-6)
    np.testing.assert_array_equal(new.trials[keep], trials[keep])
    assert int(new.evaluations) == int(st.evaluations) + S + 1
    assert int(new.phase) == 0


def test_strategy_optimize_sphere_and_counts(key):
    es = colony.ABC(num_sources=16, num_dims=3, group=1, guided=True)
    params = es.default_params(-5 * jnp.ones(3), 5 * jnp.ones(3))

    @jax.jit
    def go(k):
        x0 = es.initial(k, params)
        st = es.init(k, sphere(x0), x0, params)
        return colony.optimize(es, sphere, st, jax.random.fold_in(k, 1), params,
                               iterations=150)

    st, hist = go(key)
    assert float(st.best_cost) < 1e-3
    assert np.all(np.diff(np.asarray(hist)) <= 0)
    n = int(st.evaluations) - 16 - 150 * 2 * 16  # scouts: at most one per iteration
    assert 0 <= n <= 150
    np.testing.assert_allclose(float(sphere(st.best_x[None])[0]), float(st.best_cost),
                               rtol=1e-5)


def test_strategy_validates():
    with pytest.raises(ValueError, match="ABC.num_sources"):
        colony.ABC(num_sources=1, num_dims=2)
    with pytest.raises(ValueError, match="ABC.group"):
        colony.ABC(num_sources=4, num_dims=3, group=2)
    with pytest.raises(ValueError, match="lower/upper"):
        ES.default_params(LO[:2], HI[:2])
