"""Ocean-model currents on a chart: read a NetCDF forecast, plan in longitude/latitude or metres.

:func:`jaxabc.io.read_currents` opens a file (HYCOM, Copernicus Marine, a regional model on a
projected grid) and returns a :class:`Chart`. A chart holds the velocities in m/s, the file's
land/no-data mask and the geometry; :meth:`Chart.scene` turns it into a :class:`jaxabc.Scene`
for a start and goal given in the chart's own coordinates, and :meth:`Chart.to_geo` converts
a planned path back.

Conventions:

* Arrays are ``[row, col]`` with row 0 at the north, like ``Scene.grid`` (files with latitude
  ascending are flipped). ``chart.land[row, col]`` is True for land or no data (NaN, the fill
  value, or an implausible speed above 100 m/s in either component at any time step read).
* Coordinates: ``chart.kind == "lonlat"`` (degrees east, degrees north) or ``"xy"``
  (projected metres; ``km`` coordinates are converted).
* Scene units: a scene built from a chart has square cells of ``chart.cell_size(refine)``
  metres, and its time unit is one hour (:data:`TIME_UNIT` seconds): ``usv_speed`` and the
  currents are in cells per hour, ``result.travel_time`` in hours (``chart.seconds`` converts).

Geodesy (``kind == "lonlat"``): an equirectangular projection at the chart's middle latitude
``lat0``, with the WGS84 meridional and prime-vertical radii of curvature at ``lat0``. East-west
distances at latitude ``lat`` are scaled by ``cos(lat) / cos(lat0)``; ``chart.scale_error`` is
the largest ``|cos(lat) / cos(lat0) - 1|`` over the chart's extent, a bound on the relative
error of any length or travel time computed in the scene (about ``tan(lat0) * half the
latitude span in radians``: 0.7 % for a 2 degree chart at 22 N). North-south distances use the
meridional radius at ``lat0`` (its change over a few degrees is below 0.1 %). Charts many
degrees tall, or near the poles, need a projected grid instead.
"""

from __future__ import annotations

import math
import re
from typing import NamedTuple

import numpy as np

#: Seconds per scene time unit for scenes built from a chart (one hour).
TIME_UNIT = 3600.0
# WGS84 ellipsoid.
_A = 6378137.0
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)
# Speeds above this (m/s) are unmasked fill values, not water.
_MAX_SPEED = 100.0

EAST_NAMES = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity",
              "x_sea_water_velocity", "sea_water_x_velocity", "surface_sea_water_x_velocity",
              "surface_geostrophic_eastward_sea_water_velocity")
NORTH_NAMES = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity",
               "y_sea_water_velocity", "sea_water_y_velocity", "surface_sea_water_y_velocity",
               "surface_geostrophic_northward_sea_water_velocity")
VAR_NAMES = (("water_u", "water_v"), ("uo", "vo"), ("u", "v"), ("U", "V"), ("uo_sfc", "vo_sfc"),
             ("ugos", "vgos"), ("u_surface", "v_surface"))
_TIME_FACTORS = {"second": 1.0, "sec": 1.0, "s": 1.0, "minute": 60.0, "min": 60.0,
                 "hour": 3600.0, "hr": 3600.0, "h": 3600.0, "day": 86400.0, "d": 86400.0}


def _radii(lat0: float) -> tuple[float, float]:
    """WGS84 metres per radian north (meridional) and east (parallel) at latitude ``lat0``."""
    s = math.sin(math.radians(lat0))
    w = math.sqrt(1 - _E2 * s * s)
    m = _A * (1 - _E2) / w ** 3
    n = _A / w
    return m, n * math.cos(math.radians(lat0))


class _Grid(NamedTuple):
    h: int  # scene rows
    w: int  # scene columns
    size: float  # metres per scene cell


