"""Scene construction, validation, the signed-distance lattice, serials, stacking and padding."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

import jaxabc
from jaxabc.scene import SDF_RES, Scene

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref


def _block_scene_grid():
    g = np.zeros((5, 5), bool)
    g[2, 2] = True  # covers x in [2, 3], y in [2, 3]
    return g


# --------------------------------------------------------------------------------------------
# from_grid: shapes, dtypes, signed distance
# --------------------------------------------------------------------------------------------


def test_from_grid_shapes_and_dtypes(tiny_scene):
    h, w = 8, 8
    assert tiny_scene.grid.shape == (h, w) and tiny_scene.grid.dtype == np.bool_
    assert tiny_scene.start.shape == (2,) and tiny_scene.start.dtype == np.float32
    assert tiny_scene.goal.shape == (2,) and tiny_scene.goal.dtype == np.float32
    assert tiny_scene.margin.shape == () and float(tiny_scene.margin) == pytest.approx(0.1)
    assert tiny_scene.sdf.shape == (4 * h + 1, 4 * w + 1) == (SDF_RES * h + 1, SDF_RES * w + 1)
    assert tiny_scene.sdf.dtype == np.float32
    assert tiny_scene.shape == (h, w)
    np.testing.assert_array_equal(np.asarray(tiny_scene.start), [0.5, 7.5])
    np.testing.assert_array_equal(np.asarray(tiny_scene.goal), [7.5, 0.5])


def test_from_grid_accepts_numeric_01_grid():
    g = _block_scene_grid()
    s_bool = Scene.from_grid(g, (0.5, 0.5), (4.5, 4.5))
    s_int = Scene.from_grid(g.astype(np.int32), (0.5, 0.5), (4.5, 4.5))
    s_flt = Scene.from_grid(g.astype(np.float64), (0.5, 0.5), (4.5, 4.5))
    for s in (s_int, s_flt):
        assert s.grid.dtype == np.bool_
        np.testing.assert_array_equal(np.asarray(s.grid), g)
        np.testing.assert_array_equal(np.asarray(s.sdf), np.asarray(s_bool.sdf))


def _lattice_points(h, w):
    i = np.arange(SDF_RES * h + 1)
    j = np.arange(SDF_RES * w + 1)
    x = np.broadcast_to(j[None, :] / SDF_RES, (len(i), len(j)))
    y = np.broadcast_to(h - i[:, None] / SDF_RES, (len(i), len(j)))
    return np.stack([x, y], -1).reshape(-1, 2)


def _in_blocked_interior(grid, pts):
    """True where a point lies in the open interior of the blocked cells and the map outside."""
    h, w = grid.shape
    out = np.zeros(len(pts), bool)
    for n, (x, y) in enumerate(pts):
        cols = {math.floor(x)} | ({x - 1} if x == int(x) else set())
        rows_y = {math.floor(y)} | ({y - 1} if y == int(y) else set())
        cells = [(h - 1 - int(yy), int(cc)) for cc in cols for yy in rows_y]
        out[n] = all(not (0 <= r < h and 0 <= c < w) or grid[r, c] for r, c in cells)
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_sdf_matches_reference_distances(tiny_scene, seed):
    if seed == 0:
        scene = tiny_scene
    else:
        rng = np.random.default_rng(seed)
        g = rng.random((7, 9)) < 0.3
        g[6, 0] = False
        g[:, 4] = False
        g[0, 8] = False
        g[1, 7] = g[0, 7] = g[1, 8] = False
        g[5, 0] = g[6, 1] = g[5, 1] = False
        scene = Scene.from_grid(g, (0.5, 0.5), (8.5, 6.5), margin=0.1)
    grid = np.asarray(scene.grid)
    h, w = grid.shape
    pts = _lattice_points(h, w)
    sdf = np.asarray(scene.sdf).reshape(-1)
    clear = ref.point_clearance(grid, pts)
    inside = _in_blocked_interior(grid, pts)

    free = clear > 0
    assert free.any() and inside.any()
    # Free space: positive and equal to the exact clearance (capped at 2).
    assert np.all(sdf[free] > 0)
    np.testing.assert_allclose(sdf[free], np.minimum(clear[free], 2.0), atol=1e-5)
    # Interior of the blocked set: negative, minus the distance to the free cells (capped at 2).
    assert np.all(sdf[inside] < 0)
    free_grid = np.pad(~grid, 3, constant_values=False)  # "blocked" = free cells of `grid`
    d_free = ref.point_clearance(free_grid, pts + 3.0)
    np.testing.assert_allclose(sdf[inside], -np.minimum(d_free[inside], 2.0), atol=1e-5)
    # On the boundary of the blocked set (and the map border) it is zero.
    boundary = ~free & ~inside
    assert boundary.any()
    np.testing.assert_allclose(sdf[boundary], 0.0, atol=1e-6)


# --------------------------------------------------------------------------------------------
# from_grid: validation
# --------------------------------------------------------------------------------------------

G = _block_scene_grid()
OK_START, OK_GOAL = (0.5, 0.5), (4.5, 4.5)


@pytest.mark.parametrize(
    "grid",
    [
        np.zeros(5, bool),  # 1-D
        np.zeros((2, 3, 3), bool),  # 3-D
        np.zeros((0, 5), bool),  # empty
        np.zeros((5, 0), bool),  # empty
        np.where(G, 2, 0),  # not 0/1
        np.where(G, -1.0, 0.0),  # not 0/1
        np.where(G, 0.5, 0.0),  # not 0/1
        np.where(G, np.nan, 0.0),  # NaN
        np.where(G, np.inf, 0.0),  # inf
        np.full((5, 5), "x"),  # not numeric
    ],
    ids=["1d", "3d", "empty_rows", "empty_cols", "two", "minus_one", "half", "nan", "inf",
         "str"],
)
def test_bad_grid_raises(grid):
    with pytest.raises(ValueError, match=r"^grid:"):
        Scene.from_grid(grid, OK_START, OK_GOAL)


@pytest.mark.parametrize(
    "field, start, goal, margin",
    [
        ("start", (-0.5, 0.5), OK_GOAL, 0.1),  # west of the map
        ("start", (0.5, 5.5), OK_GOAL, 0.1),  # north of the map
        ("goal", OK_START, (5.01, 4.5), 0.1),  # east of the map
        ("goal", OK_START, (2.5, 2.5), 0.1),  # in the blocked cell
        ("goal", OK_START, (2.0, 2.5), 0.1),  # on the blocked cell's west edge
        ("start", (3.05, 2.5), OK_GOAL, 0.1),  # 0.05 east of the blocked cell
        ("start", (2.5, 1.95), OK_GOAL, 0.1),  # 0.05 south of the blocked cell
        ("goal", OK_START, (3.05, 3.05), 0.1),  # 0.07 from its corner
        ("start", (0.05, 0.5), OK_GOAL, 0.1),  # 0.05 from the map border
        ("start", (np.nan, 0.5), OK_GOAL, 0.1),
        ("goal", OK_START, (4.5, np.inf), 0.1),
        ("start", (0.5, 0.5, 0.5), OK_GOAL, 0.1),  # wrong shape
        ("start", (0.5,), OK_GOAL, 0.1),
        ("goal", OK_START, [[4.5, 4.5]], 0.1),
        ("start", "ab", OK_GOAL, 0.1),
        ("margin", OK_START, OK_GOAL, -0.1),
        ("margin", OK_START, OK_GOAL, 1.5),
        ("margin", OK_START, OK_GOAL, 7.0),
        ("margin", OK_START, OK_GOAL, float("nan")),
        ("margin", OK_START, OK_GOAL, "wide"),
    ],
)
def test_bad_point_or_margin_raises(field, start, goal, margin):
    with pytest.raises(ValueError, match=rf"^{field}:"):
        Scene.from_grid(G, start, goal, margin=margin)


def test_margin_check_is_not_overly_strict():
    # The same points as in the margin failures above are accepted with a smaller margin.
    Scene.from_grid(G, (3.05, 2.5), (3.05, 3.05), margin=0.04)
    Scene.from_grid(G, (0.05, 0.5), OK_GOAL, margin=0.05)
    # With margin 0 a point must still not touch the border or a blocked cell (a path from it
    # could never be certified), but anything strictly inside free water is accepted.
    with pytest.raises(ValueError, match="start"):
        Scene.from_grid(G, (0.0, 0.0), (5.0, 5.0), margin=0.0)
    s = Scene.from_grid(G, (0.01, 0.01), (4.99, 4.99), margin=0.0)
    assert float(s.margin) == 0.0
    s = Scene.from_grid(np.zeros((6, 6), bool), (3.0, 3.0), (2.6, 3.4), margin=1.49)
    assert float(s.margin) == pytest.approx(1.49)


# --------------------------------------------------------------------------------------------
# Serial numbers (paper Eq. 1)
# --------------------------------------------------------------------------------------------


def _eq1(s, n):
    x = s % n - 0.5
    if x == -0.5:
        x = n - 0.5
    y = n + 0.5 - math.ceil(s / n)
    return x, y


@pytest.mark.parametrize("n", [20, 7])
def test_serial_to_xy_matches_eq1(n):
    s = np.arange(1, n * n + 1)
    x, y = jaxabc.serial_to_xy(s, n)
    want = np.array([_eq1(int(v), n) for v in s])
    np.testing.assert_array_equal(x, want[:, 0])
    np.testing.assert_array_equal(y, want[:, 1])
    # Scalars give floats.
    for v in (1, n, n + 1, n * n):
        assert jaxabc.serial_to_xy(v, n) == _eq1(v, n)
    # Serials run row-major from the top-left cell: the centre of cell (r, c).
    for v in s:
        r, c = (v - 1) // n, (v - 1) % n
        assert _eq1(int(v), n) == ref.cell_centre((n, n), r, c)


def test_xy_to_serial_round_trip():
    n = 20
    s = np.arange(1, n * n + 1)
    x, y = jaxabc.serial_to_xy(s, n)
    back = jaxabc.xy_to_serial(x, y, n)
    np.testing.assert_array_equal(back, s)
    # Any point of a cell's interior maps to that cell's serial.
    rng = np.random.default_rng(0)
    off = rng.uniform(-0.49, 0.49, (2, n * n))
    np.testing.assert_array_equal(jaxabc.xy_to_serial(x + off[0], y + off[1], n), s)
    assert int(jaxabc.xy_to_serial(0.5, 19.5, n)) == 1
    assert int(jaxabc.xy_to_serial(19.5, 0.5, n)) == 400
    for v in rng.integers(1, n * n + 1, 20):
        xx, yy = _eq1(int(v), n)
        r, c = ref.xy_to_cell((n, n), xx, yy)
        assert r * n + c + 1 == v == int(jaxabc.xy_to_serial(xx, yy, n))


# --------------------------------------------------------------------------------------------
# Stacking and padding
# --------------------------------------------------------------------------------------------


def test_stack_scenes_shapes():
    scenes = [jaxabc.scenes.paper(i) for i in (1, 2, 3)]
    b = jaxabc.stack_scenes(scenes)
    assert isinstance(b, Scene)
    assert b.grid.shape == (3, 20, 20)
    assert b.start.shape == (3, 2) and b.goal.shape == (3, 2)
    assert b.margin.shape == (3,)
    assert b.sdf.shape == (3, 81, 81)
    assert b.shape == (20, 20)
    for i, s in enumerate(scenes):
        np.testing.assert_array_equal(np.asarray(b.grid[i]), np.asarray(s.grid))
        np.testing.assert_array_equal(np.asarray(b.sdf[i]), np.asarray(s.sdf))


def test_stack_scenes_rejects_mixed_shapes(tiny_scene):
    with pytest.raises(ValueError, match=r"^scenes:"):
        jaxabc.stack_scenes([jaxabc.scenes.paper(1), tiny_scene])
    with pytest.raises(ValueError, match=r"^scenes:"):
        jaxabc.stack_scenes([])


def test_tree_map_stack_gives_scene():
    scenes = [jaxabc.scenes.paper(i) for i in (1, 4)]
    b = jax.tree_util.tree_map(lambda *x: np.stack(x), *scenes)
    assert isinstance(b, Scene)
    assert b.grid.shape == (2, 20, 20) and b.sdf.shape == (2, 81, 81)
    np.testing.assert_array_equal(b.start[1], np.asarray(scenes[1].start))


def test_pad_grid_keeps_world_coordinates():
    rng = np.random.default_rng(3)
    g = rng.random((5, 7)) < 0.4
    p = jaxabc.pad_grid(g, (9, 10))
    assert p.shape == (9, 10) and p.dtype == np.bool_
    h, w = g.shape
    n_free = 0
    for r in range(h):
        for c in range(w):
            x, y = ref.cell_centre(g.shape, r, c)
            rr, cc = ref.xy_to_cell(p.shape, x, y)
            assert p[rr, cc] == g[r, c]
            n_free += not g[r, c]
    assert n_free > 0
    # Everything outside the original map's world rectangle is blocked.
    for r in range(9):
        for c in range(10):
            x, y = ref.cell_centre(p.shape, r, c)
            if not (0 <= x <= w and 0 <= y <= h):
                assert p[r, c]
    assert int(p.sum()) == int(g.sum()) + 9 * 10 - h * w
    with pytest.raises(ValueError, match=r"^shape:"):
        jaxabc.pad_grid(g, (4, 7))


def test_pad_scene_stacks_with_bigger(tiny_scene):
    big = jaxabc.scenes.paper(2)
    padded = jaxabc.pad_scene(tiny_scene, big.shape)
    assert padded.shape == (20, 20)
    np.testing.assert_array_equal(np.asarray(padded.start), np.asarray(tiny_scene.start))
    np.testing.assert_array_equal(np.asarray(padded.goal), np.asarray(tiny_scene.goal))
    assert float(padded.margin) == float(tiny_scene.margin)
    # Clearance in the original map's world rectangle is unchanged by the padding.
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 8, (200, 2))
    np.testing.assert_allclose(ref.point_clearance(np.asarray(padded.grid), pts),
                               ref.point_clearance(np.asarray(tiny_scene.grid), pts))
    b = jaxabc.stack_scenes([padded, big])
    assert b.grid.shape == (2, 20, 20)


@pytest.mark.parametrize("margin", [True, "0.1", b"0.1"])
def test_margin_must_be_a_number(margin):
    with pytest.raises(ValueError, match="margin: expected a number"):
        Scene.from_grid(G, OK_START, OK_GOAL, margin=margin)


def test_complex_grid_and_text_current_are_rejected():
    with pytest.raises(ValueError, match="grid: expected bool or 0/1 numbers"):
        Scene.from_grid(G.astype(complex), OK_START, OK_GOAL)
    for bad in ("E", ("E", "N"), object()):
        with pytest.raises(ValueError, match="current: expected"):
            Scene.from_grid(G, OK_START, OK_GOAL, current=bad)


def test_with_grid_recomputes_the_signed_distance():
    g = np.zeros((6, 7), bool)
    sc = jaxabc.Scene.from_grid(g, (0.5, 0.5), (6.5, 5.5))
    g2 = g.copy()
    g2[2:4, 3] = True
    new = sc.with_grid(g2)
    ref = jaxabc.Scene.from_grid(g2, (0.5, 0.5), (6.5, 5.5))
    np.testing.assert_array_equal(np.asarray(new.sdf), np.asarray(ref.sdf))
    assert not np.array_equal(np.asarray(new.sdf), np.asarray(sc.sdf))
    with pytest.raises(ValueError, match="grid"):
        sc.with_grid(np.zeros((5, 7), bool))
