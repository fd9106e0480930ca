"""Water currents: fields, the heading-corrected motion model, travel time and energy.

A current is a velocity field ``(u, v)`` = (east, north) in cells per unit time. Fields are
given on the grid's cell centres and interpolated bilinearly between them (clamped at the map
border); :class:`Field` objects build those arrays for a grid shape.

**Motion under current** (the paper's resultant-force correction, Figs. 8-9). To track a
segment direction ``e`` at through-water speed ``V`` in a current ``c``, split
``c = c_par e + c_perp n``. The vehicle steers the crab angle ``phi = asin(|c_perp| / V)`` into
the current, cancelling the cross-flow, and moves along ``e`` over ground at

    s = c_par + sqrt(V**2 - c_perp**2).

The paper's bands for the error angle (Eq. 17): ``|phi| < pi/4`` handled directly,
``pi/4 .. pi/3`` smoothed in advance, beyond ``pi/3`` the stretch is unreachable. A stretch
whose crab angle exceeds ``Config.max_crab`` (default pi/3), or whose ground speed is ``<= 0``,
is infeasible.

**Energy model.** ``objective="energy"`` integrates ``|v_tw|**3 dt`` for a vehicle that holds
a constant speed over ground ``usv_speed`` along the path, so ``v_tw = usv_speed e - c`` and
``dt = ds / usv_speed``: going with the current is cheap, against it expensive. (At constant
*through-water* speed the energy would be ``V**3 T``, i.e. the time objective again.)

**One motion model** (:func:`segment_motion`, :func:`chain_motion`) serves the cost's time,
energy and current terms and :func:`travel_time`/:func:`energy`: a segment is cut into ``n``
equal pieces, each sailed at the ground speed at its midpoint, so a segment takes
``length * mean(1 / s)`` (stalled pieces counted at the floor speed ``MIN_SPEED_FRACTION *
V``; :func:`travel_time` reports them as ``inf``).

**Currents that change with time.** A scene may carry layers ``current_series (T, H, W, 2)``
at times ``current_times (T,)`` measured from the departure. The current is then linear in
time between layers (the nearest layer holds outside their span) and each piece's midpoint
current is taken at the moment the vehicle enters the piece: under heading correction at
through-water speed ``V`` (a sequential integration along the path, ``lax.scan``), and for the
energy model at the constant ground speed (time = distance / ``usv_speed``). A scene without
layers (a snapshot) is computed exactly as before, bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# Direction the water flows *towards*, as an angle counter-clockwise from east (Figs. 6-7).
DIRECTIONS = {"E": 0.0, "NE": 45.0, "N": 90.0, "NW": 135.0, "W": 180.0, "SW": 225.0,
              "S": 270.0, "SE": 315.0}
# Ground speeds below this fraction of the through-water speed count as a stall.
MIN_SPEED_FRACTION = 1e-3


class Field:
    """A current field; ``field.on_grid((H, W))`` gives ``(H, W, 2)`` float32 at cell centres."""

    def __init__(self, fn, name: str):
        self._fn = fn
        self.name = name

    def __repr__(self):
        return f"Field({self.name})"

    def at(self, x, y, shape=None):
        """``(u, v)`` at world points (numpy arrays); ``shape`` = the map's ``(H, W)``."""
        return self._fn(np.asarray(x, float), np.asarray(y, float), shape)

    def on_grid(self, shape) -> np.ndarray:
        h, w = shape
        x = np.arange(w) + 0.5
        y = h - np.arange(h) - 0.5
        xx, yy = np.meshgrid(x, y)
        u, v = self._fn(xx, yy, (h, w))
        out = np.stack(np.broadcast_arrays(u, v), -1).astype(np.float32)
        if out.shape != (h, w, 2):
            raise ValueError(f"current: field {self.name} gives shape {out.shape[:2]}, "
                             f"the grid is {(h, w)}")
        if not np.all(np.isfinite(out)):
            raise ValueError(f"current: field {self.name} has non-finite values")
        return out


def _angle(direction) -> float:
    if isinstance(direction, str):
        key = direction.upper()
        if key not in DIRECTIONS:
            raise ValueError(f"direction: {direction!r} is not one of {sorted(DIRECTIONS)} "
                             "(the direction the water flows towards) or an angle in radians")
        return math.radians(DIRECTIONS[key])
    a = float(direction)
    if not math.isfinite(a):
        raise ValueError(f"direction: angle must be finite, got {direction!r}")
    return a


