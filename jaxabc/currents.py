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
"""

from __future__ import annotations

import math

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


def current_at(points, field):
    """Bilinear interpolation of ``field (H, W, 2)`` (cell centres) at world ``points (..., 2)``.

    Outside the span of cell centres the nearest border values are used.
    """
    h, w = field.shape[:2]
    gx = jnp.clip(points[..., 0] - 0.5, 0.0, w - 1.0)
    gy = jnp.clip(h - 0.5 - points[..., 1], 0.0, h - 1.0)  # row coordinate
    c0 = jnp.clip(jnp.floor(gx).astype(jnp.int32), 0, max(w - 2, 0))
    r0 = jnp.clip(jnp.floor(gy).astype(jnp.int32), 0, max(h - 2, 0))
    c1 = jnp.minimum(c0 + 1, w - 1)
    r1 = jnp.minimum(r0 + 1, h - 1)
    fx = (gx - c0)[..., None]
    fy = (gy - r0)[..., None]
    top = field[r0, c0] * (1 - fx) + field[r0, c1] * fx
    bot = field[r1, c0] * (1 - fx) + field[r1, c1] * fx
    return top * (1 - fy) + bot * fy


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


def segment_motion(a, b, field, speed, samples: int):
    """Sampled motion along segments ``a -> b``.

    Returns:
      ``(length (...), ground_speed (..., samples), sin_crab (..., samples), pts, e)``.
    """
    d = b - a
    length = jnp.sqrt(jnp.sum(d * d, -1) + 1e-12)
    e = d / length[..., None]
    t = (jnp.arange(samples, dtype=a.dtype) + 0.5) / samples
    pts = a[..., None, :] + t[:, None] * d[..., None, :]
    c = current_at(pts, field)
    s, sin_crab, _ = motion(e[..., None, :], c, speed)
    return length, s, sin_crab, pts, e


def stretch_ok(s, sin_crab, speed, max_crab):
    """Feasible stretches: crab angle within ``max_crab`` and positive ground speed."""
    return (sin_crab <= jnp.sin(max_crab)) & (s > MIN_SPEED_FRACTION * speed)


def path_motion(path, field, speed, *, samples: int = 8):
    """Per-segment travel time and worst stretch of a polyline ``(M, 2)``.

    Returns:
      ``(times (M-1,), worst_sin_crab (M-1,), min_ground_speed (M-1,))``; a segment with any
      stalled sample has time ``inf``.
    """
    a, b = path[:-1], path[1:]
    length, s, sin_crab, _, _ = segment_motion(a, b, field, speed, samples)
    stall = jnp.any(s <= MIN_SPEED_FRACTION * speed, -1)
    inv = 1.0 / jnp.maximum(s, MIN_SPEED_FRACTION * speed)
    times = jnp.where(stall, jnp.inf, length * jnp.mean(inv, -1))
    return times, jnp.max(sin_crab, -1), jnp.min(s, -1)


def _dense(path, extra: int):
    from jaxabc.clearance import densify  # local import: clearance is the lower layer

    return densify(path, extra)


def travel_time(path, scene, *, max_crab: float = math.pi / 3, samples: int = 4,
                extra: int | None = None):
    """Time to sail ``path (M, 2)`` at ``scene.usv_speed`` through ``scene.current``.

    The vehicle steers the heading correction of the module docstring on every stretch. The
    path is densified (``extra`` points, default ``3 (H + W)``) and each piece sampled at
    ``samples`` points (midpoint rule).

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
    times, sin_crab, s_min = path_motion(dense, scene.current, scene.usv_speed, samples=samples)
    ok = jnp.all(stretch_ok(s_min, sin_crab, scene.usv_speed, max_crab))
    return jnp.where(ok, jnp.sum(times), jnp.inf)


def energy(path, scene, *, samples: int = 4, extra: int | None = None):
    """``integral |v_tw|^3 dt`` along ``path`` at constant ground speed ``scene.usv_speed``
    (the energy model of the module docstring)."""
    h, w = scene.grid.shape[-2:]
    dense = _dense(path, 3 * (h + w) if extra is None else extra)
    a, b = dense[:-1], dense[1:]
    length, _, _, pts, e = segment_motion(a, b, scene.current, scene.usv_speed, samples)
    c = current_at(pts, scene.current)
    vtw = scene.usv_speed * e[:, None, :] - c
    return jnp.sum(length * jnp.mean(jnp.sum(vtw * vtw, -1) ** 1.5, -1)) / scene.usv_speed
