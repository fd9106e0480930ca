"""Moving obstacles: the padded Movers pytree, their motion (constant velocity and the
four-direction random walk, reversing at obstacles), Eq. 8-10 screening, prediction, Scene
validation of ``movers=`` and batching scenes with different mover counts.

Clearances are checked with the independent numpy reference (``reference.point_clearance``)."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import clearance, movers
from jaxabc.movers import Movers

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

COMPASS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], np.float64)


def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


@partial(jax.jit, static_argnames=("steps", "dt"))
def roll(mv, grid, key, steps, dt):
    """``steps`` calls of movers.advance from the movers' own state; (T, M, 2) twice."""
    h, w = grid.shape
    padded = clearance.pad_blocked(grid)

    def body(carry, k):
        pos, vel = movers.advance(carry[0], carry[1], mv, k, dt, padded, h, w)
        return (pos, vel), (pos, vel)

    _, (pos, vel) = jax.lax.scan(body, (jnp.asarray(mv.pos), jnp.asarray(mv.vel)),
                                 jax.random.split(key, steps))
    return pos, vel


def wall_grid():
    """10x10 map with column 7 blocked (x in [7, 8]) and a block at rows 0-1, cols 2-3."""
    g = np.zeros((10, 10), bool)
    g[:, 7] = True
    g[0:2, 2:4] = True
    return g


# --------------------------------------------------------------------------------------------
# Construction
# --------------------------------------------------------------------------------------------


