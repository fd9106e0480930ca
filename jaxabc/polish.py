"""Gradient polish: a few optax steps on the colony's best polygon.

The path cost (:mod:`jaxabc.cost`) is differentiable in the waypoints, so once the colony has
found the right corridor, gradient descent can pull its best polygon tight around the
corners faster than further random moves. The polish minimises the same cost as the colony,
with a denser obstacle penalty (``samples`` per segment, so that the gradient cannot slip a
corner between two penalty samples), by Adam with a cosine-decayed step, projected onto the
search box after every step; it returns the cheapest iterate it saw (under the colony's own
cost). The planner then treats the polished polygon as one more candidate: it is certified
and smoothed like the colony's, and if it is not certified the colony's polygon stands.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from jaxabc import clearance


def polish(cost_fn, x0, lower, upper, *, steps: int, learning_rate=0.03):
    """``steps`` projected Adam steps on ``cost_fn`` from ``x0``; the best iterate.

    Args:
      cost_fn: differentiable ``f(x (D,)) -> ()`` that is minimised.
      x0: ``(D,)`` start (the colony's best source).
      lower, upper: ``(D,)`` box the iterates are clipped to.
      steps: number of gradient steps (static), ``>= 1``.
      learning_rate: Adam's initial step (cells; may be traced), cosine-decayed to 0.

    Returns:
      ``(x (D,), cost ())``: of the iterates whose cost was evaluated (``x0`` and the
      first ``steps - 1`` steps), the cheapest.

    Examples:
      >>> import jax.numpy as jnp
      >>> from jaxabc import polish
      >>> f = lambda x: jnp.sum((x - 1.0) ** 2)
      >>> x, c = polish.polish(f, jnp.zeros(2), -5 * jnp.ones(2), 5 * jnp.ones(2), steps=100)
      >>> bool(c < 1e-3)
      True
    """
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps: expected an integer >= 1, got {steps!r}")
    opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps))
    value_and_grad = jax.value_and_grad(cost_fn)

    def clean(c):
        return jnp.where(jnp.isnan(c), jnp.inf, c)

    def body(carry, _):
        x, state, best_x, best_c = carry
        c, g = value_and_grad(x)
        c = clean(c)
        better = c < best_c  # the cost of x, before this step moves it
        best_x, best_c = jnp.where(better, x, best_x), jnp.where(better, c, best_c)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        u, state = opt.update(g, state, x)
        x = jnp.clip(optax.apply_updates(x, u), lower, upper)
        return (x, state, best_x, best_c), None

    init = (x0, opt.init(x0), x0, jnp.asarray(jnp.inf, x0.dtype))
    (_, _, x, c), _ = jax.lax.scan(body, init, None, length=steps)
    return x, c


def tighten(poly, bits, height: int, width: int, margin, *, rounds: int, pieces: int):
    """Pulls a clear polygon tight against the margin, keeping it exactly clear.

    Each interior vertex moves straight towards the chord of its two neighbours (which
    shortens the polygon), by no more than the slack of its two segments: their exact
    clearance (:func:`jaxabc.clearance.near_clearance`) less ``margin``. Moving one end of a
    segment by ``s`` moves no point of it by more than ``s``, so the segment's clearance
    falls by at most ``s``: every step keeps both segments at least ``margin`` from every
    blocked cell, with no trial and no check. Odd and even vertices move in turn (their
    segments do not overlap), ``rounds`` times each. A segment longer than ``pieces``
    cells, or one already closer than ``margin``, gets no slack: its vertices stay put.

    Args:
      poly: ``(K + 2, 2)`` polygon, start and goal first and last (they stay put).
      bits: :func:`jaxabc.clearance.neighbour_bits` of the padded grid.
      height, width: the map's size (static).
      margin: clearance to keep (below :data:`jaxabc.clearance.NEAR_CAP`; a larger one
        leaves the polygon as it is).
      rounds: rounds of moves (static).
      pieces: pieces of at most one cell per segment in the clearance (static).

    Returns:
      ``(K + 2, 2)``: the tightened polygon, no longer than ``poly``.

    Examples:
      >>> import numpy as np, jax.numpy as jnp
      >>> from jaxabc import clearance, polish
      >>> g = np.zeros((4, 4), bool); g[1, 1] = True
      >>> bits = clearance.neighbour_bits(clearance.pad_blocked(g))
      >>> poly = jnp.array([[0.5, 0.5], [0.5, 3.5], [3.5, 3.5]])  # length 6, west of the cell
      >>> t = polish.tighten(poly, bits, 4, 4, 0.1, rounds=8, pieces=4)
      >>> length = jnp.sum(jnp.linalg.norm(jnp.diff(t, axis=0), axis=-1))
      >>> bool(5.2 < length < 5.25)  # one bend round the corner (1, 3): at best 5.21
      True
      >>> bool(clearance.polyline_clearance(t, clearance.pad_blocked(g), 4, 4,
      ...                                   pieces_per_segment=4).min() >= 0.1 - 1e-6)
      True
    """
    k = poly.shape[0] - 2
    if k < 1 or rounds < 1:
        return poly
    t = jnp.arange(pieces + 1, dtype=poly.dtype) / pieces
    odd = (jnp.arange(1, k + 1) % 2) == 1

    def move(j, p):  # the odd vertices on even j, the even ones on odd j
        a, b = p[:-1], p[1:]
        pts = a[:, None] + t[:, None] * (b - a)[:, None]  # (K + 1, pieces + 1, 2)
        c = jnp.min(clearance.near_clearance(pts[:, :-1], pts[:, 1:], bits, height, width), -1)
        short = jnp.sum((b - a) ** 2, -1) <= (pieces * (1.0 - 1e-6)) ** 2
        c = jnp.where(short, c, 0.0)
        slack = jnp.minimum(c[:-1], c[1:]) - margin  # (K,) of each interior vertex
        a, v, b = p[:-2], p[1:-1], p[2:]
        ab = b - a
        s = jnp.clip(jnp.sum((v - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-12),
                     0.0, 1.0)
        d = a + s[:, None] * ab - v
        dist = jnp.sqrt(jnp.sum(d * d, -1))
        step = jnp.clip(jnp.minimum(slack, dist), 0.0, None)
        step = jnp.where(odd == (j % 2 == 0), step, 0.0)
        frac = jnp.where(dist > 0, step / jnp.where(dist > 0, dist, 1.0), 0.0)
        return p.at[1:-1].add(frac[:, None] * d)

    return jax.lax.fori_loop(0, 2 * rounds, move, poly)


def chamfer(poly, bits, height: int, width: int, margin, *, rounds: int):
    """Cuts each interior corner of a clear polygon by a chord, keeping it exactly clear.

    Corner ``V`` becomes the two points ``A = V + t u_in`` and ``B = V + t u_out``, at the
    same distance ``t`` along its two edges (``u``: their unit directions), so the polygon
    runs ``... -> A -> B -> ...`` and no longer through ``V``; the rest of each edge stays
    as it was. ``t`` starts at 0 (the chord is the point ``V``) and grows, ``rounds`` times,
    by the slack of the chord: its exact clearance
    (:func:`jaxabc.clearance.near_clearance`) less ``margin``. Growing ``t`` by ``s``
    moves ``A`` and ``B``, and so every point of the chord, by no more than ``s``, so the
    chord keeps at least ``margin`` from every blocked cell, with no trial and no check (the
    argument of :func:`tighten`). At a corner that bends round a blocked cell's corner at
    the margin, ``t`` tends to where the chord touches the margin's disc round it; elsewhere
    up to half a cell, and never beyond half of either edge, so the chords of neighbouring
    corners do not overlap. The polygon gets no longer (a chord is no longer than the two
    pieces of edge it replaces).

    Args:
      poly: ``(N, 2)`` polygon, start and goal first and last (they stay put); its segments
        should keep ``margin`` (the remaining pieces of edge keep what their edge kept).
      bits: :func:`jaxabc.clearance.neighbour_bits` of the padded grid.
      height, width: the map's size (static).
      margin: clearance to keep (below :data:`jaxabc.clearance.NEAR_CAP`; a larger one
        leaves every corner as it is, ``A = B = V``).
      rounds: rounds of growth (static).

    Returns:
      ``(2 N - 2, 2)``: start, ``A_1, B_1, ..., A_{N-2}, B_{N-2}``, goal.

    Examples:
      >>> import numpy as np, jax.numpy as jnp
      >>> from jaxabc import clearance, polish
      >>> g = np.zeros((4, 4), bool); g[2, 2] = True  # the cell x in [2, 3], y in [1, 2]
      >>> bits = clearance.neighbour_bits(clearance.pad_blocked(g))
      >>> m = 0.1  # a right-angle bend at the margin round the cell's corner (2, 2)
      >>> poly = jnp.array([[1.9, 0.5], [1.9, 2.1], [3.5, 2.1]])
      >>> out = polish.chamfer(poly, bits, 4, 4, m, rounds=6)
      >>> out.shape
      (4, 2)
      >>> t = float(jnp.linalg.norm(out[1] - poly[1]))  # the tangent chord: t = (2 - sqrt 2) m
      >>> bool(abs(t - (2 - 2 ** 0.5) * m) < 1e-3)
      True
      >>> bool(clearance.polyline_clearance(out, clearance.pad_blocked(g), 4, 4,
      ...                                   pieces_per_segment=4).min() >= m - 1e-6)
      True
    """
    k = poly.shape[0] - 2
    if k < 1:
        return poly
    v = poly[1:-1]
    e_in, e_out = poly[:-2] - v, poly[2:] - v
    l_in = jnp.sqrt(jnp.sum(e_in * e_in, -1))
    l_out = jnp.sqrt(jnp.sum(e_out * e_out, -1))
    u_in = e_in / jnp.where(l_in > 0, l_in, 1.0)[:, None]
    u_out = e_out / jnp.where(l_out > 0, l_out, 1.0)[:, None]
    # Half of each edge at most (the neighbouring corner may take the other half) and half a
    # cell (the chord, at most a cell long, is one piece of near_clearance).
    cap = jnp.minimum(jnp.minimum(l_in, l_out) * 0.5, 0.5)

    def ends(t):
        return v + t[:, None] * u_in, v + t[:, None] * u_out

    def grow(_, t):
        a, b = ends(t)
        slack = clearance.near_clearance(a, b, bits, height, width) - margin
        return jnp.minimum(t + jnp.maximum(slack, 0.0), cap)

    t = jax.lax.fori_loop(0, rounds, grow, jnp.zeros((k,), poly.dtype))
    a, b = ends(t)
    mid = jnp.stack([a, b], 1).reshape(2 * k, 2)
    return jnp.concatenate([poly[:1], mid, poly[-1:]], 0)
