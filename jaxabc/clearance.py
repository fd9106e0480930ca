"""Exact clearance of points and polylines against the blocked cells of a grid.

Clearance is the Euclidean distance to the nearest blocked cell (a closed unit square) or to
the outside of the map. The functions here are exact within a capped range: any distance below
``CAP`` (1.5 cells for polylines, 2 cells for points) is returned exactly, larger distances are
returned as ``CAP``. This is enough to certify a safety margin below ``CAP`` and it keeps every
query local (a 5x5 neighbourhood of cells), so it costs the same on any map size.

These functions decide ``Result.feasible``; the optimiser itself uses the smooth, interpolated
signed-distance field in :mod:`jaxabc.cost`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# Cells of blocked padding around the map: the outside of the map counts as blocked.
PAD = 2
# Neighbourhood radius in cells. Boxes at offset >= RADIUS+1 are at least RADIUS away from any
# point of the centre cell, so distances below RADIUS are exact.
RADIUS = 2
POINT_CAP = float(RADIUS)
# A polyline piece of length <= 1 stays within 0.5 of its midpoint, so distances below
# RADIUS - 0.5 from the piece are exact.
PIECE_CAP = RADIUS - 0.5
MAX_MARGIN = PIECE_CAP


def pad_blocked(grid):
    """Pads an ``(H, W)`` bool grid with ``PAD`` blocked cells on every side."""
    return jnp.pad(jnp.asarray(grid, bool), PAD, constant_values=True)


def _neighbour_bits(padded):
    """``(H + 2*PAD, W + 2*PAD)`` int32: bit ``5 i + j`` of entry ``[r, c]`` says whether the
    padded cell ``[r + i - RADIUS, c + j - RADIUS]`` (indices clipped to the padded grid) is
    blocked.

    One gather of these bits replaces the 25 gathers of a 5x5 neighbourhood per query: on CPU,
    XLA runs gathers one element at a time, and they dominated every clearance query.
    """
    hp, wp = padded.shape
    edge = jnp.pad(jnp.asarray(padded, bool), RADIUS, mode="edge").astype(jnp.int32)
    n = 2 * RADIUS + 1
    bits = jnp.zeros((hp, wp), jnp.int32)
    for i in range(n):
        for j in range(n):
            bits = bits | (edge[i:i + hp, j:j + wp] << (i * n + j))
    return bits


def _bits_at(col, row, bits):
    """Entries of ``bits`` (:func:`_neighbour_bits` of a padded grid) at the cells
    ``(row, col)`` (map indices, any shape)."""
    hp, wp = bits.shape
    pr = jnp.clip(row + PAD, 0, hp - 1)
    pc = jnp.clip(col + PAD, 0, wp - 1)
    return bits.reshape(-1)[pr * wp + pc]


def _centre_bits(col, row, padded):
    """The :func:`_neighbour_bits` of the cells ``(row, col)`` (map indices, any shape)."""
    return _bits_at(col, row, _neighbour_bits(padded))


def _neighbourhood(centres, bits, height, radius=RADIUS):
    """Boxes of the ``(2 radius + 1)^2`` cells (``radius <= RADIUS``) around the cell
    containing each centre.

    Args:
      bits: :func:`_neighbour_bits` of the padded grid.

    Returns:
      lo, hi: ``(..., n, 2)`` lower-left and upper-right corners of the boxes (world coords).
      blocked: ``(..., n)`` bool.
    """
    col = jnp.floor(centres[..., 0]).astype(jnp.int32)
    row = (height - 1 - jnp.floor(centres[..., 1])).astype(jnp.int32)
    off = np.arange(-radius, radius + 1)
    rows = row[..., None, None] + off[:, None]  # (..., m, 1)
    cols = col[..., None, None] + off[None, :]  # (..., 1, m)
    rows, cols = jnp.broadcast_arrays(rows, cols)
    n = off.size ** 2  # explicit, so that empty batches reshape too
    rows = rows.reshape(rows.shape[:-2] + (n,))
    cols = cols.reshape(cols.shape[:-2] + (n,))
    # A centre more than PAD cells outside the map is clipped onto the padding, so its
    # neighbours differ from clipping each neighbour alone; such points are outside the map,
    # and every caller reports them as clearance 0.
    cell = _bits_at(col, row, bits)
    # The bit of each of these cells in the 5x5 layout of _neighbour_bits.
    which = np.array([(i + RADIUS) * (2 * RADIUS + 1) + (j + RADIUS) for i in off for j in off],
                     np.int32)
    blocked = ((cell[..., None] >> which) & 1) > 0
    lo = jnp.stack([cols, height - rows - 1], -1).astype(centres.dtype)
    return lo, lo + 1.0, blocked


def _outside(points, height, width):
    x, y = points[..., 0], points[..., 1]
    return (x < 0) | (x > width) | (y < 0) | (y > height)


def point_clearance(points, padded, height, width):
    """Exact clearance of points, capped at ``POINT_CAP``.

    Args:
      points: ``(..., 2)`` world coordinates.
      padded: ``(H + 2*PAD, W + 2*PAD)`` bool, from :func:`pad_blocked`.
      height, width: the map's ``H`` and ``W`` (static ints).

    Returns:
      ``(...)`` distances; 0 inside a blocked cell or outside the map.
    """
    points = jnp.asarray(points)
    x, y = points[..., 0], points[..., 1]
    col = jnp.floor(x).astype(jnp.int32)
    row = (height - 1 - jnp.floor(y)).astype(jnp.int32)
    bits = _centre_bits(col, row, padded)
    # The 25 boxes one by one on the query's own shape (elementwise work that XLA fuses and
    # vectorises); the same arithmetic as a box [lo, lo + 1] of _neighbourhood.
    n = 2 * RADIUS + 1
    gx2, gy2 = [], []
    for k in range(n):
        off = k - RADIUS
        lox = (col + off).astype(points.dtype)
        g = jnp.maximum(jnp.maximum(lox - x, x - (lox + 1.0)), 0.0)
        gx2.append(g * g)
        loy = (height - (row + off) - 1).astype(points.dtype)
        g = jnp.maximum(jnp.maximum(loy - y, y - (loy + 1.0)), 0.0)
        gy2.append(g * g)
    best = jnp.full(x.shape, POINT_CAP * POINT_CAP, points.dtype)
    for i in range(n):
        for j in range(n):
            blocked = ((bits >> (i * n + j)) & 1) > 0
            best = jnp.where(blocked, jnp.minimum(best, gx2[j] + gy2[i]), best)
    d = jnp.minimum(jnp.sqrt(best), POINT_CAP)
    return jnp.where(_outside(points, height, width), 0.0, d)


def _point_segment_sq(p, a, b):
    ab = b - a
    denom = jnp.sum(ab * ab, -1)
    t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.where(denom > 0, denom, 1.0), 0.0, 1.0)
    q = a + t[..., None] * ab
    return jnp.sum((p - q) ** 2, -1)


def _segment_hits_box(a, b, lo, hi):
    """Liang-Barsky slab test: does segment ``a -> b`` meet the closed box ``[lo, hi]``?"""
    d = b - a
    nz = jnp.abs(d) > 0
    inv = 1.0 / jnp.where(nz, d, 1.0)
    t1 = (lo - a) * inv
    t2 = (hi - a) * inv
    inside_slab = (a >= lo) & (a <= hi)
    tmin = jnp.where(nz, jnp.minimum(t1, t2), jnp.where(inside_slab, -jnp.inf, jnp.inf))
    tmax = jnp.where(nz, jnp.maximum(t1, t2), jnp.where(inside_slab, jnp.inf, -jnp.inf))
    enter = jnp.maximum(jnp.max(tmin, -1), 0.0)
    leave = jnp.minimum(jnp.min(tmax, -1), 1.0)
    return enter <= leave


def segment_box_distance(a, b, lo, hi):
    """Exact distance between segments ``a -> b`` and closed boxes ``[lo, hi]`` (broadcast).

    Two disjoint convex sets in the plane are closest at a vertex of one of them, so the
    distance is the smallest of the endpoint-to-box and corner-to-segment distances.
    """
    def point_box_sq(p):
        gap = jnp.maximum(jnp.maximum(lo - p, p - hi), 0.0)
        return jnp.sum(gap * gap, -1)

    corners = [lo, hi, jnp.stack([lo[..., 0], hi[..., 1]], -1),
               jnp.stack([hi[..., 0], lo[..., 1]], -1)]
    d2 = jnp.minimum(point_box_sq(a), point_box_sq(b))
    for c in corners:
        d2 = jnp.minimum(d2, _point_segment_sq(c, a, b))
    return jnp.where(_segment_hits_box(a, b, lo, hi), 0.0, jnp.sqrt(d2))


def _capped_pieces(a, b, bits, height, width, radius, cap):
    """Exact clearance of pieces of length <= 1 from the boxes within ``radius`` cells of
    each midpoint's cell, capped at ``cap`` (``radius - 0.5``)."""
    mid = 0.5 * (a + b)
    lo, hi, blocked = _neighbourhood(mid, bits, height, radius)
    d = segment_box_distance(a[..., None, :], b[..., None, :], lo, hi)
    d = jnp.min(jnp.where(blocked, d, cap), -1)
    d = jnp.minimum(d, cap)
    out = _outside(a, height, width) | _outside(b, height, width)
    return jnp.where(out, 0.0, d)


