"""Bezier / B-spline smoothing, the spread parameter and the collision-safe smoother."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabc import clearance, smooth

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

ZIGZAG = jnp.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [3.0, 1.0], [4.0, 0.0], [6.0, 2.0]],
                   jnp.float32)


def _dist_to_polygon(pts, poly):
    pts = np.asarray(pts, np.float64)
    poly = np.asarray(poly, np.float64)
    best = np.full(len(pts), np.inf)
    for a, b in zip(poly[:-1], poly[1:], strict=True):
        d = b - a
        dd = d @ d
        t = np.clip((pts - a) @ d / dd, 0, 1) if dd > 0 else np.zeros(len(pts))
        best = np.minimum(best, np.linalg.norm(pts - (a + t[:, None] * d), axis=1))
    return best


def _length(p):
    return float(np.linalg.norm(np.diff(np.asarray(p, np.float64), axis=0), axis=1).sum())


def _max_heading_change(p):
    d = np.diff(np.asarray(p, np.float64), axis=0)
    d = d[np.linalg.norm(d, axis=1) > 1e-9]
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((np.diff(ang) + np.pi) % (2 * np.pi) - np.pi)
    return float(turn.max())


@pytest.mark.parametrize("order", [3, 4, 5])
def test_bspline_endpoints_exact(order):
    rng = np.random.default_rng(order)
    poly = jnp.asarray(rng.uniform(0, 10, (7, 2)), jnp.float32)
    for spread in (0.0, 0.3, 0.5):
        c = np.asarray(smooth.bspline_curve(poly, jnp.full(5, spread), order=order, samples=6))
        np.testing.assert_array_equal(c[0], np.asarray(poly[0]))
        np.testing.assert_array_equal(c[-1], np.asarray(poly[-1]))
    b = np.asarray(smooth.bezier_curve(poly, jnp.full(5, 0.4)))
    np.testing.assert_array_equal(b[0], np.asarray(poly[0]))
    np.testing.assert_array_equal(b[-1], np.asarray(poly[-1]))


@pytest.mark.parametrize("mode", ["bspline", "bezier"])
def test_spread_zero_lies_on_polygon(mode):
    rng = np.random.default_rng(1)
    poly = jnp.asarray(rng.uniform(0, 10, (8, 2)), jnp.float32)
    c = smooth.curve(poly, jnp.zeros(6), mode)
    assert _dist_to_polygon(c, poly).max() < 1e-5
    # The polygon's corners are on the path, so its segments lie on the polygon too and the
    # length is the polygon's.
    for v in np.asarray(poly):
        assert np.min(np.linalg.norm(np.asarray(c) - v, axis=1)) < 1e-5
    assert _length(c) == pytest.approx(_length(poly), rel=1e-5)


def test_bezier_corner_points_follow_eq23():
    poly = jnp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0]])
    c = np.asarray(smooth.bezier_curve(poly, jnp.array([0.5]), samples=4))
    assert c.shape == (2 + 1 * 5, 2)
    # L = 0.5 * min(4, 2) = 1: A = (3, 0), B = (4, 1); midpoint (t = 1/2) = (A + 2V + B) / 4.
    np.testing.assert_allclose(c[1], [3.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(c[-2], [4.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(c[3], [(3 + 8 + 4) / 4, (0 + 0 + 1) / 4], atol=1e-6)


@pytest.mark.parametrize("mode", ["bspline", "bezier"])
def test_smoothing_shortens_and_straightens_zigzag(mode):
    k = ZIGZAG.shape[0] - 2
    c = smooth.curve(ZIGZAG, jnp.full(k, 0.5), mode)
    assert _length(c) < _length(ZIGZAG) - 0.1
    assert _max_heading_change(c) < _max_heading_change(ZIGZAG) - 0.3
    assert _max_heading_change(ZIGZAG) == pytest.approx(np.pi / 2)
    # Less spread, less rounding: the length is monotone in the spread.
    c2 = smooth.curve(ZIGZAG, jnp.full(k, 0.25), mode)
    assert _length(c) < _length(c2) < _length(ZIGZAG)


def test_curve_none_and_unknown_mode():
    assert smooth.curve(ZIGZAG, jnp.zeros(4), "none") is ZIGZAG
    with pytest.raises(ValueError, match="smooth"):
        smooth.curve(ZIGZAG, jnp.zeros(4), "spline")


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_cardinal_basis_partition_of_unity(order):
    b = smooth._cardinal_basis(order, 8)
    assert b.shape == (9, order)
    np.testing.assert_allclose(b.sum(1), 1.0, atol=1e-6)
    assert np.all(b >= -1e-7)
    if order == 4:  # cubic uniform B-spline at t = 0: (1, 4, 1, 0) / 6
        np.testing.assert_allclose(b[0], [1 / 6, 4 / 6, 1 / 6, 0.0], atol=1e-6)
        np.testing.assert_allclose(b[-1], [0.0, 1 / 6, 4 / 6, 1 / 6], atol=1e-6)


# --------------------------------------------------------------------------------------------
# Collision-safe smoothing
# --------------------------------------------------------------------------------------------


def _corner_case():
    g = np.zeros((5, 5), bool)
    g[2, 2] = True  # x in [2, 3], y in [2, 3]
    # North along x = 1.8 (0.2 west of the block), then east along y = 3.2 (0.2 above it).
    poly = jnp.array([[1.8, 0.6], [1.8, 3.2], [4.4, 3.2]], jnp.float32)
    return g, poly


@functools.partial(jax.jit, static_argnums=(2, 3, 5, 6))
def _safe(poly, padded, h, w, margin, mode, rounds):
    return smooth.safe_smooth(poly, padded, h, w, margin, mode, rounds=rounds)


@pytest.mark.parametrize("mode", ["bspline", "bezier"])
def test_safe_smooth_repairs_corner_cut(mode):
    g, poly = _corner_case()
    margin = 0.1
    padded = clearance.pad_blocked(g)
    assert ref.polyline_clearance(g, np.asarray(poly, np.float64)) >= margin  # feasible polygon
    raw, f0 = _safe(poly, padded, 5, 5, margin, mode, 0)
    assert float(f0[0]) == 0.5
    assert ref.polyline_clearance(g, np.asarray(raw, np.float64)) < margin  # unguarded cuts it
    safe, f = _safe(poly, padded, 5, 5, margin, mode, 4)
    safe = np.asarray(safe)
    assert ref.polyline_clearance(g, safe.astype(np.float64)) >= margin - 1e-5
    assert float(f[0]) < 0.5
    np.testing.assert_array_equal(safe[0], np.asarray(poly[0]))
    np.testing.assert_array_equal(safe[-1], np.asarray(poly[-1]))
    assert _length(safe) <= _length(poly) + 1e-5


def test_num_points_is_the_length_of_the_curve():
    poly = jnp.asarray(np.random.default_rng(2).uniform(0, 5, (7, 2)), jnp.float32)
    for mode in smooth.MODES:
        assert smooth.num_points(5, mode) == smooth.curve(poly, jnp.full(5, 0.3), mode).shape[0]


def test_safe_smooth_returns_its_fallback_where_a_violation_survives():
    g, poly = _corner_case()
    padded = clearance.pad_blocked(g)
    # A margin no curve keeps: the last resort is the polygon, or the fallback if given,
    # spread over the same number of points with every one of its vertices kept.
    back = jnp.asarray([poly[0], [2.5, 1.0], [1.0, 2.0], [3.5, 4.5], poly[-1]], jnp.float32)
    plain, _ = smooth.safe_smooth(poly, padded, 5, 5, 5.0, "bspline")
    path, f = smooth.safe_smooth(poly, padded, 5, 5, 5.0, "bspline", fallback=back)
    assert np.all(np.asarray(f) == 0) and path.shape == plain.shape
    assert _dist_to_polygon(plain, poly).max() < 1e-5
    pts = np.asarray(path, np.float64)
    idx = [int(np.argmin(np.linalg.norm(pts - v, axis=1))) for v in np.asarray(back)]
    assert idx == sorted(idx) and idx[0] == 0 and idx[-1] == len(pts) - 1
    assert max(np.min(np.linalg.norm(pts - v, axis=1)) for v in np.asarray(back)) == 0
    assert _dist_to_polygon(pts, back).max() < 1e-5
    assert _length(pts) == pytest.approx(_length(back), rel=1e-5)


@pytest.mark.parametrize("mode", ["bspline", "bezier"])
def test_safe_smooth_keeps_spread_when_clear(mode):
    g = np.zeros((10, 10), bool)
    padded = clearance.pad_blocked(g)
    poly = jnp.array([[2.0, 2.0], [5.0, 7.0], [8.0, 3.0]], jnp.float32)
    path, f = _safe(poly, padded, 10, 10, 0.1, mode, 4)
    np.testing.assert_array_equal(np.asarray(f), [0.5])
    np.testing.assert_allclose(np.asarray(path), np.asarray(smooth.curve(poly, f, mode)),
                               atol=1e-6)
    assert _length(path) < _length(poly) - 0.5


def _corner_points(rng, g, margin):
    """Free points just outside the corners of blocked cells (where smoothing cuts in)."""
    h = g.shape[0]
    pts = []
    for r, c in np.argwhere(g):
        for dx, dy in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
            d = rng.uniform(0.12, 0.3)
            pts.append((c + (dx > 0) + dx * d, h - r - 1 + (dy > 0) + dy * d))
    pts = np.array(pts)
    return pts[ref.point_clearance(g, pts) >= margin]


@pytest.mark.parametrize("mode", ["bspline", "bezier"])
def test_safe_smooth_random_feasible_polygons(mode):
    """Any polygon with clearance >= margin comes back with clearance >= margin."""
    rng = np.random.default_rng(7)
    h = w = 10
    margin = 0.1
    checked = repaired = 0
    for _ in range(6):
        g = rng.random((h, w)) < 0.15
        padded = clearance.pad_blocked(g)
        cp = _corner_points(rng, g, margin)
        for _ in range(60):
            seq = [int(rng.integers(len(cp)))]
            for _ in range(4):
                d = np.linalg.norm(cp - cp[seq[-1]], axis=1)
                near = np.nonzero((d > 0.5) & (d < 3))[0]
                if len(near) == 0:
                    break
                seq.append(int(near[rng.integers(len(near))]))
            pts = cp[seq]
            if len(pts) != 5 or ref.polyline_clearance(g, pts) < margin:
                continue
            poly = jnp.asarray(pts, jnp.float32)
            path, f = _safe(poly, padded, h, w, margin, mode, 4)
            assert ref.polyline_clearance(g, np.asarray(path, np.float64)) >= margin - 1e-5
            raw = smooth.curve(poly, jnp.full(3, 0.5), mode)
            if ref.polyline_clearance(g, np.asarray(raw, np.float64)) < margin:
                repaired += 1
                assert np.any(np.asarray(f) < 0.5)
            checked += 1
    assert checked >= 30
    assert repaired >= 3  # the guard was really needed in some of them
