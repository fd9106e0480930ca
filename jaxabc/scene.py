"""The planning scene: occupancy grid, start, goal, safety margin and precomputed fields.

Coordinate convention (the paper's Eq. 1): ``grid[row, col]``, ``True`` = blocked, row 0 at the
top (north). World coordinates have x to the east and y to the north, in cell units; cell
``(r, c)`` covers ``x in [c, c+1]``, ``y in [H-r-1, H-r]`` and has its centre at
``(c + 0.5, H - r - 0.5)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import clearance
from jaxabc.movers import Movers

# Lattice points per cell of the signed-distance field used by the differentiable cost.
SDF_RES = 4
DEFAULT_MARGIN = 0.1


class Scene(NamedTuple):
    """A planning problem on a grid map (a pytree; batch scenes of one grid shape by stacking).

    Build it with :meth:`Scene.from_grid`, which validates the input; the fields below are
    what the jitted planner reads.
    """

    grid: jax.Array  # (H, W) bool, True = blocked, row 0 at the top
    start: jax.Array  # (2,) float32, world (x, y)
    goal: jax.Array  # (2,) float32, world (x, y)
    margin: jax.Array  # () float32, required clearance from blocked cells, in cells
    sdf: jax.Array  # (SDF_RES*H + 1, SDF_RES*W + 1) float32 signed distance, capped at +-2
    current: jax.Array  # (H, W, 2) float32 water velocity (u east, v north) at cell centres
    usv_speed: jax.Array  # () float32 through-water speed of the vehicle, cells per unit time
    movers: Movers  # moving obstacles, (M,)-leading arrays, padded and masked
    # A current that changes with time (None: the snapshot `current` holds at all times).
    current_series: jax.Array | None = None  # (T, H, W, 2) float32, layers at current_times
    current_times: jax.Array | None = None  # (T,) float32 increasing, time since departure

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the grid (the trailing two axes, also for a batch)."""
        return tuple(self.grid.shape[-2:])

    @classmethod
    def from_grid(cls, grid, start, goal, *, margin: float = DEFAULT_MARGIN, current=None,
                  usv_speed: float = 1.0, movers: Movers | None = None,
                  current_times=None) -> Scene:
        """Validates the input and builds a scene.

        Args:
          grid: ``(H, W)`` array, truthy = blocked; bool or 0/1 numbers.
          start: ``(x, y)`` world coordinates of the start.
          goal: ``(x, y)`` world coordinates of the goal.
          margin: clearance in cells that a feasible path keeps from every blocked cell and
            from the map border, ``0 <= margin < 1.5``.
          current: water current: a :class:`jaxabc.currents.Field` (``currents.uniform``,
            ``currents.from_arrays``, ...), a ``(u, v)`` pair of ``(H, W)`` arrays, an
            ``(H, W, 2)`` array, or ``None`` for still water; or a ``(T, H, W, 2)`` stack of
            layers together with ``current_times``.
          usv_speed: the vehicle's through-water speed, cells per unit time, ``> 0``.
          movers: moving obstacles (:class:`jaxabc.Movers`), or ``None``.
          current_times: ``(T,)`` strictly increasing times of the layers of a ``(T, H, W, 2)``
            current, in the scene's time unit, measured from the departure (the vehicle leaves
            at time 0). Between layers the current is linear in time; before the first and
            after the last the nearest layer holds. ``scene.current`` is then the current at
            the departure.

        Returns:
          A :class:`Scene`.

        Raises:
          ValueError: naming the offending field and how to fix it.

        Examples:
          >>> import numpy as np, jaxabc
          >>> grid = np.zeros((5, 5), bool); grid[2, 1:4] = True
          >>> scene = jaxabc.Scene.from_grid(grid, start=(0.5, 4.5), goal=(4.5, 0.5))
          >>> scene.shape
          (5, 5)
        """
        g = _validate_grid(grid)
        h, w = g.shape
        margin = _validate_margin(margin)
        pts = {}
        for name, p in (("start", start), ("goal", goal)):
            pts[name] = _validate_point(name, p, g, margin)
        series, times, cur = _validate_series(current, current_times, g.shape)
        if cur is None:
            cur = _validate_current(current, g.shape)
        try:
            speed = float(usv_speed)
        except (TypeError, ValueError) as e:
            raise ValueError(f"usv_speed: expected a number, got {usv_speed!r}") from e
        if not math.isfinite(speed) or speed <= 0:
            raise ValueError(f"usv_speed: must be finite and > 0 cells per unit time, "
                             f"got {usv_speed!r}")
        mv = _validate_movers(movers, g)
        return cls(
            grid=jnp.asarray(g),
            start=jnp.asarray(pts["start"], jnp.float32),
            goal=jnp.asarray(pts["goal"], jnp.float32),
            margin=jnp.asarray(margin, jnp.float32),
            sdf=_signed_distance_lattice(jnp.asarray(g)),
            current=jnp.asarray(cur),
            usv_speed=jnp.asarray(speed, jnp.float32),
            movers=Movers(*(jnp.asarray(a) for a in mv)),
            current_series=None if series is None else jnp.asarray(series),
            current_times=None if times is None else jnp.asarray(times),
        )

    def replace(self, **kwargs) -> Scene:
        """Returns a copy with fields replaced (no re-validation; prefer :meth:`from_grid`)."""
        return self._replace(**kwargs)

    def with_grid(self, grid) -> Scene:
        """A copy with another ``(H, W)`` grid of the same shape and its signed-distance
        lattice recomputed (jittable; not validated: the start, goal and movers are kept as
        they are)."""
        grid = jnp.asarray(grid, bool)
        if grid.shape != self.grid.shape:
            raise ValueError(f"grid: expected shape {self.grid.shape}, got {grid.shape}")
        return self._replace(grid=grid, sdf=_signed_distance_lattice(grid))