def test_random_walk_fields():
    pos = [[1.5, 2.5], [3.5, 4.5], [5.5, 1.5]]
    mv = Movers.random_walk(pos, radius=0.4, step=0.7, turn_time=3.0, key=jax.random.key(5))
    assert mv.pos.shape == (3, 2) and mv.vel.shape == (3, 2)
    for name in ("radius", "speed", "turn_time", "walk", "mask"):
        assert getattr(mv, name).shape == (3,), name
    assert mv.pos.dtype == np.float32 and mv.vel.dtype == np.float32
    assert mv.radius.dtype == np.float32 and mv.walk.dtype == bool and mv.mask.dtype == bool
    np.testing.assert_array_equal(mv.pos, np.array(pos, np.float32))
    np.testing.assert_allclose(mv.radius, 0.4)
    np.testing.assert_allclose(mv.speed, 0.7)
    np.testing.assert_allclose(mv.turn_time, 3.0)
    assert mv.walk.all() and mv.mask.all() and mv.count == 3
    # Each initial velocity is one of the four compass directions times the speed.
    d = np.abs(mv.vel[:, None, :] / 0.7 - COMPASS[None]).max(-1)
    assert np.all(d.min(1) < 1e-6)
    # Per-mover values, and a single point.
    mv2 = Movers.random_walk(pos, radius=[0.1, 0.2, 0.3], step=[0.5, 1.0, 1.5])
    np.testing.assert_allclose(mv2.radius, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(np.linalg.norm(mv2.vel, axis=1), [0.5, 1.0, 1.5], rtol=1e-6)
    assert Movers.random_walk([2.0, 3.0]).pos.shape == (1, 2)


def test_random_walk_initial_directions_depend_on_key():
    pos = np.stack([np.arange(20) + 0.5, np.full(20, 2.5)], -1)
    a = Movers.random_walk(pos, key=jax.random.key(0))
    b = Movers.random_walk(pos, key=jax.random.key(1))
    assert not np.array_equal(a.vel, b.vel)
    np.testing.assert_array_equal(a.vel, Movers.random_walk(pos, key=jax.random.key(0)).vel)


def test_constant_velocity_fields():
    mv = Movers.constant_velocity([[1.0, 1.0], [2.0, 2.0]], [[3.0, 4.0], [0.0, -0.5]],
                                  radius=0.25)
    assert mv.pos.shape == (2, 2) and mv.pos.dtype == np.float32
    np.testing.assert_allclose(mv.vel, [[3, 4], [0, -0.5]])
    np.testing.assert_allclose(mv.speed, [5.0, 0.5])
    np.testing.assert_allclose(mv.radius, 0.25)
    assert not mv.walk.any() and mv.mask.all() and mv.count == 2


@pytest.mark.parametrize("args, kwargs", [
    (([[1, 1], [2, 2]], [[1, 0]]), {}),  # velocities do not match
    (([[1, 1, 1]], [[1, 0, 0]]), {}),  # not (M, 2)
    (([[np.nan, 1]], [[1, 0]]), {}),
    (([[1, 1]], [[np.inf, 0]]), {}),
    (([[1, 1]], [[1, 0]]), {"radius": -0.1}),
])
def test_constant_velocity_rejects_bad_input(args, kwargs):
    with pytest.raises(ValueError):
        Movers.constant_velocity(*args, **kwargs)


def test_random_walk_rejects_bad_input():
    with pytest.raises(ValueError, match="positions"):
        Movers.random_walk(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="step"):
        Movers.random_walk([[1, 1]], step=-1.0)
    with pytest.raises(ValueError, match="radius"):
        Movers.random_walk([[1, 1]], radius=np.nan)


def test_none_pad_concat():
    z = Movers.none()
    assert z.pos.shape == (0, 2) and z.mask.shape == (0,) and z.count == 0
    a = Movers.constant_velocity([[1.0, 2.0], [3.0, 4.0]], [[1.0, 0.0], [0.0, 1.0]])
    b = Movers.random_walk([[5.0, 6.0]], step=0.5)
    ab = a.concat(b)
    assert ab.count == 3 and ab.pos.shape == (3, 2)
    np.testing.assert_array_equal(ab.walk, [False, False, True])
    p = ab.pad(5)
    assert p.pos.shape == (5, 2) and p.radius.shape == (5,)
    np.testing.assert_array_equal(p.mask, [True, True, True, False, False])
    np.testing.assert_array_equal(p.pos[:3], ab.pos)
    assert p.count == 3
    for f_pad, f in zip(p, ab, strict=True):
        assert f_pad.dtype == f.dtype
    assert z.pad(2).count == 0 and z.pad(2).pos.shape == (2, 2)
    with pytest.raises(ValueError, match="pad"):
        ab.pad(2)


# --------------------------------------------------------------------------------------------
# Motion
# --------------------------------------------------------------------------------------------


def test_advance_constant_velocity_free_space():
    grid = jnp.zeros((10, 10), bool)
    mv = Movers.constant_velocity([[3.0, 3.0], [6.0, 5.0]], [[0.5, 0.25], [-0.4, 0.0]])
    pos, vel = roll(mv, grid, jax.random.key(0), steps=10, dt=0.1)
    pos, vel = np.asarray(pos, np.float64), np.asarray(vel, np.float64)
    t = 0.1 * (np.arange(10) + 1)
    want = np.asarray(mv.pos)[None] + t[:, None, None] * np.asarray(mv.vel)[None]
    np.testing.assert_allclose(pos, want, atol=1e-5)
    np.testing.assert_allclose(vel, np.broadcast_to(mv.vel, vel.shape), atol=0)


def test_advance_reverses_at_walls_and_never_enters_them():
    g = wall_grid()
    radius = 0.3
    # Eastward towards the wall at x = 7, then back west to the map border at x = 0.
    mv = Movers.constant_velocity([[5.5, 5.5], [1.5, 3.5]], [[1.0, 0.0], [0.0, 0.9]],
                                  radius=radius)
    pos, vel = roll(mv, jnp.asarray(g), jax.random.key(0), steps=200, dt=0.1)
    pos, vel = np.asarray(pos, np.float64), np.asarray(vel, np.float64)
    clear = ref.point_clearance(g, pos.reshape(-1, 2))
    assert clear.min() >= radius - 1e-5
    x = pos[:, 0, 0]
    assert x.max() <= 7 - radius + 1e-5 and x.max() > 7 - radius - 0.1 - 1e-5
    assert x.min() >= radius - 1e-5 and x.min() < radius + 0.1 + 1e-5
    flips = np.sum(np.diff(np.sign(vel[:, 0, 0])) != 0)
    assert flips >= 2  # reversed at the wall and at the border
    np.testing.assert_allclose(np.abs(vel[:, 0, 0]), 1.0)
    np.testing.assert_allclose(vel[:, 0, 1], 0.0)
    assert np.all(np.abs(pos[:, 0, 1] - 5.5) < 1e-5)
    # The northbound mover bounces between the border (y = 10) and the block (y = 8 at x in
    # [2, 4]); it is at x = 1.5, so only the border matters.
    y = pos[:, 1, 1]
    assert y.max() <= 10 - radius + 1e-5 and y.min() >= radius - 1e-5
    assert np.sum(np.diff(np.sign(vel[:, 1, 1])) != 0) >= 2


def test_random_walkers_stay_in_free_water():
    scene = jaxabc.scenes.paper_movers(1, step=1.0, turn_time=1.0)
    g = np.asarray(scene.grid)
    mv = _np(scene.movers)
    pos, vel = roll(mv, jnp.asarray(g), jax.random.key(3), steps=1500, dt=0.1)
    pos, vel = np.asarray(pos, np.float64), np.asarray(vel, np.float64)
    m = mv.pos.shape[0]
    flat = pos.reshape(-1, 2)
    assert np.all((flat >= 0) & (flat <= 20))
    clear = ref.point_clearance(g, flat).reshape(-1, m)
    assert clear.min() >= mv.radius.min() - 1e-5
    # Velocity: always a compass direction times the speed.
    d = np.abs(vel[:, :, None, :] / mv.speed[None, :, None, None] - COMPASS[None, None])
    assert np.all(d.max(-1).min(-1) < 1e-5)
    # They really wander: every walker changes direction and covers some ground.
    for j in range(m):
        assert len({tuple(v) for v in np.round(vel[:, j], 4)}) >= 3
        assert np.ptp(pos[:, j], axis=0).max() > 1.0


def test_padded_slots_never_move():
    g = jnp.zeros((10, 10), bool)
    live = Movers.random_walk([[5.5, 5.5]], step=1.0, turn_time=0.5)
    mv = live.pad(3)
    # Give the padding slots a position and a velocity: they still must not move.
    mv = mv._replace(pos=np.array([[5.5, 5.5], [2.0, 2.0], [0.0, 0.0]], np.float32),
                     vel=np.array(mv.vel[:1].tolist() + [[1.0, 0.0], [0.0, 1.0]], np.float32),
                     speed=np.array([1.0, 1.0, 1.0], np.float32),
                     walk=np.array([True, True, False]))
    pos, vel = roll(mv, g, jax.random.key(1), steps=100, dt=0.1)
    pos, vel = np.asarray(pos), np.asarray(vel)
    np.testing.assert_array_equal(pos[:, 1], np.broadcast_to([2.0, 2.0], (100, 2)))
    np.testing.assert_array_equal(pos[:, 2], 0.0)
    np.testing.assert_array_equal(vel[:, 1:], 0.0)
    assert np.ptp(pos[:, 0], axis=0).max() > 0.5  # the live one does move


def test_advance_with_no_movers():
    g = jnp.zeros((6, 6), bool)
    pos, vel = movers.advance(jnp.zeros((0, 2)), jnp.zeros((0, 2)), _np(Movers.none()),
                              jax.random.key(0), 0.1, clearance.pad_blocked(g), 6, 6)
    assert pos.shape == (0, 2) and vel.shape == (0, 2)


# --------------------------------------------------------------------------------------------
# Screening (Eq. 8-10) and prediction
# --------------------------------------------------------------------------------------------


def _screen(positions, usv, target, d_usv=5.0, d_line=3.0, mask=None):
    mv = Movers.constant_velocity(positions, np.zeros((len(positions), 2)))
    if mask is not None:
        mv = mv._replace(mask=np.asarray(mask))
    return np.asarray(movers.screen(mv, jnp.asarray(usv, jnp.float32),
                                    jnp.asarray(target, jnp.float32), d_usv, d_line))


def test_screen_horizontal_line():
    # Near the vehicle (1.41 < 5); near the line (1 < 3) but 8.06 from the vehicle;
    # far from both (10 from the vehicle, 6 from the line).
    got = _screen([[1.0, 1.0], [8.0, 1.0], [8.0, 6.0]], (0.0, 0.0), (10.0, 0.0))
    np.testing.assert_array_equal(got, [True, True, False])
    # Near the vehicle even though far off the line; on the far side of the line.
    got = _screen([[-2.0, 4.0], [6.0, -2.9], [6.0, -3.1]], (0.0, 0.0), (10.0, 0.0))
    np.testing.assert_array_equal(got, [True, True, False])


def test_screen_vertical_line():
    got = _screen([[3.0, 1.0], [3.0, 8.0], [8.0, 8.0]], (2.0, 0.0), (2.0, 10.0))
    np.testing.assert_array_equal(got, [True, True, False])
    # Pointing south, and a diagonal line (x = y): (7, 5) is sqrt(2) off it, 7.07 away.
    got = _screen([[3.0, 1.0], [3.0, -8.0], [8.0, -8.0]], (2.0, 0.0), (2.0, -10.0))
    np.testing.assert_array_equal(got, [True, True, False])
    got = _screen([[7.0, 5.0], [9.0, 3.0]], (0.0, 0.0), (10.0, 10.0))
    np.testing.assert_array_equal(got, [True, False])


def test_screen_thresholds_and_padding():
    # Exactly at a threshold is outside (strict <).
    got = _screen([[5.0, 0.0], [8.0, 3.0], [8.0, 2.99]], (0.0, 0.0), (10.0, 0.0), 5.0, 3.0)
    np.testing.assert_array_equal(got, [True, False, True])  # (5, 0) is on the line
    got = _screen([[1.0, 1.0], [1.0, 1.0]], (0.0, 0.0), (10.0, 0.0), mask=[True, False])
    np.testing.assert_array_equal(got, [True, False])


def test_point_line_distance_by_hand():
    p = jnp.array([[3.0, 4.0], [0.0, 5.0], [-1.0, -1.0]])
    d = np.asarray(movers.point_line_distance(p, jnp.array([0.0, 0.0]), jnp.array([0.0, 2.0])))
    np.testing.assert_allclose(d, [3.0, 0.0, 1.0], atol=1e-6)
    d = np.asarray(movers.point_line_distance(p, jnp.array([0.0, 0.0]), jnp.array([1.0, 1.0])))
    np.testing.assert_allclose(d, [1 / math.sqrt(2), 5 / math.sqrt(2), 0.0], atol=1e-6)
    same = movers.point_line_distance(p, jnp.array([1.0, 1.0]), jnp.array([1.0, 1.0]))
    np.testing.assert_allclose(np.asarray(same), [math.hypot(2, 3), math.hypot(1, 4),
                                                  math.hypot(2, 2)], atol=1e-6)


def test_predict_by_hand():
    cv = Movers.constant_velocity([[1.0, 2.0]], [[0.5, -1.0]], radius=0.3)
    rw = Movers.random_walk([[4.0, 4.0]], radius=0.2, step=0.6)
    mv = cv.concat(rw)
    t = jnp.array([0.0, 2.0])
    centres, radii = movers.predict(mv, t, 1.5)
    centres, radii = np.asarray(centres), np.asarray(radii)
    assert centres.shape == (2, 2, 2) and radii.shape == (2, 2)
    np.testing.assert_allclose(centres[:, 0], [[1.0, 2.0], [2.0, 0.0]], atol=1e-6)
    np.testing.assert_allclose(centres[:, 1], [[4.0, 4.0], [4.0, 4.0]], atol=1e-6)
    np.testing.assert_allclose(radii[:, 0], 0.3, atol=1e-6)
    np.testing.assert_allclose(radii[:, 1], 0.2 + 0.6 * 1.5, atol=1e-6)


# --------------------------------------------------------------------------------------------
# Scenes with movers
# --------------------------------------------------------------------------------------------


def test_scene_accepts_movers():
    mv = Movers.random_walk([[5.5, 5.5], [1.5, 8.5]])
    scene = jaxabc.Scene.from_grid(wall_grid(), (0.5, 0.5), (5.5, 9.5), movers=mv)
    assert scene.movers.pos.shape == (2, 2) and isinstance(scene.movers.pos, jax.Array)
    assert scene.movers.count == 2
    np.testing.assert_array_equal(np.asarray(scene.movers.pos), mv.pos)
    empty = jaxabc.Scene.from_grid(wall_grid(), (0.5, 0.5), (5.5, 9.5))
    assert empty.movers.pos.shape == (0, 2) and empty.movers.count == 0
    # Padding slots (at (0, 0), on the border) are not validated.
    padded = jaxabc.Scene.from_grid(wall_grid(), (0.5, 0.5), (5.5, 9.5), movers=mv.pad(4))
    assert padded.movers.pos.shape == (4, 2) and padded.movers.count == 2


@pytest.mark.parametrize("pos", [
    [7.5, 5.5],  # inside the blocked column
    [2.5, 9.5],  # inside the top-left block
    [7.0, 5.5],  # on the wall's edge
    [-1.0, 5.0], [5.0, 10.5], [11.0, 2.0], [3.0, -0.2],  # outside the map
    [0.0, 5.0],  # on the map border
])
def test_scene_rejects_mover_off_free_water(pos):
    mv = Movers.random_walk([[5.5, 5.5], pos])
    with pytest.raises(ValueError, match="movers"):
        jaxabc.Scene.from_grid(wall_grid(), (0.5, 0.5), (5.5, 9.5), movers=mv)


def test_scene_rejects_non_movers():
    with pytest.raises(ValueError, match="movers"):
        jaxabc.Scene.from_grid(wall_grid(), (0.5, 0.5), (5.5, 9.5), movers=[[1.0, 1.0]])


def test_stack_scenes_pads_movers():
    g = wall_grid()
    counts = (0, 2, 3)
    pts = [[5.5, 5.5], [1.5, 3.5], [4.5, 2.5]]
    scenes = [jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 9.5),
                                     movers=Movers.random_walk(pts[:n]) if n else None)
              for n in counts]
    b = jaxabc.stack_scenes(scenes)
    assert b.movers.pos.shape == (3, 3, 2)
    assert b.movers.mask.shape == (3, 3) and b.movers.radius.shape == (3, 3)
    mask = np.asarray(b.movers.mask)
    np.testing.assert_array_equal(mask.sum(1), counts)
    np.testing.assert_array_equal(mask, [[False] * 3, [True, True, False], [True] * 3])
    np.testing.assert_array_equal(np.asarray(b.movers.pos[1, :2]), np.array(pts[:2], np.float32))
    np.testing.assert_array_equal(np.asarray(b.movers.pos[2]), np.array(pts, np.float32))
    # Order does not matter, and scenes without movers stack among themselves.
    b2 = jaxabc.stack_scenes(scenes[::-1])
    np.testing.assert_array_equal(np.asarray(b2.movers.mask).sum(1), counts[::-1])
    b0 = jaxabc.stack_scenes([scenes[0], scenes[0]])
    assert b0.movers.pos.shape == (2, 0, 2)


