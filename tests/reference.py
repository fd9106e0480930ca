"""Independent reference implementations used to check the path planner.

Everything here uses only numpy, scipy and the standard library, and deliberately does not
import ``jaxabc``: these functions are the yardstick the library is measured against.

Conventions:
    ``grid`` is a numpy bool array of shape ``(H, W)`` indexed ``grid[row, col]``, True means
    blocked, row 0 is the top (north). World coordinates are ``x`` east and ``y`` north in cell
    units: cell ``(r, c)`` covers ``x in [c, c + 1]``, ``y in [H - r - 1, H - r]``. Everything
    outside the map ``[0, W] x [0, H]`` counts as blocked.
"""

from __future__ import annotations

import functools
import heapq
import math

import numpy as np

SQRT2 = math.sqrt(2.0)

# Elements per broadcast block (pairs x boxes); keeps temporaries at a few tens of MB.
_BLOCK = 1 << 21


# --------------------------------------------------------------------------------------------
# Coordinates
# --------------------------------------------------------------------------------------------


def cell_centre(grid_shape, r, c):
    """World coordinates ``(x, y)`` of the centre of cell ``(r, c)``.

    Args:
        grid_shape: ``(H, W)``.
        r: row index (0 = north).
        c: column index (0 = west).

    Returns:
        ``(c + 0.5, H - r - 0.5)`` as floats.
    """
    h = grid_shape[0]
    return float(c) + 0.5, float(h - r) - 0.5


def xy_to_cell(grid_shape, x, y):
    """Cell ``(r, c)`` that contains the world point ``(x, y)``.

    Points on a shared cell edge go to the cell east / south of it (floor convention); the far
    map edges ``x == W`` and ``y == 0`` are clamped into the last column / row. No bounds check
    is made otherwise, so points outside the map give indices outside ``[0, H) x [0, W)``.

    Args:
        grid_shape: ``(H, W)``.
        x: east coordinate.
        y: north coordinate.

    Returns:
        ``(r, c)`` as ints.
    """
    h, w = grid_shape
    c = int(math.floor(x))
    r = h - 1 - int(math.floor(y))
    if c == w and x == w:
        c = w - 1
    if r == h and y == 0:
        r = h - 1
    return r, c


def _blocked_boxes(grid):
    """Closed boxes ``[x0, x1, y0, y1]`` of the blocked cells, shape ``(B, 4)`` float64."""
    grid = np.asarray(grid, dtype=bool)
    h = grid.shape[0]
    rows, cols = np.nonzero(grid)
    x0 = cols.astype(np.float64)
    y0 = (h - 1 - rows).astype(np.float64)
    return np.stack([x0, x0 + 1.0, y0, y0 + 1.0], axis=1)


def _check_grid(grid):
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.dtype != bool:
        raise ValueError(f"grid must be a 2-D bool array, got shape {grid.shape} {grid.dtype}")
    return grid


# --------------------------------------------------------------------------------------------
# Octile Dijkstra (MovingAI convention)
# --------------------------------------------------------------------------------------------


def octile_dijkstra(grid, start_rc, goal_rc):
    """8-connected shortest path length between two cell centres, without corner cutting.

    Orthogonal steps cost 1, diagonal steps cost sqrt(2); a diagonal step is allowed only when
    both orthogonally adjacent cells are free (the MovingAI benchmark convention).

    Args:
        grid: ``(H, W)`` bool, True = blocked.
        start_rc: ``(r, c)`` of the start cell.
        goal_rc: ``(r, c)`` of the goal cell.

    Returns:
        The path length, or ``math.inf`` when the goal cannot be reached (including a blocked
        start or goal).
    """
    grid = _check_grid(grid)
    h, w = grid.shape
    start = (int(start_rc[0]), int(start_rc[1]))
    goal = (int(goal_rc[0]), int(goal_rc[1]))
    for name, (r, c) in (("start_rc", start), ("goal_rc", goal)):
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"{name}={(r, c)} is outside the grid of shape {(h, w)}")
    if grid[start] or grid[goal]:
        return math.inf

    def free(r, c):
        return 0 <= r < h and 0 <= c < w and not grid[r, c]

    moves = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
    dist = {start: 0.0}
    heap = [(0.0, start)]
    done = set()
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) in done:
            continue
        if (r, c) == goal:
            return d
        done.add((r, c))
        for dr, dc in moves:
            nr, nc = r + dr, c + dc
            if not free(nr, nc):
                continue
            if dr != 0 and dc != 0:
                if not (free(r + dr, c) and free(r, c + dc)):
                    continue
                step = SQRT2
            else:
                step = 1.0
            nd = d + step
            if nd < dist.get((nr, nc), math.inf):
                dist[(nr, nc)] = nd
                heapq.heappush(heap, (nd, (nr, nc)))
    return math.inf


def octile_distances(grid, goal_rc):
    """Octile distance from every cell to ``goal_rc`` (one Dijkstra from the goal).

    Same moves and costs as :func:`octile_dijkstra` (the move rules are symmetric).

    Returns:
        ``(H, W)`` float64 array, ``inf`` where blocked or unreachable.
    """
    grid = _check_grid(grid)

    def step(pr, pc, dr, dc):
        if dr and dc and (grid[pr + dr, pc] or grid[pr, pc + dc]):
            return math.inf
        return SQRT2 if dr and dc else 1.0

    return _dijkstra_to_goal(grid, goal_rc, _MOVES8, step)


