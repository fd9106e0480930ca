"""The improved colony (``Config(variant="iabc")``): waypoint-group and best-guided moves,
feasible plans on the built-in scenes with movers, the time objective in a shear current
(checked with an independent travel-time integration) and the crab-angle limit on every path
that is flagged feasible (checked by dense sampling)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import colony, currents

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

MAX_CRAB = math.pi / 3


def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


sail = ref.sail  # independent motion check (NumPy): (time, worst sin crab, slowest speed)


# --------------------------------------------------------------------------------------------
# Search moves: colony._neighbour with waypoint groups and best guidance
# --------------------------------------------------------------------------------------------


_neighbour = jax.jit(colony._neighbour, static_argnames=("moves",))


def test_config_iabc_settings():
    cfg = jaxabc.Config(variant="iabc")
    assert cfg.improved and not jaxabc.Config().improved
    assert cfg.moves == colony.Moves(group=2, guide=cfg.guide)
    assert jaxabc.Config().moves == colony.Moves()
    p = cfg.cost_params
    assert p.currents and p.movers and p.max_crab == pytest.approx(MAX_CRAB)
    assert not jaxabc.Config().cost_params.movers
    assert jaxabc.Config(objective="time").cost_params.currents
    with pytest.raises(ValueError, match="variant"):
        jaxabc.Config(variant="iABC+")
    with pytest.raises(ValueError, match="objective"):
        jaxabc.Config(objective="fuel")
    for bad in (0.0, math.pi / 2, -0.1, 2.0):
        with pytest.raises(ValueError, match="max_crab"):
            jaxabc.Config(max_crab=bad)


@pytest.mark.parametrize("group", [1, 2])
def test_neighbour_changes_exactly_one_group(group):
    moves = colony.Moves(group=group)
    s, d = 16, 12
    rng = np.random.default_rng(group)
    sources = jnp.asarray(rng.uniform(-10, 10, (s, d)), jnp.float32)
    u = jnp.asarray(rng.uniform(0.01, 0.99, (colony._rows(moves), s)), jnp.float32)
    lo, hi = jnp.full(d, -100.0), jnp.full(d, 100.0)
    base = jnp.arange(s)
    cand, first, partner = (np.asarray(a) for a in _neighbour(u, sources, base, lo, hi,
                                                               moves=moves))
    x, un = np.asarray(sources, np.float64), np.asarray(u, np.float64)
    assert np.all(partner != np.arange(s)) and np.all((partner >= 0) & (partner < s))
    assert np.all(first % group == 0)
    for i in range(s):
        changed = np.nonzero(cand[i] != x[i])[0]
        np.testing.assert_array_equal(changed, first[i] + np.arange(group))
        for q in range(group):
            j = first[i] + q
            phi = 2 * un[2 + q, i] - 1
            want = x[i, j] + phi * (x[i, j] - x[partner[i], j])
            assert cand[i, j] == pytest.approx(want, rel=1e-5, abs=1e-5)
    # The drawn group covers every waypoint over many rows.
    if group == 2:
        assert len(set(first.tolist())) > 3


def test_neighbour_guide_moves_towards_best():
    moves = colony.Moves(group=2, guide=1.5)
    assert colony._rows(moves) == 6
    s, d = 8, 10
    x0 = np.linspace(-3, 3, d).astype(np.float32)
    sources = jnp.asarray(np.tile(x0, (s, 1)))  # identical sources: the Eq. 3 term vanishes
    best = jnp.asarray(np.linspace(4, -4, d), jnp.float32)
    rng = np.random.default_rng(0)
    u = jnp.asarray(rng.uniform(0.01, 0.99, (6, s)), jnp.float32)
    lo, hi = jnp.full(d, -100.0), jnp.full(d, 100.0)
    cand, first, _ = (np.asarray(a) for a in _neighbour(u, sources, jnp.arange(s), lo, hi,
                                                         best, moves=moves))
    un, b = np.asarray(u, np.float64), np.asarray(best, np.float64)
    for i in range(s):
        for q in range(2):
            j = first[i] + q
            psi = 1.5 * un[4 + q, i]
            step = cand[i, j] - x0[j]
            assert step == pytest.approx(psi * (b[j] - x0[j]), rel=1e-5, abs=1e-6)
            assert np.sign(step) == np.sign(b[j] - x0[j])
        others = np.setdiff1d(np.arange(d), [first[i], first[i] + 1])
        np.testing.assert_array_equal(cand[i, others], x0[others])
    # Without guidance the identical sources cannot move at all.
    plain, _, _ = _neighbour(u[:4], sources, jnp.arange(s), lo, hi, best,
                             moves=colony.Moves(group=2))
    np.testing.assert_array_equal(np.asarray(plain), np.asarray(sources))


def test_iabc_moves_minimise_a_sphere():
    sphere = lambda x: jnp.sum((x - 1.0) ** 2, -1)  # noqa: E731
    moves = colony.Moves(group=2, guide=1.5)
    run = jax.jit(lambda k: colony.minimize(sphere, -5 * jnp.ones(6), 5 * jnp.ones(6), k,
                                            num_sources=12, iterations=150, moves=moves))
    r = run(jax.random.key(0))
    assert float(r.cost) < 1e-3
    assert 12 + 2 * 12 * 150 <= int(r.evaluations) <= 12 + 2 * 12 * 150 + 150


# --------------------------------------------------------------------------------------------
# Built-in scenes with movers
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def iabc_paper(small_cfg):
    scenes = [jaxabc.scenes.paper_movers(i) for i in (1, 2, 3, 4)]
    batch = jaxabc.stack_scenes(scenes)
    cfg = small_cfg.replace(variant="iabc")
    keys = jnp.stack([jax.random.key(0)] * 4)
    return scenes, cfg, _np(jaxabc.solve_batch(batch, keys, cfg))


def test_iabc_solves_paper_scenes_feasibly(iabc_paper):
    scenes, _, r = iabc_paper
    assert r.feasible.shape == (4,)
    for b, scene in enumerate(scenes):
        assert bool(r.feasible[b]), b
        path = r.path[b].astype(np.float64)
        np.testing.assert_array_equal(r.path[b, 0], np.asarray(scene.start))
        np.testing.assert_array_equal(r.path[b, -1], np.asarray(scene.goal))
        exact = ref.polyline_clearance(np.asarray(scene.grid), path)
        assert exact >= float(scene.margin) - 1e-5 and exact > 0
        length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        assert float(r.length[b]) == pytest.approx(length, rel=1e-5)
        # Still water at unit speed: travel time = length.
        assert float(r.travel_time[b]) == pytest.approx(length, rel=1e-4)
        assert math.isfinite(float(r.grid_length[b])) and length <= float(r.grid_length[b])


def test_still_water_shortcut_changes_nothing(small_cfg, key):
    """solve() drops iabc's current correction when the current is zero everywhere (it adds
    exactly 0 there) and takes the travel time as length / speed; a traced scene (inside
    vmap) keeps both. They give the same bits, but for the travel time's rounding."""
    cfg = small_cfg.replace(variant="iabc")
    scene = jaxabc.scenes.paper(2)
    alone = _np(jaxabc.solve(scene, key=key, config=cfg))
    traced = _np(jax.vmap(lambda s: jaxabc.solve(s, key=key, config=cfg))(
        jaxabc.stack_scenes([scene])))
    for name in alone._fields:
        a, b = getattr(alone, name), getattr(traced, name)[0]
        if name == "travel_time":
            np.testing.assert_allclose(a, b, rtol=1e-6)
            np.testing.assert_allclose(a, alone.length / float(scene.usv_speed), rtol=1e-7)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)