@pytest.mark.parametrize("i, count", [(1, 4), (2, 5), (3, 6), (4, 3)])
def test_paper_movers(i, count):
    scene = jaxabc.scenes.paper_movers(i)
    mv = _np(scene.movers)
    g = np.asarray(scene.grid)
    np.testing.assert_array_equal(g, jaxabc.scenes.paper(i).grid)
    assert mv.count == count and mv.walk.all()
    clear = ref.point_clearance(g, mv.pos)
    assert clear.min() >= mv.radius.max()
    s, t = np.asarray(scene.start, np.float64), np.asarray(scene.goal, np.float64)
    d = t - s
    line = np.abs(d[0] * (mv.pos[:, 1] - s[1]) - d[1] * (mv.pos[:, 0] - s[0])) / np.hypot(*d)
    assert line.max() < 3.0  # near the start-goal diagonal
    assert np.linalg.norm(mv.pos - s, axis=1).min() > 4
    assert np.linalg.norm(mv.pos - t, axis=1).min() > 4


def test_random_walk_radius_per_mover_and_empty_lists():
    with pytest.raises(ValueError, match="radius: expected a scalar or one value per mover"):
        Movers.random_walk([(1.0, 1.0), (2.0, 2.0)], radius=[0.3, 0.3, 0.3])
    with pytest.raises(ValueError, match="step"):
        Movers.random_walk([(1.0, 1.0)], step="fast")
    mv = Movers.random_walk([(1.0, 1.0), (2.0, 2.0)], radius=[0.2, 0.4])
    np.testing.assert_allclose(mv.radius, [0.2, 0.4])
    for empty in (Movers.random_walk([]), Movers.constant_velocity([], [])):
        assert empty.pos.shape == (0, 2) and empty.count == 0
    g = np.zeros((6, 6), bool)
    s = jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 5.5), movers=Movers.random_walk([]))
    assert s.movers.pos.shape == (0, 2)