def uniform(direction, speed: float) -> Field:
    """A uniform current flowing towards ``direction`` at ``speed`` cells per unit time.

    Args:
      direction: one of the paper's eight compass directions ``"N"``, ``"NE"``, ... ``"NW"``
        (Figs. 6-7; the direction the water flows *towards*), or an angle in radians
        counter-clockwise from east.
      speed: cells per unit time, ``>= 0``.

    Examples:
      >>> f = uniform("NE", 0.5)
      >>> [round(float(c), 4) for c in f.at(0.0, 0.0)]
      [0.3536, 0.3536]
    """
    a = _angle(direction)
    speed = float(speed)
    if not math.isfinite(speed) or speed < 0:
        raise ValueError(f"speed: must be finite and >= 0, got {speed!r}")
    u, v = speed * math.cos(a), speed * math.sin(a)
    return Field(lambda x, y, shape: (np.full_like(x, u), np.full_like(y, v)),
                 f"uniform {direction} {speed:g}")


def from_arrays(u, v) -> Field:
    """A gridded current given per cell: ``u`` east and ``v`` north, ``(H, W)`` each, row 0 at
    the top like the grid; bilinear between cell centres."""
    u = np.asarray(u, np.float32)
    v = np.asarray(v, np.float32)
    if u.ndim != 2 or u.shape != v.shape:
        raise ValueError(f"current: u and v must be (H, W) arrays of one shape, got {u.shape} "
                         f"and {v.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
        raise ValueError("current: u and v must be finite (fill land cells with 0)")

    def fn(x, y, shape):
        if x.shape != u.shape:
            raise ValueError(f"current: arrays have shape {u.shape}, the grid is {x.shape}")
        return u, v

    return Field(fn, f"arrays {u.shape}")


def shear(max_speed: float, *, direction="E", centre: float | None = None,
          half_width: float | None = None, axis: str = "y") -> Field:
    """A river-like shear current: parabolic profile across a channel, fastest on its axis.

    The flow runs towards ``direction`` (default east) with speed
    ``max_speed * max(0, 1 - ((q - centre) / half_width)**2)`` where ``q`` is the world
    coordinate ``axis`` (``"y"``: a west-east river, ``"x"``: a south-north one). ``centre``
    and ``half_width`` default to the middle and half the map along ``axis``.
    """
    a = _angle(direction)
    if axis not in ("x", "y"):
        raise ValueError(f"axis: 'x' or 'y', got {axis!r}")

    def fn(x, y, shape):
        q = y if axis == "y" else x
        if (centre is None or half_width is None) and shape is None:
            raise ValueError("shear: pass centre and half_width, or the map shape")
        extent = None if shape is None else (shape[0] if axis == "y" else shape[1])
        c = extent / 2 if centre is None else centre
        hw = extent / 2 if half_width is None else half_width
        s = max_speed * np.maximum(0.0, 1.0 - ((q - c) / hw) ** 2)
        return s * math.cos(a), s * math.sin(a)

    return Field(fn, f"shear {max_speed:g}")


def vortex(centre, circulation: float, core_radius: float = 2.0) -> Field:
    """A Lamb-Oseen vortex: tangential speed ``G / (2 pi r) (1 - exp(-r^2 / rc^2))``,
    counter-clockwise for positive circulation ``G``."""
    cx, cy = (float(c) for c in centre)

    def fn(x, y, shape):
        dx, dy = x - cx, y - cy
        r2 = dx * dx + dy * dy
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.where(r2 > 0, circulation / (2 * np.pi * r2)
                         * (1 - np.exp(-r2 / core_radius ** 2)), 0.0)
        return -k * dy, k * dx

    return Field(fn, f"vortex {circulation:g}")


# --- JAX side -------------------------------------------------------------------------------


def _bilinear_index(points, h, w):
    gx = jnp.clip(points[..., 0] - 0.5, 0.0, w - 1.0)
    gy = jnp.clip(h - 0.5 - points[..., 1], 0.0, h - 1.0)  # row coordinate
    c0 = jnp.clip(jnp.floor(gx).astype(jnp.int32), 0, max(w - 2, 0))
    r0 = jnp.clip(jnp.floor(gy).astype(jnp.int32), 0, max(h - 2, 0))
    c1 = jnp.minimum(c0 + 1, w - 1)
    r1 = jnp.minimum(r0 + 1, h - 1)
    return r0, r1, c0, c1, (gx - c0)[..., None], (gy - r0)[..., None]


def current_at(points, field):
    """Bilinear interpolation of ``field (H, W, 2)`` (cell centres) at world ``points (..., 2)``.

    Outside the span of cell centres the nearest border values are used.
    """
    h, w = field.shape[:2]
    r0, r1, c0, c1, fx, fy = _bilinear_index(points, h, w)
    top = field[r0, c0] * (1 - fx) + field[r0, c1] * fx
    bot = field[r1, c0] * (1 - fx) + field[r1, c1] * fx
    return top * (1 - fy) + bot * fy


def current_at_time(points, t, series, times):
    """The current of layers ``series (T, H, W, 2)`` at ``times (T,)``, at world ``points
    (..., 2)`` and times ``t (...)``: bilinear in space, linear in time (nearest layer held
    before the first and after the last).

    Examples:
      >>> import jax.numpy as jnp
      >>> layers = jnp.stack([jnp.zeros((2, 2, 2)), jnp.ones((2, 2, 2))])
      >>> c = current_at_time(jnp.array([[1.0, 1.0]]), jnp.array([0.25]), layers,
      ...                     jnp.array([0.0, 1.0]))
      >>> c.tolist()
      [[0.25, 0.25]]
    """
    nt, h, w = series.shape[:3]
    r0, r1, c0, c1, fx, fy = _bilinear_index(points, h, w)
    t = jnp.broadcast_to(t, points.shape[:-1])
    if nt == 1:
        k0 = k1 = jnp.zeros(t.shape, jnp.int32)
        ft = jnp.zeros(t.shape + (1,), series.dtype)
    else:
        k0 = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, nt - 2).astype(jnp.int32)
        k1 = k0 + 1
        ft = jnp.clip((t - times[k0]) / (times[k1] - times[k0]), 0.0, 1.0)[..., None]

    def layer(k):
        top = series[k, r0, c0] * (1 - fx) + series[k, r0, c1] * fx
        bot = series[k, r1, c0] * (1 - fx) + series[k, r1, c1] * fx
        return top * (1 - fy) + bot * fy

    return layer(k0) * (1 - ft) + layer(k1) * ft


