"""Collision avoidance among moving obstacles: the conflict point (Eq. 11-12, 15-16), the times
to it (Eq. 13-14), the rule choice of decide() on hand-built situations, and simulate()
rollouts (shapes, arrival, separation recomputed from the rollout arrays, head-on and crossing
encounters with and without the rules, Monte Carlo over keys)."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import avoidance, clearance, currents
from jaxabc.avoidance import ASIDE, BACK, KEEP, RULES, SLOW, SPEED, STOP, AvoidParams
from jaxabc.movers import Movers

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

DT = 0.1
PARAMS = AvoidParams()

conflict_point = jax.jit(avoidance.conflict_point)
time_to_point = jax.jit(avoidance.time_to_point)
_decide = jax.jit(avoidance.decide, static_argnums=9)
simulate = jax.jit(avoidance.simulate, static_argnames=("dt", "steps", "rules", "params"))


def decide(m, vm, *, p=(0.0, 0.0), e=(1.0, 0.0), v=1.0, radius=0.3, live=None, left=True,
           right=True):
    m = jnp.asarray(m, jnp.float32).reshape(-1, 2)
    vm = jnp.asarray(vm, jnp.float32).reshape(-1, 2)
    n = m.shape[0]
    live = jnp.ones(n, bool) if live is None else jnp.asarray(live)
    rule, side = _decide(jnp.asarray(p, jnp.float32), jnp.asarray(e, jnp.float32),
                         jnp.asarray(v, jnp.float32), m, vm, jnp.full(n, radius, jnp.float32),
                         live, jnp.asarray(left), jnp.asarray(right), PARAMS)
    return int(rule), float(side)


def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


# --------------------------------------------------------------------------------------------
# Conflict point and times to it
# --------------------------------------------------------------------------------------------


def test_rule_codes():
    assert RULES == ("keep", "slow", "stop", "speed", "aside", "back", "timed")
    assert (KEEP, SLOW, STOP, SPEED, ASIDE, BACK, avoidance.TIMED) == (0, 1, 2, 3, 4, 5, 6)


def test_conflict_point_by_hand():
    #        vehicle p,   e,            mover m,      vm
    cases = [((0, 0), (1, 0), (2, -2), (0, 1)),  # crossing from the right -> (2, 0)
             ((0, 0), (1, 0), (4, -3), (-1.2, 1.6)),  # diagonal: beta = 3.75 -> (1.75, 0)
             ((1, 1), (0, 1), (4, 5), (-2, 0)),  # vertical vehicle line -> (1, 5)
             ((0, 0), (1, 0), (2, -2), (0, -1)),  # mover heading away
             ((0, 0), (1, 0), (-2, -2), (0, 1)),  # crossing behind the vehicle
             ((0, 0), (1, 0), (2, 1), (1, 0)),  # parallel
             ((0, 0), (1, 0), (2, -2), (0, 0))]  # standing still
    p, e, m, vm = (jnp.asarray([c[i] for c in cases], jnp.float32) for i in range(4))
    pt, s_usv, s_obs, valid = (np.asarray(a) for a in conflict_point(p, e, m, vm))
    np.testing.assert_array_equal(valid, [True, True, True, False, False, False, False])
    np.testing.assert_allclose(pt[:3], [[2, 0], [1.75, 0], [1, 5]], atol=1e-5)
    np.testing.assert_allclose(s_usv[:3], [2, 1.75, 4], atol=1e-5)
    np.testing.assert_allclose(s_obs[:3], [2, 3.75, 3], atol=1e-5)


def test_time_to_point_eq13():
    s = jnp.array([3.0, 3.0, 0.0, 10.0, 2.0])
    v = jnp.array([1.0, 1.5, 1.0, 0.5, 2.0])
    a = jnp.array([2.0, 0.0, 2.0, 1.0, 0.0])
    t = np.asarray(time_to_point(s, v, a), np.float64)
    # s = v t + a t^2 / 2  ->  t = (sqrt(v^2 + 2 a s) - v) / a; a = 0: s / v.
    want = [(math.sqrt(1 + 12) - 1) / 2, 2.0, 0.0, (math.sqrt(0.25 + 20) - 0.5) / 1.0, 1.0]
    np.testing.assert_allclose(t, want, rtol=1e-5, atol=1e-6)
    sv, vv, av = (np.asarray(x, np.float64) for x in (s, v, a))
    np.testing.assert_allclose(vv * t + av * t * t / 2, sv, rtol=1e-5, atol=1e-5)


def test_time_to_point_tends_to_s_over_v_as_a_vanishes():
    # t = 2 s / (sqrt(v^2 + 2 a s) + v) -> s / v; in float32 the textbook form
    # (sqrt(v^2 + 2 a s) - v) / a cancels catastrophically for small a.
    a = jnp.array([1e-2, 1e-4, 1e-6, 1e-7], jnp.float32)
    t = np.asarray(time_to_point(jnp.full(4, 2.0), jnp.full(4, 2.0), a), np.float64)
    want = 4.0 / (np.sqrt(4.0 + 4.0 * np.asarray(a, np.float64)) + 2.0)
    np.testing.assert_allclose(t, want, rtol=1e-4)


# --------------------------------------------------------------------------------------------
# decide(): rule choice on hand-built situations (vehicle at the origin heading east, v = 1)
# --------------------------------------------------------------------------------------------


def test_decide_crossing_mover_first_at_conflict_point_slows():
    # P = (1, 0): t_usv = (sqrt(1 + 4) - 1) / 2 = 0.62 > t_obs = 0.6 / 2 = 0.3; d = 1.17.
    assert decide([1.0, -0.6], [0.0, 2.0])[0] == SLOW
    assert decide([1.0, 0.6], [0.0, -2.0])[0] == SLOW  # from the left


def test_decide_crossing_mover_very_close_stops():
    # d = 0.72 < stop_distance; t_usv = (sqrt(1 + 2.4) - 1) / 2 = 0.42 > t_obs = 0.2.
    assert decide([0.6, -0.4], [0.0, 2.0])[0] == STOP


def test_decide_vehicle_first_at_conflict_point():
    # P = (0.5, 0): t_usv = 0.37 < t_obs = 1.5 / 0.5 = 3.
    assert decide([0.5, -1.5], [0.0, 0.5])[0] in (SPEED, KEEP)


def test_decide_slower_mover_ahead_same_direction():
    m, vm = [1.2, 0.1], [0.3, 0.0]  # slightly to the left, slower
    assert decide(m, vm, left=False, right=False)[0] == STOP
    rule, side = decide(m, vm, left=True, right=True)
    assert rule == ASIDE and side == -1.0  # away from the mover: to the right
    rule, side = decide([1.2, -0.1], vm)
    assert rule == ASIDE and side == 1.0
    # As fast as the vehicle: keep going.
    assert decide(m, [1.0, 0.0])[0] == KEEP


def test_decide_head_on():
    rule, side = decide([1.5, 0.0], [-0.5, 0.0])
    assert rule == ASIDE and abs(side) == 1.0
    assert decide([1.5, 0.0], [-0.5, 0.0], left=False, right=False)[0] == BACK


def test_decide_nothing_within_safe_distance_keeps():
    assert decide([5.0, 0.0], [-1.0, 0.0])[0] == KEEP  # head-on but 5 away
    assert decide([1.0, -2.5], [0.0, 2.0])[0] == KEEP  # crossing, 2.7 away
    assert decide([1.2, 1.8], [0.0, -1.0], v=0.5)[0] == KEEP  # 2.16 away


def test_decide_ignores_padding_and_takes_the_most_urgent():
    stop_m, stop_v = [0.6, -0.4], [0.0, 2.0]
    slow_m, slow_v = [1.0, -0.6], [0.0, 2.0]
    far_m, far_v = [6.0, 0.0], [-1.0, 0.0]
    assert decide(stop_m, stop_v, live=[False])[0] == KEEP
    assert decide([stop_m, far_m], [stop_v, far_v], live=[False, True])[0] == KEEP
    assert decide([stop_m, slow_m], [stop_v, slow_v], live=[False, True])[0] == SLOW
    assert decide([slow_m, stop_m], [slow_v, stop_v])[0] == STOP
    assert decide([stop_m, slow_m], [stop_v, slow_v])[0] == STOP


def test_decide_vertical_track():
    # The crossing case rotated by 90 degrees: vehicle heading north, mover from the east.
    assert decide([0.6, 1.0], [-2.0, 0.0], e=(0.0, 1.0))[0] == SLOW
    assert decide([0.0, 1.5], [0.0, -0.5], e=(0.0, 1.0), left=False, right=False)[0] == BACK


# --------------------------------------------------------------------------------------------
# simulate()
# --------------------------------------------------------------------------------------------


def _open_scene(movers=None, current=None, usv_speed=1.0, shape=(20, 20), start=(2.0, 10.0),
                goal=(18.0, 10.0), grid=None):
    g = np.zeros(shape, bool) if grid is None else grid
    return jaxabc.Scene.from_grid(g, start, goal, movers=movers, current=current,
                                  usv_speed=usv_speed)


def separation(r, mv, dt=DT):
    """Independent min over steps up to arrival of |usv - mover| - radius (live movers)."""
    usv = np.asarray(r.usv, np.float64)
    pos = np.asarray(r.movers, np.float64)
    t = dt * (np.arange(usv.shape[0]) + 1)
    arrival = float(r.arrival_time)
    underway = t <= arrival + 0.5 * dt
    d = np.linalg.norm(usv[:, None] - pos, axis=-1) - np.asarray(mv.radius)[None]
    d = d[underway][:, np.asarray(mv.mask, bool)]
    return float(d.min()) if d.size else math.inf


def test_simulate_without_movers_arrives_on_time():
    path = jnp.array([[2.0, 10.0], [10.0, 10.0], [10.0, 14.0]])  # 12 cells
    for speed, cur, want in ((1.0, None, 12.0), (2.0, None, 6.0),
                             (1.0, currents.uniform("E", 0.5), 8 / 1.5 + 4 / math.sqrt(0.75))):
        scene = _open_scene(current=cur, usv_speed=speed, goal=(10.0, 14.0))
        r = _np(simulate(scene, path, key=jax.random.key(0), dt=DT, steps=200))
        assert r.usv.shape == (200, 2) and r.movers.shape == (200, 0, 2)
        assert r.rule.shape == (200,) and r.speed.shape == (200,)
        assert bool(r.reached) and not bool(r.collided)
        assert float(r.arrival_time) == pytest.approx(want, abs=3 * DT)
        assert np.all(r.rule == KEEP)
        np.testing.assert_allclose(r.usv[-1], [10.0, 14.0], atol=1e-5)
        # On the path: y = 10 along the first leg, x = 10 along the second.
        on = np.minimum(np.abs(r.usv[:, 1] - 10.0) + np.maximum(r.usv[:, 0] - 10, 0),
                        np.abs(r.usv[:, 0] - 10.0))
        assert on.max() < 1e-4


def test_simulate_padding_only_movers_arrives_on_time():
    mv = Movers.constant_velocity([[5.0, 10.0]], [[0.0, 0.0]]).pad(2)
    mv = mv._replace(mask=np.array([False, False]))  # padding only, in the vehicle's way
    scene = _open_scene(mv)
    path = jnp.array([[2.0, 10.0], [18.0, 10.0]])
    r = _np(simulate(scene, path, key=jax.random.key(0), dt=DT, steps=200))
    assert r.movers.shape == (200, 2, 2)
    assert bool(r.reached) and float(r.arrival_time) == pytest.approx(16.0, abs=3 * DT)
    assert np.all(r.rule == KEEP) and float(r.min_separation) == math.inf
    assert not bool(r.collided)


ENCOUNTERS = {
    # (positions, velocities, radius)
    # A mover coming head-on along the path.
    "head_on": ([[12.0, 10.0]], [[-0.5, 0.0]], 0.3),
    "head_on_fast": ([[14.0, 10.0]], [[-1.0, 0.0]], 0.3),
    # Crossing movers that reach the vehicle's track at (8, 10) at t = 5.3, 0.7 before the
    # vehicle would: the mover is first at the conflict point, and blind the two still touch.
    "cross_right": ([[8.0, 4.7]], [[0.0, 1.0]], 0.6),
    "cross_left": ([[8.0, 15.3]], [[0.0, -1.0]], 0.6),
    # A slow mover ahead in the same direction.
    "overtake": ([[5.0, 10.0]], [[0.3, 0.0]], 0.3),
}


@pytest.fixture(scope="module")
def encounters():
    path = jnp.array([[2.0, 10.0], [18.0, 10.0]])
    out = {}
    for name, (pos, vel, radius) in ENCOUNTERS.items():
        mv = Movers.constant_velocity(pos, vel, radius=radius)
        scene = _open_scene(mv)
        out[name] = (mv, {rules: _np(simulate(scene, path, key=jax.random.key(0), dt=DT,
                                              steps=300, rules=rules))
                          for rules in (False, True)})
    return out


@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_encounter_collides_blind_and_not_with_rules(encounters, name):
    mv, rolls = encounters[name]
    blind, ruled = rolls[False], rolls[True]
    # Blind: the vehicle sails straight through the mover.
    sep_blind = separation(blind, mv)
    assert sep_blind < 0 and bool(blind.collided)
    assert float(blind.min_separation) == pytest.approx(sep_blind, abs=1e-5)
    assert np.all(blind.rule == KEEP)
    assert float(blind.arrival_time) == pytest.approx(16.0, abs=3 * DT)
    # With the rules: no collision, the rules acted, and the vehicle still arrives.
    sep = separation(ruled, mv)
    assert sep > 0 and not bool(ruled.collided)
    assert float(ruled.min_separation) == pytest.approx(sep, abs=1e-5)
    assert np.any(ruled.rule != KEEP)
    assert bool(ruled.reached)
    np.testing.assert_allclose(ruled.usv[-1], [18.0, 10.0], atol=1e-5)


def test_crossing_encounter_slows_down(encounters):
    for name in ("cross_right", "cross_left"):
        _, rolls = encounters[name]
        r = rolls[True]
        assert np.any(np.isin(r.rule, [SLOW, STOP]))
        assert r.speed.min() < 1.0
        # The mover crosses ahead of the vehicle: at the crossing time the vehicle has not
        # reached x = 8 yet, and it is further back than blind.
        k = int(np.argmin(np.abs(r.movers[:, 0, 1] - 10.0)))
        assert r.usv[k, 0] < rolls[False].usv[k, 0] - 0.2 < 8.0


@pytest.fixture(scope="module")
def monte_carlo():
    g = np.zeros((20, 20), bool)
    g[12:14, 3:5] = True  # a block near the path: x in [3, 5], y in [6, 8]
    mv = Movers.random_walk([[6.5, 5.5], [10.5, 11.5], [13.5, 12.5], [8.5, 9.5]], step=0.5,
                            turn_time=2.0, radius=0.3, key=jax.random.key(7))
    scene = _open_scene(mv, grid=g, start=(2.0, 2.0), goal=(18.0, 18.0))
    path = jnp.array([[2.0, 2.0], [18.0, 18.0]])
    keys = jax.random.split(jax.random.key(11), 4)
    run = jax.jit(jax.vmap(lambda k: avoidance.simulate(scene, path, key=k, dt=DT, steps=350)))
    return scene, mv, _np(run(keys))


def test_monte_carlo_shapes_and_codes(monte_carlo):
    _, _, r = monte_carlo
    assert isinstance(r, avoidance.Rollout)
    assert r.usv.shape == (4, 350, 2) and r.movers.shape == (4, 350, 4, 2)
    assert r.rule.shape == (4, 350) and r.rule.dtype == np.int32
    assert r.speed.shape == (4, 350)
    for name in ("reached", "collided", "arrival_time", "min_separation", "min_clearance"):
        assert getattr(r, name).shape == (4,), name
    assert set(np.unique(r.rule)) <= set(range(len(RULES)))
    # Different keys, different random walks.
    assert not np.allclose(r.movers[0], r.movers[1])


def test_monte_carlo_separation_recomputed(monte_carlo):
    _, mv, r = monte_carlo
    for b in range(4):
        one = jax.tree_util.tree_map(lambda a, b=b: a[b], r)
        sep = separation(one, mv)
        assert float(one.min_separation) == pytest.approx(sep, abs=1e-5)
        assert bool(one.collided) == (sep < 0)
        # reached agrees with an independent distance-to-goal check.
        at_goal = np.linalg.norm(one.usv[-1].astype(np.float64) - [18.0, 18.0])
        assert bool(one.reached) == (at_goal <= avoidance.GOAL_TOLERANCE)
        if bool(one.reached):
            assert math.isfinite(float(one.arrival_time))
        else:
            assert float(one.arrival_time) == math.inf


def test_monte_carlo_clearance_and_free_water(monte_carlo):
    scene, mv, r = monte_carlo
    g = np.asarray(scene.grid)
    for b in range(4):
        clear = ref.point_clearance(g, r.usv[b])
        # Reported: the exact clearance, capped at 2 cells.
        assert float(r.min_clearance[b]) == pytest.approx(min(clear.min(), 2.0), abs=1e-4)
        assert clear.min() >= float(scene.margin) - 1e-5  # never into the static margin
        mclear = ref.point_clearance(g, r.movers[b].reshape(-1, 2))
        assert mclear.min() >= float(mv.radius.min()) - 1e-5


# --------------------------------------------------------------------------------------------
# predicted_separation(): the safety check's prediction, against a dense brute force
# --------------------------------------------------------------------------------------------


def _segment_distance(p, a, b):
    ab = b - a
    u = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + u[..., None] * ab), axis=-1)


def _square_distance(d, reach):
    """Distance from offsets ``d (..., 2)`` to the square with corners ``(+-reach, 0)``,
    ``(0, +-reach)``: 0 inside, else the nearest of its four edges."""
    r = reach[..., None]
    z = np.zeros_like(r)
    corners = [np.concatenate(c, -1) for c in ((r, z), (z, r), (-r, z), (z, -r))]
    edges = [_segment_distance(d, corners[i], corners[(i + 1) % 4]) for i in range(4)]
    inside = np.abs(d[..., 0]) + np.abs(d[..., 1]) <= reach
    return np.where(inside, 0.0, np.min(edges, 0))


def _brute_separation(params, sigma, offset, k_now, s_nom, v0, m, vm, radius, walk, speed):
    """Per action: max over escapes of min over a dense time grid of the worst-case separation
    (a random walker anywhere it can reach at its speed), on the straight track ``y = offset``."""
    _, ks, sides = (np.asarray(a, np.float64) for a in avoidance._actions(params))
    fb = np.asarray(avoidance._fallbacks(params))
    t = np.linspace(0.0, params.horizon, 4001)
    dt = t[1] - t[0]
    rate = params.accel / v0

    def ramp(x0, first, then, r):
        out = np.empty_like(t)
        x = x0
        for i, ti in enumerate(t):  # explicit integration of the rate-limited approach
            out[i] = x
            tgt = first if ti < params.commit else then
            x = x + np.clip(tgt - x, -r * dt, r * dt)
        return out

    best = np.full(len(ks), -np.inf)
    for a in range(len(ks)):
        for f in fb:
            k = ramp(k_now, ks[a], ks[f], rate)
            o = ramp(offset, params.aside_offset * sides[a], params.aside_offset * sides[f],
                     params.aside_speed)
            x = sigma + np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * s_nom * dt)])
            q = np.stack([x, o], -1)
            mp = np.where(walk[:, None, None], m[:, None], m[:, None] + t[None, :, None]
                          * vm[:, None])
            reach = np.where(walk, speed, 0.0)[:, None] * t[None]  # (M, T)
            if params.compass:  # a walker is within the square |dx| + |dy| <= reach
                sep = _square_distance(q[None] - mp, reach) - radius[:, None]
            else:
                sep = np.linalg.norm(q[None] - mp, axis=-1) - radius[:, None] - reach
            best[a] = max(best[a], sep.min())
    return best


@pytest.mark.parametrize("case", range(4))
def test_predicted_separation_is_a_tight_lower_bound(case):
    rng = np.random.default_rng(case)
    n = 3
    m = np.stack([rng.uniform(0.5, 3.0, n), rng.uniform(-1.5, 1.5, n)], -1)
    vm = rng.uniform(-1.0, 1.0, (n, 2))
    walk = np.array([True, False, case % 2 == 0])
    radius = np.full(n, 0.3)
    speed = np.full(n, 0.3)
    k_now, offset = (1.0, 0.0, 1.5, 0.4)[case], (0.0, 0.3, -0.2, 0.5)[case]
    params = AvoidParams()

    def track(sig, off):
        return sig, off

    got = np.asarray(jax.jit(lambda: avoidance.predicted_separation(
        track, 0.0, offset, k_now, 1.0, 1.0, jnp.asarray(m, jnp.float32),
        jnp.asarray(vm, jnp.float32), jnp.asarray(radius, jnp.float32),
        jnp.ones(n, bool), jnp.asarray(walk), jnp.asarray(speed, jnp.float32), params))())
    want = _brute_separation(params, 0.0, offset, k_now, 1.0, 1.0, m, vm, radius, walk, speed)
    # Never more optimistic than the dense truth, and not much more pessimistic.
    assert np.all(got <= want + 1e-3), (got, want)
    assert np.all(got >= want - 0.2), (got, want)


def test_walker_in_a_corridor_is_never_hit():
    """A random walker patrolling a one-cell-wide channel the path runs through: there is no
    room to pass, so the vehicle must wait or back off, and never touch the walker."""
    g = np.ones((7, 20), bool)
    g[1:6, :4] = False  # open water at both ends
    g[1:6, 16:] = False
    g[3, :] = False  # the channel, y in [3, 4]
    mv = Movers.random_walk([[10.5, 3.5]], step=0.3, turn_time=1.0, radius=0.3,
                            key=jax.random.key(3))
    scene = jaxabc.Scene.from_grid(g, (1.5, 3.5), (18.5, 3.5), movers=mv)
    path = jnp.array([[1.5, 3.5], [18.5, 3.5]])
    keys = jax.random.split(jax.random.key(5), 8)
    r = _np(jax.jit(jax.vmap(lambda k: avoidance.simulate(scene, path, key=k, dt=DT,
                                                          steps=1500)))(keys))
    blind = _np(jax.jit(jax.vmap(lambda k: avoidance.simulate(
        scene, path, key=k, dt=DT, steps=1500, rules=False)))(keys))
    assert blind.collided.all()  # the walker cannot leave the channel: blind always hits it
    for b in range(len(keys)):
        one = jax.tree_util.tree_map(lambda a, b=b: a[b], r)
        assert separation(one, mv) > 0
    assert not r.collided.any()
    assert (r.rule != KEEP).any()
    clear = ref.point_clearance(g, r.usv.reshape(-1, 2))
    assert clear.min() >= float(scene.margin) - 1e-5


def test_offset_positions_move_continuously_round_a_sharp_bend():
    """Stepping aside at a right-angle bend: the offset position (what step() moves the vehicle
    to) changes by little when the arc length changes by little, on either side of the bend,
    and the prediction's track() agrees with it. With the path's own normal, the position 0.9
    to the right (the outer side) jumped by 0.9 sqrt(2) where the arc length crossed the
    vertex."""
    g = np.zeros((10, 10), bool)
    scene = jaxabc.Scene.from_grid(g, (1.5, 1.5), (5.5, 5.5))
    path = jnp.array([[1.5, 1.5], [5.5, 1.5], [5.5, 5.5]])  # east 4 cells, then north
    c = avoidance.corridor(scene, path, PARAMS)
    sig = jnp.linspace(2.0, 6.0, 801)  # steps of 0.005 across the vertex at 4
    for off in (-0.9, -0.5, 0.5, 0.9):
        q = np.asarray(jax.vmap(lambda s, off=off: c.pose(s, off))(sig))
        jump = np.linalg.norm(np.diff(q, axis=0), axis=-1)
        assert jump.max() < 0.02, (off, jump.max())  # 0.005 of arc length, stretched <= 4x
        tx, ty = jax.vmap(lambda s, off=off: c.track(s, off))(sig)
        # (track() runs on the corridor's samples, 0.02 apart here: their chord cuts the vertex.)
        np.testing.assert_allclose(np.stack([tx, ty], -1), q, atol=0.01, err_msg=str(off))
        # Far from the bend the offset is square to the path, as before.
        np.testing.assert_allclose(q[0], [3.5, 1.5 + off], atol=1e-5)  # arc length 2
        np.testing.assert_allclose(q[-1], [5.5 - off, 3.5], atol=1e-5)  # arc length 6


def test_the_vehicle_is_where_the_prediction_puts_it_where_the_corridor_narrows():
    """Stepping aside to the left along a channel that narrows (0.9 of room to 0.4) and widens
    again: step() puts the vehicle where the prediction's track() puts the state's offset
    (clipped to the corridor), keeps the margin (checked against a brute-force clearance),
    and never holds it up. Before, the clipped offset was carried on and the vehicle was held
    where the corridor narrowed faster than it could move sideways, so that it ended up
    nearer its track than predicted."""
    g = np.ones((5, 12), bool)
    g[1:4, :] = False  # open water y in [1, 4]
    g[1, 4:8] = True  # narrower over x in [4, 8]: y in [1, 3]
    scene = jaxabc.Scene.from_grid(g, (0.5, 2.5), (11.5, 2.5), margin=0.1)
    path = jnp.array([[0.5, 2.5], [11.5, 2.5]])
    env = avoidance.make_env(scene, path, dt=DT, params=PARAMS)
    c = env.corridor
    _, st = avoidance.reset(jax.random.key(0), scene, env)
    act = avoidance.Action(jnp.int32(ASIDE), jnp.float32(1.0), jnp.float32(1.0), jnp.int32(0))
    stepj = jax.jit(lambda s: avoidance.step(jax.random.key(1), s, act, env))
    qs, sig = [], []
    for _ in range(95):
        _, st, fr = stepj(st)
        tx, ty = c.track(st.sigma, st.offset)
        np.testing.assert_allclose(np.asarray(fr.usv), [float(tx), float(ty)], atol=1e-5)
        qs.append(np.asarray(fr.usv))
        sig.append(float(st.sigma))
    qs = np.array(qs)
    assert np.all(np.diff(sig) > 0.099)  # never held: 0.1 of arc length a step
    assert ref.point_clearance(g, qs).min() >= 0.1 - 1e-5
    x, y = qs[:, 0], qs[:, 1]
    assert y[(x > 4.6) & (x < 7.4)].max() < 2.91  # at the narrow channel's margin ...
    assert y[(x > 3.0) & (x < 3.4)].min() > 3.35  # ... 0.9 aside before it
    assert y[x > 8.5].min() > 3.35  # ... and after it


def test_after_arrival_nothing_moves(encounters):
    """The mission ends on arrival: every later row repeats the arrival state, also the rows
    the chunked loop never simulated (steps=300, arrival near step 165)."""
    for name in ("head_on", "overtake"):
        mv, rolls = encounters[name]
        r = rolls[True]
        assert bool(r.reached)
        k = int(round(float(r.arrival_time) / DT))  # the step that arrived (1-based)
        assert 100 < k < 250
        tail = slice(k - 1, None)
        np.testing.assert_array_equal(r.usv[tail], np.broadcast_to(r.usv[k - 1],
                                                                   r.usv[tail].shape))
        np.testing.assert_allclose(r.usv[k - 1], [18.0, 10.0], atol=1e-5)
        np.testing.assert_array_equal(r.movers[tail], np.broadcast_to(
            r.movers[k - 1], r.movers[tail].shape))
        assert np.all(r.rule[k:] == KEEP)
        assert np.all(r.speed[k:] == r.speed[k - 1])
        # Before arrival the mover did move.
        assert not np.allclose(r.movers[0], r.movers[k - 2])


def test_simulate_rejects_bad_settings():
    scene = _open_scene()
    path = jnp.array([[2.0, 10.0], [18.0, 10.0]])
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="steps"):
        avoidance.simulate(scene, path, key=key, steps=0)
    with pytest.raises(ValueError, match="samples"):
        avoidance.simulate(scene, path, key=key, params=AvoidParams(samples=1))
    for dt in (0, 0.0, -0.1, math.nan, math.inf, "0.1", True, None):
        with pytest.raises(ValueError, match="^dt"):
            avoidance.simulate(scene, path, key=key, dt=dt)
    for steps in (2.5, 2.0, -3, True, "10", np.float32(3)):
        with pytest.raises(ValueError, match="^steps"):
            avoidance.simulate(scene, path, key=key, steps=steps)
    for bad in (AvoidParams(fast_factor=1.0), AvoidParams(patience=-1.0),
                AvoidParams(patience=math.nan), AvoidParams(patient_buffer=-0.1),
                AvoidParams(patient_samples=1), AvoidParams(patient_samples=30.0),
                AvoidParams(patient_samples=-2), AvoidParams(shuttle_hold=-0.1),
                AvoidParams(shuttle_hold=math.nan), AvoidParams(shuttle_hold=True),
                AvoidParams(shuttle_hold="0.1")):
        with pytest.raises(ValueError, match="^params"):
            avoidance.simulate(scene, path, key=key, params=bad)


def test_simulate_rejects_paths_that_miss_start_or_goal():
    scene = _open_scene()  # start (2, 10), goal (18, 10)
    key = jax.random.key(0)
    cases = {"ends": [[2.0, 10.0], [10.0, 10.0]],  # half a path
             "starts": [[3.0, 10.0], [18.0, 10.0]]}
    for word, path in cases.items():
        with pytest.raises(ValueError, match=f"^result: the path {word} at"):
            avoidance.simulate(scene, np.array(path), key=key)
    for path in ([[2.0, 10.0]], np.zeros((3, 3)), np.zeros(4), [[2.0, 10.0], [np.nan, 1.0]]):
        with pytest.raises(ValueError, match="^result"):
            avoidance.simulate(scene, np.array(path), key=key)
    # Within the stated tolerance is fine (nothing is compiled: steps is rejected after).
    ok = np.array([[2.0, 10.0], [18.0 + 0.5 * avoidance.GOAL_TOLERANCE, 10.0]])
    with pytest.raises(ValueError, match="^steps"):
        avoidance.simulate(scene, ok, key=key, steps=0)


def test_simulate_rejects_batched_and_mismatched_scenes():
    scene = _open_scene()
    path = np.array([[2.0, 10.0], [18.0, 10.0]])
    batch = jaxabc.stack_scenes([scene, scene])
    with pytest.raises(ValueError, match="^scene: expected an unbatched"):
        avoidance.simulate(batch, path, key=jax.random.key(0))
    with pytest.raises(ValueError, match="^scene: current"):
        avoidance.simulate(scene._replace(current=scene.current[:5]), path,
                           key=jax.random.key(0))
    mv = Movers.constant_velocity([[5.0, 5.0]], [[0.0, 0.0]])
    bad = _open_scene(mv)
    bad = bad._replace(movers=bad.movers._replace(radius=np.ones(2, np.float32)))
    with pytest.raises(ValueError, match="^scene: movers"):
        avoidance.simulate(bad, path, key=jax.random.key(0))
    with pytest.raises(ValueError, match="^scene"):
        avoidance.simulate(path, path, key=jax.random.key(0))


def test_traced_path_short_of_the_goal_is_not_reached():
    """Under jit the path cannot be checked in Python; reached still means at scene.goal."""
    scene = _open_scene(goal=(10.0, 14.0))  # shapes as in the first simulate test: no compile
    short = jnp.array([[2.0, 10.0], [10.0, 10.0], [10.0, 12.0]])
    r = _np(simulate(scene, short, key=jax.random.key(0), dt=DT, steps=200))
    assert math.isfinite(float(r.arrival_time))  # it did get to the end of its path
    assert np.linalg.norm(r.usv[-1] - [10.0, 14.0]) > 1.9
    assert not bool(r.reached)


# --------------------------------------------------------------------------------------------
# simulate_batch(): a pool of rollouts, against simulate() one by one
# --------------------------------------------------------------------------------------------


def test_simulate_batch_matches_simulate_and_independent_checks():
    # Shapes and settings as in simulate_batch's doctest (4 x 8 grid, one mover, a 2-point
    # path, 3 keys, 2 slots), so that the pool compiles once for both.
    g = np.zeros((4, 8), bool)
    g[0, 3:5] = True  # a block just north of the walker
    mv = Movers.random_walk([[4.0, 2.5]], step=0.3, key=jax.random.key(1))
    scene = jaxabc.Scene.from_grid(g, (1.0, 2.0), (7.0, 2.0), movers=mv)
    path = np.array([[1.0, 2.0], [7.0, 2.0]], np.float32)
    keys = jax.random.split(jax.random.key(4), 3)
    # Fewer slots than rollouts: a finished rollout hands its slot to the waiting one.
    runs = _np(avoidance.simulate_batch(scene, path, keys, slots=2))
    one = jax.jit(lambda k: avoidance.simulate(scene, path, key=k))
    assert runs.usv.shape == (3, 480, 2) and runs.movers.shape == (3, 480, 1, 2)
    for b in range(3):
        want = _np(one(keys[b]))
        got = jax.tree_util.tree_map(lambda a, b=b: a[b], runs)
        np.testing.assert_array_equal(got.rule, want.rule)
        np.testing.assert_allclose(got.usv, want.usv, atol=1e-4)
        np.testing.assert_allclose(got.movers, want.movers, atol=1e-4)
        assert bool(got.reached) == bool(want.reached)
        assert bool(got.collided) == bool(want.collided)
        # Independent checks on the returned trajectories.
        sep = separation(got, mv)
        assert float(got.min_separation) == pytest.approx(sep, abs=1e-5)
        assert bool(got.collided) == (sep < 0)
        at_goal = np.linalg.norm(got.usv[-1].astype(np.float64) - [7.0, 2.0])
        assert bool(got.reached) == (at_goal <= avoidance.GOAL_TOLERANCE)
    assert runs.reached.all() and (runs.rule != KEEP).any()
    with pytest.raises(ValueError, match="^keys"):
        avoidance.simulate_batch(scene, path, jax.random.key(0))
    with pytest.raises(ValueError, match="^slots"):
        avoidance.simulate_batch(scene, path, keys, slots=0)


# --- trapped movers: predicted as they shuttle; known movers weigh more when nothing is safe ---


@functools.partial(jax.jit, static_argnames=("dt", "n"))
def _stepped(mv, padded, *, dt, n):
    """``(n, 2)``: the first mover's positions now and after each of ``n - 1`` steps of
    ``dt`` by jaxabc.movers.advance (the motion the predictions are checked against)."""
    from jaxabc import movers as mov

    h, w = (int(d) - 2 * clearance.PAD for d in padded.shape)

    def one(c, _):
        p, v = mov.advance(c[0], c[1], mv, jax.random.key(0), dt, padded, h, w)
        return (p, v), p[0]

    return jnp.concatenate([mv.pos[:1], jax.lax.scan(one, (mv.pos, mv.vel), None,
                                                     length=n - 1)[1]])


def test_shuttle_prediction_follows_the_simulated_motion():
    """A trapped mover's predicted centres (between its segment's ends, held for a step at
    each) against its motion stepped by jaxabc.movers.advance, from several places and
    headings, among them an end with the mover heading out (it turns on the next step) and in:
    exact with the hold, off by a step per turn without it."""
    from jaxabc import movers as mov

    g = np.ones((3, 5), bool)
    g[1, 1:4] = False  # a closed channel, x in [1, 4]: the mover shuttles on x in [1.4, 3.6]
    padded = clearance.pad_blocked(jnp.asarray(g))
    tau = np.linspace(0.0, 6.0, 61).astype(np.float32)  # the motion's own steps, dt = 0.1

    centres = jax.jit(avoidance._shuttle_centres)
    lagged = 0
    for x0, vx in ((2.0, 0.5), (3.0, -0.5), (1.5, -0.3), (3.3, 0.3), (3.6, 0.5), (3.6, -0.5),
                   (1.4, -0.3)):
        mv = Movers.constant_velocity([[x0, 1.5]], [[vx, 0.0]], radius=0.4)
        ends, hit = mov.trapped(mv, g)
        assert bool(hit[0])
        shuttle = jnp.where(hit[:, None, None], ends, jnp.nan)
        got = np.asarray(_stepped(mv, padded, dt=DT, n=len(tau)))
        x, y, on = centres(mv.pos, mv.vel, shuttle, jnp.asarray(tau), DT)
        assert bool(on[0])
        np.testing.assert_allclose(np.asarray(x[:, 0]), got[:, 0], atol=1e-4, err_msg=str(x0))
        np.testing.assert_allclose(np.asarray(y[:, 0]), 1.5, atol=1e-6)
        x, _, _ = centres(mv.pos, mv.vel, shuttle, jnp.asarray(tau), 0.0)
        lagged += float(np.max(np.abs(np.asarray(x[:, 0]) - got[:, 0]))) > abs(vx) * DT / 2
    assert lagged == 7  # without the hold: behind by at least half a step somewhere
    # A mover that is not trapped (NaN ends) is left to the straight-line prediction.
    mv = Movers.constant_velocity([[2.0, 1.5]], [[0.5, 0.0]], radius=0.4)
    _, _, on = avoidance._shuttle_centres(mv.pos, mv.vel, jnp.full((1, 2, 2), jnp.nan),
                                          jnp.asarray(tau))
    assert not bool(on[0])


def test_shuttle_hold_is_the_simulation_step():
    """The hold at each turn comes from the simulation's dt (a params.shuttle_hold of None),
    so at dt 0.05 the prediction of the env follows the motion stepped at 0.05; the params'
    bounce_step (0.1, what a prediction outside a simulation holds for) lags there."""
    dt = 0.05
    g = np.ones((3, 5), bool)
    g[1, 1:4] = False
    mv = Movers.constant_velocity([[2.0, 1.5]], [[0.5, 0.0]], radius=0.4)
    scene = jaxabc.Scene.from_grid(g, (1.5, 1.5), (3.5, 1.5), movers=mv)
    env = avoidance.make_env(scene, jnp.array([[1.5, 1.5], [3.5, 1.5]]), dt=dt)
    assert env.params.shuttle_hold == dt and AvoidParams().shuttle_hold is None
    assert avoidance.make_env(scene, jnp.array([[1.5, 1.5], [3.5, 1.5]]), dt=dt,
                              params=AvoidParams(shuttle_hold=0.3)).params.shuttle_hold == 0.3
    n = 121  # 6 time units of steps of 0.05: several turns
    tau = dt * np.arange(n, dtype=np.float32)
    got = np.asarray(_stepped(mv, env.padded, dt=dt, n=n))[:, 0]
    assert got.max() > 3.5 and got[-1] < 2.5  # to the far end and most of the way back
    x, _, on = avoidance._shuttle_centres(mv.pos, mv.vel, env.shuttle, jnp.asarray(tau),
                                          avoidance._hold(env.params))
    assert bool(on[0])
    np.testing.assert_allclose(np.asarray(x[:, 0]), got, atol=1e-4)
    x, _, _ = avoidance._shuttle_centres(mv.pos, mv.vel, env.shuttle, jnp.asarray(tau),
                                         avoidance._hold(AvoidParams()))
    assert np.max(np.abs(np.asarray(x[:, 0]) - got)) > 0.5 * dt * 0.5


def _cornered(params):
    """The vehicle on the straight track y = 0 at x = 0, stopped: a mover that stands still
    (constant velocity 0) 0.12 ahead, a random walker 0.06 behind, within ``buffer``: no
    action keeps it."""
    m = jnp.array([[0.42, 0.0], [-0.36, 0.0]], jnp.float32)
    vm = jnp.zeros((2, 2), jnp.float32)
    radius = jnp.array([0.3, 0.3], jnp.float32)
    walk = jnp.array([False, True])
    speed = jnp.array([0.0, 0.4], jnp.float32)
    veh = avoidance.Vehicle(jnp.zeros(2), jnp.array([1.0, 0.0]), jnp.float32(1.0),
                            jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.0),
                            jnp.float32(1.0))
    mv = avoidance.MoverView(m, vm, radius, jnp.ones(2, bool), walk, speed)
    obs = avoidance.Observation(veh, mv, jnp.asarray(False), jnp.asarray(False),
                                jnp.asarray(0, jnp.int32))
    return obs


def test_when_nothing_is_safe_the_known_mover_is_kept_clear(monkeypatch):
    params = AvoidParams()

    def track(sig, off):
        return sig, off

    obs = _cornered(params)
    sep = np.asarray(avoidance.separations(track, obs.vehicle, obs.movers, params))
    assert np.all(sep < params.buffer)  # nothing is safe from the walker's worst case
    still_only = obs.movers._replace(live=jnp.array([True, False]))
    sep_still = np.asarray(avoidance.separations(track, obs.vehicle, still_only, params))
    act = avoidance.choose(obs, track, params)
    assert sep_still[int(act.index)] >= params.buffer  # it does not run into the still mover
    # Without the weight on the known mover, the largest worst case over both runs into it.
    monkeypatch.setattr(avoidance, "W_CERTAIN", 0.0)
    act0 = avoidance.choose(obs, track, params)
    assert sep_still[int(act0.index)] < params.buffer


def test_the_paper_rule_leaves_trapped_movers_to_the_prediction():
    params = AvoidParams()

    def track(sig, off):
        return sig, off

    # The vehicle on the track y = 0 at x = 0 at full speed; a constant-velocity mover 1.4
    # ahead comes head-on.
    veh = avoidance.Vehicle(jnp.zeros(2), jnp.array([1.0, 0.0]), jnp.float32(1.0),
                            jnp.float32(1.0), jnp.float32(0.0), jnp.float32(0.0),
                            jnp.float32(1.0))
    mv = avoidance.MoverView(jnp.array([[1.4, 0.0]]), jnp.array([[-0.3, 0.0]]),
                             jnp.array([0.3]), jnp.ones(1, bool), jnp.zeros(1, bool),
                             jnp.zeros(1))
    obs = avoidance.Observation(veh, mv, jnp.asarray(False), jnp.asarray(False),
                                jnp.asarray(0, jnp.int32))
    rule, _ = avoidance.decide(veh.p, veh.e, veh.s_nom, mv.pos, mv.vel, mv.radius, mv.live,
                               obs.room_left, obs.room_right, params)
    assert int(rule) != avoidance.KEEP  # the paper's rule reacts to the mover
    act, _ = avoidance.rule_check(obs, track, params)
    assert int(act.rule) == int(rule)
    # The same mover known to shuttle between x = 1.2 and 1.6 (trapped): the rule no longer
    # reasons about it (its conflict point assumes a mover that keeps its velocity), and
    # going on is predicted safe (it turns back before the vehicle could reach it).
    trapped = obs._replace(movers=mv._replace(shuttle=jnp.array([[[1.2, 0.0], [1.6, 0.0]]])))
    act, ok = avoidance.rule_check(trapped, track, params)
    assert int(act.rule) == avoidance.KEEP and bool(ok)
    assert int(avoidance.choose(trapped, track, params).rule) == avoidance.KEEP
    # Within stop_distance the rule reasons about it again (there its stop and back-off kept
    # vehicles clear of trapped movers on the tuning scenes), and the prediction counts it
    # throughout: going on is not safe, and what is taken is.
    near = trapped._replace(movers=trapped.movers._replace(
        pos=jnp.array([[0.75, 0.0]]), shuttle=jnp.array([[[0.65, 0.0], [1.05, 0.0]]])))
    nv = near.movers
    assert 0.75 - 0.3 < params.stop_distance
    rule_near, _ = avoidance.decide(veh.p, veh.e, veh.s_nom, nv.pos, nv.vel, nv.radius,
                                    nv.live, near.room_left, near.room_right, params)
    act, ok = avoidance.rule_check(near, track, params)
    assert int(act.rule) == int(rule_near) != avoidance.KEEP
    sep = np.asarray(avoidance.separations(track, veh, nv, params))
    chosen = avoidance.choose(near, track, params)
    assert sep[0] < params.buffer <= sep[int(chosen.index)]
    # A vehicle that has waited for longer than patience without progress, with only trapped
    # movers near: there too the rule no longer sees the trapped mover (it would keep going,
    # which is not safe even by patient_buffer), and the prediction picks an action that
    # keeps patient_buffer, making at least as much progress as the one that keeps buffer.
    # Waited less, the rule reacts as before.
    for waited, rule_seen in ((params.patience - 0.1, int(rule_near)),
                              (params.patience + 0.1, avoidance.KEEP)):
        act, ok = avoidance.rule_check(near._replace(waited=jnp.float32(waited)), track, params)
        assert int(act.rule) == rule_seen
    patient = near._replace(waited=jnp.float32(params.patience + 0.1))
    act, ok = avoidance.rule_check(patient, track, params)
    assert sep[0] < params.patient_buffer and not bool(ok)
    got = avoidance.choose(patient, track, params)
    ks = avoidance._actions(params)[1]
    assert sep[int(got.index)] >= params.patient_buffer
    assert ks[int(got.index)] >= ks[int(chosen.index)]
    # Patience needs a trapped mover near, and only that mover is let off with
    # patient_buffer: a random walker near does not end it, but the action taken keeps
    # buffer from the walker's worst case (predicted for it alone).
    for walker_x in (-0.6, -2.5):
        both = jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([a, b]), nv,
            avoidance.MoverView(jnp.array([[walker_x, 0.0]]), jnp.zeros((1, 2)),
                                jnp.array([0.3]), jnp.ones(1, bool), jnp.ones(1, bool),
                                jnp.array([0.3]), jnp.full((1, 2, 2), jnp.nan)))
        assert bool(avoidance._patient(both, veh.p, params, patient.waited))
        got = avoidance.choose(patient._replace(movers=both), track, params)
        only = [both._replace(live=jnp.array([i == j for j in range(2)])) for i in range(2)]
        sep_t, sep_w = (np.asarray(avoidance.separations(track, veh, o, params)) for o in only)
        assert sep_t[int(got.index)] >= params.patient_buffer
        assert sep_w[int(got.index)] >= params.buffer
    far = nv._replace(pos=jnp.array([[2.5, 0.0]]))  # the trapped mover beyond safe_distance
    assert not bool(avoidance._patient(far, veh.p, params, patient.waited))
    assert not bool(avoidance._patient(nv, veh.p, params,
                                       jnp.float32(params.patience - 0.1)))


def test_progress_does_not_count_while_the_vehicle_is_patient():
    """Once patient (waited past patience with a trapped mover near), the vehicle's progress
    does not reset waited until no trapped mover is within safe_distance: it stays patient,
    and its finer prediction and smaller buffer for the trapped mover, while it squeezes
    past. Checked against the rule recomputed from the states."""
    g = np.zeros((20, 20), bool)
    g[8, 9] = g[8, 12] = True  # a mover shuttles between them: x in [10.4, 11.6], y = 11.5
    mv = Movers.constant_velocity([[11.0, 11.5]], [[0.5, 0.0]], radius=0.4)
    scene = _open_scene(movers=mv, grid=g, start=(10.5, 10.0), goal=(18.0, 10.0))
    path = jnp.array([[10.5, 10.0], [18.0, 10.0]])
    env = avoidance.make_env(scene, path, dt=DT)
    assert bool(avoidance._shuttling(env.shuttle)[0])
    params = env.params
    obs, st = avoidance.reset(jax.random.key(0), scene, env)
    keys = jax.random.split(jax.random.key(1), 100)
    step = jax.jit(lambda k, s, a: avoidance.step(k, s, a, env))

    def act(code, k):
        return avoidance.Action(jnp.int32(code), jnp.float32(k), jnp.float32(0.0), jnp.int32(0))

    plan = [act(STOP, 0.0)] * 40 + [act(KEEP, 1.0)] * 60
    p = np.asarray(scene.start, np.float64)
    mark, since, held_progress = 0.0, 0.0, 0
    for i, a in enumerate(plan):
        near = np.linalg.norm(np.asarray(st.pos[0]) - p) < params.safe_distance
        held = (float(st.t) - since > params.patience) and near
        obs, st, frame = step(keys[i], st, a)
        sig = float(st.sigma)
        if sig > mark + avoidance.PROGRESS:
            if held:
                held_progress += 1
            else:
                mark, since = sig, float(st.t)
        assert abs(float(obs.waited) - (float(st.t) - since)) < 1e-4, i
        p = np.asarray(frame.usv, np.float64)
    assert held_progress >= 5  # it got on while patient and stayed patient ...
    assert float(obs.waited) < 0.35  # ... and left patience behind with the trapped mover


def test_waited_counts_the_time_since_the_last_progress_along_the_path():
    scene = _open_scene(goal=(10.0, 10.0))
    path = jnp.array([[2.0, 10.0], [10.0, 10.0]])
    env = avoidance.make_env(scene, path, dt=DT)
    obs, st = avoidance.reset(jax.random.key(0), scene, env)
    assert float(obs.waited) == 0.0
    keys = jax.random.split(jax.random.key(1), 80)

    def act(code, k):
        return avoidance.Action(jnp.int32(code), jnp.float32(k), jnp.float32(0.0), jnp.int32(0))

    seen = []
    # 20 steps stopping (from full speed: about 0.25 cells of progress first), 20 backing
    # off, then 40 at nominal speed (0.1 cells a step).
    plan = [act(STOP, 0.0)] * 20 + [act(BACK, -1.0)] * 20 + [act(KEEP, 1.0)] * 40
    for i, a in enumerate(plan):
        obs, st, _ = avoidance.step(keys[i], st, a, env)
        seen.append((float(st.sigma), float(st.t), float(obs.waited)))
    sig, t, waited = (np.array(c) for c in zip(*seen, strict=True))
    # Independently: the time since the arc length last exceeded the previous mark by
    # PROGRESS (marks start at 0).
    mark, since, want = 0.0, 0.0, []
    for s_i, t_i in zip(sig, t, strict=True):
        if s_i > mark + avoidance.PROGRESS:
            mark, since = s_i, t_i
        want.append(t_i - since)
    np.testing.assert_allclose(waited, want, atol=1e-5)
    assert waited.max() > 3.0  # it grew while stopped and backing off ...
    assert waited[-1] < 0.35  # ... and is small again once the vehicle gets on