def test_random_movers_places_movers_where_they_matter():
    from jaxabc import gridsearch

    on_route = 0
    for seed in range(2):
        a = jaxabc.scenes.random_movers(jax.random.key(seed))
        if seed == 0:  # a deterministic function of the key
            b = jaxabc.scenes.random_movers(jax.random.key(seed))
            np.testing.assert_array_equal(np.asarray(a.grid), np.asarray(b.grid))
            np.testing.assert_array_equal(np.asarray(a.movers.pos), np.asarray(b.movers.pos))
        mv = a.movers
        live = np.asarray(mv.mask)
        assert 3 <= live.sum() <= 6 and live.shape == (6,)
        pos = np.asarray(mv.pos)[live]
        rad = np.asarray(mv.radius)[live]
        assert np.all((rad >= 0.3) & (rad <= 0.5))
        for p in (np.asarray(a.start), np.asarray(a.goal)):
            assert np.linalg.norm(pos - p, axis=1).min() > 3.0
        # Free water around each mover (brute force against the blocked cells).
        g = np.asarray(a.grid)
        assert np.all(ref.point_clearance(g, pos) >= rad - 1e-6)
        pts, _, ok = gridsearch.grid_route(g, a.start, a.goal, 80)
        assert bool(ok)
        d = np.linalg.norm(pos[:, None] - np.asarray(pts)[None], axis=-1).min(1)
        assert d.max() <= 2.5 + 1e-6  # every mover near the route
        on_route += int(np.sum(d < 0.5))
    assert on_route > 0
    assert set(jaxabc.scenes.TUNING_SEEDS).isdisjoint(jaxabc.scenes.HELD_OUT_SEEDS)
    with pytest.raises(ValueError, match="^movers"):
        jaxabc.scenes.random_movers(jax.random.key(0), movers=(4, 2))
    with pytest.raises(ValueError, match="^radius"):
        jaxabc.scenes.random_movers(jax.random.key(0), radius=(0.0, 0.3))