def _fill_dry(cur, wet):
    """``cur (T, h, w, 2)`` with each cell that no water data reaches (``~wet``) but a
    neighbour's does given the mean of those neighbours (8-connected), and 0 beyond.

    Inside the scene the current is bilinear between cell centres, so a dry cell's value
    weighs on the water up to a cell away. Left at 0 it slowed the current along a coast
    (by 0.075 m/s of 0.27 within half a cell of land on a generated chart; 2.2 % of a
    coast-hugging route's travel time against bilinear interpolation between water cells
    alone, ``tests/reference.py``'s ``chart_time``)."""
    pad_c = np.pad(cur, ((0, 0), (1, 1), (1, 1), (0, 0)))
    pad_w = np.pad(wet, 1).astype(cur.dtype)
    h, w = wet.shape
    num = np.zeros_like(cur)
    cnt = np.zeros(wet.shape, cur.dtype)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                ww = pad_w[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                num += ww[None, ..., None] * pad_c[:, 1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                cnt += ww
    fill = np.where(cnt[None, ..., None] > 0, num / np.maximum(cnt, 1)[None, ..., None], 0.0)
    return np.where(wet[None, ..., None], cur, fill)


class Chart:
    """Currents on a regular grid, with their land mask and geometry (see the module docstring).

    Build one with :func:`jaxabc.io.read_currents` or directly from arrays.

    Attributes:
      u, v: ``(T, H, W)`` float32 east / north (or grid x / y) velocity, m/s, NaN on land.
      land: ``(H, W)`` bool, True = land or no data, row 0 at the north.
      kind: ``"lonlat"`` or ``"xy"``.
      x: ``(W,)`` longitudes (degrees east) or projected x (metres) of the cell centres, west
        to east.
      y: ``(H,)`` latitudes or projected y of the cell centres, north to south (row order).
      dx, dy: cell size in metres east-west and north-south (at ``lat0`` for ``"lonlat"``).
      lat0: reference latitude of the equirectangular projection (``None`` for ``"xy"``).
      scale_error: bound on the relative length error of the projection (0 for ``"xy"``).
      times: ``(T,)`` the time coordinate as read: ``datetime64`` when decodable, else raw
        numbers (``time_units`` says what they are), or ``None`` when the file has no time.
      t_seconds: ``(T,)`` float64 seconds since the first time step read.
      depth: the depth coordinate of the level read, or ``None``.
      names: ``(u_name, v_name)`` of the variables read.
    """

    def __init__(self, u, v, x, y, *, kind="lonlat", land=None, times=None, t_seconds=None,
                 time_units=None, depth=None, names=("u", "v")):
        u = np.asarray(u, np.float32)
        v = np.asarray(v, np.float32)
        if u.ndim == 2:
            u, v = u[None], v[None]
        if u.ndim != 3 or u.shape != v.shape:
            raise ValueError(f"u, v: expected (T, H, W) or (H, W) arrays of one shape, got "
                             f"{u.shape} and {v.shape}")
        if kind not in ("lonlat", "xy"):
            raise ValueError(f"kind: 'lonlat' or 'xy', got {kind!r}")
        t, h, w = u.shape
        x = np.asarray(x, np.float64).reshape(-1)
        y = np.asarray(y, np.float64).reshape(-1)
        if x.shape != (w,) or y.shape != (h,):
            raise ValueError(f"x, y: expected {w} and {h} coordinates, got {x.size} and {y.size}")
        if w > 1 and x[1] < x[0]:
            x, u, v = x[::-1], u[..., ::-1], v[..., ::-1]
            land = None if land is None else np.asarray(land)[:, ::-1]
        if h > 1 and y[1] > y[0]:  # row 0 must be the north
            y, u, v = y[::-1], u[:, ::-1], v[:, ::-1]
            land = None if land is None else np.asarray(land)[::-1]
        bad = ~(np.isfinite(u) & np.isfinite(v)) | (np.abs(u) > _MAX_SPEED) \
            | (np.abs(v) > _MAX_SPEED)
        mask = np.any(bad, 0)
        if land is not None:
            land = np.asarray(land, bool)
            if land.shape != (h, w):
                raise ValueError(f"land: expected shape {(h, w)}, got {land.shape}")
            mask = mask | land
        if mask.all():
            raise ValueError(f"land: every cell of the chart ({h} x {w}) is land or no data; "
                             "the file holds no water to plan in (check the depth level, the "
                             "region or the fill value)")
        self.kind = kind
        self.x, self.y = x, y
        self.land = mask
        self.u = np.where(mask, np.nan, u).astype(np.float32)
        self.v = np.where(mask, np.nan, v).astype(np.float32)
        self.ddeg_x = _spacing(x, "x")
        self.ddeg_y = _spacing(y, "y")
        if kind == "lonlat":
            if np.any(np.abs(y) > 90):
                raise ValueError("y: latitudes must lie in [-90, 90]")
            lat_n = y[0] + self.ddeg_y / 2
            lat_s = y[-1] - self.ddeg_y / 2
            self.lat0 = float((lat_n + lat_s) / 2)
            if abs(self.lat0) > 80:
                raise ValueError(f"y: the chart's middle latitude {self.lat0:.1f} is too close "
                                 "to a pole for the equirectangular projection; use a "
                                 "projected grid")
            my, mx = _radii(self.lat0)
            self.dx = mx * math.radians(self.ddeg_x)
            self.dy = my * math.radians(self.ddeg_y)
            c0 = math.cos(math.radians(self.lat0))
            far = max(abs(lat_n - self.lat0), abs(lat_s - self.lat0))
            self.scale_error = float(max(abs(math.cos(math.radians(self.lat0 + s * far)) / c0
                                             - 1) for s in (-1, 1)))
        else:
            self.lat0 = None
            self.dx, self.dy = float(self.ddeg_x), float(self.ddeg_y)
            self.scale_error = 0.0
        self.times = times
        ts = np.zeros(t) if t_seconds is None else np.asarray(t_seconds, np.float64)
        if ts.shape != (t,):
            raise ValueError(f"t_seconds: expected {t} times, got shape {ts.shape}")
        if t > 1 and not np.all(np.diff(ts) > 0):
            raise ValueError("t_seconds: time steps must be strictly increasing")
        self.t_seconds = ts
        self.time_units = time_units
        self.depth = depth
        self.names = tuple(names)
        self._refine = 1

    # --- geometry -------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the data grid."""
        return self.land.shape

    def __repr__(self):
        h, w = self.shape
        unit = "deg" if self.kind == "lonlat" else "m"
        return (f"Chart({self.kind}, {h}x{w} cells of {self.dx:.0f} x {self.dy:.0f} m, "
                f"{len(self.t_seconds)} time step(s), land {self.land.mean():.0%}, "
                f"x {self.x[0]:g}..{self.x[-1]:g} {unit}, y {self.y[-1]:g}..{self.y[0]:g} "
                f"{unit})")

    def _grid(self, refine: int) -> _Grid:
        h, w = self.shape
        size = min(self.dx, self.dy) / refine
        return _Grid(int(math.ceil(h * self.dy / size - 1e-6)),
                     int(math.ceil(w * self.dx / size - 1e-6)), size)

    def cell_size(self, refine: int = 1) -> float:
        """Metres per (square) scene cell for ``refine`` cells per data cell along the data
        cell's shorter side.

        Examples:
          >>> import numpy as np
          >>> c = Chart(np.zeros((2, 3)), np.zeros((2, 3)), [0, 1000, 2000], [1000, 0], kind="xy")
          >>> c.cell_size(), c.cell_size(4)
          (1000.0, 250.0)
        """
        return self._grid(_check_refine(refine)).size

    def _metres(self, pts):
        """Chart coordinates ``(..., 2)`` -> metres east / north of the chart's south-west
        corner."""
        p = np.asarray(pts, np.float64)
        x, y = p[..., 0], p[..., 1]
        if self.kind == "lonlat":
            x = self._wrap(x)
            return np.stack([(x - (self.x[0] - self.ddeg_x / 2)) / self.ddeg_x * self.dx,
                             (y - (self.y[-1] - self.ddeg_y / 2)) / self.ddeg_y * self.dy], -1)
        return np.stack([x - (self.x[0] - self.dx / 2), y - (self.y[-1] - self.dy / 2)], -1)

    def _wrap(self, lon):
        """Brings longitudes into the chart's convention (-180..180 or 0..360)."""
        mid = (self.x[0] + self.x[-1]) / 2
        return lon - 360.0 * np.round((lon - mid) / 360.0)

    def _unmetres(self, m):
        m = np.asarray(m, np.float64)
        if self.kind == "lonlat":
            return np.stack([self.x[0] - self.ddeg_x / 2 + m[..., 0] / self.dx * self.ddeg_x,
                             self.y[-1] - self.ddeg_y / 2 + m[..., 1] / self.dy * self.ddeg_y],
                            -1)
        return np.stack([self.x[0] - self.dx / 2 + m[..., 0],
                         self.y[-1] - self.dy / 2 + m[..., 1]], -1)

    def from_geo(self, points, *, refine: int | None = None) -> np.ndarray:
        """Chart coordinates (lon/lat degrees or x/y metres) -> scene coordinates (cells).

        Args:
          points: ``(..., 2)`` ``(lon, lat)`` or ``(x, y)``.
          refine: the scene's ``refine``; default the one of the last :meth:`scene` built from
            this chart (1 before any).

        Returns:
          ``(..., 2)`` float64 scene ``(x, y)``.

        Examples:
          >>> import numpy as np
          >>> c = Chart(np.zeros((2, 3)), np.zeros((2, 3)), [0, 1000, 2000], [1000, 0], kind="xy")
          >>> c.from_geo([1000.0, 0.0]).tolist()
          [1.5, 0.5]
        """
        g = self._grid(self._refine if refine is None else _check_refine(refine))
        return self._metres(points) / g.size

    def to_geo(self, points, *, refine: int | None = None) -> np.ndarray:
        """Scene coordinates (cells) -> chart coordinates; the inverse of :meth:`from_geo`.

        Examples:
          >>> import numpy as np
          >>> c = Chart(np.zeros((2, 3)), np.zeros((2, 3)), [0, 1000, 2000], [1000, 0], kind="xy")
          >>> c.to_geo([[1.5, 0.5]]).tolist()
          [[1000.0, 0.0]]
        """
        g = self._grid(self._refine if refine is None else _check_refine(refine))
        return self._unmetres(np.asarray(points, np.float64) * g.size)

    @staticmethod
    def seconds(t):
        """A scene time (``result.travel_time``, in hours for chart scenes) in seconds.

        Examples:
          >>> Chart.seconds(1.5)
          5400.0
        """
        return np.asarray(t, np.float64) * TIME_UNIT if np.ndim(t) else float(t) * TIME_UNIT

    def cell_of(self, points):
        """Data ``(row, col)`` of chart points ``(..., 2)``; ``-1`` where outside the chart."""
        m = self._metres(points)
        h, w = self.shape
        col = np.floor(m[..., 0] / self.dx).astype(np.int64)
        row = h - 1 - np.floor(m[..., 1] / self.dy).astype(np.int64)
        out = (col < 0) | (col >= w) | (row < 0) | (row >= h)
        return np.where(out, -1, row), np.where(out, -1, col)

    def on_land(self, points) -> np.ndarray:
        """True where chart points ``(..., 2)`` lie in a land/no-data cell or outside."""
        r, c = self.cell_of(points)
        return np.where(r < 0, True, self.land[np.maximum(r, 0), np.maximum(c, 0)])

    # --- currents -------------------------------------------------------------------------

    def _departure_seconds(self, departure) -> float:
        if departure is None:
            return 0.0
        if isinstance(departure, (str, np.datetime64)) or hasattr(departure, "isoformat"):
            if self.times is None or not np.issubdtype(np.asarray(self.times).dtype,
                                                       np.datetime64):
                raise ValueError("departure: this chart's times are not calendar dates; give "
                                 "the departure as seconds after the first time step")
            d = np.datetime64(departure, "ns")
            return float((d - np.asarray(self.times, "datetime64[ns]")[0])
                         / np.timedelta64(1, "s"))
        try:
            s = float(departure)
        except (TypeError, ValueError) as e:
            raise ValueError(f"departure: expected seconds after the first time step or a "
                             f"date, got {departure!r}") from e
        if not math.isfinite(s):
            raise ValueError(f"departure: must be finite, got {departure!r}")
        return s

    def speed_at(self, step: int = 0) -> np.ndarray:
        """``(H, W)`` current speed in m/s at time step ``step`` (NaN on land)."""
        return np.hypot(self.u[step], self.v[step])

    def _resample(self, g: _Grid):
        """Scene grid (blocked where any overlapped data cell is land or outside the chart)
        and the current ``(T, h, w, 2)`` in m/s at scene cell centres (a centre that no water
        data reaches, on land, takes the mean of its water neighbours: :func:`_fill_dry`)."""
        h, w = self.shape
        eps = 1e-6
        # Data cells overlapped by each scene column / row (data rows counted from the south).
        c_lo = np.arange(g.w) * g.size / self.dx
        c_hi = (np.arange(g.w) + 1) * g.size / self.dx
        j0 = np.floor(c_lo + eps).astype(int)
        j1 = np.ceil(c_hi - eps).astype(int)  # exclusive
        r_lo = (g.h - 1 - np.arange(g.h)) * g.size / self.dy
        r_hi = (g.h - np.arange(g.h)) * g.size / self.dy
        i0 = np.floor(r_lo + eps).astype(int)
        i1 = np.ceil(r_hi - eps).astype(int)
        # Land counted from the south, padded with "no data" beyond the chart.
        south = self.land[::-1].astype(np.int64)
        pad = np.ones((h + g.h + 2, w + g.w + 2), np.int64)
        pad[:h, :w] = south
        csum = np.zeros((pad.shape[0] + 1, pad.shape[1] + 1), np.int64)
        csum[1:, 1:] = pad.cumsum(0).cumsum(1)
        a0, a1 = i0[:, None], i1[:, None]
        b0, b1 = j0[None, :], j1[None, :]
        count = csum[a1, b1] - csum[a0, b1] - csum[a1, b0] + csum[a0, b0]
        blocked = count > 0
        # Water-weighted bilinear interpolation between data cell centres.
        xc = (np.arange(g.w) + 0.5) * g.size / self.dx - 0.5
        yc = (g.h - np.arange(g.h) - 0.5) * g.size / self.dy - 0.5  # south-based data row
        gx = np.clip(xc, 0, w - 1)
        gy = np.clip(yc, 0, h - 1)
        x0 = np.clip(np.floor(gx).astype(int), 0, max(w - 2, 0))
        y0 = np.clip(np.floor(gy).astype(int), 0, max(h - 2, 0))
        x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
        fx, fy = (gx - x0)[None, :], (gy - y0)[:, None]
        water = (~self.land[::-1]).astype(np.float64)
        uv = np.stack([np.nan_to_num(self.u[:, ::-1]), np.nan_to_num(self.v[:, ::-1])], -1)
        num = 0.0
        den = 0.0
        for yy, wy in ((y0, 1 - fy), (y1, fy)):
            for xx, wx in ((x0, 1 - fx), (x1, fx)):
                wgt = wy * wx * water[yy[:, None], xx[None, :]]
                num = num + wgt[None, ..., None] * uv[:, yy[:, None], xx[None, :]]
                den = den + wgt
        wet = den > 0
        cur = np.where(wet[None, ..., None], num / np.maximum(den, 1e-300)[None, ..., None],
                       0.0)
        return blocked, _fill_dry(cur, wet)

    def scene(self, start, goal, *, usv_speed: float, margin: float | None = None,
              refine: int = 1, departure=None):
        """A :class:`jaxabc.Scene` for a route between two points of the chart.

        Land and no-data cells are blocked (a scene cell is blocked when it overlaps any of
        them, so a feasible path never enters one), and the current is resampled to the scene
        cells (bilinear between water cells) in cells per hour.

        Args:
          start, goal: ``(lon, lat)`` degrees or ``(x, y)`` metres, in the chart's coordinates.
          usv_speed: the vehicle's through-water speed, m/s.
          margin: clearance from land in metres; default 0.1 scene cell. At most 1.5 scene
            cells (use a smaller ``refine`` for wider margins).
          refine: scene cells per data cell along its shorter side (``refine=4`` lets routes
            use channels narrower than a data cell; land stays blocked).
          departure: when the vehicle leaves: seconds after the chart's first time step, or a
            date (``"2020-11-17T12:00"``) for charts with calendar times; default the first
            step. Charts with several time steps give a scene whose current changes with time.

        Returns:
          A :class:`jaxabc.Scene` in cells and hours; ``to_geo``/``seconds`` convert results.

        Raises:
          ValueError: a point outside the chart or on land, a vehicle slower than the current
            everywhere near the start, a departure outside the chart's times, a bad margin.

        Examples:
          >>> import numpy as np
          >>> u = np.full((4, 6), 0.2); u[0, :2] = np.nan  # y ascending: row 0 is the south
          >>> c = Chart(u, np.zeros((4, 6)), np.arange(6) * 1e3, np.arange(4) * 1e3, kind="xy")
          >>> s = c.scene((2000.0, 0.0), (5000.0, 3000.0), usv_speed=1.0)
          >>> s.shape, bool(s.grid[3, 0]), round(float(s.usv_speed), 3)
          ((4, 6), True, 3.6)
        """
        from jaxabc.scene import DEFAULT_MARGIN, Scene

        refine = _check_refine(refine)
        try:
            speed = float(usv_speed)
        except (TypeError, ValueError) as e:
            raise ValueError(f"usv_speed: expected a number of m/s, got {usv_speed!r}") from e
        if not math.isfinite(speed) or speed <= 0:
            raise ValueError(f"usv_speed: must be finite and > 0 m/s, got {usv_speed!r}")
        g = self._grid(refine)
        if margin is None:
            m_cells = DEFAULT_MARGIN
        else:
            try:
                m_m = float(margin)
            except (TypeError, ValueError) as e:
                raise ValueError(f"margin: expected metres, got {margin!r}") from e
            if not math.isfinite(m_m) or m_m < 0:
                raise ValueError(f"margin: must be finite and >= 0 metres, got {margin!r}")
            m_cells = m_m / g.size
            if m_cells >= 1.5:
                raise ValueError(
                    f"margin: {m_m:g} m is {m_cells:.2f} scene cells of {g.size:.0f} m; at "
                    f"most 1.5 cells are supported: lower refine (now {refine}) or the margin")
        pts = {}
        unit = "deg" if self.kind == "lonlat" else "m"
        for name, p in (("start", start), ("goal", goal)):
            a = np.asarray(p, np.float64)
            if a.shape != (2,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: expected a finite point (x, y) in the chart's "
                                 f"coordinates, got {p!r}")
            r, c = self.cell_of(a)
            if r < 0:
                x0, x1 = self.x[0] - self.ddeg_x / 2, self.x[-1] + self.ddeg_x / 2
                y0, y1 = self.y[-1] - self.ddeg_y / 2, self.y[0] + self.ddeg_y / 2
                raise ValueError(f"{name}: ({a[0]:g}, {a[1]:g}) is outside the chart "
                                 f"x {x0:g}..{x1:g}, y {y0:g}..{y1:g} {unit}")
            if self.land[r, c]:
                raise ValueError(f"{name}: ({a[0]:g}, {a[1]:g}) is on land or in a no-data "
                                 f"cell (row {int(r)}, col {int(c)}) of the chart; choose a "
                                 "point in water")
            pts[name] = self._metres(a) / g.size
        blocked, cur = self._resample(g)
        dep = self._departure_seconds(departure)
        ts = self.t_seconds
        if len(ts) > 1 and not ts[0] <= dep <= ts[-1]:
            raise ValueError(f"departure: {dep:g} s after the first step is outside the chart's "
                             f"times 0..{ts[-1]:g} s")
        # Speed near the start, at the departure's time step, over the water cells around it.
        k = int(np.clip(np.searchsorted(ts, dep, "right") - 1, 0, len(ts) - 1))
        r, c = self.cell_of(np.asarray(start, np.float64))
        sp = self.speed_at(k)[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2]
        slowest = float(np.nanmin(sp))
        if slowest >= speed:
            raise ValueError(
                f"usv_speed: {speed:g} m/s is not faster than the current anywhere near the "
                f"start (at least {slowest:.3g} m/s in the cells around it); the vehicle "
                "cannot hold a course there")
        scale = TIME_UNIT / g.size  # m/s -> cells per hour
        cur = (cur * scale).astype(np.float32)
        if len(ts) > 1:
            current, times = cur, ((ts - dep) / TIME_UNIT).astype(np.float32)
        else:
            current, times = cur[0], None
        try:
            scene = Scene.from_grid(blocked, pts["start"], pts["goal"], margin=m_cells,
                                    current=current, current_times=times,
                                    usv_speed=speed * scale)
        except ValueError as e:
            if not str(e).startswith(("start", "goal")):
                raise
            raise ValueError(
                f"{e} [in scene cells of {g.size:.0f} m: the point is in a water cell of the "
                "chart, but too close to land or no data for the scene (a scene cell is "
                "blocked when it overlaps any land cell); move it away from the coast, lower "
                "the margin or use a larger refine]") from None
        self._refine = refine
        return scene


def _check_refine(refine) -> int:
    if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 1:
        raise ValueError(f"refine: expected an integer >= 1, got {refine!r}")
    return int(refine)


def _spacing(c, name) -> float:
    if c.size == 1:
        raise ValueError(f"{name}: the chart needs at least 2 cells along each axis")
    d = np.abs(np.diff(c))
    if not np.all(np.isfinite(c)) or d.min() <= 0:
        raise ValueError(f"{name}: coordinates must be finite and strictly monotonic")
    # Coordinates stored as float32 wobble by ~0.2 %; a real stretch is much larger.
    if d.max() - d.min() > 0.02 * d.mean():
        raise ValueError(f"{name}: coordinates are not evenly spaced (steps {d.min():g} to "
                         f"{d.max():g}); only regular grids are supported")
    return float(abs(c[-1] - c[0]) / (c.size - 1))


# --- reading files (xarray, imported lazily) --------------------------------------------------


def _find_pair(ds):
    by_std = {}
    for name, var in ds.data_vars.items():
        sn = var.attrs.get("standard_name")
        if sn:
            by_std.setdefault(sn, name)
    for e, n in zip(EAST_NAMES, NORTH_NAMES, strict=True):
        if e in by_std and n in by_std:
            return by_std[e], by_std[n]
    for e, n in VAR_NAMES:
        if e in ds.data_vars and n in ds.data_vars:
            return e, n
    have = ", ".join(f"{k} ({v.attrs['standard_name']})" if "standard_name" in v.attrs else k
                     for k, v in ds.data_vars.items()) or "none"
    raise ValueError(
        "source: no velocity variables found: looked for CF standard_name "
        f"{EAST_NAMES[0]}/{NORTH_NAMES[0]} (or the surface_, x_/y_ forms) and the names "
        f"{', '.join('/'.join(p) for p in VAR_NAMES)}; the file has: {have}. Pass "
        "variables=(u_name, v_name)")


def _axis_kind(ds, dim):
    """'x', 'y', 'lon', 'lat', 't', 'z' or None for a dimension of the velocity variable."""
    var = ds[dim] if dim in ds.variables else None
    attrs = {} if var is None else var.attrs
    sn = str(attrs.get("standard_name", "")).lower()
    units = str(attrs.get("units", "")).lower()
    axis = str(attrs.get("axis", "")).upper()
    low = dim.lower()
    if sn == "longitude" or units.startswith("degree") and ("east" in units or units.endswith(
            "_e")) or low in ("lon", "longitude", "nav_lon"):
        return "lon"
    if sn == "latitude" or units.startswith("degree") and ("north" in units or units.endswith(
            "_n")) or low in ("lat", "latitude", "nav_lat"):
        return "lat"
    if sn == "projection_x_coordinate" or low in ("x", "xc", "x_m"):
        return "x"
    if sn == "projection_y_coordinate" or low in ("y", "yc", "y_m"):
        return "y"
    if sn == "time" or axis == "T" or low in ("time", "t", "ocean_time", "time_counter"):
        return "t"
    if axis == "Z" or sn in ("depth", "height", "altitude") or low in (
            "depth", "lev", "level", "z", "deptht", "depthu", "s_rho", "zlev"):
        return "z"
    if axis == "X":
        return "x"
    if axis == "Y":
        return "y"
    return None


def _metres_factor(ds, dim) -> float:
    units = str(ds[dim].attrs.get("units", "m")).strip().lower() if dim in ds.variables else "m"
    if units in ("km", "kilometre", "kilometer", "kilometres", "kilometers"):
        return 1000.0
    if units in ("m", "meter", "metre", "meters", "metres", ""):
        return 1.0
    raise ValueError(f"{dim}: projected coordinate units {units!r} are not metres or km")


def _time_seconds(ds, tname, raw):
    """Seconds since the first step and the calendar times (or raw numbers) of ``raw``."""
    var = ds[tname]
    if np.issubdtype(raw.dtype, np.datetime64):
        t = raw.astype("datetime64[ns]")
        return (t - t[0]) / np.timedelta64(1, "s"), t, None
    if np.issubdtype(raw.dtype, np.timedelta64):
        return (raw - raw[0]) / np.timedelta64(1, "s"), None, None
    units = str(var.attrs.get("units", var.encoding.get("units", "")))
    vals = np.asarray(raw, np.float64)
    m = re.match(r"\s*([a-zA-Z]+)\s+since\s+(.*)", units)
    factor = None
    if m:
        word = m.group(1).lower().rstrip("s") if m.group(1).lower() not in ("s",) else "s"
        factor = _TIME_FACTORS.get(word)
    if factor is None:
        if vals.size > 1:
            raise ValueError(f"{tname}: time units {units!r} are not '<unit> since <origin>'; "
                             "cannot tell the time between steps")
        return np.zeros(vals.size), vals, units
    secs = (vals - vals[0]) * factor
    # Try to decode the calendar time (undecodable origins such as 'analysis' stay raw).
    try:
        import xarray as xr

        dec = xr.decode_cf(var.to_dataset(name="_t"))["_t"].values
        if np.issubdtype(dec.dtype, np.datetime64):
            return secs, np.atleast_1d(dec), None
    except Exception:  # noqa: BLE001 - undecodable times keep their raw values
        pass
    return secs, vals, units


def _open(source):
    import xarray as xr

    if isinstance(source, xr.Dataset):
        return source, None
    try:
        return xr.open_dataset(source), None
    except ValueError as e:
        if "decode" not in str(e) and "time" not in str(e):
            raise
        # Undecodable time units (HYCOM GLBy's 'hours since analysis'): read raw, decode the
        # time coordinate alone below if it can be.
        return xr.open_dataset(source, decode_times=False), e


def read_currents(source, *, time=0, depth=0, variables=None) -> Chart:
    """Reads ocean currents from a NetCDF file or an ``xarray.Dataset`` (see
    :func:`jaxabc.io.read_currents`, the public entry point)."""
    try:
        import xarray  # noqa: F401
    except ImportError as e:
        raise ImportError("read_currents needs xarray and a NetCDF engine: "
                          "pip install 'jaxabc[ocean]'") from e
    ds, _ = _open(source)
    if variables is None:
        un, vn = _find_pair(ds)
    else:
        un, vn = variables
        for n in (un, vn):
            if n not in ds.variables:
                raise ValueError(f"variables: {n!r} is not in the file; it has "
                                 f"{', '.join(ds.data_vars)}")
    u, v = ds[un], ds[vn]
    if u.dims != v.dims:
        raise ValueError(f"source: {un} {u.dims} and {vn} {v.dims} are on different grids "
                         "(staggered); interpolate them to one grid first")
    kinds = {d: _axis_kind(ds, d) for d in u.dims}
    hor = [d for d in u.dims if kinds[d] in ("lon", "lat", "x", "y")]
    if len(hor) != 2:
        raise ValueError(f"source: cannot tell the horizontal axes of {un} {u.dims} (found "
                         f"{hor}); give them CF standard_name/axis attributes")
    ydim, xdim = hor
    if kinds[xdim] in ("lat", "y") and kinds[ydim] in ("lon", "x"):
        ydim, xdim = xdim, ydim
    lonlat = kinds[xdim] == "lon"
    if xdim not in ds.variables or ydim not in ds.variables:
        raise ValueError(f"source: {un} has no coordinate values for {xdim}/{ydim}")
    sel = {}
    tdim = next((d for d in u.dims if kinds[d] == "t"), None)
    zdim = next((d for d in u.dims if kinds[d] == "z"), None)
    others = [d for d in u.dims if d not in (xdim, ydim, tdim, zdim)]
    for d in others:
        if u.sizes[d] != 1:
            raise ValueError(f"source: {un} has an extra axis {d!r} of size {u.sizes[d]}")
        sel[d] = 0
    depth_val = None
    if zdim is not None:
        if isinstance(depth, bool) or not isinstance(depth, (int, np.integer)):
            raise ValueError(f"depth: expected a level index, got {depth!r}")
        if not -u.sizes[zdim] <= depth < u.sizes[zdim]:
            raise ValueError(f"depth: index {depth} out of range; {zdim} has {u.sizes[zdim]} "
                             "levels")
        sel[zdim] = int(depth)
        if zdim in ds.variables:
            depth_val = float(ds[zdim].values[int(depth)])
    if tdim is not None:
        n = u.sizes[tdim]
        if time is None:
            tsel = slice(None)
        elif isinstance(time, slice):
            tsel = time
        elif isinstance(time, (int, np.integer)) and not isinstance(time, bool):
            if not -n <= time < n:
                raise ValueError(f"time: index {time} out of range; the file has {n} time "
                                 "step(s)")
            tsel = slice(int(time) % n, int(time) % n + 1)
        else:
            raise ValueError(f"time: expected an index, a slice or None (all steps), got "
                             f"{time!r}")
        sel[tdim] = tsel
    elif time not in (0, None) and not isinstance(time, slice):
        raise ValueError(f"time: {un} has no time axis; leave time=0")
    u = u.isel(sel)
    v = v.isel(sel)
    order = ([tdim] if tdim is not None else []) + [ydim, xdim]
    uu = np.asarray(u.transpose(*order).values, np.float64)
    vv = np.asarray(v.transpose(*order).values, np.float64)
    if tdim is None:
        uu, vv = uu[None], vv[None]
    if uu.shape[0] == 0:
        raise ValueError(f"time: the selection {time!r} holds no time steps")
    times = t_seconds = tunits = None
    if tdim is not None and tdim in ds.variables:
        raw = np.atleast_1d(ds[tdim].isel({tdim: sel[tdim]}).values)
        t_seconds, times, tunits = _time_seconds(ds, tdim, raw)
    xs = np.asarray(ds[xdim].values, np.float64)
    ys = np.asarray(ds[ydim].values, np.float64)
    if not lonlat:
        xs = xs * _metres_factor(ds, xdim)
        ys = ys * _metres_factor(ds, ydim)
    land = _mask_variable(ds, ydim, xdim)
    return Chart(uu, vv, xs, ys, kind="lonlat" if lonlat else "xy", land=land, times=times,
                 t_seconds=t_seconds, time_units=tunits, depth=depth_val, names=(un, vn))


def _mask_variable(ds, ydim, xdim):
    """A land mask variable on the same grid, if the file has one (True = land)."""
    for name, var in ds.data_vars.items():
        if set(var.dims) != {ydim, xdim}:
            continue
        sn = str(var.attrs.get("standard_name", ""))
        if sn == "land_binary_mask" or name in ("land", "landmask", "land_mask"):
            return np.asarray(var.transpose(ydim, xdim).values) > 0.5
        if sn == "sea_binary_mask" or name in ("mask", "mask_rho", "seamask", "sea_mask"):
            return ~(np.asarray(var.transpose(ydim, xdim).values) > 0.5)
    return None