def _validate_current(current, shape) -> np.ndarray:
    from jaxabc.currents import Field  # local: currents is an optional concept

    h, w = shape
    if current is None:
        return np.zeros((h, w, 2), np.float32)
    if isinstance(current, Field):
        return current.on_grid(shape)
    try:
        if isinstance(current, (tuple, list)) and len(current) == 2:
            u, v = (np.asarray(c, np.float32) for c in current)
            arr = np.stack([u, v], -1) if u.shape == v.shape else None
        else:
            arr = np.asarray(current, np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"current: expected a currents.Field, a (u, v) pair of {(h, w)} "
                         f"arrays or an {(h, w, 2)} array of numbers, got {current!r}") from e
    if arr is None or arr.shape != (h, w, 2):
        raise ValueError(f"current: expected a currents.Field, a (u, v) pair of {(h, w)} "
                         f"arrays or an {(h, w, 2)} array, got {getattr(arr, 'shape', None)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("current: values must be finite (use 0 on land)")
    return arr


def _validate_series(current, times, shape):
    """``(series (T, H, W, 2), times (T,), current at time 0 (H, W, 2))`` for a current given
    with ``times``, else ``(None, None, None)``.

    A one-layer stack is the snapshot case (stored as ``current`` alone)."""
    h, w = shape
    if times is None:
        a = None if current is None or isinstance(current, (tuple, list)) else current
        if a is not None and getattr(a, "ndim", 0) == 4:
            raise ValueError("current_times: a (T, H, W, 2) current needs its layer times")
        return None, None, None
    try:
        t = np.asarray(times, np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ValueError(f"current_times: expected (T,) numbers, got {times!r}") from e
    arr = np.asarray(current, np.float32)
    if arr.ndim != 4 or arr.shape[1:] != (h, w, 2) or arr.shape[0] != t.size:
        raise ValueError(f"current: with current_times of {t.size} times, expected a "
                         f"({t.size}, {h}, {w}, 2) array, got shape {arr.shape}")
    if not np.all(np.isfinite(t)) or (t.size > 1 and not np.all(np.diff(t) > 0)):
        raise ValueError("current_times: must be finite and strictly increasing")
    if not np.all(np.isfinite(arr)):
        raise ValueError("current: values must be finite (use 0 on land)")
    if t.size == 1:
        return None, None, arr[0]
    # The layer at the departure (time 0), linear in time, held outside the layers' span.
    i = int(np.clip(np.searchsorted(t, 0.0, "right") - 1, 0, t.size - 2))
    f = float(np.clip((0.0 - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0))
    now = ((1 - f) * arr[i] + f * arr[i + 1]).astype(np.float32)
    return arr, t.astype(np.float32), now


def _validate_movers(movers, grid) -> Movers:
    if movers is None:
        return Movers.none()
    if not isinstance(movers, Movers):
        raise ValueError(f"movers: expected a jaxabc.Movers, got {type(movers).__name__}")
    mv = Movers(*(np.asarray(a) for a in movers))
    h, w = grid.shape
    live = mv.mask.astype(bool)
    p = mv.pos[live]
    if p.size and (np.any(p[:, 0] < 0) | np.any(p[:, 0] > w) | np.any(p[:, 1] < 0)
                   | np.any(p[:, 1] > h)):
        raise ValueError(f"movers: positions must lie in the map x in [0, {w}], y in [0, {h}]")
    if p.size:
        d = np.asarray(clearance.point_clearance(jnp.asarray(p), clearance.pad_blocked(grid),
                                                 h, w))
        if np.any(d <= 0):
            i = int(np.argmax(d <= 0))
            raise ValueError(f"movers: mover at {tuple(p[i])} is inside a blocked cell or on "
                             "the map border; place movers in free water")
    return mv


def _validate_grid(grid) -> np.ndarray:
    try:
        g = np.asarray(grid)
    except Exception as e:  # pragma: no cover - numpy's own message is clear enough
        raise ValueError(f"grid: could not convert to an array ({e})") from e
    if g.ndim != 2:
        raise ValueError(
            f"grid: expected a 2-D (H, W) occupancy array, got shape {g.shape}; "
            "pass grid[row, col] with True = blocked")
    if g.size == 0:
        raise ValueError(f"grid: the map is empty (shape {g.shape}); give it at least one cell")
    if g.dtype != bool:
        if not (np.issubdtype(g.dtype, np.integer) or np.issubdtype(g.dtype, np.floating)):
            raise ValueError(f"grid: expected bool or 0/1 numbers, got dtype {g.dtype}")
        if not np.all(np.isfinite(g)):
            raise ValueError("grid: contains NaN or inf; use True/1 for blocked, False/0 for free")
        if not np.all((g == 0) | (g == 1)):
            raise ValueError("grid: numeric grids must hold only 0 (free) and 1 (blocked)")
        g = g.astype(bool)
    return g


def _validate_margin(margin) -> float:
    if isinstance(margin, (bool, np.bool_, str, bytes)):
        raise ValueError(f"margin: expected a number of cells, got {margin!r}")
    try:
        m = float(margin)
    except (TypeError, ValueError) as e:
        raise ValueError(f"margin: expected a number of cells, got {margin!r}") from e
    if not math.isfinite(m) or m < 0 or m >= clearance.MAX_MARGIN:
        raise ValueError(
            f"margin: must be finite and in [0, {clearance.MAX_MARGIN}) cells, got {margin!r}; "
            "inflate the obstacles in the grid for larger safety distances")
    return m


def _validate_point(name, p, grid, margin) -> np.ndarray:
    h, w = grid.shape
    try:
        a = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected (x, y) numbers, got {p!r}") from e
    if a.shape != (2,):
        raise ValueError(f"{name}: expected a point (x, y) of shape (2,), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: coordinates must be finite, got {tuple(a)}")
    x, y = a
    if not (0 <= x <= w and 0 <= y <= h):
        raise ValueError(
            f"{name}: ({x:g}, {y:g}) is outside the map x in [0, {w}], y in [0, {h}]; "
            "world coordinates are x east, y north, in cells (cell (r, c) has centre "
            "(c+0.5, H-r-0.5))")
    c = min(int(math.floor(x)), w - 1)
    r = h - 1 - min(int(math.floor(y)), h - 1)
    if grid[r, c]:
        raise ValueError(
            f"{name}: ({x:g}, {y:g}) lies in blocked cell (row {r}, col {c}); "
            "choose a free cell or clear grid[row, col]")
    clear = float(clearance.point_clearance(
        jnp.asarray(a, jnp.float32), clearance.pad_blocked(grid), h, w))
    if clear < margin or clear <= 0:
        raise ValueError(
            f"{name}: ({x:g}, {y:g}) is only {clear:.3g} cells from a blocked cell or the map "
            f"border, less than margin={margin:g}; move it towards a cell centre or lower margin")
    return a


def _signed_distance_lattice(grid):
    """Signed distance to the blocked set at lattice points ``SDF_RES`` per cell, capped at 2.

    Index ``[i, j]`` is the world point ``(j / SDF_RES, H - i / SDF_RES)``: negative inside
    blocked cells (and outside the map), positive in free space.
    """
    h, w = grid.shape
    i = jnp.arange(SDF_RES * h + 1)
    j = jnp.arange(SDF_RES * w + 1)
    x = j[None, :] / SDF_RES
    y = h - i[:, None] / SDF_RES
    pts = jnp.stack(jnp.broadcast_arrays(x, y), -1).astype(jnp.float32)
    d_blocked = clearance.point_clearance(pts, clearance.pad_blocked(grid), h, w)
    free_padded = jnp.pad(~grid, clearance.PAD, constant_values=False)
    d_free = clearance.point_clearance(pts, free_padded, h, w)
    return (d_blocked - d_free).astype(jnp.float32)


_signed_distance_lattice = jax.jit(_signed_distance_lattice)


def serial_to_xy(s, n: int):
    """Centre of the cell with 1-based serial number ``s`` on an ``n x n`` map (paper Eq. 1).

    Serial numbers run row-major from the top-left cell. Works on scalars and arrays.

    Examples:
      >>> serial_to_xy(1, 20)
      (0.5, 19.5)
      >>> serial_to_xy(400, 20)
      (19.5, 0.5)
    """
    s = np.asarray(s)
    x = np.mod(s, n) - 0.5
    x = np.where(x == -0.5, n - 0.5, x)  # Eq. (1): "if x = -0.5, x = n - 0.5"
    y = n + 0.5 - np.ceil(s / n)
    if x.ndim == 0:
        return float(x), float(y)
    return x, y


def xy_to_serial(x, y, n: int):
    """1-based serial number of the cell containing world point ``(x, y)`` (inverse of Eq. 1).

    Examples:
      >>> int(xy_to_serial(0.5, 19.5, 20)), int(xy_to_serial(19.5, 0.5, 20))
      (1, 400)
    """
    x, y = np.asarray(x), np.asarray(y)
    c = np.clip(np.floor(x), 0, n - 1)
    r = n - 1 - np.clip(np.floor(y), 0, n - 1)
    return (r * n + c + 1).astype(np.int64)


def stack_scenes(scenes: Sequence[Scene]) -> Scene:
    """Stacks scenes of one grid shape into a batch (leading axis ``B``).

    Use :func:`pad_scene` first to bring maps of different sizes to one shape.
    """
    scenes = list(scenes)
    if not scenes:
        raise ValueError("scenes: need at least one scene to stack")
    shapes = {s.shape for s in scenes}
    if len(shapes) != 1:
        raise ValueError(
            f"scenes: grids have different shapes {sorted(shapes)}; pad them to one shape "
            "with jaxabc.pad_scene(scene, shape) first")
    timed = {s.current_series is None for s in scenes}
    if len(timed) != 1:
        raise ValueError("scenes: some scenes have a time-varying current and some a snapshot; "
                         "stack scenes of one kind")
    if False in timed and len({s.current_series.shape for s in scenes}) != 1:
        raise ValueError("scenes: time-varying currents have different numbers of layers")
    # Scenes with different numbers of movers share a batch through masked padding slots.
    m = max(s.movers.pos.shape[0] for s in scenes)
    scenes = [s._replace(movers=Movers(*map(jnp.asarray, s.movers.pad(m)))) for s in scenes]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scenes)


def pad_grid(grid, shape: tuple[int, int]) -> np.ndarray:
    """Pads a grid with blocked cells to ``shape``, keeping every cell's world coordinates.

    Rows are added at the top (north) and columns at the right (east): with y measured from
    the bottom edge, that leaves the world position of every original cell unchanged.
    """
    g = _validate_grid(grid)
    h, w = g.shape
    th, tw = shape
    if th < h or tw < w:
        raise ValueError(f"shape: {shape} is smaller than the grid {g.shape}; cannot crop")
    return np.pad(g, ((th - h, 0), (0, tw - w)), constant_values=True)


def pad_scene(scene: Scene, shape: tuple[int, int]) -> Scene:
    """Pads a single scene's grid to ``shape`` with blocked cells (see :func:`pad_grid`).

    The current is extended with still water; movers keep their world positions.
    """
    h, w = scene.shape
    th, tw = shape
    cur = np.pad(np.asarray(scene.current), ((th - h, 0), (0, tw - w), (0, 0))) \
        if th >= h and tw >= w else None
    times = None
    if scene.current_series is not None and cur is not None:
        cur = np.pad(np.asarray(scene.current_series),
                     ((0, 0), (th - h, 0), (0, tw - w), (0, 0)))
        times = np.asarray(scene.current_times)
    return Scene.from_grid(pad_grid(np.asarray(scene.grid), shape), np.asarray(scene.start),
                           np.asarray(scene.goal), margin=float(scene.margin), current=cur,
                           current_times=times,
                           usv_speed=float(scene.usv_speed), movers=scene.movers)