def _add_movers_map():
    """A 16 x 24 map with a few walls (row 0 at the top), start top-left, goal bottom-right."""
    g = np.zeros((16, 24), bool)
    g[3:12, 6] = True
    g[5:16, 12] = True
    g[0:9, 17] = True
    g[12, 15:21] = True
    return g


def test_add_movers_places_movers_on_a_map_of_your_own():
    g = _add_movers_map()
    base = jaxabc.Scene.from_grid(g, (0.5, 15.5), (23.5, 0.5), margin=0.2, usv_speed=1.5)
    h, w = g.shape
    # Independent: cells on some shortest 8-connected route (no corner cutting), by Dijkstra.
    d_start = ref.octile_distances(g, (0, 0))
    d_goal = ref.octile_distances(g, (h - 1, w - 1))
    best = d_start[h - 1, w - 1]
    on_cells = np.argwhere(np.abs(d_start + d_goal - best) < 1e-6)
    on_xy = np.stack([on_cells[:, 1] + 0.5, h - on_cells[:, 0] - 0.5], -1)
    on_route = 0
    for seed in range(3):
        sc = jaxabc.scenes.add_movers(jax.random.key(seed), base, movers=(3, 5))
        for f in ("grid", "start", "goal", "margin", "usv_speed", "current", "sdf"):
            np.testing.assert_array_equal(np.asarray(getattr(sc, f)), np.asarray(getattr(base, f)))
        mv = sc.movers
        live = np.asarray(mv.mask)
        assert live.shape == (5,) and 3 <= live.sum() <= 5 and sc.movers.count == live.sum()
        pos = np.asarray(mv.pos)[live]
        rad = np.asarray(mv.radius)[live]
        assert np.all((rad >= 0.3) & (rad <= 0.5))
        for p in (np.asarray(sc.start), np.asarray(sc.goal)):
            assert np.linalg.norm(pos - p, axis=1).min() > 3.0
        assert np.all(ref.point_clearance(g, pos) >= rad - 1e-6)  # free water (brute force)
        d = np.linalg.norm(pos[:, None] - on_xy[None], axis=-1).min(1)
        assert d.max() <= 2.5 + 1e-6  # near a shortest route
        on_route += int(np.sum(d < 1e-6))
        for i in range(len(pos)):
            for j in range(i):
                assert np.linalg.norm(pos[i] - pos[j]) >= 2 * (rad[i] + rad[j]) + 0.5 - 1e-5
        if seed == 0:  # a deterministic function of the key and the scene
            again = jaxabc.scenes.add_movers(jax.random.key(seed), base, movers=(3, 5))
            for a, b in zip(again.movers, mv, strict=True):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            runs = jaxabc.simulate_batch(sc, jaxabc.solve(sc, key=jax.random.key(0)).path,
                                         jax.random.split(jax.random.key(1), 2))
            assert runs.movers.shape[2] == 5  # the scene simulates as it is
    assert on_route > 0


