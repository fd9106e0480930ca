"""Checks of the independent reference module on hand-worked cases and MovingAI data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

SQRT2 = math.sqrt(2.0)
MOVINGAI = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai"


def _parse_map(path):
    """MovingAI ``.map`` -> ``(H, W)`` bool grid, True = blocked."""
    lines = Path(path).read_text().splitlines()
    header = dict(line.split(maxsplit=1) for line in lines[1:3])
    h, w = int(header["height"]), int(header["width"])
    assert lines[0].strip() == "type octile" and lines[3].strip() == "map"
    rows = lines[4 : 4 + h]
    assert len(rows) == h and all(len(row) >= w for row in rows)
    passable = set(".GS")
    return np.array([[ch not in passable for ch in row[:w]] for row in rows], dtype=bool)


def _parse_scen(path, n_rows):
    """First ``n_rows`` of a MovingAI ``.scen``: ``(start_rc, goal_rc, optimal_length)``."""
    lines = Path(path).read_text().splitlines()
    assert lines[0].startswith("version")
    out = []
    for line in lines[1 : 1 + n_rows]:
        f = line.split("\t")
        sx, sy, gx, gy = (int(v) for v in f[4:8])
        out.append(((sy, sx), (gy, gx), float(f[8])))
    return out


def _random_grid(rng, h, w, p):
    return rng.random((h, w)) < p


def _random_free_cell(rng, grid):
    free = np.argwhere(~grid)
    return tuple(int(v) for v in free[rng.integers(len(free))])


# --------------------------------------------------------------------------------------------
# Coordinates
# --------------------------------------------------------------------------------------------


def test_cell_centre_and_xy_to_cell():
    shape = (3, 4)
    assert ref.cell_centre(shape, 0, 0) == (0.5, 2.5)
    assert ref.cell_centre(shape, 2, 3) == (3.5, 0.5)
    assert ref.xy_to_cell(shape, 0.5, 2.5) == (0, 0)
    assert ref.xy_to_cell(shape, 3.9, 0.1) == (2, 3)
    assert ref.xy_to_cell(shape, 4.0, 0.0) == (2, 3)  # far edges clamp into the map
    for r in range(3):
        for c in range(4):
            assert ref.xy_to_cell(shape, *ref.cell_centre(shape, r, c)) == (r, c)


# --------------------------------------------------------------------------------------------
# Octile Dijkstra
# --------------------------------------------------------------------------------------------


def test_octile_empty_and_no_corner_cutting():
    g = np.zeros((3, 3), dtype=bool)
    assert ref.octile_dijkstra(g, (0, 0), (2, 2)) == pytest.approx(2 * SQRT2)
    assert ref.octile_dijkstra(g, (0, 0), (2, 1)) == pytest.approx(1 + SQRT2)
    assert ref.octile_dijkstra(g, (1, 1), (1, 1)) == 0.0
    g[1, 1] = True
    # No diagonal past the blocked centre: around the edge, 4 orthogonal steps.
    assert ref.octile_dijkstra(g, (0, 0), (2, 2)) == pytest.approx(4.0)
    assert ref.octile_dijkstra(g, (0, 1), (1, 2)) == pytest.approx(2.0)


def test_octile_wall_with_gap():
    g = np.zeros((5, 5), dtype=bool)
    g[:, 2] = True
    g[2, 2] = False
    # (0,0) -> (2,1): 1 + sqrt2; through the gap: 2; (2,3) -> (0,4): 1 + sqrt2.
    assert ref.octile_dijkstra(g, (0, 0), (0, 4)) == pytest.approx(4 + 2 * SQRT2)


def test_octile_unreachable():
    g = np.zeros((4, 4), dtype=bool)
    g[:, 2] = True
    assert ref.octile_dijkstra(g, (0, 0), (0, 3)) == math.inf
    pinch = np.array([[False, True], [True, False]])
    assert ref.octile_dijkstra(pinch, (0, 0), (1, 1)) == math.inf
    assert ref.octile_dijkstra(g, (0, 2), (0, 0)) == math.inf  # blocked start
    with pytest.raises(ValueError, match="start_rc"):
        ref.octile_dijkstra(g, (4, 0), (0, 0))


# --------------------------------------------------------------------------------------------
# Any-angle shortest path
# --------------------------------------------------------------------------------------------


def test_any_angle_empty_map_is_straight_line():
    g = np.zeros((6, 9), dtype=bool)
    rng = np.random.default_rng(0)
    for _ in range(10):
        s, t = rng.uniform(0.1, [8.9, 5.9], size=(2, 2))
        assert ref.any_angle_shortest(g, s, t) == pytest.approx(np.hypot(*(t - s)), abs=1e-12)


def test_any_angle_around_one_cell():
    g = np.zeros((3, 3), dtype=bool)
    g[1, 1] = True  # box [1, 2] x [1, 2]
    # Over the top: (0.5, 1.5) -> (1, 2) -> (2, 2) -> (2.5, 1.5).
    d = ref.any_angle_shortest(g, (0.5, 1.5), (2.5, 1.5))
    assert d == pytest.approx(1 + SQRT2, abs=1e-4)
    assert d >= 1 + SQRT2  # the eps inflation can only lengthen it
    # Around one corner.
    s, c, t = np.array([0.2, 1.5]), np.array([1.0, 2.0]), np.array([1.9, 2.3])
    expect = np.hypot(*(c - s)) + np.hypot(*(t - c))
    assert ref.any_angle_shortest(g, s, t) == pytest.approx(expect, abs=1e-4)
    # Symmetric: the same both ways.
    assert ref.any_angle_shortest(g, t, s) == pytest.approx(expect, abs=1e-4)


def test_any_angle_wall_with_gap():
    g = np.zeros((5, 5), dtype=bool)
    g[:, 2] = True
    g[2, 2] = False  # gap covers x in [2, 3], y in [2, 3]
    # Straight through the gap.
    assert ref.any_angle_shortest(g, (0.5, 2.5), (4.5, 2.5)) == pytest.approx(4.0, abs=1e-12)
    # (0.5, 4.5) -> (2, 3) -> (3, 3) -> (4.5, 4.5).
    d = ref.any_angle_shortest(g, (0.5, 4.5), (4.5, 4.5))
    assert d == pytest.approx(1 + 3 * SQRT2, abs=1e-4)


def test_any_angle_runs_along_walls_but_not_through_pinch():
    # A corridor one cell wide: the straight line along its middle is free.
    g = np.ones((3, 6), dtype=bool)
    g[1, :] = False
    assert ref.any_angle_shortest(g, (0.5, 1.5), (5.5, 1.5)) == pytest.approx(5.0, abs=1e-12)
    # Two cells touching at a corner close the diagonal.
    pinch = np.array([[False, True], [True, False]])
    assert ref.any_angle_shortest(pinch, (0.5, 1.5), (1.5, 0.5)) == math.inf
    # A diagonal pair of blocked cells seals the corner cell (0, 0) off.
    g = np.zeros((4, 4), dtype=bool)
    g[0, 1] = g[1, 0] = True
    assert ref.any_angle_shortest(g, (0.5, 3.5), (3.5, 0.5)) == math.inf


def test_any_angle_unreachable_and_bad_endpoints():
    g = np.zeros((4, 4), dtype=bool)
    g[:, 2] = True
    assert ref.any_angle_shortest(g, (0.5, 0.5), (3.5, 0.5)) == math.inf
    assert ref.any_angle_shortest(g, (2.5, 0.5), (0.5, 0.5)) == math.inf  # start blocked
    assert ref.any_angle_shortest(g, (-1.0, 0.5), (0.5, 0.5)) == math.inf  # outside the map


def test_any_angle_prune_agrees_with_all_pairs_and_bounds():
    rng = np.random.default_rng(1)
    n_finite = 0
    for _ in range(6):
        g = _random_grid(rng, 12, 12, 0.25)
        for _ in range(4):
            s_rc, t_rc = _random_free_cell(rng, g), _random_free_cell(rng, g)
            s, t = ref.cell_centre(g.shape, *s_rc), ref.cell_centre(g.shape, *t_rc)
            a = ref.any_angle_shortest(g, s, t, prune=True)
            b = ref.any_angle_shortest(g, s, t, prune=False)
            o = ref.octile_dijkstra(g, s_rc, t_rc)
            assert math.isfinite(a) == math.isfinite(o)  # same connectivity (4-connected)
            if math.isfinite(a):
                n_finite += 1
                assert a == pytest.approx(b, abs=1e-9)
                assert np.hypot(t[0] - s[0], t[1] - s[1]) - 1e-12 <= a <= o + 1e-9
            else:
                assert b == math.inf
    assert n_finite >= 10


def test_any_angle_eps_converges():
    rng = np.random.default_rng(2)
    g = _random_grid(rng, 10, 10, 0.3)
    s_rc, t_rc = (0, 0), (9, 9)
    g[s_rc] = g[t_rc] = False
    s, t = ref.cell_centre(g.shape, *s_rc), ref.cell_centre(g.shape, *t_rc)
    a = ref.any_angle_shortest(g, s, t, eps=1e-6)
    b = ref.any_angle_shortest(g, s, t, eps=1e-8)
    if math.isfinite(a):
        assert a == pytest.approx(b, abs=1e-4)
    else:
        assert b == math.inf


# --------------------------------------------------------------------------------------------
# Clearance
# --------------------------------------------------------------------------------------------


def _over_a_cell(start, cell_top_left, goal, m, steps=32):
    """A polyline from ``start`` over the top of a unit cell to ``goal``: quarter circles
    round its two top corners, their chords ``m`` from the corner (vertices at radius
    ``m / cos(step / 2)``), joined along the top at height ``m / cos(step / 2)``."""
    pts = [np.asarray(start, float)]
    x0, y1 = cell_top_left
    for c, a in (((x0, y1), np.linspace(np.pi, np.pi / 2, steps + 1)),
                 ((x0 + 1.0, y1), np.linspace(np.pi / 2, 0.0, steps + 1))):
        r = m / np.cos((a[0] - a[1]) / 2)
        pts += list(np.asarray(c, float) + r * np.stack([np.cos(a), np.sin(a)], 1))
    pts.append(np.asarray(goal, float))
    return np.array(pts)


def test_margin_length_bound_between_any_angle_and_a_margin_path():
    g = np.zeros((9, 9), bool)
    g[4, 4] = True  # x in [4, 5], y in [4, 5]
    s, t, m = (0.5, 4.5), (8.5, 4.5), 0.1
    aa = ref.any_angle_shortest(g, s, t)
    assert aa == pytest.approx(2 * math.hypot(3.5, 0.5) + 1, abs=1e-4)
    lb = ref.margin_length_bound(g, s, t, m)
    path = _over_a_cell(s, (4.0, 5.0), t, m)
    assert ref.polyline_clearance(g, path) >= m - 1e-9  # a path that keeps the margin
    upper = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    assert aa + 0.01 < lb <= upper
    assert upper - lb < 0.15
    # No margin: the plain optimum.
    assert ref.margin_length_bound(g, s, t, 0.0) == pytest.approx(aa)
    with pytest.raises(ValueError, match="push"):
        ref.any_angle_shortest(g, s, t, eps=0.1, push=0.1)


def test_point_clearance_hand_values():
    g = np.zeros((5, 5), dtype=bool)
    g[2, 2] = True  # box [2, 3] x [2, 3]
    pts = np.array(
        [
            [1.5, 1.5],  # nearest the box corner (2, 2)
            [2.5, 2.5],  # inside the box
            [2.5, 1.2],  # below the box
            [0.3, 4.0],  # nearest the west border
            [-1.0, 2.0],  # outside the map
            [3.0, 2.5],  # on the box edge
        ]
    )
    expect = [math.sqrt(0.5), 0.0, 0.8, 0.3, 0.0, 0.0]
    np.testing.assert_allclose(ref.point_clearance(g, pts), expect, atol=1e-12)
    empty = np.zeros((2, 3), dtype=bool)
    np.testing.assert_allclose(ref.point_clearance(empty, [[1.5, 1.0], [0.2, 1.5]]), [1.0, 0.2])


def test_polyline_clearance_hand_values():
    g = np.zeros((5, 5), dtype=bool)
    g[2, 2] = True  # box [2, 3] x [2, 3]
    # Parallel to the bottom face of the box, 0.4 below it.
    assert ref.polyline_clearance(g, [[1.0, 1.6], [4.0, 1.6]]) == pytest.approx(0.4)
    # The line x + y = 3.5 passes the corner (2, 2) at 0.5 / sqrt2; both endpoints are far.
    d = ref.polyline_clearance(g, [[1.0, 2.5], [2.5, 1.0]])
    assert d == pytest.approx(0.5 / SQRT2, abs=1e-12)
    # Through the box (no vertex inside it), and through the corner point exactly.
    assert ref.polyline_clearance(g, [[1.0, 2.5], [4.0, 2.5]]) == 0.0
    assert ref.polyline_clearance(g, [[1.0, 1.0], [4.0, 4.0]]) == 0.0
    assert ref.polyline_clearance(g, [[1.0, 3.0], [3.0, 1.0]]) == 0.0  # touches (2, 2)
    # Map border.
    assert ref.polyline_clearance(g, [[0.5, 0.5], [0.5, 4.5]]) == pytest.approx(0.5)
    assert ref.polyline_clearance(g, [[0.5, 0.5], [-0.5, 4.5]]) == 0.0
    # A single point.
    assert ref.polyline_clearance(g, [[1.5, 1.5]]) == pytest.approx(math.sqrt(0.5))


def test_polyline_clearance_matches_sampled():
    rng = np.random.default_rng(3)
    spacing = 0.01
    n_positive = 0
    for _ in range(8):
        g = _random_grid(rng, 8, 8, 0.12)
        for _ in range(6):
            start = rng.uniform(0.0, 8.0, size=2)
            steps = rng.normal(scale=0.8, size=(rng.integers(1, 5), 2))
            path = np.vstack([start, start + np.cumsum(steps, axis=0)])
            exact = ref.polyline_clearance(g, path)
            sampled = ref.sampled_clearance(g, path, spacing=spacing)
            assert -1e-12 <= sampled - exact <= spacing / 2 + 1e-12
            n_positive += exact > 0
    assert n_positive >= 10


# --------------------------------------------------------------------------------------------
# MovingAI benchmark
# --------------------------------------------------------------------------------------------


def test_movingai_random_32_32_10():
    map_path = MOVINGAI / "random-32-32-10.map"
    scen_path = MOVINGAI / "random-32-32-10-random-1.scen"
    if not (map_path.exists() and scen_path.exists()):
        pytest.skip(f"MovingAI data not found under {MOVINGAI}")
    g = _parse_map(map_path)
    assert g.shape == (32, 32)
    rows = _parse_scen(scen_path, 40)
    assert len(rows) == 40
    for s_rc, t_rc, optimal in rows:
        o = ref.octile_dijkstra(g, s_rc, t_rc)
        assert o == pytest.approx(optimal, abs=1e-4)
        a = ref.any_angle_shortest(
            g, ref.cell_centre(g.shape, *s_rc), ref.cell_centre(g.shape, *t_rc)
        )
        assert a <= o + 1e-9


def _superset_graph_length(grid, s, t, eps=1e-6):
    """Any-angle length with every free lattice offset as a vertex and every pair tested."""
    h, w = grid.shape
    xs, ys = np.meshgrid(np.arange(w + 1.0), np.arange(h + 1.0))
    lattice = np.stack([xs.ravel(), ys.ravel()], axis=1)
    offsets = 2 * eps * np.array([(1, 1), (1, -1), (-1, 1), (-1, -1)], dtype=float)
    pts = (lattice[None, :, :] + offsets[:, None, :]).reshape(-1, 2)
    boxes = ref._blocked_boxes(grid) + np.array([-eps, eps, -eps, eps])
    inside = (
        (boxes[None, :, 0] < pts[:, None, 0])
        & (pts[:, None, 0] < boxes[None, :, 1])
        & (boxes[None, :, 2] < pts[:, None, 1])
        & (pts[:, None, 1] < boxes[None, :, 3])
    ).any(axis=1)
    in_map = np.all((pts >= eps) & (pts <= np.array([w, h]) - eps), axis=1)
    v = np.vstack([pts[in_map & ~inside], s, t])
    ia, ib = np.triu_indices(len(v), k=1)
    ok = ~ref._any_segment_hits(v[ia], v[ib], boxes, closed=False)
    wgt = np.linalg.norm(v[ia[ok]] - v[ib[ok]], axis=1)
    m = sp.coo_matrix((wgt, (ia[ok], ib[ok])), shape=(len(v), len(v))).tocsr()
    return float(dijkstra(m, directed=False, indices=len(v) - 2)[len(v) - 1])


def test_any_angle_matches_superset_vertex_graph():
    # Checks the convex-corner vertex rule and the tangent pruning against a graph that uses
    # every free lattice offset as a vertex and no pruning.
    rng = np.random.default_rng(4)
    for _ in range(4):
        g = _random_grid(rng, 7, 7, 0.3)
        for _ in range(2):
            s = np.array(ref.cell_centre(g.shape, *_random_free_cell(rng, g)))
            t = np.array(ref.cell_centre(g.shape, *_random_free_cell(rng, g)))
            s, t = s + rng.uniform(-0.4, 0.4, 2), t + rng.uniform(-0.4, 0.4, 2)
            a = ref.any_angle_shortest(g, s, t)
            b = _superset_graph_length(g, s, t)
            assert math.isfinite(a) == math.isfinite(b)
            if math.isfinite(a):
                assert a == pytest.approx(b, abs=1e-6)