def test_iabc_counts_evaluations_like_abc(iabc_paper, small_cfg, key):
    _, cfg, r = iabc_paper
    abc = jaxabc.solve(jaxabc.scenes.paper(1), key=key, config=small_cfg)
    s, it = cfg.num_sources, cfg.iterations
    base = s + 2 * s * it  # initial sources, then employed + onlookers per iteration
    assert base <= int(abc.evaluations) <= base + it  # plus at most one scout per iteration
    np.testing.assert_array_equal(r.evaluations, int(abc.evaluations))
    assert r.history.shape == (4, it)
    assert np.all(np.diff(r.history, axis=1) <= 1e-6)  # best cost never worsens


# --------------------------------------------------------------------------------------------
# Objective "time" in currents
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def time_cfg(small_cfg):
    return small_cfg.replace(variant="iabc", objective="time")


def _open(current, start, goal, shape=(20, 20)):
    return jaxabc.Scene.from_grid(np.zeros(shape, bool), start, goal, current=current)


@pytest.fixture(scope="module")
def shear_case(time_cfg, key):
    scene = _open(currents.shear(0.8, direction="E"), (0.5, 2.5), (19.5, 2.5))
    return scene, _np(jaxabc.solve(scene, key=key, config=time_cfg))


def test_time_objective_rides_the_fast_water(shear_case):
    scene, r = shear_case
    assert bool(r.feasible)
    line = np.array([[0.5, 2.5], [19.5, 2.5]])  # the length-optimal path on an empty map
    t_line, _, _ = sail(line, scene.current, 1.0)
    t_path, worst, slowest = sail(r.path, scene.current, 1.0)
    assert t_line == pytest.approx(19.0 / (1 + 0.8 * (1 - 0.75 ** 2)), rel=2e-3)
    assert math.isfinite(t_path) and worst <= math.sin(MAX_CRAB) and slowest > 0
    # Result.travel_time agrees with the independent integration.
    assert float(r.travel_time) == pytest.approx(t_path, rel=1e-3)
    # Clearly faster than the straight line (the optimum is about 5.5% faster) ...
    assert t_path < 0.97 * t_line, (t_path, t_line, 1 - t_path / t_line)
    # ... by swinging north into the faster water, at the price of a longer path.
    assert r.path[:, 1].max() > 3.2
    assert float(r.length) > 19.0