def test_add_movers_errors():
    g = _add_movers_map()
    base = jaxabc.Scene.from_grid(g, (0.5, 15.5), (23.5, 0.5))
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="^scene: has movers"):
        jaxabc.scenes.add_movers(key, jaxabc.scenes.add_movers(key, base))
    with pytest.raises(ValueError, match="^scene: expected an unbatched"):
        jaxabc.scenes.add_movers(key, jaxabc.stack_scenes([base, base]))
    with pytest.raises(ValueError, match="^scene: expected a jaxabc.Scene"):
        jaxabc.scenes.add_movers(key, g)
    with pytest.raises(ValueError, match="^max_tries"):
        jaxabc.scenes.add_movers(key, base, max_tries=0)
    with pytest.raises(ValueError, match="^radius"):
        jaxabc.scenes.add_movers(key, base, radius=(0.5, 0.3))
    with pytest.raises(ValueError, match="^turn_time"):
        jaxabc.scenes.add_movers(key, base, turn_time=0.0)
    walled = g.copy()
    walled[:, 12] = True
    with pytest.raises(RuntimeError, match="cannot be reached"):
        jaxabc.scenes.add_movers(key, jaxabc.Scene.from_grid(walled, (0.5, 15.5), (23.5, 0.5)))
    close = jaxabc.Scene.from_grid(g, (0.5, 15.5), (3.5, 15.5))  # no water 3 cells from both
    with pytest.raises(RuntimeError, match="no placement"):
        jaxabc.scenes.add_movers(key, close, max_tries=3)


