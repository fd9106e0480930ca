"""Water currents: field builders, bilinear lookup, the heading-corrected motion model, travel
time and energy along a path, the current-aware segment cost, and Scene validation of
``current=`` / ``usv_speed=``.

Travel times are checked against an independent numpy integration written here (fine
sampling of the path, scipy's bilinear ``map_coordinates`` for the gridded field)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

import jaxabc
from jaxabc import currents
from jaxabc.cost import CostParams, polygon_terms, segment_terms

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

S2 = math.sqrt(0.5)


# --------------------------------------------------------------------------------------------
# Independent reference: bilinear field lookup and travel-time integration (numpy / scipy)
# --------------------------------------------------------------------------------------------


def bilinear(field, pts):
    """Bilinear lookup of an ``(H, W, 2)`` cell-centre field at world points, clamped."""
    field = np.asarray(field, np.float64)
    h, w = field.shape[:2]
    pts = np.asarray(pts, np.float64).reshape(-1, 2)
    coords = np.stack([h - 0.5 - pts[:, 1], pts[:, 0] - 0.5])  # (row, col)
    coords[0] = np.clip(coords[0], 0, h - 1)
    coords[1] = np.clip(coords[1], 0, w - 1)
    return np.stack([map_coordinates(field[..., k], coords, order=1, mode="nearest")
                     for k in range(2)], -1)


def ref_travel_time(path, field, speed, max_crab=math.pi / 3, ds=0.005):
    """Time along ``path`` at through-water ``speed``: s = c.e + sqrt(V^2 - (c x e)^2),
    dt = ds / s; ``inf`` if a sample needs a crab angle beyond ``max_crab`` or stalls."""
    path = np.asarray(path, np.float64)
    total = 0.0
    for a, b in zip(path[:-1], path[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        if length == 0:
            continue
        e = d / length
        n = max(1, int(math.ceil(length / ds)))
        t = (np.arange(n) + 0.5) / n
        c = bilinear(field, a + t[:, None] * d)
        c_par = c @ e
        c_cross = c[:, 0] * e[1] - c[:, 1] * e[0]
        if np.any(np.abs(c_cross) > speed * math.sin(max_crab) + 1e-9):
            return math.inf
        s = c_par + np.sqrt(speed ** 2 - c_cross ** 2)
        if np.any(s <= 0):
            return math.inf
        total += float(np.sum((length / n) / s))
    return total


def ref_energy(path, field, speed, ds=0.005):
    """integral |speed e - c|^3 dt at ground speed ``speed`` (dt = ds / speed)."""
    path = np.asarray(path, np.float64)
    total = 0.0
    for a, b in zip(path[:-1], path[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        e = d / length
        n = max(1, int(math.ceil(length / ds)))
        t = (np.arange(n) + 0.5) / n
        vtw = speed * e - bilinear(field, a + t[:, None] * d)
        total += float(np.sum(np.linalg.norm(vtw, axis=1) ** 3)) * (length / n) / speed
    return total


def open_scene(current=None, usv_speed=1.0, shape=(10, 20), start=(1.0, 1.0), goal=(19.0, 8.0)):
    return jaxabc.Scene.from_grid(np.zeros(shape, bool), start, goal, current=current,
                                  usv_speed=usv_speed)


# Jitted once per module (eager dispatch of these small ops is slow on CPU).
travel_time = jax.jit(currents.travel_time, static_argnames=("max_crab", "samples", "extra"))
energy = jax.jit(currents.energy, static_argnames=("samples", "extra"))
seg_terms = jax.jit(segment_terms, static_argnums=3)
_polygon_terms = jax.jit(polygon_terms, static_argnums=2)


PATH = np.array([[1.0, 1.0], [8.0, 7.0], [15.0, 3.0], [19.0, 8.0]], np.float32)


# --------------------------------------------------------------------------------------------
# Field builders
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("direction, want", [
    ("E", (1.0, 0.0)), ("NE", (S2, S2)), ("N", (0.0, 1.0)), ("NW", (-S2, S2)),
    ("W", (-1.0, 0.0)), ("SW", (-S2, -S2)), ("S", (0.0, -1.0)), ("SE", (S2, -S2)),
    ("ne", (S2, S2)), (math.pi / 2, (0.0, 1.0)), (math.pi / 6, (math.sqrt(3) / 2, 0.5)),
    (-math.pi / 2, (0.0, -1.0)),
])
def test_uniform_direction_is_where_the_water_flows_to(direction, want):
    f = currents.uniform(direction, 0.4)
    u, v = f.at(np.array([0.3, 7.0]), np.array([2.0, 1.0]))
    np.testing.assert_allclose(u, 0.4 * want[0], atol=1e-12)
    np.testing.assert_allclose(v, 0.4 * want[1], atol=1e-12)
    grid = f.on_grid((3, 4))
    assert grid.shape == (3, 4, 2) and grid.dtype == np.float32
    np.testing.assert_allclose(grid[..., 0], 0.4 * want[0], atol=1e-7)
    np.testing.assert_allclose(grid[..., 1], 0.4 * want[1], atol=1e-7)


@pytest.mark.parametrize("direction", ["X", "north", "", math.nan, math.inf])
def test_uniform_rejects_bad_direction(direction):
    with pytest.raises(ValueError, match="direction"):
        currents.uniform(direction, 0.5)


@pytest.mark.parametrize("speed", [-0.1, math.nan, math.inf])
def test_uniform_rejects_bad_speed(speed):
    with pytest.raises(ValueError, match="speed"):
        currents.uniform("E", speed)


def test_from_arrays_orientation_and_checks():
    u = np.arange(12, dtype=np.float32).reshape(3, 4)
    v = -u
    grid = currents.from_arrays(u, v).on_grid((3, 4))
    np.testing.assert_array_equal(grid[..., 0], u)  # row 0 stays the top row
    np.testing.assert_array_equal(grid[..., 1], v)
    with pytest.raises(ValueError, match="shape"):
        currents.from_arrays(u, np.zeros((3, 5)))
    with pytest.raises(ValueError):
        currents.from_arrays(np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        currents.from_arrays(np.full((3, 4), np.nan), v)
    with pytest.raises(ValueError, match="grid"):
        currents.from_arrays(u, v).on_grid((4, 3))


def test_shear_profile_by_hand():
    f = currents.shear(0.8, direction="E")
    shape = (20, 20)
    y = np.array([10.0, 5.0, 15.0, 0.0, 20.0, -3.0, 25.0])
    u, v = f.at(np.full_like(y, 4.0), y, shape)
    np.testing.assert_allclose(u, [0.8, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    grid = f.on_grid(shape)
    yc = 20 - np.arange(20) - 0.5  # cell-centre y of each row
    np.testing.assert_allclose(grid[:, 7, 0], 0.8 * (1 - ((yc - 10) / 10) ** 2), rtol=1e-6)
    assert np.all(grid[:, :, 0] == grid[:, :1, 0])  # constant along the river
    # A south-north river across x with explicit centre and width.
    g = currents.shear(0.8, direction="N", centre=3.0, half_width=2.0, axis="x")
    u, v = g.at(np.array([3.0, 4.0, 2.0, 5.0, 8.0]), np.zeros(5))
    np.testing.assert_allclose(v, [0.8, 0.6, 0.6, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(u, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="axis"):
        currents.shear(0.5, axis="z")
    with pytest.raises(ValueError, match="shape"):
        currents.shear(0.5).at(1.0, 1.0)


@pytest.mark.parametrize("r", [0.25, 1.0, 2.0, 3.5, 8.0])
def test_vortex_is_lamb_oseen(r):
    gamma, rc, cx, cy = 3.0, 2.0, 5.0, 4.0
    f = currents.vortex((cx, cy), gamma, rc)
    want = gamma / (2 * math.pi * r) * (1 - math.exp(-r * r / rc ** 2))
    for ang in (0.0, 1.0, 2.5, 4.0):
        x, y = cx + r * math.cos(ang), cy + r * math.sin(ang)
        u, v = f.at(x, y)
        # Tangential, counter-clockwise: velocity = speed * (-sin, cos).
        np.testing.assert_allclose([u, v], [-want * math.sin(ang), want * math.cos(ang)],
                                   rtol=1e-9, atol=1e-12)
    u, v = f.at(cx, cy)
    assert u == 0 and v == 0
    u, _ = currents.vortex((cx, cy), -gamma, rc).at(cx, cy + r)
    assert u == pytest.approx(want)  # clockwise for negative circulation


# --------------------------------------------------------------------------------------------
# Bilinear lookup
# --------------------------------------------------------------------------------------------


def test_current_at_bilinear_on_2x2_field_by_hand():
    u = np.array([[1.0, 2.0], [3.0, 4.0]])  # row 0 = north; centres y = 1.5 (row 0), 0.5
    field = jnp.asarray(np.stack([u, 10 * u], -1), jnp.float32)
    pts = jnp.array([
        [0.5, 1.5], [1.5, 1.5], [0.5, 0.5], [1.5, 0.5],  # the four centres
        [1.0, 1.0],  # the middle: mean of all four
        [0.75, 1.25],  # 1 + 0.25 * 1 (east) + 0.25 * 2 (south)
        [1.25, 0.75],  # 1 + 0.75 + 0.75 * 2
        [-3.0, 5.0],  # clamped to the north-west centre
        [1.0, -2.0],  # clamped to the south row, halfway
        [5.0, 1.0],  # clamped to the east column, halfway
        [9.0, -9.0],  # south-east centre
    ], jnp.float32)
    want = np.array([1, 2, 3, 4, 2.5, 1.75, 3.25, 1, 3.5, 3, 4], np.float64)
    got = np.asarray(currents.current_at(pts, field))
    np.testing.assert_allclose(got[:, 0], want, atol=1e-6)
    np.testing.assert_allclose(got[:, 1], 10 * want, atol=1e-5)
    np.testing.assert_allclose(got, bilinear(field, pts), atol=1e-5)


def test_current_at_matches_scipy_on_a_random_field():
    rng = np.random.default_rng(0)
    field = rng.normal(size=(7, 9, 2)).astype(np.float32)
    pts = rng.uniform([-1, -1], [10, 8], size=(200, 2)).astype(np.float32)
    got = np.asarray(currents.current_at(jnp.asarray(pts), jnp.asarray(field)))
    np.testing.assert_allclose(got, bilinear(field, pts), atol=1e-5)


# --------------------------------------------------------------------------------------------
# Motion model
# --------------------------------------------------------------------------------------------


def _motion(e, c, speed):
    s, sin_crab, heading = currents.motion(jnp.asarray(e, jnp.float32),
                                           jnp.asarray(c, jnp.float32), speed)
    return float(s), float(sin_crab), np.asarray(heading, np.float64)


def test_motion_cross_current_by_hand():
    s, sin_crab, heading = _motion([1, 0], [0, 0.5], 1.0)
    assert sin_crab == pytest.approx(0.5, abs=1e-6)
    assert s == pytest.approx(math.sqrt(0.75), abs=1e-6)
    # Steer into the current (south of east) so that the northward drift cancels.
    np.testing.assert_allclose(heading, [math.sqrt(0.75), -0.5], atol=1e-6)


@pytest.mark.parametrize("c, want", [([0.3, 0.0], 1.3), ([-0.3, 0.0], 0.7), ([0, 0], 1.0)])
def test_motion_along_track_by_hand(c, want):
    s, sin_crab, heading = _motion([1, 0], c, 1.0)
    assert s == pytest.approx(want, abs=1e-6)
    assert sin_crab == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(heading, [1, 0], atol=1e-6)


def test_motion_cross_current_too_strong():
    s, sin_crab, _ = _motion([1, 0], [0, 1.2], 1.0)
    assert s == -math.inf
    assert sin_crab == pytest.approx(1.2)
    s, _, _ = _motion([0, 1], [-1.5, 0.2], 1.4)  # vertical track
    assert s == -math.inf


def test_motion_heading_cancels_cross_flow():
    rng = np.random.default_rng(1)
    ang = rng.uniform(0, 2 * np.pi, 64)
    e = np.stack([np.cos(ang), np.sin(ang)], -1)
    c = rng.uniform(-0.6, 0.6, (64, 2))
    speed = 1.3
    s, sin_crab, heading = (np.asarray(a, np.float64) for a in currents.motion(
        jnp.asarray(e, jnp.float32), jnp.asarray(c, jnp.float32), speed))
    np.testing.assert_allclose(np.linalg.norm(heading, axis=1), 1.0, atol=1e-5)
    ground = speed * heading + c  # over-ground velocity
    cross = ground[:, 0] * e[:, 1] - ground[:, 1] * e[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-5)  # parallel to e
    np.testing.assert_allclose(np.sum(ground * e, 1)[:, None] * e, ground, atol=1e-5)
    np.testing.assert_allclose(np.sum(ground * e, 1), s, atol=1e-5)
    assert np.all(s > 0)
    c_cross = c[:, 0] * e[:, 1] - c[:, 1] * e[:, 0]
    np.testing.assert_allclose(sin_crab, np.abs(c_cross) / speed, atol=1e-6)
    np.testing.assert_allclose(s, np.sum(c * e, 1) + np.sqrt(speed ** 2 - c_cross ** 2),
                               atol=1e-5)


# --------------------------------------------------------------------------------------------
# Travel time and energy
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("current, speed", [
    (None, 1.0), (None, 2.5),
    (currents.uniform("E", 0.3), 1.0), (currents.uniform(-0.6, 0.4), 1.5),
    (currents.uniform("SW", 0.5), 1.0),
    (currents.shear(0.6, direction="E"), 1.0),
    (currents.vortex((10.0, 5.0), 2.0, 2.0), 1.0),
])
def test_travel_time_matches_independent_integration(current, speed):
    scene = open_scene(current, speed)
    got = float(travel_time(jnp.asarray(PATH), scene))
    want = ref_travel_time(PATH, scene.current, speed)
    assert math.isfinite(want)
    assert got == pytest.approx(want, rel=1e-3)


def test_travel_time_still_water_is_length_over_speed():
    scene = open_scene(None, 2.0)
    length = np.linalg.norm(np.diff(PATH.astype(np.float64), axis=0), axis=1).sum()
    assert float(travel_time(jnp.asarray(PATH), scene)) == pytest.approx(
        length / 2.0, rel=1e-5)


def _band_field(shape=(10, 20), v=0.95, cols=(8, 12)):
    """Northward current of ``v`` in columns ``cols``, still water elsewhere."""
    u = np.zeros(shape, np.float32)
    vv = np.zeros(shape, np.float32)
    vv[:, cols[0]:cols[1]] = v
    return currents.from_arrays(u, vv)


def test_travel_time_inf_beyond_crab_limit():
    scene = open_scene(_band_field())
    east = jnp.array([[1.0, 5.0], [19.0, 5.0]])
    assert float(travel_time(east, scene)) == math.inf
    assert ref_travel_time(east, scene.current, 1.0) == math.inf
    # sin(1.3) = 0.964 > 0.95: a looser crab limit lets the vehicle through.
    loose = float(travel_time(east, scene, max_crab=1.3))
    assert loose == pytest.approx(ref_travel_time(east, scene.current, 1.0, max_crab=1.3),
                                  rel=1e-3)
    # Sailing with the band (north) is fine, and faster than in still water.
    north = jnp.array([[10.0, 1.0], [10.0, 9.0]])
    t_north = float(travel_time(north, scene))
    assert t_north == pytest.approx(8.0 / 1.95, rel=1e-3)
    # A weaker band (0.8 < sin(pi/3)) is crossable.
    weak = open_scene(_band_field(v=0.8))
    assert float(travel_time(east, weak)) == pytest.approx(
        ref_travel_time(east, weak.current, 1.0), rel=1e-3)


def test_travel_time_inf_when_current_beats_the_vehicle():
    scene = open_scene(currents.uniform("W", 1.2))
    east = jnp.array([[1.0, 5.0], [19.0, 5.0]])
    assert float(travel_time(east, scene)) == math.inf
    west = east[::-1]
    assert float(travel_time(west, scene)) == pytest.approx(18.0 / 2.2, rel=1e-4)


def test_travel_time_uniform_cross_current_north_095():
    scene = open_scene(currents.uniform("N", 0.95))
    east = jnp.array([[1.0, 5.0], [19.0, 5.0]])
    assert float(travel_time(east, scene)) == math.inf
    # cos(45 deg) * 0.95 = 0.67 < 0.866: a diagonal stretch is sailable.
    diag = jnp.array([[1.0, 1.0], [9.0, 9.0]])
    c_par = 0.95 * S2
    want = 8 * math.sqrt(2) / (c_par + math.sqrt(1 - c_par ** 2))
    assert float(travel_time(diag, scene)) == pytest.approx(want, rel=1e-4)


def test_energy_by_hand_and_against_independent_integration():
    east = jnp.array([[1.0, 5.0], [11.0, 5.0]])
    west = east[::-1]
    with_c = open_scene(currents.uniform("E", 0.3))
    assert float(energy(east, with_c)) == pytest.approx(10 * 0.7 ** 3, rel=1e-4)
    assert float(energy(west, with_c)) == pytest.approx(10 * 1.3 ** 3, rel=1e-4)
    assert float(energy(west, with_c)) > 6 * float(energy(east, with_c))
    still = open_scene(None, 2.0)
    assert float(energy(east, still)) == pytest.approx(10 * 2.0 ** 2, rel=1e-4)
    cross = open_scene(currents.uniform("N", 0.3))
    assert float(energy(east, cross)) == pytest.approx(10 * 1.09 ** 1.5, rel=1e-4)
    for cur in (currents.shear(0.7), currents.uniform("SE", 0.4)):
        scene = open_scene(cur)
        got = float(energy(jnp.asarray(PATH), scene))
        assert got >= 0
        assert got == pytest.approx(ref_energy(PATH, scene.current, 1.0), rel=1e-3)


# --------------------------------------------------------------------------------------------
# The current-aware segment cost (jaxabc.cost)
# --------------------------------------------------------------------------------------------


def test_segment_terms_time_and_energy_by_hand():
    scene = open_scene(currents.uniform("E", 0.3))
    a, b = jnp.array([[3.0, 5.0]]), jnp.array([[9.0, 5.0]])  # 3 cells from everything
    c_len, d_len = seg_terms(a, b, scene, CostParams())
    assert float(c_len[0]) == pytest.approx(6.0, rel=1e-5)
    assert float(d_len[0]) == pytest.approx(6.0, rel=1e-5)  # geometry only: L / V
    c_t, d_t = seg_terms(a, b, scene, CostParams(objective="time"))
    assert float(d_t[0]) == pytest.approx(6.0 / 1.3, rel=1e-5)
    assert float(c_t[0]) == pytest.approx(6.0 / 1.3, rel=1e-5)
    c_back, d_back = seg_terms(b, a, scene, CostParams(objective="time"))
    assert float(d_back[0]) == pytest.approx(6.0 / 0.7, rel=1e-5)
    c_e, _ = seg_terms(a, b, scene, CostParams(objective="energy"))
    assert float(c_e[0]) == pytest.approx(6.0 * 0.7 ** 3, rel=1e-4)
    c_e, _ = seg_terms(b, a, scene, CostParams(objective="energy"))
    assert float(c_e[0]) == pytest.approx(6.0 * 1.3 ** 3, rel=1e-4)


def test_segment_terms_penalise_crab_violations():
    scene = open_scene(currents.uniform("N", 0.95))
    a, b = jnp.array([[3.0, 5.0]]), jnp.array([[9.0, 5.0]])
    plain, _ = seg_terms(a, b, scene, CostParams())
    checked, _ = seg_terms(a, b, scene, CostParams(currents=True))
    assert float(plain[0]) == pytest.approx(6.0, rel=1e-5)
    # 6 cells * weight 100 * (0.95 - sin(pi/3)).
    want = 6.0 + 100.0 * 6.0 * (0.95 - math.sin(math.pi / 3))
    assert float(checked[0]) == pytest.approx(want, rel=1e-3)
    a2, b2 = jnp.array([[3.0, 2.0]]), jnp.array([[7.0, 6.0]])  # 45 degrees: sailable
    ok, _ = seg_terms(a2, b2, scene, CostParams(currents=True))
    assert float(ok[0]) == pytest.approx(4 * math.sqrt(2), rel=1e-5)


def test_polygon_terms_durations_per_segment():
    scene = open_scene(currents.uniform("E", 0.5))
    poly = jnp.array([[3.0, 3.0], [9.0, 3.0], [9.0, 7.0], [5.0, 7.0]])
    costs, dur = _polygon_terms(poly, scene, CostParams(objective="time"))
    want = [6.0 / 1.5, 4.0 / math.sqrt(0.75), 4.0 / 0.5]
    np.testing.assert_allclose(np.asarray(dur), want, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(costs), want, rtol=1e-5)


# --------------------------------------------------------------------------------------------
# Scene validation of current= and usv_speed=
# --------------------------------------------------------------------------------------------


def test_scene_current_forms_agree():
    g = np.zeros((4, 6), bool)
    rng = np.random.default_rng(2)
    u, v = rng.normal(size=(2, 4, 6)).astype(np.float32)
    a = jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 3.5), current=(u, v))
    b = jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 3.5), current=np.stack([u, v], -1))
    c = jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 3.5), current=currents.from_arrays(u, v))
    for s in (a, b, c):
        assert s.current.shape == (4, 6, 2) and s.current.dtype == jnp.float32
        np.testing.assert_array_equal(np.asarray(s.current[..., 0]), u)
        np.testing.assert_array_equal(np.asarray(s.current[..., 1]), v)
    still = jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 3.5))
    assert still.current.shape == (4, 6, 2) and not np.any(np.asarray(still.current))
    assert float(still.usv_speed) == 1.0
    fast = jaxabc.Scene.from_grid(g, (0.5, 0.5), (5.5, 3.5), usv_speed=2.5)
    assert float(fast.usv_speed) == 2.5


@pytest.mark.parametrize("current", [
    np.zeros((4, 6, 3)), np.zeros((5, 6, 2)), np.zeros((6, 4, 2)), np.zeros((4, 6)),
    (np.zeros((4, 6)), np.zeros((4, 5))), (np.zeros((3, 6)), np.zeros((3, 6))),
    currents.from_arrays(np.zeros((3, 3)), np.zeros((3, 3))),
])
def test_scene_rejects_wrong_current_shape(current):
    with pytest.raises(ValueError, match="current"):
        jaxabc.Scene.from_grid(np.zeros((4, 6), bool), (0.5, 0.5), (5.5, 3.5), current=current)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_scene_rejects_non_finite_current(bad):
    cur = np.zeros((4, 6, 2), np.float32)
    cur[1, 2, 0] = bad
    with pytest.raises(ValueError, match="current"):
        jaxabc.Scene.from_grid(np.zeros((4, 6), bool), (0.5, 0.5), (5.5, 3.5), current=cur)
    with pytest.raises(ValueError, match="current"):
        jaxabc.Scene.from_grid(np.zeros((4, 6), bool), (0.5, 0.5), (5.5, 3.5),
                               current=(cur[..., 0], cur[..., 1]))


@pytest.mark.parametrize("speed", [0.0, -1.0, math.nan, math.inf, "fast", None])
def test_scene_rejects_bad_usv_speed(speed):
    with pytest.raises(ValueError, match="usv_speed"):
        jaxabc.Scene.from_grid(np.zeros((4, 6), bool), (0.5, 0.5), (5.5, 3.5), usv_speed=speed)


# --------------------------------------------------------------------------------------------
# Current-aware seed search (objective "time" / "energy")
# --------------------------------------------------------------------------------------------


_costs = jax.jit(currents.move_costs, static_argnames="neighbours")
_field = jax.jit(jaxabc.gridsearch.weighted_distance_field)


def _fast_route(scene):
    cost = currents.move_costs(scene)
    return jaxabc.gridsearch.weighted_route(scene.grid, scene.start, scene.goal, 24, cost)


_fast_route_jit = jax.jit(_fast_route)
H, W = 7, 9  # one shape for the seed-search tests below (one compilation each)


def test_weighted_field_matches_independent_dijkstra():
    """Move times under a current, swept by the grid search, equal a separate directed
    Dijkstra with its own move times (tests/reference.py); the current is strong enough that
    some moves cannot be sailed."""
    rng = np.random.default_rng(5)
    g = rng.random((H, W)) < 0.2
    g[3, 4] = False
    cur = np.stack([0.6 + 0.4 * rng.random((H, W)), 0.5 * rng.standard_normal((H, W))],
                   -1).astype(np.float32)
    scene = jaxabc.Scene.from_grid(g, (0.5, 0.5), (4.5, 3.5), current=cur)
    cost = _costs(scene)
    assert np.isinf(np.asarray(cost)).any()  # some moves cannot be sailed
    want = ref.current_lattice_times(g, (3, 4), cur, 1.0, pieces=4)
    got = np.asarray(_field(g, (3, 4), cost), np.float64)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    assert fin.sum() > 10 and (~fin & ~g).sum() > 0  # reachable cells, and some cut off
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-5)
    # With the knight moves too (16 neighbours): again the separate Dijkstra, and faster.
    want16 = ref.current_lattice_times(g, (3, 4), cur, 1.0, pieces=4, neighbours=16)
    got16 = np.asarray(_field(g, (3, 4), _costs(scene, neighbours=16)), np.float64)
    np.testing.assert_array_equal(np.isinf(got16), np.isinf(want16))
    fin = np.isfinite(want16)
    np.testing.assert_allclose(got16[fin], want16[fin], rtol=1e-5)
    assert np.all(want16 <= want + 1e-9) and np.any(want16[fin] < want[fin] - 1e-3)
    # With octile move costs the weighted sweeps are the plain distance field, bit for bit.
    steps = np.array([math.hypot(*m) for m in jaxabc.gridsearch.MOVES], np.float32)
    octile = np.broadcast_to(steps[:, None, None], (8, H, W))
    np.testing.assert_array_equal(np.asarray(_field(g, (3, 4), octile)),
                                  np.asarray(jaxabc.gridsearch.distance_field(g, (3, 4))))


def test_unsailable_moves_are_no_moves():
    """In a uniform current of 1.2 x the vehicle's speed flowing east, no move with a west,
    north or south heading can be sailed (no headway, or a crab angle beyond 60 deg); east,
    north-east and south-east can. So only cells west of the goal, within the cone of those
    moves, reach it, and every route moves one column east per step."""
    g = np.zeros((H, W), bool)
    scene = jaxabc.Scene.from_grid(g, (0.5, 6.5), (5.5, 3.5),
                                   current=currents.uniform("E", 1.2))
    d = np.asarray(_field(g, (3, 5), _costs(scene)))
    rr, cc = np.mgrid[:H, :W]
    reach = ((cc < 5) & (np.abs(rr - 3) <= 5 - cc)) | ((rr == 3) & (cc == 5))
    np.testing.assert_array_equal(np.isfinite(d), reach)
    pts, length, ok, to_go = _fast_route_jit(scene)  # from row 0, col 0
    steps = np.diff(np.asarray(pts), axis=0)
    moving = np.abs(steps).sum(1) > 0
    assert bool(ok) and moving.sum() == 5 and np.all(steps[moving, 0] == 1.0)
    assert float(length) == pytest.approx(2 + 3 * math.sqrt(2), rel=1e-6)
    assert float(to_go[0]) == pytest.approx(float(d[0, 0]), rel=1e-6) and float(to_go[-1]) == 0


def test_weighted_route_vmaps():
    """The current-aware seed search is vmappable: a batch gives each scene's own route."""
    g = np.zeros((H, W), bool)
    scenes = jaxabc.stack_scenes([
        jaxabc.Scene.from_grid(g, (0.5, 0.5), (6.5, 6.5), current=currents.uniform(d, 0.5))
        for d in ("N", "E", "SW")])
    batched = jax.jit(jax.vmap(_fast_route))(scenes)
    for b in range(3):
        alone = _fast_route_jit(jax.tree_util.tree_map(lambda x, b=b: x[b], scenes))
        for x, y in zip(alone, batched, strict=True):
            np.testing.assert_array_equal(np.asarray(y[b]), np.asarray(x))
    # The diagonal, at ground speed c/sqrt(2) + sqrt(1 - c^2/2) with a quartering current,
    # 1 - 0.5 against it (by hand).
    to_go = np.asarray(batched[3][:, 0])
    q = 0.5 / math.sqrt(2)
    np.testing.assert_allclose(to_go, 6 * math.sqrt(2) / np.array(
        [q + math.sqrt(1 - q * q)] * 2 + [0.5]), rtol=1e-5)