def motion(e, c, speed):
    """Heading-corrected motion along unit direction ``e`` in current ``c`` at through-water
    ``speed``.

    Returns:
      ``(ground_speed, sin_crab, heading)``: speed over ground along ``e`` (``-inf`` when the
      cross-flow cannot be cancelled), ``|c_perp| / speed`` and the unit heading to steer.
    """
    c_par = jnp.sum(c * e, -1)
    n = jnp.stack([-e[..., 1], e[..., 0]], -1)
    c_perp = jnp.sum(c * n, -1)
    ratio = c_perp / jnp.maximum(speed, 1e-12)
    cos = jnp.sqrt(jnp.maximum(1.0 - ratio ** 2, 0.0))
    s = jnp.where(jnp.abs(ratio) <= 1.0, c_par + speed * cos, -jnp.inf)
    heading = cos[..., None] * e - jnp.clip(ratio, -1, 1)[..., None] * n
    return s, jnp.abs(ratio), heading


class Motion(NamedTuple):
    """Sampled motion along segments (the one model of the module docstring)."""

    length: jax.Array  # (...) segment length
    e: jax.Array  # (..., 2) unit direction
    pts: jax.Array  # (..., n, 2) piece midpoints
    current: jax.Array  # (..., n, 2) water velocity at each midpoint when the vehicle passes
    ground_speed: jax.Array  # (..., n) speed over ground; -inf: cross-flow cannot be cancelled
    sin_crab: jax.Array  # (..., n) |c_perp| / usv_speed
    duration: jax.Array  # (...) time, stalled pieces counted at the floor speed (finite)
    stall: jax.Array  # (...) bool: a piece at or below the floor speed


