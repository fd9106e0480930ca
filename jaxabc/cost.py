"""The differentiable path cost: length (Eq. 28) plus an obstacle penalty along the polyline.

A path is ``K`` intermediate waypoints between the scene's fixed start and goal. Its cost is

    cost = sum_i L_i + weight * sum_i L_i * mean_s relu(margin + buffer - sdf(p_is))

where ``L_i`` is the length of segment ``i`` (Eq. 28), ``p_is`` are ``samples`` points spread
along that segment (midpoint rule) and ``sdf`` is the signed distance to the blocked cells,
bilinearly interpolated from a lattice of ``SDF_RES`` points per cell. The penalty is the
paper's Eq. (7) idea (fitness worsened by proximity to obstacles) measured along the whole
polyline, not only at the waypoints, and it grows with the depth of a violation, so it has a
useful gradient everywhere near and inside obstacles.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxabc import currents as _cur
from jaxabc.scene import SDF_RES, Scene

OBJECTIVES = ("length", "time", "energy")


class CostParams(NamedTuple):
    """Settings and numbers of the path cost.

    ``samples``, ``objective``, ``currents`` and ``movers`` shape the computation (Python
    values). The other fields are numbers and may be (traced) arrays: the planner builds its
    ``CostParams`` inside jit from :class:`jaxabc.Params`, so they can change without
    recompiling. These defaults are the planner's too (``Config`` and ``Params`` take them
    from here).
    """

    weight: float = 100.0  # penalty per cell of path length and cell of violation depth
    buffer: float = 0.05  # extra clearance beyond the margin that the penalty asks for
    samples: int = 16  # penalty samples per segment
    objective: str = "length"  # "length", "time" (under the current) or "energy"
    currents: bool = False  # penalise stretches the vehicle cannot sail (crab limit, stall)
    max_crab: float = math.pi / 3  # crab-angle limit (Eq. 17 bands), radians
    current_weight: float = 100.0  # penalty per unit of crab-limit / stall violation
    movers: bool = False  # penalise predicted proximity to (screened) moving obstacles
    mover_weight: float = 50.0  # penalty per cell of intrusion into a mover's safety disc
    mover_clearance: float = 0.7  # extra safety distance around a mover's radius
    mover_horizon: float = 1.0  # how far ahead (time) a random walker's disc is inflated


def sdf_corners(sdf):
    """Packs the lattice so that one gather fetches a lattice square's four corner values.

    :func:`sdf_lookup` no longer needs it (four scalar gathers from the lattice itself are
    several times faster on CPU than one gather of these rows); kept for callers that use it.

    Returns:
      ``((ni - 1) * (nj - 1), 4)``: ``[s00, s01, s10, s11]`` per square, row-major.
    """
    q = jnp.stack([sdf[:-1, :-1], sdf[:-1, 1:], sdf[1:, :-1], sdf[1:, 1:]], -1)
    return q.reshape(-1, 4)


def sdf_lookup(points, sdf, height, corners=None, *, index=None):
    """Bilinear interpolation of the lattice signed-distance field at world points.

    Args:
      points: ``(..., 2)`` world ``(x, y)``.
      sdf: ``(SDF_RES*H + 1, SDF_RES*W + 1)`` lattice, ``Scene.sdf``; or with ``index``, a
        stack of them ``(B, ...)``, a batch's ``Scene.sdf``.
      height: ``H`` of the map (static int).
      corners: unused (accepted for compatibility: it was a faster layout of ``sdf`` for
        one wide gather; four scalar gathers from ``sdf`` are faster on CPU still).
      index: which lattice of the stack ``sdf`` to read (``()`` int, may be traced). Reading
        the stack in place saves copying one lattice out of it (4 MB at 256x256), which
        XLA does before a loop that reads a slice.

    Returns:
      ``(...)`` interpolated signed distance (points outside the map are clamped to it).
    """
    del corners
    ni, nj = sdf.shape[-2:]
    u = jnp.clip(points[..., 0] * SDF_RES, 0.0, nj - 1.0)
    v = jnp.clip((height - points[..., 1]) * SDF_RES, 0.0, ni - 1.0)
    j0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, nj - 2)
    i0 = jnp.clip(jnp.floor(v).astype(jnp.int32), 0, ni - 2)
    fu = u - j0
    fv = v - i0
    # Four scalar gathers: XLA on CPU runs a gather of 4-wide rows element by element, about
    # 5x slower than these.
    flat = sdf.reshape(-1)
    i = i0 * nj + j0
    if index is not None:
        i = i + jnp.asarray(index, jnp.int32) * (ni * nj)
    s00, s01, s10, s11 = flat[i], flat[i + 1], flat[i + nj], flat[i + nj + 1]
    top = s00 + fu * (s01 - s00)
    bot = s10 + fu * (s11 - s10)
    return top + fv * (bot - top)


def _mean_last(v):
    """Mean over the last axis as a product (XLA on CPU runs the reduction, fused into the
    elementwise work before it, several times slower)."""
    n = v.shape[-1]
    return v @ jnp.full((n,), 1.0 / n, v.dtype)


def _static_terms(a, b, scene: Scene, params: CostParams, corners, t0=None,
                  products: bool = False):
    """Objective part, static-obstacle and current penalties, and duration of segments.

    With a time-varying current, ``a -> b`` are consecutive segments along axis -2 (the
    first starting at ``t0``, default the departure) so that each piece meets the current
    of the moment the vehicle passes it (:func:`jaxabc.currents.chain_motion`).

    Returns:
      ``(cost (...), duration (...), sample points (..., samples, 2), length (...))``.
    """
    length, e, pts = _cur.sample_segments(a, b, params.samples, products)
    sd = sdf_lookup(pts, scene.sdf, scene.grid.shape[-2], corners)
    viol = jax.nn.relu(scene.margin + params.buffer - sd)
    cost = params.weight * length * _mean_last(viol)
    speed = scene.usv_speed
    needs_motion = params.currents or params.objective != "length"
    if needs_motion:
        clock = "ground" if params.objective == "energy" else "sail"
        m = _cur.chain_motion(a, b, scene, params.samples, clock=clock, t0=t0)
        if clock == "ground" and _cur.timed(scene):
            # Duration and the crab/stall penalty follow the sailing schedule, the energy
            # the constant-ground-speed clock (the same in a snapshot current).
            m_sail = _cur.chain_motion(a, b, scene, params.samples, t0=t0)
        else:
            m_sail = m
        s, sin_crab = m_sail.ground_speed, m_sail.sin_crab
        floor = _cur.MIN_SPEED_FRACTION * speed
        duration = m_sail.duration
        bad = (jax.nn.relu(sin_crab - jnp.sin(params.max_crab))
               + jax.nn.relu(floor - jnp.where(jnp.isfinite(s), s, -speed)) / speed)
        cost = cost + params.current_weight * length * jnp.mean(bad, -1)
    else:
        duration = length / speed
    if params.objective == "length":
        cost = cost + length
    elif params.objective == "time":
        cost = cost + duration
    else:  # energy: constant ground speed `speed`, through-water velocity speed*e - c
        cost = cost + _cur.energy_work(m, speed) / speed
    return cost, duration, pts, length


# Relative motion (cells over a segment) below this fraction of the safety radius is
# stretched to it: the closed form's terms would cancel in float32.
_SLOW_RELATIVE = 1e-2


def disc_intrusion(r0, w, radius):
    """``integral_0^1 relu(radius - |r0 + w s|) ds`` in closed form: how deep and for how long
    a straight relative motion ``r0 -> r0 + w`` passes through a disc of ``radius`` about the
    origin.

    With ``d`` the distance of closest approach, ``q = |w|`` and ``s_c`` the parameter of the
    closest approach, ``|r0 + w s| = sqrt(d^2 + q^2 (s - s_c)^2)``, whose antiderivative in
    ``sigma = s - s_c`` is ``(sigma rho + d^2 / q asinh(q sigma / d)) / 2`` with
    ``rho = sqrt(d^2 + q^2 sigma^2)``; it is evaluated over the part of ``[0, 1]`` inside
    the disc. A relative motion slower than ``q = 0.01 radius`` (where the terms would
    cancel in float32) is stretched about its midpoint to that length, which changes the
    result by at most ``0.01 radius``. Differentiable (no NaN in the gradient).

    Args:
      r0: ``(..., 2)`` relative position at ``s = 0``.
      w: ``(..., 2)`` relative displacement over ``s in [0, 1]``.
      radius: ``(...)`` disc radius (>= 0).

    Returns:
      ``(...)`` the integral (0 where the motion stays outside the disc).

    Examples:
      >>> import jax.numpy as jnp
      >>> from jaxabc.cost import disc_intrusion
      >>> # Straight through the centre of a unit disc: relu(1 - |2 s - 1|), a triangle.
      >>> round(float(disc_intrusion(jnp.array([-1.0, 0.0]), jnp.array([2.0, 0.0]), 1.0)), 4)
      0.5
    """
    return _disc_intrusion(r0[..., 0], r0[..., 1], w[..., 0], w[..., 1], radius)


def _disc_intrusion(rx, ry, wx, wy, radius):
    """:func:`disc_intrusion` on x and y apart, with few divisions, square roots and one
    logarithm per element (this is the inner loop of the iabc cost on CPU)."""
    radius = jnp.maximum(radius, 0.0)
    r2 = radius * radius
    q2 = wx * wx + wy * wy
    # Slow relative motion: stretched about its midpoint to _SLOW_RELATIVE * radius along
    # itself (along x if none), which changes the result by at most that much (the integrand
    # is 1-Lipschitz), and far less where the disc's edge is not crossed.
    floor2 = (_SLOW_RELATIVE * _SLOW_RELATIVE) * r2 + 1e-30
    slow = q2 < floor2
    stretch = jnp.sqrt(floor2 / jnp.where(slow & (q2 > 0), q2, 1.0))
    zero = slow & ~(q2 > 0)
    wx2 = jnp.where(zero, jnp.sqrt(floor2), jnp.where(slow, wx * stretch, wx))
    wy2 = jnp.where(zero, 0.0, jnp.where(slow, wy * stretch, wy))
    rx, ry = rx + 0.5 * (wx - wx2), ry + 0.5 * (wy - wy2)
    wx, wy = wx2, wy2
    q2 = jnp.maximum(q2, floor2)
    iq2 = 1.0 / q2
    q = jnp.sqrt(q2)
    sc = -(rx * wx + ry * wy) * iq2  # closest approach at s = sc ...
    cross = rx * wy - ry * wx
    d2 = cross * cross * iq2  # ... at distance sqrt(d2)
    inside = d2 < r2
    h = jnp.sqrt(jnp.where(inside, (r2 - d2) * iq2, 0.0))  # half-width (in s) in the disc
    lo = jnp.clip(sc - h, 0.0, 1.0)
    hi = jnp.clip(sc + h, 0.0, 1.0)
    inside = inside & (hi > lo)
    s1, s2 = lo - sc, hi - sc
    rho1 = jnp.sqrt(d2 + q2 * s1 * s1)
    rho2 = jnp.sqrt(d2 + q2 * s2 * s2)
    # sgn(s2) asinh(q |s2| / d) - sgn(s1) asinh(q |s1| / d) as one logarithm:
    # asinh(q |s| / d) = log(p / d) with p = q |s| + rho, free of cancellation for either sign.
    p1, p2 = q * jnp.abs(s1) + rho1, q * jnp.abs(s2) + rho2
    neg1, pos2 = s1 < 0, s2 >= 0
    num = jnp.where(neg1, p1, 1.0) * jnp.where(pos2, p2, 1.0)
    den = jnp.where(neg1, jnp.where(pos2, d2, p2), p1)
    # (the floor keeps 1 / den^2 finite for the gradient; the term has a factor d2)
    ratio = jnp.where(inside, jnp.maximum(num / jnp.maximum(den, 1e-15), 1.0), 1.0)
    area = 0.5 * (s2 * rho2 - s1 * rho1 + d2 * q * iq2 * jnp.log(ratio))
    return jnp.where(inside, jnp.maximum(radius * (hi - lo) - area, 0.0), 0.0)


def _mover_penalty(a, b, length, duration, t0, scene: Scene, params: CostParams, active):
    """Eq. (7) with time: intrusion into the movers' predicted safety discs along segments
    ``a -> b`` (``(..., 2)``) that start at times ``t0`` and take ``duration``.

    The vehicle is taken to sail each segment at a uniform pace. A constant-velocity mover is
    extrapolated (``pos + vel t``); a random walker is a disc at its position grown by what it
    can cover within ``mover_horizon``. Per segment and mover, the intrusion
    ``relu(radius + mover_clearance - separation)`` is integrated exactly over the segment
    (:func:`disc_intrusion`, the relative motion being straight) and averaged:

        mover_weight * length * sum_movers mean_segment relu(r + clearance - |p(t) - m(t)|)

    Returns:
      ``(...)`` penalty per segment.
    """
    mv = scene.movers
    lead = length.shape
    # Movers on the leading axis and all segments flat on the trailing one: on CPU, XLA runs
    # this elementwise work about 4x faster than with the (short) mover axis last.
    ax, ay = a[..., 0].reshape(1, -1), a[..., 1].reshape(1, -1)
    bx, by = b[..., 0].reshape(1, -1), b[..., 1].reshape(1, -1)
    t0, dur = t0.reshape(1, -1), duration.reshape(1, -1)
    cv = (~mv.walk)[:, None]
    # Relative position at the segment's start and displacement over it (a random walker
    # stays put, its disc grows instead). The products are taken before the selection so
    # that a walker stays finite even for an infinite time.
    vx, vy = mv.vel[:, :1], mv.vel[:, 1:]  # (M, 1)
    rx = ax - mv.pos[:, :1] - jnp.where(cv, vx * t0, 0.0)
    ry = ay - mv.pos[:, 1:] - jnp.where(cv, vy * t0, 0.0)
    wx = bx - ax - jnp.where(cv, vx * dur, 0.0)
    wy = by - ay - jnp.where(cv, vy * dur, 0.0)
    grow = jnp.where(mv.walk, mv.speed * params.mover_horizon, 0.0)
    radius = (mv.radius + grow + params.mover_clearance)[:, None]
    act = (mv.mask if active is None else active)[:, None]
    intr = jnp.where(act, _disc_intrusion(rx, ry, wx, wy, radius), 0.0)  # (M, N)
    # The sum over movers as a product: XLA on CPU fuses a sum into the elementwise work
    # above and then runs it about 10x slower (not vectorised).
    total = (jnp.ones((1, intr.shape[0]), intr.dtype) @ intr).reshape(lead)
    return params.mover_weight * length * total


def _uses_movers(scene: Scene, params: CostParams) -> bool:
    return params.movers and scene.movers.pos.shape[0] > 0


def segment_terms(a, b, scene: Scene, params: CostParams | None = None, corners=None,
                  t0=None, active=None):
    """Cost and duration of straight segments ``a -> b``.

    Args:
      a, b: ``(..., 2)`` segment endpoints.
      scene: an unbatched :class:`Scene`.
      params: cost numbers.
      corners: optional ``sdf_corners(scene.sdf)``, precomputed.
      t0: ``(...)`` time at which each segment starts (for the mover penalty and a
        time-varying current); default 0.
      active: ``(M,)`` bool, movers that take part (default: all live movers).

    Returns:
      ``(cost (...), duration (...))``: the objective's part (length, time or energy) plus
      penalties, and the time the vehicle needs for the segment.
    """
    params = CostParams() if params is None else params
    if _cur.timed(scene):  # each segment its own chain, starting at its t0
        cost, duration, pts, length = _static_terms(a[..., None, :], b[..., None, :], scene,
                                                    params, corners, t0)
        cost, duration, pts, length = cost[..., 0], duration[..., 0], pts[..., 0, :, :], \
            length[..., 0]
    else:
        cost, duration, pts, length = _static_terms(a, b, scene, params, corners)
    if _uses_movers(scene, params):
        t0 = jnp.zeros(length.shape, a.dtype) if t0 is None else t0
        cost = cost + _mover_penalty(a, b, length, duration, t0, scene, params, active)
    return cost, duration


def polygon_terms(poly, scene: Scene, params: CostParams | None = None, corners=None,
                  active=None):
    """Per-segment cost of polygons ``(..., K + 2, 2)`` with the vehicle's arrival times.

    Segments are time-parameterised in order (each starts when the previous one ends), which
    is what the mover penalty needs.

    Returns:
      ``(costs (..., K + 1), durations (..., K + 1))``.
    """
    params = CostParams() if params is None else params
    return _polygon_terms(poly, scene, params, corners, active)


def _polygon_terms(poly, scene: Scene, params: CostParams, corners=None, active=None,
                   products: bool = False):
    """:func:`polygon_terms`; ``products``: sample points for a fast gradient
    (:func:`jaxabc.currents.sample_segments`)."""
    a, b = poly[..., :-1, :], poly[..., 1:, :]
    cost, dur, pts, length = _static_terms(a, b, scene, params, corners, products=products)
    if _uses_movers(scene, params):
        t0 = jnp.cumsum(dur, -1) - dur
        cost = cost + _mover_penalty(a, b, length, dur, t0, scene, params, active)
    return cost, dur


def gradient_cost(x, scene: Scene, params: CostParams, *, waypoints: int, active=None):
    """The cost of flat sources ``x (..., 2K)``, as ``path_objective(...).full`` gives it,
    written for differentiation: its gradient runs several times faster on CPU (the
    samples' sums as matrix products, :func:`jaxabc.currents.sample_segments` with
    ``products``); values agree to rounding.

    Examples:
      >>> import jax, jax.numpy as jnp, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> x = jnp.linspace(scene.start, scene.goal, 6)[1:-1].reshape(1, 8)
      >>> c = jaxabc.cost.gradient_cost(x, scene, jaxabc.CostParams(), waypoints=4)
      >>> full = jaxabc.cost.path_objective(scene, waypoints=4).full(x)[0]
      >>> bool(jnp.allclose(c, full, rtol=1e-6))
      True
      >>> jax.grad(lambda x: jaxabc.cost.gradient_cost(x, scene, jaxabc.CostParams(),
      ...                                               waypoints=4)[0])(x).shape
      (1, 8)
    """
    poly = polygon(x.reshape(x.shape[:-1] + (waypoints, 2)), scene)
    seg, _ = _polygon_terms(poly, scene, params, active=active, products=True)
    return jnp.sum(seg, -1)


def closest_approach_penalty(poly, scene: Scene, params: CostParams, samples: int):
    """The obstacle penalty at each segment's closest approach, as one more sample.

    The penalty samples the midpoints of ``samples`` equal pieces of each segment, so a
    long segment that grazes an obstacle corner between two samples goes unseen, and the
    polish, pulling the path taut, drives it into the margin there (on 64x64 mazes a quarter
    of the polished paths missed the margin by about 0.005 and were dropped). Here the
    lowest-``sdf`` sample is refined on a grid 4x finer around it (no gradient through the
    search) and the penalty is taken at that point (with its gradient), weighted like one
    of the segment's samples. The planner's polish adds it, times
    :data:`jaxabc.planner.DIP_WEIGHT`, to :func:`gradient_cost`.

    Args:
      poly: ``(..., K + 2, 2)`` polygons from start to goal.
      scene: an unbatched :class:`Scene`.
      params: the cost's ``weight`` and ``buffer``.
      samples: the cost's penalty samples per segment.

    Returns:
      ``(...)`` the penalty.

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> poly = jnp.stack([scene.start, scene.goal])[None]  # straight through the map
      >>> p = jaxabc.cost.closest_approach_penalty(poly, scene, jaxabc.CostParams(), 16)
      >>> p.shape, bool(p[0] > 0)
      ((1,), True)
    """
    sg = jax.lax.stop_gradient
    h = scene.shape[0]
    a, b = poly[..., :-1, :], poly[..., 1:, :]
    a0, b0 = sg(a), sg(b)
    t = (jnp.arange(samples, dtype=poly.dtype) + 0.5) / samples

    def lowest(tt):  # tt (..., K + 1, n): the t of the lowest sdf along each segment
        pts = a0[..., None, :] + tt[..., None] * (b0 - a0)[..., None, :]
        j = jnp.argmin(sdf_lookup(pts, scene.sdf, h), -1)
        return jnp.take_along_axis(tt, j[..., None], -1)[..., 0]

    coarse = lowest(jnp.broadcast_to(t, a.shape[:-1] + (samples,)))
    fine = jnp.clip(coarse[..., None] + (jnp.arange(9, dtype=poly.dtype) - 4) / (4 * samples),
                    0.0, 1.0)
    ts = lowest(fine)
    pt = a + ts[..., None] * (b - a)
    viol = jax.nn.relu(scene.margin + params.buffer - sdf_lookup(pt, scene.sdf, h))
    length = jnp.sqrt(jnp.sum((b - a) ** 2, -1) + 1e-12)
    return params.weight * jnp.sum(length * viol, -1) / samples


def polygon(waypoints, scene: Scene):
    """``(..., K, 2)`` interior waypoints -> ``(..., K + 2, 2)`` polygon from start to goal."""
    lead = waypoints.shape[:-2]
    s = jnp.broadcast_to(scene.start, lead + (1, 2)).astype(waypoints.dtype)
    g = jnp.broadcast_to(scene.goal, lead + (1, 2)).astype(waypoints.dtype)
    return jnp.concatenate([s, waypoints, g], -2)


class MoverAux(NamedTuple):
    """What :func:`path_objective` keeps per source with a mover penalty."""

    static: jax.Array  # (S, K + 1) segment costs without the mover penalty
    duration: jax.Array  # (S, K + 1) time to sail each segment


class PathObjective(NamedTuple):
    """The path cost as a colony objective over flat sources ``x (S, 2K)`` (a
    :class:`jaxabc.colony.Objective`).

    ``full(x) -> (cost (S,), segment costs (S, K + 1))``; ``partial(x, dims, seg)``
    re-evaluates sources of which only waypoint ``dims // 2`` moved, from the segment costs
    ``seg`` of the sources they came from: only the two segments at that waypoint change.
    With a mover penalty the ``aux`` is a :class:`MoverAux` instead of the segment costs
    (see :func:`path_objective`).
    """

    full: Callable
    partial: Callable


def path_objective(scene: Scene, params: CostParams | None = None, *, waypoints: int,
                   active=None) -> PathObjective:
    """The incremental path objective of ``waypoints`` (``K``) interior waypoints.

    With a time-parameterised mover penalty (``params.movers`` and a scene with movers), a
    move shifts the timing of every later segment: ``partial`` then updates the static part
    and the durations of the two segments that moved (kept per source as a
    :class:`MoverAux`, the ``aux`` of ``full``) and evaluates the closed-form mover penalty of
    the whole polygon at the new times, which gives exactly what ``full`` gives. With a
    current that changes with time, ``partial`` re-evaluates the whole polygon.

    Args:
      scene: an unbatched :class:`Scene`.
      params: cost settings and numbers.
      waypoints: ``K`` (static).
      active: ``(M,)`` bool, movers that take part (default: all live movers).

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> ob = jaxabc.cost.path_objective(scene, waypoints=4)
      >>> x = jnp.linspace(scene.start, scene.goal, 6)[1:-1].reshape(1, 8)
      >>> c, seg = ob.full(x)
      >>> c2, _ = ob.partial(x.at[0, 2].add(1.0), jnp.array([2]), seg)
      >>> bool(jnp.allclose(c2, ob.full(x.at[0, 2].add(1.0))[0]))
      True
    """
    params = CostParams() if params is None else params
    k = waypoints
    corners = sdf_corners(scene.sdf)

    def full(x):
        poly = polygon(x.reshape(x.shape[0], k, 2), scene)
        seg, _ = polygon_terms(poly, scene, params, corners, active)  # (S, K + 1)
        return jnp.sum(seg, -1), seg

    # A current that changes with time: moving one waypoint changes when every later
    # segment is sailed, so that case re-evaluates the whole polygon.
    timed_current = _cur.timed(scene) and (params.currents or params.objective != "length")
    if timed_current:
        return PathObjective(full, lambda x, dims, aux: full(x))

    def moved(x, dims):
        """The polygons and the two segments at the moved waypoint, re-evaluated without
        movers: ``(poly, v, cost (S, 2), duration (S, 2))``."""
        s = x.shape[0]
        poly = polygon(x.reshape(s, k, 2), scene)
        v = dims // 2 + 1  # polygon vertex that moved
        rows = jnp.arange(s)
        prev, here, nxt = poly[rows, v - 1], poly[rows, v], poly[rows, v + 1]
        c, dur = segment_terms(jnp.stack([prev, here], 1), jnp.stack([here, nxt], 1), scene,
                               params._replace(movers=False), corners)
        return poly, v, c, dur

    def put(v, new, old):
        # Select rather than scatter: much cheaper on CPU for these small rows.
        col = jnp.arange(k + 1)[None, :]
        return jnp.where(col == (v - 1)[:, None], new[:, :1],
                         jnp.where(col == v[:, None], new[:, 1:], old))

    if _uses_movers(scene, params):
        # The mover penalty depends on when each segment is sailed, which a move changes for
        # every later segment: the static part and the durations are kept per segment and
        # updated at the two segments that moved; the (closed-form, cheap) mover penalty is
        # then evaluated for the whole polygon at the new times. Exactly ``full``.
        still = params._replace(movers=False)

        def full_movers(x):
            poly = polygon(x.reshape(x.shape[0], k, 2), scene)
            a, b = poly[..., :-1, :], poly[..., 1:, :]
            seg, dur = polygon_terms(poly, scene, still, corners)
            return _with_movers(a, b, seg, dur), MoverAux(seg, dur)

        def partial_movers(x, dims, aux):
            poly, v, c, d = moved(x, dims)
            seg, dur = put(v, c, aux.static), put(v, d, aux.duration)
            return _with_movers(poly[..., :-1, :], poly[..., 1:, :], seg, dur), \
                MoverAux(seg, dur)

        def _with_movers(a, b, seg, dur):
            length = jnp.sqrt(jnp.sum((b - a) ** 2, -1))
            t0 = jnp.cumsum(dur, -1) - dur
            pen = _mover_penalty(a, b, length, dur, t0, scene, params, active)
            return jnp.sum(seg + pen, -1)

        return PathObjective(full_movers, partial_movers)

    def partial(x, dims, seg):
        _, v, c, _ = moved(x, dims)
        seg = put(v, c, seg)
        return jnp.sum(seg, -1), seg

    return PathObjective(full, partial)


def path_cost(waypoints, scene: Scene, params: CostParams | None = None):
    """Differentiable cost of the path ``start -> waypoints -> goal``.

    Args:
      waypoints: ``(K, 2)`` (or ``(..., K, 2)``) interior waypoints in world coordinates.
      scene: an unbatched :class:`Scene`.
      params: cost numbers (``Config().cost_params`` gives the planner's); the default is the
        length objective with the static-obstacle penalty.

    Returns:
      ``()`` (or ``(...)``) cost: the objective (length, time or energy) plus penalties.

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> w = jnp.linspace(scene.start, scene.goal, 6)[1:-1]
      >>> bool(jaxabc.path_cost(w, scene) > jnp.linalg.norm(scene.goal - scene.start))
      True
    """
    if hasattr(waypoints, "grid"):
        raise TypeError("waypoints: got a Scene; the order is path_cost(waypoints, scene)")
    if not hasattr(scene, "grid"):
        raise TypeError(f"scene: expected a jaxabc.Scene, got {type(scene).__name__}")
    w = jnp.asarray(waypoints, jnp.result_type(float))
    if w.ndim < 2 or w.shape[-1] != 2:
        raise ValueError(f"waypoints: expected (K, 2) (or (..., K, 2)) interior waypoints, got "
                         f"shape {w.shape}; reshape flat colony sources with x.reshape(-1, K, 2)")
    if scene.grid.ndim != 2:
        raise ValueError(f"scene: expected one scene with a (H, W) grid, got grid shape "
                         f"{scene.grid.shape}; use jax.vmap for a batch")
    return jnp.sum(polygon_terms(polygon(w, scene), scene, params)[0], -1)


def path_length(path):
    """Length of a polyline ``(..., M, 2)`` (Eq. 28)."""
    d = jnp.diff(path, axis=-2)
    return jnp.sum(jnp.sqrt(jnp.sum(d * d, -1)), -1)
