"""Capped exact clearance (points, certified polylines) against the reference brute force."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabc import clearance

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref


def _random_grid(rng, h, w, p):
    return rng.random((h, w)) < p


@functools.partial(jax.jit, static_argnums=(2, 3))
def _point_clear(pts, padded, h, w):
    return clearance.point_clearance(pts, padded, h, w)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _certify(path, padded, h, w, extra):
    return clearance.certify(path, padded, h, w, extra)


@pytest.mark.parametrize("seed, shape, p", [(0, (9, 13), 0.25), (1, (6, 6), 0.5),
                                            (2, (12, 8), 0.1)])
def test_point_clearance_matches_reference(seed, shape, p):
    rng = np.random.default_rng(seed)
    g = _random_grid(rng, *shape, p)
    h, w = shape
    pts = np.column_stack([rng.uniform(-0.5, w + 0.5, 3000), rng.uniform(-0.5, h + 0.5, 3000)])
    # Points on cell edges, corners and the map border.
    lat = np.column_stack([rng.integers(0, w + 1, 300), rng.integers(0, h + 1, 300)])
    pts = np.concatenate([pts, lat, lat + [0.5, 0.0], lat + [0.0, 0.25]]).astype(np.float32)
    got = np.asarray(_point_clear(jnp.asarray(pts), clearance.pad_blocked(g), h, w))
    want = np.minimum(ref.point_clearance(g, pts.astype(np.float64)), 2.0)
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.any(want == 2.0) or p > 0.2
    assert np.any(want == 0.0) and np.any((want > 0) & (want < 2))


def test_point_clearance_empty_map_is_border_distance():
    g = np.zeros((10, 10), bool)
    pts = jnp.array([[5.0, 5.0], [0.5, 5.0], [9.0, 9.5], [1.2, 1.3], [10.0, 3.0], [-1.0, 3.0]])
    got = np.asarray(_point_clear(pts, clearance.pad_blocked(g), 10, 10))
    np.testing.assert_allclose(got, [2.0, 0.5, 0.5, 1.2, 0.0, 0.0], atol=1e-6)


def _random_polylines(rng, h, w, n, m, span):
    out = []
    for _ in range(n):
        p0 = rng.uniform([0.2, 0.2], [w - 0.2, h - 0.2])
        steps = rng.normal(size=(m - 1, 2)) * span
        out.append(np.clip(np.vstack([p0, p0 + np.cumsum(steps, 0)]), -0.3,
                           [w + 0.3, h + 0.3]))
    return np.asarray(out, np.float32)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_certify_matches_reference(seed):
    rng = np.random.default_rng(seed)
    h, w = (10, 14) if seed % 2 else (8, 8)
    g = _random_grid(rng, h, w, 0.15 + 0.05 * seed)
    padded = clearance.pad_blocked(g)
    extra = 24
    polys = _random_polylines(rng, h, w, 200, 5, 0.6 + 0.6 * (seed % 3))
    got = np.asarray(_certify(jnp.asarray(polys), padded, h, w, extra))
    want = np.array([ref.polyline_clearance(g, p.astype(np.float64)) for p in polys])
    lengths = np.linalg.norm(np.diff(polys.astype(np.float64), axis=1), axis=2).sum(1)
    assert got.shape == (200,)
    # Always a lower bound ...
    assert np.all(got <= want + 1e-5)
    # ... and exact (capped at 1.5) whenever the polyline is shorter than `extra` cells.
    short = lengths <= extra * 0.999
    assert short.sum() > 50
    np.testing.assert_allclose(got[short], np.minimum(want[short], 1.5), atol=1e-4)
    # The sample contains both clear and colliding polylines.
    assert np.any(want[short] == 0) and np.any(want[short] > 0.05)


def test_certify_lattice_aligned_polylines():
    """Vertices on the cell lattice and axis-aligned runs along cell edges (degenerate cases)."""
    rng = np.random.default_rng(11)
    h = w = 8
    for _ in range(3):
        g = _random_grid(rng, h, w, 0.25)
        polys = rng.integers(0, 4 * w + 1, (300, 4, 2)) / 4.0
        polys[::3, 1, 0] = polys[::3, 0, 0]  # vertical
        polys[::3, 2, 1] = polys[::3, 1, 1]  # horizontal
        polys[::5, 2] = polys[::5, 1]  # zero-length segment
        polys = polys.astype(np.float32)
        got = np.asarray(_certify(jnp.asarray(polys), clearance.pad_blocked(g), h, w, 40))
        want = np.array([ref.polyline_clearance(g, p.astype(np.float64)) for p in polys])
        lengths = np.linalg.norm(np.diff(polys.astype(np.float64), axis=1), axis=2).sum(1)
        assert np.all(got <= want + 1e-5)
        short = lengths <= 40
        np.testing.assert_allclose(got[short], np.minimum(want[short], 1.5), atol=1e-4)
        assert np.any(want == 0) and np.any(want > 0)


def test_certify_long_polyline_is_conservative():
    g = np.zeros((6, 6), bool)
    padded = clearance.pad_blocked(g)
    # A zig-zag of total length ~27 in an empty 6x6 map: true clearance 0.5.
    path = jnp.array([[0.5, 0.5], [5.5, 5.5], [0.5, 5.5], [5.5, 0.5], [0.5, 0.5], [5.5, 0.5]])
    assert ref.polyline_clearance(g, np.asarray(path, np.float64)) == pytest.approx(0.5)
    assert float(_certify(path, padded, 6, 6, 40)) == pytest.approx(0.5, abs=1e-5)
    assert float(_certify(path, padded, 6, 6, 10)) == 0.0  # pieces > 1 cell: not certified


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _certify_fast(path, padded, h, w, extra, exact):
    return clearance.certify_fast(path, padded, h, w, extra, exact=exact)


def test_certify_fast_is_exact_along_a_wall():
    """A path that runs close to a wall for its whole length: most pieces have Lipschitz bounds
    below the clearance, more than one round of exact checks holds, and the result is still
    the exact clearance (an earlier version returned the 33rd-lowest bound, 0.05 here)."""
    g = np.zeros((5, 40), bool)
    g[0, :] = g[4, :] = True  # a corridor y in [1, 4]
    xs = np.arange(40) + 0.5
    path = np.stack([xs, np.where(np.arange(40) % 2, 1.2, 1.25)], 1)
    want = ref.polyline_clearance(g, path)
    assert want == pytest.approx(0.2)
    padded = clearance.pad_blocked(g)
    bounds = np.asarray(clearance.lipschitz_clearance(
        clearance.densify(jnp.asarray(path, jnp.float32), 60), padded, 5, 40, samples=2))
    assert np.sum(bounds < want - 0.05) > 64  # so 32 exact pieces a round cannot settle it
    for exact in (4, 32):
        got = float(_certify_fast(jnp.asarray(path, jnp.float32), padded, 5, 40, 60, exact))
        assert got == pytest.approx(want, abs=1e-4)


def test_certify_fast_matches_reference():
    rng = np.random.default_rng(5)
    h, w = 10, 14
    g = _random_grid(rng, h, w, 0.2)
    polys = _random_polylines(rng, h, w, 200, 5, 1.2)
    padded = clearance.pad_blocked(g)
    got = np.asarray(_certify_fast(jnp.asarray(polys), padded, h, w, 24, 3))
    want = np.array([ref.polyline_clearance(g, p.astype(np.float64)) for p in polys])
    lengths = np.linalg.norm(np.diff(polys.astype(np.float64), axis=1), axis=2).sum(1)
    assert np.all(got <= want + 1e-5)
    short = lengths <= 24 * 0.999
    assert short.sum() > 50 and np.any(want[short] == 0) and np.any(want[short] > 0.05)
    np.testing.assert_allclose(got[short], np.minimum(want[short], 1.5), atol=1e-4)


def test_certify_catches_corner_pinch():
    # Two blocked cells that touch only at a corner: a path through that point has clearance 0.
    g = np.zeros((4, 4), bool)
    g[1, 1] = g[2, 2] = True  # x in [1, 2] y in [2, 3], and x in [2, 3] y in [1, 2]
    path = jnp.array([[1.0, 1.0], [3.0, 3.0]])
    assert ref.polyline_clearance(g, np.asarray(path, np.float64)) == 0.0
    assert float(_certify(path, clearance.pad_blocked(g), 4, 4, 12)) == 0.0


@pytest.mark.parametrize("extra", [1, 7, 30])
def test_densify_keeps_vertices_and_length(extra):
    rng = np.random.default_rng(extra)
    path = rng.uniform(0, 10, (6, 2)).astype(np.float32)
    path[3] = path[2]  # a zero-length segment
    dense = np.asarray(jax.jit(clearance.densify, static_argnums=1)(jnp.asarray(path), extra))
    assert dense.shape == (6 + extra, 2)
    np.testing.assert_array_equal(dense[0], path[0])
    np.testing.assert_array_equal(dense[-1], path[-1])
    # Every original vertex is a vertex of the dense path, in order.
    pos = [int(np.argmin(np.linalg.norm(dense - v, axis=1))) for v in path]
    for v, i in zip(path, pos, strict=True):
        np.testing.assert_allclose(dense[i], v, atol=1e-5)
    assert pos == sorted(pos)
    total = np.linalg.norm(np.diff(path.astype(np.float64), axis=0), axis=1).sum()
    pieces = np.linalg.norm(np.diff(dense.astype(np.float64), axis=0), axis=1)
    assert pieces.sum() == pytest.approx(total, rel=1e-5)
    assert pieces.max() <= total / extra * (1 + 1e-5) + 1e-5
    # Every dense point lies on the original polyline.
    dist = np.min(np.stack([_point_segment_dist(dense, a, b)
                            for a, b in zip(path[:-1], path[1:], strict=True)]), 0)
    assert dist.max() < 1e-5


def test_densify_batched():
    paths = jnp.asarray(np.random.default_rng(0).uniform(0, 5, (3, 2, 4, 2)), jnp.float32)
    dense = clearance.densify(paths, 5)
    assert dense.shape == (3, 2, 9, 2)
    single = clearance.densify(paths[1, 0], 5)
    np.testing.assert_allclose(np.asarray(dense[1, 0]), np.asarray(single), atol=1e-6)


def _point_segment_dist(pts, a, b):
    pts, a, b = (np.asarray(v, np.float64) for v in (pts, a, b))
    d = b - a
    dd = d @ d
    t = np.clip((pts - a) @ d / dd, 0, 1) if dd > 0 else np.zeros(len(pts))
    return np.linalg.norm(pts - (a + t[:, None] * d), axis=1)


@pytest.mark.parametrize("seed", [0, 1])
def test_lipschitz_clearance_is_a_lower_bound(seed):
    rng = np.random.default_rng(seed)
    h, w = 9, 11
    g = _random_grid(rng, h, w, 0.2)
    polys = _random_polylines(rng, h, w, 60, 8, 0.4)
    lb = np.asarray(jax.jit(clearance.lipschitz_clearance, static_argnums=(2, 3))(
        jnp.asarray(polys), clearance.pad_blocked(g), h, w))
    assert lb.shape == (60, 7)
    exact = np.array([[ref.polyline_clearance(g, p[i:i + 2].astype(np.float64))
                       for i in range(7)] for p in polys])
    assert np.all(lb <= exact + 1e-5)
    # And not looser than the bound allows: both end clearances are >= the segment's, so
    # (d_a + d_b - L) / 2 >= min(exact, cap) - L / 2.
    seg = np.linalg.norm(np.diff(polys.astype(np.float64), axis=1), axis=2)
    assert np.all(lb >= np.minimum(exact, 2.0) - seg / 2 - 1e-5)
    assert np.any(lb > 0.1)


def test_piece_clearance_segment_box_cases():
    g = np.zeros((5, 5), bool)
    g[2, 2] = True  # x in [2, 3], y in [2, 3]
    padded = clearance.pad_blocked(g)
    a = jnp.array([[1.0, 1.5], [1.5, 3.5], [2.5, 1.9], [1.2, 2.5], [3.2, 3.2], [0.5, 0.5]])
    b = jnp.array([[1.8, 2.1], [2.2, 3.5], [2.5, 1.2], [1.9, 2.5], [3.4, 3.6], [0.5, 1.0]])
    got = np.asarray(clearance.piece_clearance(a, b, padded, 5, 5))
    want = [ref.polyline_clearance(g, np.stack([np.asarray(p), np.asarray(q)]).astype(float))
            for p, q in zip(a, b, strict=True)]
    np.testing.assert_allclose(got, np.minimum(want, 1.5), atol=1e-6)