def sample_segments(a, b, samples: int, products: bool = False):
    """``(length (...), e (..., 2), pts (..., samples, 2))`` of segments ``a -> b``, with the
    midpoints of ``samples`` equal pieces.

    ``products``: the sample points as a matrix product of the two ends with the
    ``(2, samples)`` interpolation weights, for a cost that is differentiated (the gradient
    polish). Its gradient then sums over the samples by matrix products too, where autodiff
    of the broadcast writes reductions that XLA on CPU runs several times slower (the polish
    spent most of its time in them). The points agree to rounding, not bit for bit, and XLA
    rounds a product differently for a batch and a single scene, so the colony keeps the
    broadcast (``solve_batch`` and ``solve`` agree more closely).
    """
    d = b - a
    # sqrt with a floor keeps the gradient finite for zero-length segments.
    length = jnp.sqrt(jnp.sum(d * d, -1) + 1e-12)
    e = d / length[..., None]
    t = (jnp.arange(samples, dtype=a.dtype) + 0.5) / samples
    if products:
        weights = jnp.stack([1.0 - t, t])  # (2, samples)
        ends = jnp.stack([a, b], -1)  # (..., 2 coordinates, 2 ends)
        return length, e, jnp.swapaxes(ends @ weights, -1, -2)  # (..., samples, 2)
    pts = a[..., None, :] + t[:, None] * d[..., None, :]
    return length, e, pts


def _floor_speed(s, speed):
    floor = MIN_SPEED_FRACTION * speed
    return jnp.where(jnp.isfinite(s), jnp.maximum(s, floor), floor), s <= floor


def _motion_from(length, e, pts, c, speed):
    s, sin_crab, _ = motion(e[..., None, :], c, speed)
    s_safe, slow = _floor_speed(s, speed)
    return Motion(length, e, pts, c, s, sin_crab, length * jnp.mean(1.0 / s_safe, -1),
                  jnp.any(slow, -1))


def segment_motion(a, b, field, speed, samples: int):
    """Motion along independent segments ``a -> b`` in a snapshot ``field (H, W, 2)``.

    Returns:
      ``(length (...), ground_speed (..., samples), sin_crab (..., samples), pts, e)``; see
      :func:`chain_motion` for the full :class:`Motion` (and time-varying currents).
    """
    length, e, pts = sample_segments(a, b, samples)
    m = _motion_from(length, e, pts, current_at(pts, field), speed)
    return m.length, m.ground_speed, m.sin_crab, m.pts, m.e


def timed(scene) -> bool:
    """True when ``scene`` carries a current that changes with time (static: from shapes)."""
    return getattr(scene, "current_series", None) is not None


def chain_motion(a, b, scene, samples: int, *, clock: str = "sail", t0=None):
    """Motion along segments ``a -> b (..., N, 2)`` under ``scene``'s current.

    With a snapshot current the segments are independent (one vectorised evaluation). With a
    time-varying current each segment starts when the previous one (along the second-last
    axis) ends, the first at ``t0`` (default 0, the departure), and every piece's current is
    taken at the moment the vehicle enters it.

    Args:
      a, b: ``(..., N, 2)`` segment endpoints; consecutive along axis -2 when timed.
      scene: a :class:`jaxabc.Scene` (its current, layers and ``usv_speed``).
      samples: pieces per segment.
      clock: ``"sail"``: the vehicle moves at its heading-corrected ground speed (travel
        time); ``"ground"``: at constant ground speed ``usv_speed`` (the energy model).
      t0: ``(...)`` start time of the first segment.

    Returns:
      A :class:`Motion` with ``(..., N)`` leading axes.
    """
    speed = scene.usv_speed
    length, e, pts = sample_segments(a, b, samples)
    if not timed(scene):
        return _motion_from(length, e, pts, current_at(pts, scene.current), speed)
    series, times = scene.current_series, scene.current_times
    lead = pts.shape[:-3]
    nseg = pts.shape[-3]
    t0 = jnp.zeros(lead, pts.dtype) if t0 is None else jnp.broadcast_to(t0, lead)
    dl = jnp.broadcast_to((length / samples)[..., None], lead + (nseg, samples))
    if clock == "ground":
        arc = jnp.cumsum(dl.reshape(lead + (-1,)), -1) - dl.reshape(lead + (-1,))
        t_in = (t0[..., None] + arc / speed).reshape(dl.shape)
        return _motion_from(length, e, pts, current_at_time(pts, t_in, series, times), speed)
    if clock != "sail":
        raise ValueError(f"clock: 'sail' or 'ground', got {clock!r}")
    flat = pts.reshape(lead + (nseg * samples, 2))
    ee = jnp.broadcast_to(e[..., None, :], lead + (nseg, samples, 2)).reshape(flat.shape)
    seq = (jnp.moveaxis(flat, -2, 0), jnp.moveaxis(ee, -2, 0),
           jnp.moveaxis(dl.reshape(lead + (-1,)), -1, 0))

    def step(t, x):
        p, d, piece = x
        c = current_at_time(p, t, series, times)
        s, _, _ = motion(d, c, speed)
        s_safe, _ = _floor_speed(s, speed)
        return t + piece / s_safe, c

    _, c = jax.lax.scan(step, t0, seq)
    c = jnp.moveaxis(c, 0, -2).reshape(lead + (nseg, samples, 2))
    return _motion_from(length, e, pts, c, speed)


