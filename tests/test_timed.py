"""The timed pass of trapped movers (jaxabc.hindsight.pass_table, AvoidParams(timed_pass=True))."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import avoidance, hindsight

STEPS = 300
PARAMS = avoidance.AvoidParams(timed_pass=True)


def _scene(current=None):
    # A one-cell channel (row 2, y in [2, 3]) crossed by a side bay (column 4, y in [1, 4])
    # in which a constant-velocity mover of radius 0.4 shuttles up and down across the
    # channel; a random walker in a pocket below the channel's right half (row 4, x in
    # [5, 8]), sealed off from the bay, comes within safe_distance of the vehicle there.
    g = np.ones((5, 9), bool)
    g[2] = False
    g[1:4, 4] = False
    g[4, 5:8] = False
    mv = jaxabc.Movers.constant_velocity([[4.5, 3.6]], [[0.0, -0.5]], radius=0.4).concat(
        jaxabc.Movers.random_walk([[6.5, 0.5]], radius=0.3, step=0.4))
    kw = {} if current is None else {"current": current}
    return jaxabc.Scene.from_grid(g, (0.5, 2.5), (8.5, 2.5), movers=mv, margin=0.3, **kw)


PATH = np.array([[0.5, 2.5], [8.5, 2.5]])


@pytest.fixture(scope="module")
def table():
    return hindsight.pass_table(_scene(), PATH, steps=STEPS, params=PARAMS)


def _unpack(words, n_v):
    return ((np.asarray(words)[..., None] >> np.arange(n_v, dtype=np.uint32)) & 1) == 1


def test_pass_table_is_the_set_of_states_that_get_by(table):
    """Checked from the definition in NumPy: a state is good exactly when it is inside the
    corridor, at least the spare (patient_buffer) clear of the constant-velocity mover, and
    either at the window's end or one step (speed within 2 levels, offset within 1) from a
    good state of the next step."""
    sc = _scene()
    _, spacing, k_lo, k_hi, _ = hindsight.speed_lattice(PARAMS, 0.1)
    n_v = k_hi - k_lo + 1
    t_n, _, n_l = table.good.shape
    w, lo, levels = int(table.length), int(table.start), int(table.levels)
    assert t_n == STEPS and 0 < lo and w > 1
    c = avoidance.corridor(sc, jnp.asarray(PATH, jnp.float32), PARAMS)
    sig = np.minimum(spacing * (lo + np.arange(w)), float(c.total))
    off = float(table.step_off) * (np.arange(n_l) - levels)
    px, py = (np.asarray(a) for a in c.track(jnp.asarray(sig)[:, None],
                                             jnp.asarray(off)[None, :]))
    left, right = (np.asarray(a) for a in c.room(jnp.asarray(sig)))
    inside = (off[None] <= left[:, None] + 1e-6) & (-off[None] <= right[:, None] + 1e-6)
    cv = sc._replace(movers=sc.movers._replace(mask=jnp.asarray([True, False])))
    tracks = np.asarray(hindsight.mover_tracks(cv, jax.random.key(5)[None], steps=STEPS))[0]
    reach = float(sc.movers.radius[0]) + PARAMS.patient_buffer
    i = np.arange(w)
    j = np.arange(n_v)
    for t in range(0, STEPS - 1, 37):
        good = _unpack(table.good[t], n_v)[:w]
        nxt = _unpack(table.good[t + 1], n_v)[:w]
        d = np.hypot(px - tracks[t, 0, 0], py - tracks[t, 0, 1])
        clear = inside & (d >= reach)
        succ = np.zeros((w, n_l, n_v), bool)
        for dv in range(-2, 3):
            j2 = j + dv
            ok_j = (j2 >= 0) & (j2 < n_v)
            for dl in (-1, 0, 1):
                l2 = np.arange(n_l) + dl
                ok_l = (l2 >= 0) & (l2 < n_l)
                i2 = np.clip(i[:, None] + k_lo + np.clip(j2, 0, n_v - 1)[None, :], 0, w - 1)
                got = nxt[i2[:, None, :], np.clip(l2, 0, n_l - 1)[None, :, None],
                          np.clip(j2, 0, n_v - 1)[None, None, :]]
                succ |= got & ok_j[None, None, :] & ok_l[None, :, None]
        expect = clear[..., None] & ((i == w - 1)[:, None, None] | succ)
        np.testing.assert_array_equal(good, expect, err_msg=f"step {t}")
        assert good.any() and not good.all()
    # Padding rows are never good.
    assert not np.any(np.asarray(table.good)[:, w:])


def test_timed_pass_gets_through_and_cedes_to_the_rules_near_walkers():
    sc = _scene()
    keys = jax.random.split(jax.random.key(3), 6)
    runs = jaxabc.simulate_batch(sc, PATH, keys, steps=STEPS, params=PARAMS)
    rules = jaxabc.simulate_batch(sc, PATH, keys, steps=STEPS)
    usv, mov = np.asarray(runs.usv), np.asarray(runs.movers)
    rule = np.asarray(runs.rule)
    assert np.all(np.asarray(runs.reached))
    # Independent separation check, rows up to arrival.
    n_run = np.round(np.asarray(runs.arrival_time) / 0.1).astype(int)
    rows = np.arange(STEPS)[None] < n_run[:, None]
    sep = np.hypot(*(usv[:, :, None] - mov).transpose(3, 0, 1, 2)) - np.asarray(
        sc.movers.radius)
    assert np.all(np.where(rows, sep[..., 0], np.inf) >= PARAMS.patient_buffer - 2e-3)
    assert not np.any(np.asarray(runs.collided))
    assert np.all(np.where(rows[..., None], sep, np.inf).min((1, 2)) >= 0)
    timed_rows = rule == avoidance.TIMED
    assert timed_rows.any(1).all()
    # Near the walker (within safe_distance of the vehicle as it chose: its position after
    # the step before, the movers where that step's row has them) the rules act, unless the
    # pass's move is predicted to keep the buffer from it: both happen here.
    before = np.concatenate([np.broadcast_to(PATH[0], (len(keys), 1, 2)), usv[:, :-1]], 1)
    near = np.hypot(*(before - mov[:, :, 1]).transpose(2, 0, 1)) < PARAMS.safe_distance
    assert np.any(rows & ~timed_rows & near)
    assert np.any(rows & timed_rows & near)
    # The pass goes by the shuttle sooner than the rules, which wait for it to clear.
    assert np.all(np.asarray(runs.arrival_time) < np.asarray(rules.arrival_time))
    # simulate runs the same pass.
    one = jaxabc.simulate(sc, PATH, key=keys[0], steps=STEPS, params=PARAMS)
    np.testing.assert_allclose(np.asarray(one.usv), usv[0], atol=1e-4)
    np.testing.assert_array_equal(np.asarray(one.rule), rule[0])


def test_pass_table_none_without_anything_to_time():
    sc = _scene()
    walkers_only = sc._replace(movers=sc.movers._replace(mask=jnp.asarray([False, True])))
    assert hindsight.pass_table(walkers_only, PATH, steps=STEPS) is None
    flow = np.zeros((5, 9, 2), np.float32)
    flow[..., 0] = 0.1
    assert hindsight.pass_table(_scene(current=flow), PATH, steps=STEPS) is None
    with pytest.raises(ValueError, match="spare"):
        hindsight.pass_table(sc, PATH, steps=STEPS, spare=-0.1)


def test_timed_pass_needs_a_concrete_scene():
    sc = _scene()
    with pytest.raises(ValueError, match="timed_pass"):
        jax.jit(lambda s: jaxabc.simulate(s, PATH, key=jax.random.key(0), steps=STEPS,
                                          params=PARAMS).reached)(sc)