# --- trapped movers -----------------------------------------------------------------------


def test_trapped_shuttle_ends_at_the_walls():
    # A closed channel x in [1, 6], y in [1, 2]: a constant-velocity mover turns where its disc
    # would touch a wall, so it shuttles between x = 1 + r and x = 6 - r (to within one step).
    g = np.ones((3, 7), bool)
    g[1, 1:6] = False
    r, v, dt = 0.4, 0.5, 0.1
    mv = Movers.constant_velocity([[3.0, 1.5], [2.0, 1.5]], [[v, 0.0], [0.0, 0.0]], radius=r)
    mv = mv.concat(Movers.random_walk([[4.0, 1.5]], radius=0.3, step=0.5)).pad(4)
    # The segment (4.2 cells) is longer than TRAP_LENGTH: trapped only without the bound.
    ends, hit = movers.trapped(mv, g, dt=dt, steps=200, max_length=np.inf)  # 2 turns: ~140
    assert np.asarray(hit).tolist() == [True, False, False, False]  # not: still, walker, pad
    assert not bool(movers.trapped(mv, g, dt=dt, steps=100, max_length=np.inf)[1][0])  # 1 turn
    assert movers.TRAP_LENGTH < 4.2
    assert not bool(movers.trapped(mv, g, dt=dt)[1][0])
    xs = sorted(np.asarray(ends[0, :, 0]).tolist())
    assert abs(xs[0] - (1 + r)) <= v * dt + 1e-5 and abs(xs[1] - (6 - r)) <= v * dt + 1e-5
    np.testing.assert_allclose(np.asarray(ends[0, :, 1]), 1.5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ends[1]), [[2.0, 1.5], [2.0, 1.5]], atol=1e-6)