def stretch_ok(s, sin_crab, speed, max_crab):
    """Feasible stretches: crab angle within ``max_crab`` and positive ground speed."""
    return (sin_crab <= jnp.sin(max_crab)) & (s > MIN_SPEED_FRACTION * speed)


def path_motion(path, field, speed, *, samples: int = 8):
    """Per-segment travel time and worst stretch of a polyline ``(M, 2)`` in a snapshot
    ``field``.

    Returns:
      ``(times (M-1,), worst_sin_crab (M-1,), min_ground_speed (M-1,))``; a segment with any
      stalled sample has time ``inf``.
    """
    length, e, pts = sample_segments(path[:-1], path[1:], samples)
    m = _motion_from(length, e, pts, current_at(pts, field), speed)
    return _path_summary(m)


def _path_summary(m: Motion):
    times = jnp.where(m.stall, jnp.inf, m.duration)
    return times, jnp.max(m.sin_crab, -1), jnp.min(m.ground_speed, -1)


def _dense(path, extra: int):
    from jaxabc.clearance import densify  # local import: clearance is the lower layer

    return densify(path, extra)


def travel_time(path, scene, *, max_crab: float = math.pi / 3, samples: int = 4,
                extra: int | None = None):
    """Time to sail ``path (M, 2)`` at ``scene.usv_speed`` through ``scene.current``.

    The vehicle steers the heading correction of the module docstring on every stretch. The
    path is densified (``extra`` points, default ``3 (H + W)``) and each piece sampled at
    ``samples`` points (midpoint rule). A time-varying current is integrated from the
    departure (time 0) along the path.

    Returns:
      ``()`` time, ``inf`` if any stretch needs a crab angle beyond ``max_crab`` or cannot
      make headway.

    Examples:
      >>> import jaxabc
      >>> from jaxabc import currents
      >>> s = jaxabc.scenes.paper(1)
      >>> s = s.replace(current=jnp.asarray(currents.uniform("E", 0.5).on_grid(s.shape)))
      >>> line = jnp.stack([s.start, s.goal])
      >>> bool(travel_time(line, s) < jnp.linalg.norm(s.goal - s.start) / s.usv_speed)
      True
    """
    h, w = scene.grid.shape[-2:]
    dense = _dense(path, 3 * (h + w) if extra is None else extra)
    times, sin_crab, s_min = _path_summary(
        chain_motion(dense[:-1], dense[1:], scene, samples))
    ok = jnp.all(stretch_ok(s_min, sin_crab, scene.usv_speed, max_crab))
    return jnp.where(ok, jnp.sum(times), jnp.inf)


def energy(path, scene, *, samples: int = 4, extra: int | None = None):
    """``integral |v_tw|^3 dt`` along ``path`` at constant ground speed ``scene.usv_speed``
    (the energy model of the module docstring)."""
    h, w = scene.grid.shape[-2:]
    dense = _dense(path, 3 * (h + w) if extra is None else extra)
    m = chain_motion(dense[:-1], dense[1:], scene, samples, clock="ground")
    return jnp.sum(energy_work(m, scene.usv_speed)) / scene.usv_speed


