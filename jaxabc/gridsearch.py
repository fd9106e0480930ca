"""Jittable 8-connected grid search, used to seed the colony with a route through corridors.

The distance field is computed by directional Gauss-Seidel sweeps (fast sweeping): one pass
relaxes the rows from north to south, then south to north, then the columns from west to east
and east to west, each row (column) from its already updated neighbour row (column) with the
vertical and the two diagonal moves. A ``while_loop`` repeats passes until nothing changes. A
pass settles every stretch of the route that is monotone in rows or in columns, so a route
needs about one pass per change of general heading (5-8 on 256x256 city and maze maps), not
one whole-grid sweep per step as synchronous Bellman-Ford does. Each pass is ``O(H W)`` work,
each sweep a ``fori_loop`` that updates the field's rows in place, and everything vectorises
over scenes. Diagonal moves may not cut the corner of a blocked cell
(the MovingAI convention). ``moves=16`` adds the knight moves (length sqrt 5), whose sweeps
reach two columns (rows) aside. ``grid_route(..., subdivide=2)`` searches half cells, where
corridors one or two cells wide leave room for slanting moves.

The field is exact: every value is the length of a route, each relaxation is monotone, and a
fixed point of the relaxation is the shortest-route length, computed by the same float
additions along the route as Bellman-Ford would (so the two agree bit for bit).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


def cell_of(p, height, width):
    """``(row, col)`` of the cell holding the world point ``p`` (clipped to the map)."""
    c = jnp.clip(jnp.floor(p[0]).astype(jnp.int32), 0, width - 1)
    r = jnp.clip(height - 1 - jnp.floor(p[1]).astype(jnp.int32), 0, height - 1)
    return r, c


def _move_ok(free):
    """``(8, H, W)``: may one move from each cell in each direction?"""
    h, w = free.shape
    fp = jnp.pad(free, 1, constant_values=False)

    def at(dr, dc):
        return fp[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]

    oks = []
    for dr, dc in _MOVES:
        ok = free & at(dr, dc)
        if dr and dc:
            ok = ok & at(dr, 0) & at(0, dc)
        oks.append(ok)
    return jnp.stack(oks)


_SQRT2 = math.sqrt(2.0)
_SQRT5 = math.sqrt(5.0)


def _sweep(d, costs, reverse: bool = False, knights: bool = False):
    """One Gauss-Seidel sweep over the rows of ``d``, in place: north to south (each row
    relaxed from the updated row above), or south to north with ``reverse``.

    ``costs`` are 3 (lateral offsets 0, -1, +1) or 7 (0, -1, +1, -2, +2, then -1, +1 to the
    row after it: the knight moves) ``(H, W)`` arrays, ``costs[k][r, c]``: the cost of the
    move from cell ``(r, c)`` to the row the sweep comes from (``r - 1``, or ``r + 1`` with
    ``reverse``; the last two, ``r - 2`` or ``r + 2``), column ``c`` plus the offset. Or
    ``costs`` is the ``(H, W)`` bool free mask itself, for the octile moves of
    :func:`distance_field` (1 and sqrt 2, no corner cutting), tested row by row instead of
    read from cost arrays (which took a third of the field's time to build); with
    ``knights``, also the four knight moves (length sqrt 5) towards the rows the sweep comes
    from: to the next row two columns aside and to the row after it one column aside, allowed
    as in :func:`_move_ok16` (the two cells that the move passes through free). With both
    kinds in every sweep, a sweep settles every stretch of route that is monotone in rows,
    as with 8 moves (with one kind per sweep, the fields of generated mazes took twice as
    many passes). The 7 cost arrays do the same for the weighted sweeps.

    A ``fori_loop`` that updates ``d`` row by row: on the CPU about twice as fast as a
    ``scan`` that stacks new rows (and reversed or transposed copies of them) for the next
    sweep, on the same float operations."""
    h, w = d.shape
    octile = not isinstance(costs, tuple)
    lat = (2 if knights else 1) if octile else (1 if len(costs) == 3 else 2)
    inf = jnp.full((lat,), jnp.inf, d.dtype)

    def shifted(prev, k, fill=inf):  # prev[c + k], fill beyond the ends
        if k < 0:
            return jnp.concatenate([fill[:-k], prev[:k]])
        return jnp.concatenate([prev[k:], fill[:k]])

    def at(x, r):
        return jax.lax.dynamic_index_in_dim(x, r, keepdims=False)

    def body(i, carry):
        # prev: the row swept last, not padded (with a padded copy in the carry XLA no
        # longer updated d in place: 18x slower on 256x256)
        d, prev, prev2 = carry  # prev2: the row swept before prev (knights only)
        r = h - 1 - i if reverse else i
        row = at(d, r)
        if octile:
            # Blocked cells hold inf and stay so; a diagonal move also needs the two cells
            # beside it free: the one beside it in the row it leaves and the one it passes in
            # the row it enters.
            here = at(costs, r)
            there = at(costs, jnp.clip(r + 1 if reverse else r - 1, 0, h - 1))
            no = jnp.zeros((1,), bool)
            diag = jnp.float32(_SQRT2)
            left = jnp.where(there & shifted(here, -1, no), shifted(prev, -1) + diag, jnp.inf)
            right = jnp.where(there & shifted(here, 1, no), shifted(prev, 1) + diag, jnp.inf)
            best = jnp.minimum(prev + jnp.float32(1.0), jnp.minimum(left, right))
            if knights:
                sq5 = jnp.float32(_SQRT5)
                kl = jnp.where(shifted(here, -1, no) & shifted(there, -1, no),
                               shifted(prev, -2) + sq5, jnp.inf)
                kr = jnp.where(shifted(here, 1, no) & shifted(there, 1, no),
                               shifted(prev, 2) + sq5, jnp.inf)
                # Two rows on, one column aside: through the row between, straight on and
                # one column aside.
                kl2 = jnp.where(there & shifted(there, -1, no), shifted(prev2, -1) + sq5, jnp.inf)
                kr2 = jnp.where(there & shifted(there, 1, no), shifted(prev2, 1) + sq5, jnp.inf)
                best = jnp.minimum(jnp.minimum(best, jnp.minimum(kl, kr)),
                                   jnp.minimum(kl2, kr2))
            new = jnp.minimum(row, jnp.where(here, best, jnp.inf))
        else:
            a = [at(x, r) for x in costs]
            new = jnp.minimum(jnp.minimum(row, prev + a[0]),
                              jnp.minimum(shifted(prev, -1) + a[1], shifted(prev, 1) + a[2]))
            if lat == 2:
                new = jnp.minimum(new, jnp.minimum(shifted(prev, -2) + a[3],
                                                   shifted(prev, 2) + a[4]))
                new = jnp.minimum(new, jnp.minimum(shifted(prev2, -1) + a[5],
                                                   shifted(prev2, 1) + a[6]))
        return jax.lax.dynamic_update_index_in_dim(d, new, r, 0), new, prev

    empty = jnp.full((w,), jnp.inf, d.dtype)
    d, _, _ = jax.lax.fori_loop(0, h, body, (d, empty, empty))
    return d


def distance_field(grid, goal_rc, start_rc=None, moves: int = 8):
    """8-connected, no-corner-cutting distance from every cell to ``goal_rc``.

    Args:
      grid: ``(H, W)`` bool, True = blocked.
      goal_rc: ``(row, col)`` of the goal cell.
      start_rc: optional ``(row, col)``: the sweeps stop once every cell nearer the goal than
        about the start is final (see :func:`_relax`). Those cells, and so the start's
        distance and the route down the field from it (:func:`grid_route`), are bit for bit
        those of the full field; the other cells may hold more than their distance.
      moves: 8, or 16 for the 8 moves and the knight moves of :data:`MOVES16` (length
        sqrt 5, allowed when the four cells that their segment passes through are free):
        the same field as :func:`weighted_distance_field` with each move's length as its
        cost, without building the cost arrays. With 8 headings a route's length overstates
        the straight line between its ends by up to 8 %, with 16 by under 3 %.

    Returns:
      ``(H, W)`` float32 path lengths in cells (``inf`` where unreachable or blocked).

    Examples:
      >>> import numpy as np
      >>> g = np.zeros((3, 4), bool); g[1, 1:3] = True
      >>> d = distance_field(g, (0, 0))
      >>> [float(x) for x in d[2]]  # no corner cutting round the wall
      [2.0, 3.0, 4.0, 5.0]
    """
    if moves not in (8, 16):
        raise ValueError(f"moves: expected 8 or 16, got {moves!r}")
    grid = jnp.asarray(grid, bool)
    h, w = grid.shape
    free = ~grid
    d0 = jnp.full((h, w), jnp.inf, jnp.float32).at[goal_rc].set(0.0)
    d0 = jnp.where(free, d0, jnp.inf)
    # The sweeps test the moves on the free mask (rows, then columns: transposed once).
    ft = free.T
    return _relax(d0, free, free, ft, ft, start_rc, knights=moves == 16)


def _relax(d0, down, up, east, west, start_rc=None, knights: bool = False):
    """Gauss-Seidel: sweeps down, up, east and west (each with its move costs, see
    :func:`_sweep`; ``east`` and ``west`` for the transposed grid) until a whole pass lowers
    no distance; with ``start_rc``, until a whole pass lowers no distance to below ``T``, a
    little more than the start's distance.

    Why that is exact below ``T``: a pass relaxes every cell from each of its neighbours, and
    values only fall. Once a whole pass has lowered nothing to below ``T``, a later pass could
    give a cell a value below ``T`` only from a neighbour below ``T`` that changed after that
    pass, which by the same argument cannot happen first. So every cell below ``T`` is final,
    every other cell holds at least ``T``, and a descent from the start (where every cell on
    the way is below ``T``) takes the same steps as on the full field."""

    def body(c):
        d, _ = c
        n = _sweep(_sweep(d, down, knights=knights), up, reverse=True, knights=knights)
        n = _sweep(_sweep(n.T, east, knights=knights), west, reverse=True, knights=knights).T
        lower = n < d
        if start_rc is not None:
            ds = n[start_rc[0], start_rc[1]]
            lower = lower & (n < ds + jnp.maximum(1e-3 * ds, 1e-3))  # inf: the full field
        return n, jnp.any(lower)

    return jax.lax.while_loop(lambda c: c[1], body, (d0, jnp.asarray(True)))[0]


def narrow_cells(grid, width: int = 1):
    """``(H, W)`` bool: the free cells of one-cell corridors, whose two neighbours across
    (north and south, or west and east) are both blocked or off the map; with ``width=2``,
    of corridors one or two cells wide (blocked or off the map across within two cells).

    A disc centred in a cell of a one-cell corridor leaves ``0.5`` cells of water on either
    side, so a vehicle that keeps a margin from the walls cannot pass a mover there whose
    radius (plus a safety buffer) is more than ``0.5 - margin``.

    Examples:
      >>> import numpy as np
      >>> g = np.zeros((3, 5), bool); g[0, 1:4] = True; g[2, 1:4] = True
      >>> narrow_cells(g).astype(int)[1].tolist()  # the corridor between the two walls
      [0, 1, 1, 1, 0]
      >>> g = np.zeros((4, 3), bool); g[0] = g[3] = True  # rows 1-2: two cells wide
      >>> narrow_cells(g, 2).astype(int)[:, 1].tolist(), bool(narrow_cells(g).any())
      ([0, 1, 1, 0], False)
    """
    if width not in (1, 2):
        raise ValueError(f"width: expected 1 or 2, got {width!r}")
    grid = jnp.asarray(grid, bool)
    h, w = grid.shape
    b = jnp.pad(grid, 2, constant_values=True)

    def at(dr, dc):
        return b[2 + dr:2 + dr + h, 2 + dc:2 + dc + w]

    n, s, we, e = at(-1, 0), at(1, 0), at(0, -1), at(0, 1)
    if width == 1:
        return ~grid & ((n & s) | (we & e))
    rows = (n & (s | at(2, 0))) | (s & at(-2, 0))
    cols = (we & (e | at(0, 2))) | (e & at(0, -2))
    return ~grid & (rows | cols)


def flood_fill(seed, allowed):
    """The cells of ``allowed`` 4-connected to a cell of ``seed`` (both ``(H, W)`` bool),
    with the seed cells themselves (a ``while_loop`` of one-cell dilations; jittable).

    Examples:
      >>> import numpy as np
      >>> allowed = np.array([[1, 1, 0, 1], [0, 1, 0, 1]], bool)
      >>> seed = np.zeros((2, 4), bool); seed[0, 0] = True
      >>> flood_fill(seed, allowed).astype(int).tolist()
      [[1, 1, 0, 0], [0, 1, 0, 0]]
    """
    seed = jnp.asarray(seed, bool)
    allowed = jnp.asarray(allowed, bool) | seed

    def body(c):
        m, _ = c
        p = jnp.pad(m, 1)
        grown = (m | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]) & allowed
        return grown, jnp.any(grown != m)

    return jax.lax.while_loop(lambda c: c[1], body, (seed, jnp.asarray(True)))[0]


# Route steps walked per chunk: the walk stops at the goal, a chunk at a time, so a batch costs
# about its longest route in steps, not H*W (a batched while_loop copies its carry each round,
# so the route buffer is written once per chunk, not once per step).
_WALK_CHUNK = 32


def grid_route(grid, start, goal, max_steps: int, moves: int = 8, subdivide: int = 1):
    """Cells of a shortest 8-connected route from the start's cell to the goal's cell.

    The route descends the :func:`distance_field` from the start, one move per step, and
    stops at the goal (a route has at most ``distance / 1`` steps), so the walk costs about
    the longest route of a batch in steps, not ``max_steps``.

    Args:
      grid: ``(H, W)`` bool.
      start, goal: ``(2,)`` world points.
      max_steps: length of the returned route (static); the route is padded with the goal
        cell once it arrives.
      moves: 8; or 16, to descend (with the 8 moves) the field of the 16 moves
        (``distance_field(..., moves=16)``). The route is still 8-connected, but it follows
        the way round the blocked cells that is shortest with 16 headings, which is closer
        to the shortest way at any angle: with 8 headings a route that runs at a slant
        counts up to 8 % too long, and a shortest 8-connected route may go round a wall on
        the side that is longer at any angle. Its length is then that of the 8-connected
        route returned, which may exceed the shortest 8-connected one.
      subdivide: search a lattice of ``subdivide`` x ``subdivide`` sub-cells per cell (a
        sub-cell is blocked where its cell is): the route's points are sub-cell centres and
        its length is in cells. In passages one or two cells wide the lattice of cell
        centres cannot follow a slanting way (a diagonal move may not cut a blocked corner),
        so it overstates such a way by up to 16 % and may take a longer passage instead; on
        half cells (``subdivide=2``) the route has room to slant there. It costs about four
        times the search. ``max_steps`` counts sub-cell steps (``subdivide ** 2 * H * W``
        is always enough).

    Returns:
      ``(points (max_steps + 1, 2), length, reachable)``: the route as world points (cell
      centres, the first replaced by ``start`` and every point at the goal cell by ``goal``),
      its grid length, and whether the goal is reachable at all.

    Examples:
      >>> import numpy as np, jax.numpy as jnp
      >>> g = np.zeros((3, 3), bool); g[1, :2] = True
      >>> pts, length, ok = grid_route(g, jnp.array([0.5, 2.5]), jnp.array([0.5, 0.5]), 7)
      >>> pts[:, 0].tolist()  # round the wall (no corner cutting), then padded with the goal
      [0.5, 1.5, 2.5, 2.5, 2.5, 1.5, 0.5, 0.5]
      >>> float(length), bool(ok)
      (6.0, True)
    """
    if not isinstance(subdivide, int) or subdivide < 1:
        raise ValueError(f"subdivide: expected a positive int, got {subdivide!r}")
    if subdivide > 1:
        f = subdivide
        fine = jnp.repeat(jnp.repeat(jnp.asarray(grid, bool), f, 0), f, 1)
        pts, length, ok = grid_route(fine, start * f, goal * f, max_steps, moves=moves)
        # Back to cells; the ends exactly (start * f / f need not round-trip in floats).
        at_goal = jnp.all(pts == goal * f, axis=-1, keepdims=True)
        pts = jnp.where(at_goal, goal, pts / f).at[0].set(jnp.where(at_goal[0], goal, start))
        return pts, length / f, ok
    h, w = grid.shape
    goal_rc = cell_of(goal, h, w)
    start_rc = jnp.stack(cell_of(start, h, w))
    d = distance_field(grid, goal_rc, start_rc, moves=moves)
    reachable = jnp.isfinite(d[start_rc[0], start_rc[1]])
    cells, walked = _walk(_descend(d, _move_ok(~jnp.asarray(grid, bool))), reachable, start_rc,
                          jnp.stack(goal_rc), max_steps)
    centres = jnp.stack([cells[:, 1] + 0.5, h - cells[:, 0] - 0.5], -1).astype(jnp.float32)
    at_goal = (cells[:, 0] == goal_rc[0]) & (cells[:, 1] == goal_rc[1])
    pts = jnp.where(at_goal[:, None], goal[None], centres)
    pts = pts.at[0].set(jnp.where(at_goal[0], goal, start))
    length = d[start_rc[0], start_rc[1]] if moves == 8 else jnp.where(reachable, walked, jnp.inf)
    return pts, length, reachable


def _descend(d, ok):
    """One step of steepest descent on the field ``d``: ``step(rc) -> (next rc, moved,
    step length)``."""
    steps = jnp.array([math.hypot(dr, dc) for dr, dc in _MOVES], jnp.float32)
    moves = jnp.array(_MOVES, jnp.int32)
    dp = jnp.pad(d, 1, constant_values=jnp.inf)

    def step(rc, goal_rc):
        r, c = rc[0], rc[1]
        nb = dp[1 + r + moves[:, 0], 1 + c + moves[:, 1]]
        val = jnp.where(ok[:, r, c], nb + steps, jnp.inf)
        m = jnp.argmin(val)
        at_goal = (r == goal_rc[0]) & (c == goal_rc[1])
        move = jnp.isfinite(val[m]) & ~at_goal
        return jnp.where(move, rc + moves[m], rc), move, jnp.where(move, steps[m], 0.0)

    return step


def _walk(step, reachable, start_rc, goal_rc, max_steps: int):
    """``((max_steps + 1, 2) int32 cells, length)`` of the walk by ``step`` from
    ``start_rc`` (see :func:`_descend`), padded with the last cell (the goal; the start when
    the goal is unreachable), in chunks of :data:`_WALK_CHUNK` steps that stop once the walk
    has stopped. ``length`` sums the step lengths in walk order."""
    n = max_steps + 1
    chunk = max(1, min(_WALK_CHUNK, max_steps))
    total = -(-max_steps // chunk) * chunk + 1
    fill = jnp.where(reachable, goal_rc, start_rc).astype(jnp.int32)
    cells0 = jnp.broadcast_to(fill, (total, 2)).at[0].set(start_rc.astype(jnp.int32))

    def run_chunk(carry):
        i, rc, length, cells, _ = carry

        def one(c, _):
            rc, length, moving = c
            nxt, move, inc = step(rc, goal_rc)
            return (nxt, length + inc, move), nxt

        (rc, length, moving), out = jax.lax.scan(
            one, (rc, length, jnp.asarray(True)), None, length=chunk)
        cells = jax.lax.dynamic_update_slice(cells, out, (1 + i * chunk, 0))
        return i + 1, rc, length, cells, moving

    def more(carry):
        i, _, _, _, moving = carry
        return moving & (i * chunk < max_steps)

    init = (jnp.asarray(0), start_rc.astype(jnp.int32), jnp.float32(0.0), cells0,
            jnp.asarray(max_steps > 0))
    _, _, length, cells, _ = jax.lax.while_loop(more, run_chunk, init)
    return cells[:n], length


def _chords_clear(route, is_clear, a, j, t, chord_ok):
    """Which chords from route point ``a`` to the points ``j`` pass the tests at the
    fractions ``t`` of their length."""
    p, q = route[a], route[j]
    pts = p[None, None] + t[None, :, None] * (q - p[None])[:, None]
    ok = jnp.all(is_clear(pts), -1)
    if chord_ok is not None:
        ok = ok & chord_ok(a, j)
    return ok


# Chord samples tested first, for every chord of the window (a subset of the samples, so a chord
# that fails them fails the full test); then only the furthest chord that passed them is tested
# at all samples, and the next one if it fails.
_COARSE_SAMPLES = 16


def anchor_indices(route, is_clear, *, window: int = 16, samples: int = 64,
                   max_anchors: int = 128, stop: int | None = None, chord_ok=None):
    """Route indices of the greedy line-of-sight anchors of :func:`string_pull`.

    From the current anchor (the start first), the next is the furthest route point within
    ``window`` steps whose chord passes ``is_clear`` at ``samples`` points (and
    ``chord_ok``, if given); the walk stops at the goal (or after ``stop`` anchors).

    Args:
      route: ``(L, 2)`` route points from start to goal (padded with the goal).
      is_clear: ``is_clear(points (..., 2)) -> (...) bool``.
      max_anchors: length of the returned index array (static).
      stop: most anchors to look for (static; default: until the goal).
      chord_ok: optional ``chord_ok(a () int, j (window,) int) -> (window,) bool``, a
        further test of the chords from route point ``a`` to route points ``j``.

    Returns:
      ``(indices (max_anchors,) int32, steps () int32)``: the route index of each anchor in
      turn, the last one the goal's (index ``L - 1`` after the goal is reached, and for
      anchors beyond ``max_anchors`` none), and how many anchors were found, the goal
      included (``0`` when the start is at the goal).

    Examples:
      >>> import jax.numpy as jnp
      >>> route = jnp.array([[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [1.5, 1.5]])
      >>> idx, steps = anchor_indices(route, lambda p: (p[..., 1] < 0.6) | (p[..., 0] > 1.4),
      ...                             max_anchors=4)
      >>> idx.tolist(), int(steps)
      ([1, 3, 3, 3], 2)
    """
    n = route.shape[0]
    goal = route[-1]
    t = (jnp.arange(samples, dtype=route.dtype) + 0.5) / samples
    stride = max(1, samples // _COARSE_SAMPLES)
    coarse = t[stride // 2::stride]  # the same numbers as in t
    offs = jnp.arange(1, window + 1)
    stop = n if stop is None else stop
    idx0 = jnp.full((max(max_anchors, 1),), n - 1, jnp.int32)

    def cond(c):
        a, count, _ = c
        return ~jnp.all(route[a] == goal) & (count < stop)

    def body(c):
        a, count, idx = c
        j = jnp.minimum(a + offs, n - 1)
        # The furthest chord that passes every test: among those that pass the coarse
        # samples (and chord_ok), the furthest that passes all samples. One step along the
        # route always counts as clear, so the search ends.
        maybe = _chords_clear(route, is_clear, a, j, coarse, chord_ok) | (offs == 1)

        def untested(s):
            return ~s[2]

        def test_furthest(s):
            _, maybe, _ = s
            k = jnp.argmax(jnp.where(maybe, offs, 0))
            ok = _chords_clear(route, is_clear, a, j[k][None], t, None)[0] | (offs[k] == 1)
            return k, maybe.at[k].set(False), ok

        k, _, _ = jax.lax.while_loop(untested, test_furthest,
                                     (jnp.asarray(0), maybe, jnp.asarray(False)))
        nxt = j[k]
        idx = idx.at[count].set(nxt.astype(jnp.int32), mode="drop")
        return nxt, count + 1, idx

    _, steps, idx = jax.lax.while_loop(cond, body, (jnp.asarray(0), jnp.asarray(0), idx0))
    return idx[:max_anchors], steps.astype(jnp.int32)


def anchors_needed(route, is_clear, *, window: int = 16, samples: int = 64, chord_ok=None):
    """Interior waypoints that :func:`string_pull` needs to reach the goal with every chord
    checked (the same greedy line-of-sight step, window and test).

    Args:
      route: ``(L, 2)`` route points from start to goal (padded with the goal), as
        :func:`grid_route` returns them.
      is_clear: ``is_clear(points (..., 2)) -> (...) bool``.
      chord_ok: optional further test of the chords, as in :func:`anchor_indices`.

    Returns:
      ``()`` int32: the anchor count (0 when the goal is in sight of the start).

    Examples:
      >>> import jax.numpy as jnp
      >>> route = jnp.array([[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [1.5, 1.5]])
      >>> int(anchors_needed(route, lambda p: (p[..., 1] < 0.6) | (p[..., 0] > 1.4)))
      1
    """
    _, steps = anchor_indices(route, is_clear, window=window, samples=samples, max_anchors=1,
                              chord_ok=chord_ok)
    return jnp.maximum(steps - 1, 0).astype(jnp.int32)  # the last step lands on the goal


def string_pull(route, is_clear, num_points: int, *, window: int = 16, samples: int = 64,
                chord_ok=None, anchors=None):
    """Shortcuts a grid route into ``num_points`` interior waypoints (greedy line of sight).

    From the current anchor, the next anchor is the furthest route point within ``window``
    steps whose chord passes ``is_clear`` (tested at ``samples`` points); when the goal is
    reached with anchors to spare, the longest edges are split at their midpoints so that
    exactly ``num_points`` interior waypoints come out. Routes needing more anchors than
    ``num_points`` end with an unchecked chord to the goal (the colony then has to repair it).

    Args:
      route: ``(L, 2)`` route points from start to goal (padded with the goal).
      is_clear: ``is_clear(points (..., 2)) -> (...) bool``.
      num_points: ``K``.
      chord_ok: optional further test of the chords, as in :func:`anchor_indices`.
      anchors: optional ``(A,)`` anchor indices with ``A >= K`` that
        :func:`anchor_indices` computed for this route and test (then nothing is checked
        again; ``is_clear`` is unused).

    Returns:
      ``(K, 2)`` waypoints.
    """
    if anchors is None or anchors.shape[0] < num_points:
        anchors, _ = anchor_indices(route, is_clear, window=window, samples=samples,
                                    max_anchors=num_points, stop=num_points,
                                    chord_ok=chord_ok)
    return pull_anchors(route, anchors[:num_points], num_points)


def pull_anchors(route, anchors, num_points: int):
    """The ``(K, 2)`` waypoints of :func:`string_pull` from its anchor indices ``(K,)``: the
    anchors, then the longest edges split at their midpoints until ``K`` are in use."""
    goal = route[-1]
    pts = route[anchors]  # (K, 2); once the goal is reached the rest repeat it
    done = jnp.all(pts == goal[None], -1)
    count = jnp.argmax(done) if num_points else 0
    count = jnp.where(jnp.any(done), count, num_points)  # interior anchors in use

    poly = jnp.concatenate([route[:1], pts, goal[None]], 0)  # (K + 2, 2)
    valid = jnp.arange(num_points + 2) <= count + 1  # start, anchors, goal at index count+1
    poly = jnp.where(valid[:, None], poly, goal[None])

    def split(carry, _):
        poly, count = carry
        seg = jnp.sqrt(jnp.sum(jnp.diff(poly, axis=0) ** 2, -1))
        seg = jnp.where(jnp.arange(num_points + 1) <= count, seg, -1.0)
        i = jnp.argmax(seg)
        mid = 0.5 * (poly[i] + poly[i + 1])
        k = jnp.arange(num_points + 2)
        shifted = jnp.concatenate([poly[:1], poly[:-1]], 0)
        new = jnp.where((k <= i)[:, None], poly, jnp.where((k == i + 1)[:, None], mid, shifted))
        grow = count < num_points
        return (jnp.where(grow, new, poly), count + grow.astype(count.dtype)), None

    (poly, _), _ = jax.lax.scan(split, (poly, count), None, length=num_points)
    return poly[1:-1]


def tighten(poly, is_clear, *, rounds: int = 3, steps: int = 4, samples: int = 128):
    """Pulls a clear polygon taut: each interior point slides towards its neighbours' chord.

    Greedy line of sight leaves the anchors at route cell centres, half a cell or more off the
    obstacle corners that a shortest path bends round. In each round every interior point in
    turn (start to goal, each move seen by the next) moves the largest of ``1, 1/2, ...,
    1/2**(steps - 1)`` of the way to the closest point of the chord between its neighbours
    for which both of its chords pass ``is_clear`` at ``samples`` points; it stays where none
    does. A point on that chord already does not move, so the spare points of
    :func:`string_pull` stay on their edges.

    Args:
      poly: ``(K + 2, 2)`` polygon from start to goal.
      is_clear: ``is_clear(points (..., 2)) -> (...) bool``.
      rounds, steps, samples: passes over the points, step sizes tried, points per chord.

    Returns:
      ``(K + 2, 2)`` the tightened polygon (start and goal unchanged).

    Examples:
      >>> import jax.numpy as jnp
      >>> poly = jnp.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
      >>> tighten(poly, lambda p: p[..., 1] > -1.0).tolist()  # nothing in the way
      [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
      >>> tighten(poly, lambda p: jnp.abs(p[..., 0] - 1.0) > 0.1 * (1 - p[..., 1])).tolist()
      [[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]
    """
    k = poly.shape[0] - 2
    if k <= 0 or rounds <= 0:
        return poly
    t = (jnp.arange(samples, dtype=poly.dtype) + 0.5) / samples
    alphas = 0.5 ** jnp.arange(steps, dtype=poly.dtype)

    def clear(p, q):  # chords p -> q, (A, 2) each
        pts = p[:, None] + t[None, :, None] * (q - p)[:, None]
        return jnp.all(is_clear(pts), -1)

    def visit(poly, i):
        a, v, b = poly[i - 1], poly[i], poly[i + 1]
        ab = b - a
        s = jnp.clip(jnp.dot(v - a, ab) / jnp.maximum(jnp.dot(ab, ab), 1e-12), 0.0, 1.0)
        cand = v + alphas[:, None] * (a + s * ab - v)  # (steps, 2), largest move first
        ok = clear(jnp.broadcast_to(a, cand.shape), cand) & clear(
            cand, jnp.broadcast_to(b, cand.shape))
        new = jnp.where(jnp.any(ok), cand[jnp.argmax(ok)], v)
        return poly.at[i].set(new), None

    idx = jnp.arange(1, k + 1)
    for _ in range(rounds):
        poly, _ = jax.lax.scan(visit, poly, idx)
    return poly


# --- Weighted moves (travel time or energy under a current) ----------------------------------

MOVES = _MOVES  # (dr, dc) of the 8 moves, the order of a ``(8, H, W)`` move-cost array
# 16 moves: the 8, then the knight moves (one row and two columns, two rows and one column),
# the order of a ``(16, H, W)`` move-cost array.
MOVES16 = _MOVES + ((-1, -2), (-1, 2), (1, -2), (1, 2), (-2, -1), (-2, 1), (2, -1), (2, 1))
# Indices into MOVES16 of each sweep orientation's moves: to the row (column) that the sweep
# relaxes from, lateral offsets 0, -1, +1, -2, +2, then to the row (column) after it, lateral
# offsets -1, +1. Every knight move is in two orientations: with one kind of knight move per
# sweep, a route that alternates the kinds settled one move per pass (twice as many passes on
# generated mazes).
_SWEEP16 = ((0, 4, 5, 8, 9, 12, 13), (1, 6, 7, 10, 11, 14, 15), (2, 4, 6, 12, 14, 8, 10),
            (3, 5, 7, 13, 15, 9, 11))


def _move_ok16(free):
    """``(16, H, W)``: the 8 moves of :func:`_move_ok`, then the knight moves, allowed when
    the four cells that the move's segment passes through are free."""
    h, w = free.shape
    fp = jnp.pad(free, 2, constant_values=False)

    def at(dr, dc):
        return fp[2 + dr:2 + dr + h, 2 + dc:2 + dc + w]

    oks = [_move_ok(free)]
    for dr, dc in MOVES16[8:]:
        sr, sc = (dr > 0) - (dr < 0), (dc > 0) - (dc < 0)
        mid = (at(0, sc) & at(dr, sc)) if abs(dc) == 2 else (at(sr, 0) & at(sr, dc))
        oks.append((free & at(dr, dc) & mid)[None])
    return jnp.concatenate(oks, 0)


def _oriented(cost):
    """The move costs ``(8, H, W)`` (order :data:`MOVES`) as the ``(vertical, up-left,
    up-right)`` triples of the four sweep orientations of :func:`distance_field`: each cell's
    moves towards the row (column) that its sweep relaxes it from."""
    n, s, w, e, nw, ne, sw, se = cost
    down = (n, nw, ne)
    up = (s, sw, se)
    east = (w.T, nw.T, sw.T)
    west = (e.T, ne.T, se.T)
    return down, up, east, west


def _check_moves(move_cost) -> int:
    n = move_cost.shape[0]
    if n not in (8, 16):
        raise ValueError(f"move_cost: expected (8, H, W) or (16, H, W) move costs (MOVES or "
                         f"MOVES16), got shape {move_cost.shape}")
    return n


def weighted_distance_field(grid, goal_rc, move_cost, start_rc=None):
    """Cost of the cheapest 8-connected route from every cell to ``goal_rc`` under per-move
    costs (the same sweeps as :func:`distance_field`, with a cost per cell and direction).

    The moves are those of :func:`distance_field` (free cells, no corner cutting); a move
    whose cost is ``inf`` is not a move (a current the vehicle cannot sail, say). Costs may
    differ by direction (with and against a current): ``move_cost[m, r, c]`` is the cost of
    leaving cell ``(r, c)`` by move ``MOVES[m]``. The sweeps repeat until nothing changes, so
    the field is the exact cheapest-route cost for any non-negative costs.

    Args:
      grid: ``(H, W)`` bool, True = blocked.
      goal_rc: ``(row, col)`` of the goal cell.
      move_cost: ``(8, H, W)`` float32, non-negative (``inf``: not a move); or ``(16, H, W)``
        for the 16 moves of :data:`MOVES16` (the knight moves allowed when the four cells
        that their segment passes through are free).
      start_rc: optional ``(row, col)``: stop early as :func:`distance_field` does (exact
        for the cells cheaper than about the start, and for the route from it).

    Returns:
      ``(H, W)`` float32 route costs to the goal (``inf`` where unreachable or blocked).

    Examples:
      >>> import numpy as np
      >>> g = np.zeros((1, 3), bool)
      >>> cost = np.ones((8, 1, 3), np.float32); cost[3] = 0.5  # eastward moves are cheap
      >>> [float(x) for x in weighted_distance_field(g, (0, 2), cost)[0]]
      [1.0, 0.5, 0.0]
      >>> [float(x) for x in weighted_distance_field(g, (0, 0), cost)[0]]
      [0.0, 1.0, 2.0]
    """
    grid = jnp.asarray(grid, bool)
    h, w = grid.shape
    free = ~grid
    n = _check_moves(move_cost)
    ok = _move_ok(free) if n == 8 else _move_ok16(free)
    cost = jnp.where(ok, jnp.asarray(move_cost, jnp.float32), jnp.inf)
    d0 = jnp.full((h, w), jnp.inf, jnp.float32).at[goal_rc].set(0.0)
    d0 = jnp.where(free, d0, jnp.inf)
    if n == 8:
        down, up, east, west = _oriented(cost)
    else:
        down, up, east, west = (tuple(cost[i] for i in idx) for idx in _SWEEP16)
        east, west = tuple(x.T for x in east), tuple(x.T for x in west)
    return _relax(d0, down, up, east, west, start_rc)


def weighted_route(grid, start, goal, max_steps: int, move_cost):
    """Cells of a cheapest 8-connected route under per-move costs (see
    :func:`weighted_distance_field`), like :func:`grid_route`.

    Args:
      grid: ``(H, W)`` bool.
      start, goal: ``(2,)`` world points.
      max_steps: length of the returned route (static).
      move_cost: ``(8, H, W)`` or ``(16, H, W)`` float32 (order :data:`MOVES` or
        :data:`MOVES16`; ``inf``: not a move).

    Returns:
      ``(points (max_steps + 1, 2), length, reachable, to_go (max_steps + 1,))``: the route
      as :func:`grid_route` gives it, its length in cells (cell to cell), whether the goal is
      reachable, and the remaining route cost from each point's cell to the goal (so the cost
      of the stretch from point ``i`` to point ``j`` is ``to_go[i] - to_go[j]``).

    Examples:
      >>> import numpy as np, jax.numpy as jnp
      >>> cost = np.ones((8, 3, 3), np.float32)
      >>> cost[[0, 4, 5]] = np.inf  # no move has a northward part...
      >>> cost[0, :, 0] = 1.0  # ...but north along the west column
      >>> pts, length, ok, to_go = weighted_route(np.zeros((3, 3), bool), jnp.array([1.5, 0.5]),
      ...                                         jnp.array([1.5, 2.5]), 4, cost)
      >>> pts.tolist(), float(length), to_go.tolist()
      ([[1.5, 0.5], [0.5, 0.5], [0.5, 1.5], [0.5, 2.5], [1.5, 2.5]], 4.0, [4.0, 3.0, 2.0, 1.0, 0.0])
    """
    h, w = grid.shape
    goal_rc = cell_of(goal, h, w)
    free = ~jnp.asarray(grid, bool)
    n = _check_moves(move_cost)
    ok = _move_ok(free) if n == 8 else _move_ok16(free)
    cost = jnp.where(ok, jnp.asarray(move_cost, jnp.float32), jnp.inf)
    start_rc = jnp.stack(cell_of(start, h, w))
    d = weighted_distance_field(grid, goal_rc, cost, start_rc)
    table = MOVES16[:n]
    steps = jnp.array([math.hypot(dr, dc) for dr, dc in table], jnp.float32)
    moves = jnp.array(table, jnp.int32)
    pad = 1 if n == 8 else 2
    dp = jnp.pad(d, pad, constant_values=jnp.inf)
    reachable = jnp.isfinite(d[start_rc[0], start_rc[1]])

    def step(rc, goal_rc):
        r, c = rc[0], rc[1]
        nb = dp[pad + r + moves[:, 0], pad + c + moves[:, 1]]
        val = nb + cost[:, r, c]
        m = jnp.argmin(val)
        at_goal = (r == goal_rc[0]) & (c == goal_rc[1])
        move = jnp.isfinite(val[m]) & ~at_goal
        return jnp.where(move, rc + moves[m], rc), move, jnp.where(move, steps[m], 0.0)

    # Chunked like grid_route's walk: it stops at the goal, not after max_steps (H * W).
    cells, length = _walk(step, reachable, start_rc, jnp.stack(goal_rc), max_steps)
    centres = jnp.stack([cells[:, 1] + 0.5, h - cells[:, 0] - 0.5], -1).astype(jnp.float32)
    at_goal = (cells[:, 0] == goal_rc[0]) & (cells[:, 1] == goal_rc[1])
    pts = jnp.where(at_goal[:, None], goal[None], centres)
    pts = pts.at[0].set(jnp.where(at_goal[0], goal, start))
    to_go = d[cells[:, 0], cells[:, 1]]
    return pts, jnp.where(reachable, length, jnp.inf), reachable, to_go