_MOVES8 = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def _dijkstra_to_goal(grid, goal_rc, moves, step):
    """Cost from every free cell to ``goal_rc``: a Dijkstra from the goal over reversed moves.

    ``step(pr, pc, dr, dc)`` is the cost of the move ``(dr, dc)`` from the free, in-map cell
    ``(pr, pc)`` into the free cell ``(pr + dr, pc + dc)``, ``inf`` where it is no move.

    Returns:
        ``(H, W)`` float64, ``inf`` where blocked or unreachable.
    """
    h, w = grid.shape
    dist = np.full((h, w), math.inf)
    goal = (int(goal_rc[0]), int(goal_rc[1]))
    if grid[goal]:
        return dist
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr, dc in moves:  # a move (dr, dc) from (r - dr, c - dc) arrives at (r, c)
            pr, pc = r - dr, c - dc
            if not (0 <= pr < h and 0 <= pc < w) or grid[pr, pc]:
                continue
            nd = d + step(pr, pc, dr, dc)
            if nd < dist[pr, pc]:
                dist[pr, pc] = nd
                heapq.heappush(heap, (nd, (pr, pc)))
    return dist


# --------------------------------------------------------------------------------------------
# Segment / box geometry (vectorised)
# --------------------------------------------------------------------------------------------


def _segments_hit_boxes(p, q, boxes, closed):
    """Liang-Barsky slab test of segment ``k`` (``p[k] -> q[k]``) against box ``k``.

    Args:
        p, q: ``(K, 2)`` segment endpoints.
        boxes: ``(K, 4)`` boxes ``[x0, x1, y0, y1]``.
        closed: test against the closed box if True, else against its open interior.

    Returns:
        ``(K,)`` bool, True where the segment meets the (closed / open) box.
    """
    t0 = np.zeros(len(p))
    t1 = np.ones(len(p))
    for axis, (lo_col, hi_col) in enumerate(((0, 1), (2, 3))):
        a = p[:, axis]
        d = q[:, axis] - a
        lo = boxes[:, lo_col]
        hi = boxes[:, hi_col]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo - a) / d
            tb = (hi - a) / d
        enter = np.minimum(ta, tb)
        leave = np.maximum(ta, tb)
        # A segment parallel to the slab is inside it for all t or for none.
        flat = d == 0
        inside = (lo <= a) & (a <= hi) if closed else (lo < a) & (a < hi)
        enter = np.where(flat, np.where(inside, -np.inf, np.inf), enter)
        leave = np.where(flat, np.where(inside, np.inf, -np.inf), leave)
        t0 = np.maximum(t0, enter)
        t1 = np.minimum(t1, leave)
    return t0 <= t1 if closed else t0 < t1