def piece_clearance(a, b, padded, height, width):
    """Exact clearance of short segments (length <= 1), capped at ``PIECE_CAP``.

    Args:
      a, b: ``(..., 2)`` endpoints; each piece must be at most one cell long.
      padded: from :func:`pad_blocked`.

    Returns:
      ``(...)`` distances, 0 where the piece touches a blocked cell or leaves the map.
    """
    return _capped_pieces(a, b, _neighbour_bits(padded), height, width, RADIUS, PIECE_CAP)


def polyline_clearance(path, padded, height, width, *, pieces_per_segment=1):
    """Exact clearance (capped at ``PIECE_CAP``) of a polyline, per segment.

    Args:
      path: ``(..., M, 2)`` points joined by straight segments.
      padded: from :func:`pad_blocked`.
      pieces_per_segment: each segment is split into this many equal pieces; choose it so
        that every piece is at most one cell long (static int).

    Returns:
      ``(..., M - 1)`` clearance of each segment. A segment longer than
      ``pieces_per_segment`` cells cannot be certified this way and gets clearance 0, so the
      result is always a lower bound (exact below ``PIECE_CAP`` otherwise).
    """
    a, b = path[..., :-1, :], path[..., 1:, :]
    n = pieces_per_segment
    if n > 1:
        t = jnp.arange(n + 1, dtype=path.dtype) / n
        pts = a[..., None, :] + t[:, None] * (b - a)[..., None, :]  # (..., M-1, n+1, 2)
        d = jnp.min(piece_clearance(pts[..., :-1, :], pts[..., 1:, :], padded, height, width),
                    -1)
    else:
        d = piece_clearance(a, b, padded, height, width)
    length = jnp.sqrt(jnp.sum((b - a) ** 2, -1))
    return jnp.where(length <= n * (1.0 + 1e-6), d, 0.0)