def test_time_objective_rides_the_river(small_cfg, key):
    """A river band flows east 0.5-6.5 cells north of the start-goal line of an empty map:
    objective="time" starts from the fastest lattice route and sails faster than the
    shortest path (the straight line), both sailed by the independent integrator of
    tests/reference.py. (The config is test_iabc's time config: one compilation.)"""
    river = currents.shear(0.7, direction="E", centre=11.0, half_width=3.0)
    g = np.zeros((20, 20), bool)
    cfg = small_cfg.replace(variant="iabc", objective="time")
    for a, z in [((1.5, 7.5), (18.5, 7.5)), ((1.5, 9.0), (18.5, 6.0))]:
        scene = jaxabc.Scene.from_grid(g, a, z, current=river)
        fast = jax.device_get(jaxabc.solve(scene, key=key, config=cfg))
        assert bool(fast.feasible)
        t_line = ref.sail(np.array([a, z]), scene.current, 1.0)[0]
        t_fast = ref.sail(fast.path, scene.current, 1.0)[0]
        assert t_fast < 0.85 * t_line, (a, t_fast, t_line)
        assert float(fast.travel_time) == pytest.approx(t_fast, rel=1e-3)
        # The seed route leaves the straight line: not shorter than the shortest grid route
        # (for the level line, clearly longer).
        octile = ref.octile_dijkstra(g, ref.xy_to_cell(g.shape, *a), ref.xy_to_cell(g.shape, *z))
        assert float(fast.grid_length) >= octile - 1e-4
        assert a[1] != z[1] or float(fast.grid_length) > octile + 1