def _any_segment_hits(p, q, boxes, closed):
    """For each segment ``p[k] -> q[k]``, whether it meets any of ``boxes``.

    Boxes are first filtered by overlap with the segment's bounding box, then the exact slab
    test runs on the surviving (segment, box) pairs only.

    Args:
        p, q: ``(N, 2)`` segment endpoints.
        boxes: ``(B, 4)`` boxes ``[x0, x1, y0, y1]``.
        closed: closed boxes if True, open interiors otherwise.

    Returns:
        ``(N,)`` bool.
    """
    n = len(p)
    hit = np.zeros(n, dtype=bool)
    if n == 0 or len(boxes) == 0:
        return hit
    bx0, bx1, by0, by1 = (boxes[:, i][None, :] for i in range(4))
    chunk = max(1, _BLOCK // len(boxes))
    for s in range(0, n, chunk):
        ps, qs = p[s : s + chunk], q[s : s + chunk]
        sx0 = np.minimum(ps[:, 0], qs[:, 0])[:, None]
        sx1 = np.maximum(ps[:, 0], qs[:, 0])[:, None]
        sy0 = np.minimum(ps[:, 1], qs[:, 1])[:, None]
        sy1 = np.maximum(ps[:, 1], qs[:, 1])[:, None]
        if closed:
            near = (sx0 <= bx1) & (sx1 >= bx0) & (sy0 <= by1) & (sy1 >= by0)
        else:
            near = (sx0 < bx1) & (sx1 > bx0) & (sy0 < by1) & (sy1 > by0)
        si, bj = np.nonzero(near)
        if len(si) == 0:
            continue
        h = _segments_hit_boxes(ps[si], qs[si], boxes[bj], closed)
        hit[s + si[h]] = True
    return hit


def _samples_blocked(grid, p, q, n_samples=24):
    """Cheap sufficient test: does some sample point of ``p[k] -> q[k]`` lie in a blocked cell?

    A sample inside a closed blocked cell lies in the open interior of that cell's inflated
    box, so a True here is an exact "blocked" verdict; False says nothing (the exact slab test
    must still run). Used only to skip most blocked pairs before the exact test.

    Args:
        grid: ``(H, W)`` bool.
        p, q: ``(N, 2)`` segment endpoints inside the map.
        n_samples: samples per segment, at ``t = (k + 0.5) / n_samples``.

    Returns:
        ``(N,)`` bool.
    """
    h, w = grid.shape
    t = (np.arange(n_samples) + 0.5) / n_samples
    out = np.zeros(len(p), dtype=bool)
    chunk = max(1, _BLOCK // n_samples)
    for s in range(0, len(p), chunk):
        a, d = p[s : s + chunk], q[s : s + chunk] - p[s : s + chunk]
        x = a[:, 0:1] + t[None, :] * d[:, 0:1]
        y = a[:, 1:2] + t[None, :] * d[:, 1:2]
        c = np.clip(np.floor(x).astype(np.int64), 0, w - 1)
        r = np.clip(h - 1 - np.floor(y).astype(np.int64), 0, h - 1)
        out[s : s + chunk] = grid[r, c].any(axis=1)
    return out


def _point_box_distance(pts, boxes):
    """Euclidean distance from each point to each closed box, shape ``(N, B)``."""
    x = pts[:, 0][:, None]
    y = pts[:, 1][:, None]
    dx = np.maximum(np.maximum(boxes[None, :, 0] - x, x - boxes[None, :, 1]), 0.0)
    dy = np.maximum(np.maximum(boxes[None, :, 2] - y, y - boxes[None, :, 3]), 0.0)
    return np.hypot(dx, dy)


def _point_segment_distance(pts, a, b):
    """Euclidean distance from each point to each segment ``a[k] -> b[k]``, shape ``(N, K)``."""
    d = b - a  # (K, 2)
    dd = np.einsum("ij,ij->i", d, d)  # (K,)
    rel = pts[:, None, :] - a[None, :, :]  # (N, K, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("nkj,kj->nk", rel, d) / dd[None, :]
    t = np.where(dd[None, :] > 0, np.clip(t, 0.0, 1.0), 0.0)
    foot = a[None, :, :] + t[..., None] * d[None, :, :]
    return np.linalg.norm(pts[:, None, :] - foot, axis=-1)


# --------------------------------------------------------------------------------------------
# Any-angle shortest path (visibility graph)
# --------------------------------------------------------------------------------------------


def _corner_vertices(grid, eps, push=None):
    """Convex corners of the blocked region (map outside included), pushed out by ``2 * eps``
    (or ``push``) along each axis.

    A lattice point is a convex corner exactly when one of its four surrounding cells is blocked
    (cells outside the map count as blocked). Two blocked cells sharing an edge give a flat
    boundary, two touching diagonally give a pinch that the ``eps`` inflation closes, and three
    give a concave corner: none of these can be a bend of a shortest path.

    Returns:
        ``(verts, dirs)``: ``(V, 2)`` float64 positions and ``(V, 2)`` float64 unit-step
        directions ``(+-1, +-1)`` pointing from the vertex towards its blocked cell.
    """
    h, w = grid.shape
    pad = np.ones((h + 2, w + 2), dtype=bool)
    pad[1:-1, 1:-1] = grid
    # Lattice point (X, Y) <-> index [i, j] with i = H - Y, j = X; shapes (H + 1, W + 1).
    nw, ne = pad[:-1, :-1], pad[:-1, 1:]
    sw, se = pad[1:, :-1], pad[1:, 1:]
    count = nw.astype(int) + ne + sw + se
    off = 2.0 * eps if push is None else float(push)
    verts, dirs = [], []
    for quad, (dx, dy) in ((ne, (1, 1)), (nw, (-1, 1)), (se, (1, -1)), (sw, (-1, -1))):
        i, j = np.nonzero((count == 1) & quad)
        xs = j.astype(np.float64) - off * dx
        ys = (h - i).astype(np.float64) - off * dy
        verts.append(np.stack([xs, ys], axis=1))
        dirs.append(np.tile(np.array([dx, dy], dtype=np.float64), (len(i), 1)))
    return np.concatenate(verts), np.concatenate(dirs)


def _tangent_at(u, dirs, tol=1e-3):
    """Whether a line of direction ``u`` through a corner vertex is tangent to its cell.

    The line is tangent unless it points strictly into the blocked quadrant or strictly into
    the opposite one; a non-tangent edge can always be shortcut, so a shortest path never
    uses it. ``tol`` (relative to ``|u|``) keeps near-axis-aligned edges, whose sign could be
    flipped by the ``eps`` offsets.

    Args:
        u: ``(K, 2)`` edge directions.
        dirs: ``(K, 2)`` corner directions (towards the blocked cell).

    Returns:
        ``(K,)`` bool.
    """
    m = tol * np.linalg.norm(u, axis=1)
    a = u[:, 0] * dirs[:, 0]
    b = u[:, 1] * dirs[:, 1]
    into = (a > m) & (b > m)
    away = (a < -m) & (b < -m)
    return ~(into | away)


@functools.lru_cache(maxsize=8)
def _corner_graph_cached(shape, data, eps, prune, push=None):
    grid = np.frombuffer(data, dtype=bool).reshape(shape)
    verts, dirs = _corner_vertices(grid, eps, push)
    boxes = _blocked_boxes(grid)
    boxes = boxes + np.array([-eps, eps, -eps, eps])
    ia, ib = np.triu_indices(len(verts), k=1)
    if prune and len(ia):
        u = verts[ib] - verts[ia]
        keep = _tangent_at(u, dirs[ia]) & _tangent_at(u, dirs[ib])
        ia, ib = ia[keep], ib[keep]
    ok = ~_samples_blocked(grid, verts[ia], verts[ib])
    ia, ib = ia[ok], ib[ok]
    ok = ~_any_segment_hits(verts[ia], verts[ib], boxes, closed=False)
    ia, ib = ia[ok], ib[ok]
    wgt = np.linalg.norm(verts[ib] - verts[ia], axis=1)
    for arr in (verts, dirs, boxes, ia, ib, wgt):
        arr.setflags(write=False)
    return verts, dirs, boxes, ia, ib, wgt


def _corner_graph(grid, eps, prune, push=None):
    """Visibility graph among corner vertices; cached per (grid, eps, prune, push)."""
    grid = np.ascontiguousarray(grid, dtype=bool)
    return _corner_graph_cached(grid.shape, grid.tobytes(), float(eps), bool(prune),
                                None if push is None else float(push))


def any_angle_shortest(grid, start_xy, goal_xy, eps=1e-6, prune=True, push=None):
    """Euclidean shortest path length among the blocked cells, by an exact visibility graph.

    Blocked cells are closed squares inflated by ``eps``, and the path must stay inside
    ``[eps, W - eps] x [eps, H - eps]``; so a path may run along a wall but may not squeeze
    through the point where two blocked cells touch diagonally. Graph vertices are the start,
    the goal and the convex corners of the blocked region, each pushed ``2 * eps`` diagonally
    away from its cell so it lies strictly in free space; an edge exists when the segment does
    not meet the open interior of any inflated box (exact slab test). The result therefore
    overestimates the ``eps -> 0`` length by at most a few ``eps`` per bend.

    Args:
        grid: ``(H, W)`` bool, True = blocked.
        start_xy: ``(x, y)`` world start.
        goal_xy: ``(x, y)`` world goal.
        eps: inflation of the blocked cells and of the map border.
        prune: keep only edges tangent to the obstacle at their corner ends (standard reduced
            visibility graph; same answer, fewer segment tests). ``False`` tests all pairs.
        push: how far each corner vertex sits off its cell corner along each axis (default
            ``2 * eps``); it must exceed ``eps`` so that the vertices lie outside the boxes.

    Returns:
        The length, or ``math.inf`` when the goal is unreachable or the start or goal lies in an
        inflated blocked cell or outside the shrunk map.
    """
    grid = _check_grid(grid)
    h, w = grid.shape
    s = np.asarray(start_xy, dtype=np.float64).reshape(2)
    g = np.asarray(goal_xy, dtype=np.float64).reshape(2)
    if push is not None and not push > eps:
        raise ValueError(f"push={push} must exceed eps={eps}")
    verts, dirs, boxes, ia, ib, wgt = _corner_graph(grid, eps, prune, push)

    def free(pt):
        if not (eps <= pt[0] <= w - eps and eps <= pt[1] <= h - eps):
            return False
        inside = (
            (boxes[:, 0] < pt[0])
            & (pt[0] < boxes[:, 1])
            & (boxes[:, 2] < pt[1])
            & (pt[1] < boxes[:, 3])
        )
        return not inside.any()

    if not (free(s) and free(g)):
        return math.inf
    if np.array_equal(s, g):
        return 0.0
    if not _any_segment_hits(s[None], g[None], boxes, closed=False)[0]:
        return float(np.hypot(*(g - s)))

    nv = len(verts)
    src, dst = nv, nv + 1
    ext_a, ext_b, ext_w = [], [], []
    for node, pt in ((src, s), (dst, g)):
        if nv == 0:
            break
        cand = np.arange(nv)
        if prune:
            cand = cand[_tangent_at(verts - pt, dirs)]
        ps = np.broadcast_to(pt, (len(cand), 2))
        ok = ~_any_segment_hits(ps, verts[cand], boxes, closed=False)
        cand = cand[ok]
        ext_a.append(np.full(len(cand), node))
        ext_b.append(cand)
        ext_w.append(np.linalg.norm(verts[cand] - pt, axis=1))

    adj = [[] for _ in range(nv + 2)]
    all_a = np.concatenate([ia, *ext_a]).tolist()
    all_b = np.concatenate([ib, *ext_b]).tolist()
    all_w = np.concatenate([wgt, *ext_w]).tolist()
    for a, b, wt in zip(all_a, all_b, all_w, strict=True):
        adj[a].append((b, wt))
        adj[b].append((a, wt))

    dist = [math.inf] * (nv + 2)
    dist[src] = 0.0
    heap = [(0.0, src)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        if u == dst:
            return d
        for v, wt in adj[u]:
            nd = d + wt
            if nd < dist[v]:
                dist[v] = nd
                heapq.heappush(heap, (nd, v))
    return math.inf


# --------------------------------------------------------------------------------------------
# Clearance
# --------------------------------------------------------------------------------------------


def _border_distance(grid_shape, pts):
    """Distance from each point to the outside of the map, 0 for points outside, ``(N,)``."""
    h, w = grid_shape
    x, y = pts[:, 0], pts[:, 1]
    d = np.minimum(np.minimum(x, w - x), np.minimum(y, h - y))
    return np.maximum(d, 0.0)


def point_clearance(grid, pts):
    """Exact Euclidean distance from each point to the blocked cells and the map outside.

    Blocked cells are closed squares, so a point inside (or on the edge of) a blocked cell, or
    outside the map, has clearance 0. Brute force over all blocked cells.

    Args:
        grid: ``(H, W)`` bool, True = blocked.
        pts: ``(N, 2)`` world points ``(x, y)``.

    Returns:
        ``(N,)`` float64 clearances.
    """
    grid = _check_grid(grid)
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    out = _border_distance(grid.shape, pts)
    boxes = _blocked_boxes(grid)
    if len(boxes) == 0 or len(pts) == 0:
        return out
    chunk = max(1, _BLOCK // len(boxes))
    for s in range(0, len(pts), chunk):
        d = _point_box_distance(pts[s : s + chunk], boxes).min(axis=1)
        out[s : s + chunk] = np.minimum(out[s : s + chunk], d)
    return out


def polyline_clearance(grid, path):
    """Exact minimum distance from a polyline to the blocked cells and the map outside.

    Per segment: 0 if it meets a closed blocked box; otherwise the distance between two
    disjoint convex sets in the plane is attained at a vertex of one of them, so it is the
    minimum of (segment endpoints to box) and (box corners to segment). The distance to the map
    outside is concave along a segment (the map is convex), so the minimum over the path
    points is exact.

    Args:
        grid: ``(H, W)`` bool, True = blocked.
        path: ``(M, 2)`` polyline vertices ``(x, y)``, ``M >= 1``.

    Returns:
        The clearance (float, 0 when the path touches an obstacle or leaves the map).
    """
    grid = _check_grid(grid)
    path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(path) == 0:
        raise ValueError("path must have at least one point, got shape (0, 2)")
    best = float(point_clearance(grid, path).min())  # endpoints to boxes, and the border
    boxes = _blocked_boxes(grid)
    if len(path) == 1 or len(boxes) == 0 or best == 0.0:
        return best
    # Segments in runs of 256; a box farther than ``best`` (in x or y) from a run's bounding
    # box is farther than ``best`` from all its segments and cannot lower the minimum.
    for s0 in range(0, len(path) - 1, 256):
        n = min(256, len(path) - 1 - s0)
        a, b = path[s0:s0 + n], path[s0 + 1:s0 + 1 + n]
        lo = np.minimum(a, b).min(0) - best
        hi = np.maximum(a, b).max(0) + best
        near = boxes[(boxes[:, 1] >= lo[0]) & (boxes[:, 0] <= hi[0])
                     & (boxes[:, 3] >= lo[1]) & (boxes[:, 2] <= hi[1])]
        if len(near) == 0:
            continue
        if _any_segment_hits(a, b, near, closed=True).any():
            return 0.0
        corners = np.concatenate(
            [near[:, [0, 2]], near[:, [0, 3]], near[:, [1, 2]], near[:, [1, 3]]]
        )
        chunk = max(1, _BLOCK // len(a))
        for s in range(0, len(corners), chunk):
            best = min(best, float(_point_segment_distance(corners[s : s + chunk], a, b).min()))
    return best


def sampled_clearance(grid, path, spacing=0.01):
    """Brute-force clearance: minimum ``point_clearance`` over points resampled along the path.

    Every segment is sampled at a step of at most ``spacing`` (endpoints included). Since the
    clearance is 1-Lipschitz, this is at most ``spacing / 2`` above the exact value.

    Args:
        grid: ``(H, W)`` bool, True = blocked.
        path: ``(M, 2)`` polyline vertices ``(x, y)``, ``M >= 1``.
        spacing: maximum distance between consecutive samples.

    Returns:
        The sampled clearance (float).
    """
    path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(path) == 0:
        raise ValueError("path must have at least one point, got shape (0, 2)")
    if spacing <= 0:
        raise ValueError(f"spacing must be positive, got {spacing}")
    samples = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        samples.append(a + t * (b - a))
    return float(point_clearance(grid, np.concatenate(samples)).min())


# --------------------------------------------------------------------------------------------
# Sailing in a current
# --------------------------------------------------------------------------------------------


def bilinear_current(field, pts):
    """The current ``(H, W, 2)`` at world points ``(N, 2)``: bilinear between cell centres,
    clamped at the border."""
    field = np.asarray(field, np.float64)
    pts = np.asarray(pts, np.float64)
    h, w = field.shape[:2]
    r = np.clip(h - 0.5 - pts[:, 1], 0, h - 1)
    c = np.clip(pts[:, 0] - 0.5, 0, w - 1)
    r0, c0 = np.floor(r).astype(int), np.floor(c).astype(int)
    r1, c1 = np.minimum(r0 + 1, h - 1), np.minimum(c0 + 1, w - 1)
    fr, fc = (r - r0)[:, None], (c - c0)[:, None]
    return ((1 - fr) * (1 - fc) * field[r0, c0] + (1 - fr) * fc * field[r0, c1]
            + fr * (1 - fc) * field[r1, c0] + fr * fc * field[r1, c1])


def sail(path, field, speed, ds=0.01, max_crab=math.pi / 3):
    """Densely samples ``path`` in the current ``field``.

    Returns ``(time, worst sin crab, slowest ground speed)``; time is ``integral ds / s`` with
    ground speed ``s = c.e + sqrt(V^2 - (c x e)^2)``, inf once a sample is beyond the crab
    limit or has no ground speed.
    """
    path = np.asarray(path, np.float64)
    total, worst, slowest = 0.0, 0.0, math.inf
    for a, b in zip(path[:-1], path[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        if length < 1e-9:
            continue
        e = d / length
        n = max(2, int(math.ceil(length / ds)))
        t = (np.arange(n) + 0.5) / n
        c = bilinear_current(field, a + t[:, None] * d)
        cross = np.abs(c[:, 0] * e[1] - c[:, 1] * e[0]) / speed
        worst = max(worst, float(cross.max()))
        s = c @ e + np.sqrt(np.maximum(speed ** 2 - (cross * speed) ** 2, 0.0))
        s = np.where(cross <= 1, s, -math.inf)
        slowest = min(slowest, float(s.min()))
        total += float(np.sum((length / n) / np.maximum(s, 1e-12)))
    ok = worst <= math.sin(max_crab) + 1e-6 and slowest > 0
    return (total if ok else math.inf), worst, slowest


def chart_time(chart, path, speed, departure=0.0, km_step=0.25):
    """Travel time in seconds along ``path (M, 2)`` given in a chart's own coordinates
    (lon/lat degrees or x/y metres), computed on the file's data without the scene.

    Lengths use the local WGS84 metric at each piece's own latitude (lon/lat charts) or plain
    metres; the current is bilinear between the chart's water cells (land carries no weight)
    and linear in time between its steps (held outside them), taken at the moment the vehicle
    reaches each piece (``departure`` seconds after the first step); ground speed from the
    heading correction ``s = c.e + sqrt(V^2 - (c x e)^2)``. Pieces are ``km_step`` km.
    """
    a_, f_ = 6378137.0, 1 / 298.257223563
    e2 = f_ * (2 - f_)
    xs, ys = chart.x, chart.y[::-1]  # ascending
    u = chart.u[:, ::-1].astype(np.float64)
    v = chart.v[:, ::-1].astype(np.float64)
    water = np.isfinite(u[0])
    u, v = np.nan_to_num(u), np.nan_to_num(v)
    ts = np.asarray(chart.t_seconds, np.float64)

    def cur(x, y, t):
        gx = min(max((x - xs[0]) / (xs[1] - xs[0]), 0), xs.size - 1)
        gy = min(max((y - ys[0]) / (ys[1] - ys[0]), 0), ys.size - 1)
        i, j = min(int(gy), ys.size - 2), min(int(gx), xs.size - 2)
        fy, fx = gy - i, gx - j
        if ts.size > 1:
            k = int(np.clip(np.searchsorted(ts, t, "right") - 1, 0, ts.size - 2))
            ft = min(max((t - ts[k]) / (ts[k + 1] - ts[k]), 0.0), 1.0)
            layers = ((k, 1 - ft), (k + 1, ft))
        else:
            layers = ((0, 1.0),)
        out = np.zeros(2)
        for kk, wt in layers:
            num, den = np.zeros(2), 0.0
            for ii, wy in ((i, 1 - fy), (i + 1, fy)):
                for jj, wx in ((j, 1 - fx), (j + 1, fx)):
                    wgt = wy * wx * water[ii, jj]
                    num += wgt * np.array([u[kk, ii, jj], v[kk, ii, jj]])
                    den += wgt
            out += wt * (num / den if den > 0 else num)
        return out

    t = float(departure)
    p = np.asarray(path, np.float64)
    for a, b in zip(p[:-1], p[1:], strict=True):
        if chart.kind == "lonlat":
            mid = math.radians((a[1] + b[1]) / 2)
            w = math.sqrt(1 - e2 * math.sin(mid) ** 2)
            mx = a_ / w * math.cos(mid) * math.pi / 180
            my = a_ * (1 - e2) / w ** 3 * math.pi / 180
        else:
            mx = my = 1.0
        d = np.array([(b[0] - a[0]) * mx, (b[1] - a[1]) * my])
        length = float(np.hypot(*d))
        if length < 1e-6:
            continue
        e = d / length
        n = max(2, int(math.ceil(length / 1000 / km_step)))
        for k in range(n):
            c = cur(*(a + (k + 0.5) / n * (b - a)), t)
            cross = c[0] * e[1] - c[1] * e[0]
            if abs(cross) >= speed:
                return math.inf
            s = c @ e + math.sqrt(speed ** 2 - cross ** 2)
            if s <= 0:
                return math.inf
            t += length / n / s
    return t - float(departure)


def _sail_pieces(a, b, field, speed, max_crab, pieces):
    """Time of the straight stretch ``a -> b`` at the midpoints of ``pieces`` equal pieces
    (the heading-corrected ground speed), ``inf`` if a piece is beyond the crab limit or
    makes no headway."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    d = b - a
    length = float(np.hypot(*d))
    e = d / length
    t = (np.arange(pieces) + 0.5) / pieces
    c = bilinear_current(field, a + t[:, None] * d)
    cross = c[:, 0] * e[1] - c[:, 1] * e[0]
    if np.any(np.abs(cross) > speed * math.sin(max_crab)):
        return math.inf
    s = c @ e + np.sqrt(speed ** 2 - cross ** 2)
    if np.any(s <= 1e-3 * speed):
        return math.inf
    return float(np.sum(length / pieces / s))


def _segment_cells_free(grid, a, b, n=101):
    """Whether the cells under ``n`` points spread along ``a -> b`` are all free."""
    h, w = grid.shape
    t = np.linspace(0.0, 1.0, n)[:, None]
    p = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    c = np.floor(p[:, 0]).astype(int)
    r = h - 1 - np.floor(p[:, 1]).astype(int)
    inside = (0 <= r) & (r < h) & (0 <= c) & (c < w)
    return bool(inside.all() and not grid[r, c].any())


def lattice16_distances(grid, goal_rc):
    """Shortest route length from every cell centre to ``goal_rc`` with 16 moves: those of
    :func:`octile_distances` and the knight moves (one row and two columns, or two rows and
    one column, of length sqrt 5), allowed when every cell under their segment is free
    (sampled), as in :func:`current_lattice_times`.

    Returns:
        ``(H, W)`` float64, ``inf`` where blocked or unreachable.
    """
    grid = _check_grid(grid)

    def step(pr, pc, dr, dc):
        return math.hypot(dr, dc) if _lattice_move_ok(grid, pr, pc, dr, dc) else math.inf

    return _dijkstra_to_goal(grid, goal_rc, _lattice_moves(16), step)


def _lattice_moves(neighbours):
    """The 8 moves, and for ``neighbours=16`` the knight moves too."""
    moves = list(_MOVES8)
    if neighbours == 16:
        moves += [(dr, dc) for dr in (-2, -1, 1, 2) for dc in (-2, -1, 1, 2)
                  if abs(dr) != abs(dc)]
    return moves


def _lattice_move_ok(grid, pr, pc, dr, dc):
    """Whether the move ``(dr, dc)`` between free cells may be taken: a diagonal one cuts no
    blocked corner, a knight move crosses only free cells (sampled)."""
    if abs(dr) + abs(dc) == 3:
        return _segment_cells_free(grid, cell_centre(grid.shape, pr, pc),
                                   cell_centre(grid.shape, pr + dr, pc + dc))
    return not (dr and dc and (grid[pr + dr, pc] or grid[pr, pc + dc]))


def current_lattice_times(grid, goal_rc, field, speed, max_crab=math.pi / 3, pieces=4,
                          neighbours=8):
    """Fastest 8-connected route time from every cell centre to ``goal_rc`` in a current.

    Moves as :func:`octile_distances` (no corner cutting); with ``neighbours=16`` also the
    knight moves (one row and two columns, or two rows and one column), allowed when every
    cell under their segment is free (sampled). Each move between cell centres
    takes the time of :func:`_sail_pieces` (``pieces`` midpoint samples, bilinear current),
    and a move that cannot be sailed is no move. Moves are directed (with or against the
    current), so the Dijkstra runs from the goal over reversed moves.

    Returns:
        ``(H, W)`` float64, ``inf`` where blocked or unreachable.
    """
    grid = _check_grid(grid)

    def step(pr, pc, dr, dc):
        if not _lattice_move_ok(grid, pr, pc, dr, dc):
            return math.inf
        a = cell_centre(grid.shape, pr, pc)
        b = cell_centre(grid.shape, pr + dr, pc + dc)
        return _sail_pieces(a, b, field, speed, max_crab, pieces)

    return _dijkstra_to_goal(grid, goal_rc, _lattice_moves(neighbours), step)


def time_optimal_lattice(grid, start_xy, goal_xy, field, speed, *, margin=0.1,
                         max_crab=math.pi / 3, sub=2, reach=3, ds=0.05):
    """A fine-lattice time-optimal route in a current: an upper bound on the fastest path.

    Nodes are the points of a lattice of spacing ``1 / sub`` cells (offset half a spacing
    from the map corner) plus the start and the goal; edges join nodes that differ by
    ``(di, dj)`` lattice steps with ``max(|di|, |dj|) <= reach`` and ``gcd(di, dj) == 1``
    (``reach=3``: 32 headings), and the start and the goal to every node within 1.5 cells.
    An edge is kept when every point of it is at least ``margin`` from the blocked cells and
    the map border (checked at steps of ``ds`` against the exact clearance on a lattice of
    spacing ``ds / 2``, less the Lipschitz bound of the distance between lattice and sample
    point, so kept edges are truly clear) and it can be sailed: every ``ds`` piece within the
    crab limit with positive ground speed (bilinear current, heading correction). Edge time
    is ``sum ds_i / s_i``. scipy's Dijkstra then finds the fastest lattice route.

    Returns:
        ``(time, path (M, 2))``; ``(inf, None)`` when the goal cannot be reached.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    grid = _check_grid(grid)
    h, w = grid.shape
    # Exact clearance on a fine raster; a point within r of a raster point has at least
    # (raster value - r) clearance (distance fields are 1-Lipschitz).
    step = ds / 2
    fx = np.arange(0.0, w + 1e-9, step)
    fy = np.arange(0.0, h + 1e-9, step)
    fxx, fyy = np.meshgrid(fx, fy)
    fine = point_clearance(grid, np.stack([fxx.ravel(), fyy.ravel()], 1)).reshape(fxx.shape)

    def clear(pts):
        i = np.clip(np.rint(pts[:, 1] / step).astype(int), 0, fy.size - 1)
        j = np.clip(np.rint(pts[:, 0] / step).astype(int), 0, fx.size - 1)
        return fine[i, j] - step * SQRT2 / 2 >= margin

    xs = (np.arange(sub * w) + 0.5) / sub
    ys = (np.arange(sub * h) + 0.5) / sub
    nx, ny = xs.size, ys.size
    gx, gy = np.meshgrid(xs, ys)  # node (iy, ix) at (xs[ix], ys[iy])
    nodes = np.concatenate([np.stack([gx.ravel(), gy.ravel()], 1),
                            np.asarray([start_xy, goal_xy], np.float64)])
    n_lat = nx * ny
    src, dst = [], []
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            if (di, dj) == (0, 0) or math.gcd(di, dj) != 1:
                continue
            iy, ix = np.mgrid[max(0, -di):min(ny, ny - di), max(0, -dj):min(nx, nx - dj)]
            src.append((iy * nx + ix).ravel())
            dst.append(((iy + di) * nx + (ix + dj)).ravel())
    def near(p):
        return np.nonzero(np.hypot(nodes[:n_lat, 0] - p[0], nodes[:n_lat, 1] - p[1]) <= 1.5)[0]

    out_of_start, into_goal = near(start_xy), near(goal_xy)
    src += [np.full(out_of_start.size, n_lat), into_goal]
    dst += [out_of_start, np.full(into_goal.size, n_lat + 1)]
    src, dst = np.concatenate(src), np.concatenate(dst)
    a, b = nodes[src], nodes[dst]
    length = np.hypot(*(b - a).T)
    n = np.maximum(2, np.ceil(length / ds).astype(int))
    times = np.full(src.size, np.inf)
    for m in np.unique(n):  # edges with the same number of pieces together
        sel = np.nonzero(n == m)[0]
        t = (np.arange(m) + 0.5) / m
        pts = a[sel, None] + t[None, :, None] * (b[sel] - a[sel])[:, None]
        flat = pts.reshape(-1, 2)
        ok = np.all(clear(flat).reshape(sel.size, m), 1)
        ok &= clear(a[sel]) & clear(b[sel])
        e = (b[sel] - a[sel]) / length[sel, None]
        c = bilinear_current(field, flat).reshape(sel.size, m, 2)
        cross = c[..., 0] * e[:, None, 1] - c[..., 1] * e[:, None, 0]
        sailable = np.all(np.abs(cross) <= speed * math.sin(max_crab), 1)
        s = np.einsum("kmi,ki->km", c, e) + np.sqrt(np.maximum(speed ** 2 - cross ** 2, 0.0))
        sailable &= np.all(s > 1e-3 * speed, 1)
        tt = np.sum(length[sel, None] / m / np.maximum(s, 1e-12), 1)
        times[sel] = np.where(ok & sailable, tt, np.inf)
    keep = np.isfinite(times)
    graph = csr_matrix((times[keep], (src[keep], dst[keep])), shape=(n_lat + 2, n_lat + 2))
    dist, pred = dijkstra(graph, indices=n_lat, return_predecessors=True)
    if not np.isfinite(dist[n_lat + 1]):
        return math.inf, None
    path, k = [], n_lat + 1
    while k >= 0:
        path.append(nodes[k])
        k = pred[k]
    return float(dist[n_lat + 1]), np.asarray(path[::-1])


def margin_length_bound(grid, start_xy, goal_xy, margin):
    """A lower bound on the length of every path that keeps ``margin`` from the blocked cells
    and the map border.

    Such a path keeps a Euclidean distance of at least ``margin`` from every blocked cell, so
    an L-infinity distance of at least ``d = margin / sqrt(2)``: it never enters the open
    cells inflated by ``d``, nor leaves ``[d, W - d] x [d, H - d]``. The shortest path among
    those inflated cells is a lower bound. It is computed with :func:`any_angle_shortest` on
    cells inflated by a little less than ``d`` and vertices at their corners pushed out to
    ``d``, which overestimates that shortest path by under ``3e-5`` per bend; ``1e-3`` is
    taken off for that.

    Returns:
        The bound (``math.inf`` where the goal cannot be reached at all).
    """
    d = float(margin) / SQRT2
    if d <= 1e-5:
        return any_angle_shortest(grid, start_xy, goal_xy)
    length = any_angle_shortest(grid, start_xy, goal_xy, eps=d - 1e-5, push=d)
    return max(length - 1e-3, 0.0)