def energy_work(m: Motion, speed):
    """``(...)`` ``length * mean |v_tw|^3`` of each segment of a :class:`Motion` (the energy
    at constant ground speed ``speed`` is this divided by ``speed``)."""
    vtw = speed * m.e[..., None, :] - m.current
    return m.length * jnp.mean(jnp.sum(vtw * vtw, -1) ** 1.5, -1)


# --- Costs of straight stretches and lattice moves (the seed search) --------------------------

SEED_OBJECTIVES = ("time", "energy")


def stretch_cost(a, b, scene, objective: str = "time", *, max_crab=math.pi / 3,
                 samples: int = 4):
    """Travel time or energy of straight stretches ``a -> b (..., 2)`` in the scene's current
    (the motion model of the module docstring, ``samples`` pieces each), ``inf`` where a
    piece cannot be sailed (crab angle beyond ``max_crab``, or no headway).

    A time-varying current is taken at the departure (``scene.current``): this is the
    current of the seed search, not of the path's final travel time.

    Args:
      a, b: ``(..., 2)`` world points.
      scene: a :class:`jaxabc.Scene`.
      objective: ``"time"`` or ``"energy"`` (``integral |v_tw|^3 dt`` at constant ground
        speed).
      max_crab: crab-angle limit, radians.
      samples: pieces per stretch (midpoint rule).

    Returns:
      ``(...)`` costs.

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> s = jaxabc.Scene.from_grid(jnp.zeros((4, 4), bool), (0.5, 0.5), (3.5, 0.5),
      ...                            current=uniform("E", 0.5))
      >>> a = jnp.array([[0.5, 0.5], [3.5, 0.5], [0.5, 0.5]])
      >>> b = jnp.array([[3.5, 0.5], [0.5, 0.5], [0.5, 3.5]])
      >>> stretch_cost(a, b, s).tolist()  # with, against, across the current
      [2.0, 6.0, 3.464...]
      >>> stretch_cost(a[2], b[2], s, max_crab=0.5).tolist()  # a 30 deg crab is too much
      inf
    """
    if objective not in SEED_OBJECTIVES:
        raise ValueError(f"objective: one of {SEED_OBJECTIVES}, got {objective!r}")
    speed = scene.usv_speed
    length, e, pts = sample_segments(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32),
                                     samples)
    m = _motion_from(length, e, pts, current_at(pts, scene.current), speed)
    ok = jnp.all(stretch_ok(m.ground_speed, m.sin_crab, speed, max_crab), -1)
    cost = m.duration if objective == "time" else energy_work(m, speed) / speed
    return jnp.where(ok, cost, jnp.inf)


def move_costs(scene, objective: str = "time", *, max_crab=math.pi / 3, samples: int = 4,
               neighbours: int = 8):
    """``(N, H, W)`` cost of each move between cell centres, in the order of
    :data:`jaxabc.gridsearch.MOVES` (``neighbours=8``) or :data:`jaxabc.gridsearch.MOVES16`
    (16: with the knight moves), by :func:`stretch_cost` (``inf``: the move cannot be
    sailed). Blocked cells and corner cutting are the grid search's business, not this.

    Examples:
      >>> import jax.numpy as jnp, jaxabc
      >>> s = jaxabc.Scene.from_grid(jnp.zeros((3, 3), bool), (0.5, 0.5), (2.5, 0.5),
      ...                            current=uniform("E", 0.95))
      >>> c = move_costs(s)  # north, south, west, east, then the diagonals
      >>> [round(float(x), 3) for x in c[:, 1, 1]]
      [inf, inf, 20.0, 0.513, 20.488, 1.001, 20.488, 1.001]
    """
    from jaxabc.gridsearch import MOVES16  # local import: gridsearch does not know currents

    if neighbours not in (8, 16):
        raise ValueError(f"neighbours: 8 or 16, got {neighbours!r}")
    h, w = scene.grid.shape[-2:]
    rows, cols = jnp.meshgrid(jnp.arange(h), jnp.arange(w), indexing="ij")
    a = jnp.stack([cols + 0.5, h - rows - 0.5], -1).astype(jnp.float32)  # (H, W, 2) centres
    step = jnp.array([(dc, -dr) for dr, dc in MOVES16[:neighbours]], jnp.float32)  # (dx, dy)
    b = a[None] + step[:, None, None]
    return stretch_cost(jnp.broadcast_to(a, b.shape), b, scene, objective,
                        max_crab=max_crab, samples=samples)