# A piece of length <= 1 stays within 0.5 of its midpoint, and the cells two or more away
# from the midpoint's cell are at least 1 away from it: the 3x3 cells around the midpoint
# decide every distance below NEAR_CAP.
NEAR_CAP = 0.5


def neighbour_bits(padded):
    """Per padded cell, the blocked bits of its 5x5 neighbourhood (int32), for
    :func:`near_clearance`: computed once per map and reused by every query."""
    return _neighbour_bits(padded)


def near_clearance(a, b, bits, height, width):
    """Exact clearance of short segments (length <= 1), capped at ``NEAR_CAP`` (0.5).

    The same as :func:`piece_clearance` below ``NEAR_CAP`` at about a third of its cost (the
    3x3 cells around each piece's midpoint instead of 5x5), for checks of margins below 0.5.

    Args:
      a, b: ``(..., 2)`` endpoints; each piece must be at most one cell long.
      bits: :func:`neighbour_bits` of the padded grid.
    """
    return _capped_pieces(a, b, bits, height, width, 1, NEAR_CAP)


def densify(path, extra: int):
    """Adds ``extra`` points spread evenly by arc length to a polyline, keeping its vertices.

    The result ``(..., M + extra, 2)`` traces exactly the same curve; every piece is at most
    ``length / extra`` long and lies on one original segment.
    """
    seg = jnp.sqrt(jnp.sum(jnp.diff(path, axis=-2) ** 2, -1))
    cum = jnp.concatenate([jnp.zeros(seg.shape[:-1] + (1,), seg.dtype),
                           jnp.cumsum(seg, -1)], -1)  # (..., M)
    total = cum[..., -1:]
    s = total * (jnp.arange(extra, dtype=seg.dtype) + 0.5) / extra
    pos = jnp.sort(jnp.concatenate([cum, s], -1), -1)  # (..., M + extra)
    m = path.shape[-2]

    def interp(p, c, q):
        i = jnp.clip(jnp.searchsorted(c, q, side="right") - 1, 0, m - 2)
        span = c[i + 1] - c[i]
        t = jnp.where(span > 0, (q - c[i]) / jnp.where(span > 0, span, 1.0), 0.0)
        return p[i] + jnp.clip(t, 0.0, 1.0)[:, None] * (p[i + 1] - p[i])

    f = interp
    for _ in range(path.ndim - 2):
        f = jax.vmap(f)
    out = f(path, cum, pos)
    # Keep the end points bit-exact.
    return out.at[..., 0, :].set(path[..., 0, :]).at[..., -1, :].set(path[..., -1, :])


def certify(path, padded, height, width, extra: int):
    """Exact clearance (capped at ``PIECE_CAP``) of a polyline ``(..., M, 2)``.

    The polyline is :func:`densify`-ed with ``extra`` points so that its pieces are short,
    then checked piece by piece; pieces that stay longer than one cell count as clearance 0,
    so the result is a lower bound that is exact whenever ``length <= extra``.

    Returns:
      ``(...)`` the smallest clearance along the polyline.
    """
    dense = densify(path, extra)
    return jnp.min(polyline_clearance(dense, padded, height, width), -1)