def test_a_slow_mover_on_a_short_segment_is_trapped():
    # A channel x in [1, 3]: the mover's disc turns it at 1 + r and 3 - r, a segment of 1.2
    # cells. At speed 0.1 it turns after 6 time units and again 12 later, past the first 100
    # steps (the old test). Trapped by its segment's length, whatever its speed.
    g = np.ones((3, 5), bool)
    g[1, 1:3] = False
    r, v = 0.4, 0.1
    mv = Movers.constant_velocity([[2.0, 1.5]], [[v, 0.0]], radius=r)
    ends, hit = movers.trapped(mv, g)
    assert bool(hit[0])
    xs = sorted(np.asarray(ends[0, :, 0]).tolist())
    assert abs(xs[0] - (1 + r)) <= v * 0.1 + 1e-5 and abs(xs[1] - (3 - r)) <= v * 0.1 + 1e-5
    assert not bool(movers.trapped(mv, g, steps=100, max_length=np.inf)[1][0])  # the old test
    assert not bool(movers.trapped(mv, g, max_length=1.0)[1][0])  # longer than that bound


def test_a_mover_that_turns_once_is_not_trapped():
    g = np.zeros((4, 30), bool)
    mv = Movers.constant_velocity([[2.0, 2.0]], [[-0.5, 0.0]], radius=0.4)  # turns at x = 0.4
    ends, hit = movers.trapped(mv, g, steps=100)  # then 5 cells east: no second turn
    assert not bool(hit[0])
    assert float(np.min(ends[0, :, 0])) == pytest.approx(0.4, abs=0.05 + 1e-5)


def _segment_box_distance(a, b, x0, y0, n=2001):
    """Distance from the segment a-b to the square [x0, x0+1] x [y0, y0+1] by dense sampling
    of the segment (NumPy)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    p = a + t * (b - a)
    dx = np.maximum(np.maximum(x0 - p[:, 0], p[:, 0] - x0 - 1), 0)
    dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y0 - 1), 0)
    return float(np.min(np.hypot(dx, dy)))


def test_segment_cells_match_dense_sampling():
    rng = np.random.default_rng(3)
    h, w = 6, 7
    ends = rng.uniform([0, 0], [w, h], size=(5, 2, 2)).astype(np.float32)
    ends[1, 1] = ends[1, 0]  # a point
    ends[2, 1, 0] = ends[2, 0, 0]  # vertical
    radius = rng.uniform(0.2, 0.6, size=5).astype(np.float32)
    cells = np.asarray(movers.segment_cells(ends, radius, (h, w)))
    checked = 0
    for i in range(5):
        for r in range(h):
            for c in range(w):
                d = _segment_box_distance(ends[i, 0].astype(np.float64),
                                          ends[i, 1].astype(np.float64), c, h - 1 - r)
                if abs(d - radius[i]) > 2e-3:  # the sampling resolves the rest
                    assert cells[i, r, c] == (d < radius[i]), (i, r, c, d)
                    checked += 1
    assert checked > 150