@pytest.mark.parametrize("case", ["east_mid", "east_low", "diagonal", "band"])
def test_feasible_paths_respect_the_crab_limit(time_cfg, key, case):
    v95 = currents.uniform("N", 0.95)  # sin(pi/3) = 0.866 < 0.95: no eastward stretch
    band = np.zeros((20, 20), np.float32)
    band[:, 8:12] = 0.95  # a strong northward band across the way
    start, goal, cur = {
        "east_mid": ((0.5, 10.5), (19.5, 10.5), v95),
        "east_low": ((0.5, 2.5), (19.5, 2.5), v95),
        "diagonal": ((2.5, 2.5), (17.5, 17.5), v95),
        "band": ((0.5, 10.5), (19.5, 10.5), currents.from_arrays(np.zeros_like(band), band)),
    }[case]
    scene = _open(cur, start, goal)
    r = _np(jaxabc.solve(scene, key=key, config=time_cfg))
    t, worst, slowest = sail(r.path, scene.current, 1.0)
    clear = ref.polyline_clearance(np.asarray(scene.grid), r.path.astype(np.float64))
    sailable = math.isfinite(t)
    if bool(r.feasible):
        assert worst <= math.sin(MAX_CRAB) + 1e-6 and slowest > 0, (worst, slowest)
        assert float(r.travel_time) == pytest.approx(t, rel=2e-3)
    else:
        assert not sailable or clear < float(scene.margin)
    assert bool(r.feasible) == (sailable and clear >= float(scene.margin) - 1e-6)
    if case == "diagonal":  # cos 45 * 0.95 = 0.67: the straight diagonal is sailable
        assert bool(r.feasible)
    # The straight east line is not sailable: any path flagged feasible must avoid it.
    if case.startswith("east") or case == "band":
        line = np.array([start, goal], np.float64)
        assert sail(line, scene.current, 1.0)[0] == math.inf