def certify_fast(path, padded, height, width, extra: int, *, exact: int = 32,
                 samples: int = 2, target=None):
    """Certified lower bound of the clearance of a polyline ``(..., M, 2)`` (capped at
    ``PIECE_CAP``), at a fraction of the cost of :func:`certify`.

    The polyline is :func:`densify`-ed with ``extra`` points, as in :func:`certify`; every
    piece gets the cheap :func:`lipschitz_clearance` bound, and the pieces are then checked
    exactly, ``exact`` at a time in order of their bounds (lowest first), until the lowest
    bound among the pieces not yet checked is no lower than the smallest exact clearance
    found. So the result equals :func:`certify` (but for pieces longer than one cell, which
    keep their bound instead of counting as clearance 0), and on a path that keeps a margin
    one round usually settles it: only the pieces near the closest approaches have low
    bounds. A path that runs close to walls for long stretches (a narrow maze) takes more
    rounds; under ``vmap`` a batch takes as many as its slowest path.

    ``target``: when only ``clearance >= target`` matters (certifying a margin), the rounds
    also stop once every piece not yet checked has a bound of at least ``target``, or once a
    checked piece falls below it. The result is then still a lower bound, and at least
    ``target`` exactly when :func:`certify` gives at least ``target``.

    Returns:
      ``(...)`` a lower bound of the smallest clearance along the polyline, ``>= 0``.

    Examples:
      >>> import numpy as np, jax.numpy as jnp
      >>> from jaxabc import clearance
      >>> g = np.zeros((4, 4), bool); g[1, 1] = True
      >>> pad = clearance.pad_blocked(g)
      >>> path = jnp.array([[0.5, 0.5], [3.5, 3.5]])
      >>> fast = clearance.certify_fast(path, pad, 4, 4, 24)
      >>> bool(jnp.allclose(fast, clearance.certify(path, pad, 4, 4, 24)))
      True
    """
    dense = densify(path, extra)
    bound = jnp.minimum(lipschitz_clearance(dense, padded, height, width, samples=samples),
                        PIECE_CAP)  # (..., P)
    lead = bound.shape[:-1]
    p = bound.shape[-1]
    n = min(exact, p)
    dense = dense.reshape((-1,) + dense.shape[-2:])
    bound = bound.reshape(-1, p)

    def one(dense, bound):
        a_all, b_all = dense[:-1], dense[1:]

        def chunk(c):  # the n lowest bounds not yet checked, checked exactly
            _, low, left, _ = c
            neg, idx = jax.lax.top_k(-left, n)
            a, b = a_all[idx], b_all[idx]
            e = piece_clearance(a, b, padded, height, width)
            short = jnp.sum((b - a) ** 2, -1) <= (1.0 + 1e-6) ** 2
            low = jnp.minimum(low, jnp.min(jnp.where(short, e, -neg)))
            left = left.at[idx].set(jnp.inf)
            return jnp.min(left), low, left, c[3] + 1

        def more(c):
            nxt, low, _, rounds = c
            go = (nxt < low) & (rounds * n < p)
            if target is not None:
                go = go & (nxt < target) & (low >= target)
            return go

        # The first round outside the loop: usually the loop then runs no round at all.
        first = chunk((None, jnp.asarray(jnp.inf, bound.dtype), bound, jnp.asarray(0)))
        nxt, low, _, _ = jax.lax.while_loop(more, chunk, first)
        return jnp.maximum(jnp.minimum(low, nxt), 0.0)

    return jax.vmap(one)(dense, bound).reshape(lead)


def lipschitz_clearance(path, padded, height, width, *, samples: int = 4):
    """Cheap lower bound of each segment's clearance from point samples.

    Each segment is sampled at ``samples`` midpoints; clearance is 1-Lipschitz and every
    point of the segment is within ``length / (2 samples)`` of a sample, so
    ``min(sample clearances) - length / (2 samples)`` is a lower bound.

    Returns:
      ``(..., M - 1)`` per-segment lower bounds.
    """
    a, b = path[..., :-1, :], path[..., 1:, :]
    t = (np.arange(samples, dtype=path.dtype) + 0.5) / samples
    # One sample at a time and the minimum elementwise: XLA on CPU runs a reduction over a
    # short last axis, fused into the work before it, several times slower.
    d = None
    for ti in t:
        c = point_clearance(a + ti * (b - a), padded, height, width)
        d = c if d is None else jnp.minimum(d, c)
    length = jnp.sqrt(jnp.sum((b - a) ** 2, -1))
    return d - length / (2 * samples)
