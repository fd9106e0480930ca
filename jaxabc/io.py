"""Readers: the MovingAI grid path-finding benchmark (``.map`` and ``.scen`` files) and ocean
currents (NetCDF, :func:`read_currents`).

Pure Python and numpy; nothing here needs JAX. :func:`read_currents` needs the optional
``ocean`` extra (xarray with h5netcdf/scipy), imported only when it is called. The MovingAI format
(https://movingai.com/benchmarks/formats.html):

* ``.map``: four header lines ``type octile``, ``height H``, ``width W``, ``map``, then ``H``
  rows of ``W`` characters, row 0 at the top. ``.``, ``G`` and ``S`` (swamp) are passable;
  ``@``, ``O``, ``T`` and ``W`` (water) are blocked.
* ``.scen``: a ``version 1`` line, then one scenario per line, tab-separated:
  ``bucket map width height start_x start_y goal_x goal_y optimal_length``, with ``x`` the
  column and ``y`` the row, 0-based from the top-left, and ``optimal_length`` the 8-connected
  shortest path (diagonals cost ``sqrt(2)``, no corner cutting).

This module converts to the library's conventions: ``grid[row, col]`` with True = blocked, and
world coordinates ``x`` east, ``y`` north in cell units, so cell ``(r, c)`` has its centre at
``(c + 0.5, H - r - 0.5)``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["PASSABLE", "BLOCKED", "Scenario", "read_currents", "read_map", "read_scen"]

#: Map characters that are free (passable) cells.
PASSABLE = frozenset(".GS")
#: Map characters that are blocked cells.
BLOCKED = frozenset("@OTW")

_SCEN_FIELDS = ("bucket", "map", "width", "height", "start_x", "start_y", "goal_x", "goal_y",
                "optimal_length")


class Scenario(NamedTuple):
    """One MovingAI scenario, in both MovingAI cells and the library's world coordinates.

    Attributes:
      bucket: the scenario's difficulty bucket (roughly ``optimal_length // 4``).
      map_name: the map file named by the scenario (as written, e.g. ``"arena.map"``).
      width: map width ``W`` in cells, as given in the ``.scen`` file.
      height: map height ``H`` in cells, as given in the ``.scen`` file.
      start: world ``(x, y)`` of the start cell's centre, ``(col + 0.5, H - row - 0.5)``.
      goal: world ``(x, y)`` of the goal cell's centre.
      start_cell: ``(row, col)`` of the start cell (``grid[row, col]``).
      goal_cell: ``(row, col)`` of the goal cell.
      optimal_length: the 8-connected optimum given by the file (diagonal ``sqrt(2)``, no
        corner cutting).
    """

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[float, float]
    goal: tuple[float, float]
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    optimal_length: float


def _lines(path) -> tuple[str, list[str]]:
    """The file's name for messages and its lines without line endings (``\\r`` stripped)."""
    p = Path(os.fspath(path))
    try:
        # utf-8-sig: a byte-order mark that some editors write is not part of line 1.
        text = p.read_text(encoding="utf-8-sig", errors="strict")
    except UnicodeDecodeError as e:
        raise ValueError(f"{p}: not a text file ({e})") from e
    return str(p), [line.rstrip("\r") for line in text.split("\n")]


def _header_int(name: str, where: str, line: str, key: str) -> int:
    parts = line.split()
    if len(parts) != 2 or parts[0].lower() != key:
        raise ValueError(f"{where}: expected '{key} <integer>' in the header, got {line!r}")
    try:
        v = int(parts[1])
    except ValueError:
        raise ValueError(f"{where}: {key} must be an integer, got {parts[1]!r}") from None
    if v < 1:
        raise ValueError(f"{where}: {key} must be at least 1, got {v}")
    return v


def read_map(path) -> np.ndarray:
    """Reads a MovingAI ``.map`` file into an occupancy grid.

    Args:
      path: the ``.map`` file (``str`` or path-like).

    Returns:
      ``(H, W)`` numpy bool array indexed ``grid[row, col]``, True = blocked, row 0 at the top
      (the file's first map row). ``.``, ``G`` and ``S`` are free; ``@``, ``O``, ``T`` and
      ``W`` are blocked. A UTF-8 byte-order mark is ignored, and a file that starts with
      the ``height`` (or ``width``) line, without ``type octile``, is read as an octile map.

    Raises:
      ValueError: naming the file and line for a missing or garbled header, a height or width
        that is not a positive integer, the wrong number of rows, a row of the wrong length or
        an unknown map character.

    Examples:
      >>> import pathlib, tempfile
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "tiny.map"
      >>> _ = p.write_text("type octile\\nheight 2\\nwidth 3\\nmap\\n.@.\\n..T\\n")
      >>> read_map(p).astype(int)
      array([[0, 1, 0],
             [0, 0, 1]])
    """
    name, lines = _lines(path)
    while lines and not lines[-1].strip():  # trailing blank lines / final newline
        lines.pop()
    # Some map files leave out the 'type octile' line: read them as octile maps.
    skip = 0
    if lines and lines[0].split() and lines[0].split()[0].lower() in ("height", "width"):
        lines = ["type octile"] + lines
        skip = 1

    def at(i):  # "name, line N" for lines[i], numbered as in the file
        return f"{name}, line {i + 1 - skip}"

    if len(lines) < 4:
        raise ValueError(
            f"{name}: header incomplete: expected 4 lines 'type octile', 'height H', "
            f"'width W', 'map', found {len(lines) - skip} line(s)")
    first = lines[0].split()
    if len(first) != 2 or first[0].lower() != "type":
        raise ValueError(f"{name}, line 1: expected 'type octile', got {lines[0]!r}")
    if first[1].lower() != "octile":
        raise ValueError(f"{name}, line 1: unsupported map type {first[1]!r}; only 'octile' "
                         "maps are read")
    dims = {}
    for i in (1, 2):
        key = lines[i].split()[0].lower() if lines[i].split() else ""
        if key not in ("height", "width") or key in dims:
            raise ValueError(f"{at(i)}: expected 'height H' and 'width W' after the type "
                             f"line, got {lines[i]!r}")
        dims[key] = _header_int(name, at(i), lines[i], key)
    if lines[3].strip().lower() != "map":
        raise ValueError(f"{at(3)}: expected 'map' before the rows, got {lines[3]!r}")
    h, w = dims["height"], dims["width"]
    rows = lines[4:]
    if len(rows) != h:
        raise ValueError(
            f"{at(4 + min(len(rows), h))}: header says height {h} but the file has "
            f"{len(rows)} map row(s)")
    grid = np.empty((h, w), dtype=bool)
    for r, row in enumerate(rows):
        lineno = r + 5 - skip
        row = row.rstrip()
        if len(row) != w:
            raise ValueError(f"{name}, line {lineno}: map row {r} has {len(row)} characters, "
                             f"header says width {w}")
        for c, ch in enumerate(row):
            if ch in PASSABLE:
                grid[r, c] = False
            elif ch in BLOCKED:
                grid[r, c] = True
            else:
                raise ValueError(
                    f"{name}, line {lineno}: unknown map character {ch!r} at column {c}; "
                    f"expected one of '{''.join(sorted(PASSABLE | BLOCKED))}'")
    return grid


def _parse_scen_row(name: str, lineno: int, line: str) -> Scenario:
    where = f"{name}, line {lineno}"
    fields = line.strip().split("\t")
    if len(fields) != len(_SCEN_FIELDS):
        fields = line.split()  # tolerate spaces (or mixed whitespace) between the fields
    if len(fields) != len(_SCEN_FIELDS):
        raise ValueError(f"{where}: expected {len(_SCEN_FIELDS)} tab-separated fields "
                         f"({' '.join(_SCEN_FIELDS)}), got {len(fields)}")
    fields = [f.strip() for f in fields]
    ints = {}
    for i in (0, 2, 3, 4, 5, 6, 7):
        try:
            ints[_SCEN_FIELDS[i]] = int(fields[i])
        except ValueError:
            raise ValueError(f"{where}: {_SCEN_FIELDS[i]} must be an integer, got "
                             f"{fields[i]!r}") from None
    try:
        opt = float(fields[8])
    except ValueError:
        raise ValueError(f"{where}: optimal_length must be a number, got {fields[8]!r}") from None
    if not math.isfinite(opt) or opt < 0:
        raise ValueError(f"{where}: optimal_length must be finite and >= 0, got {fields[8]!r}")
    w, h = ints["width"], ints["height"]
    if w < 1 or h < 1:
        raise ValueError(f"{where}: width and height must be at least 1, got {w} x {h}")
    for key, lim, dim in (("start_x", w, "width"), ("start_y", h, "height"),
                          ("goal_x", w, "width"), ("goal_y", h, "height")):
        if not 0 <= ints[key] < lim:
            raise ValueError(f"{where}: {key}={ints[key]} is outside the map ({dim} {lim}; "
                             f"x is the column, y the row, both 0-based)")
    sx, sy, gx, gy = ints["start_x"], ints["start_y"], ints["goal_x"], ints["goal_y"]
    return Scenario(
        bucket=ints["bucket"], map_name=fields[1], width=w, height=h,
        start=(sx + 0.5, h - sy - 0.5), goal=(gx + 0.5, h - gy - 0.5),
        start_cell=(sy, sx), goal_cell=(gy, gx), optimal_length=opt,
    )


def read_scen(path) -> list[Scenario]:
    """Reads a MovingAI ``.scen`` file, converting its cells to world coordinates.

    MovingAI gives cells as ``x`` = column and ``y`` = row from the top-left; a scenario's
    ``start`` becomes the world point ``(x + 0.5, height - y - 0.5)`` (the cell centre) and its
    ``start_cell`` the index ``(row, col) = (y, x)``; likewise for the goal.

    Args:
      path: the ``.scen`` file (``str`` or path-like). The first line must be ``version 1``
        (``version 1.0`` and other numbers are accepted); blank lines are skipped; fields are
        tab-separated (other whitespace is tolerated when the map name has no spaces).

    Returns:
      The scenarios, a list of :class:`Scenario`, in file order.

    Raises:
      ValueError: naming the file and line for a missing version line, a row with the wrong
        number of fields, a non-numeric field or a start/goal outside ``width`` x ``height``.

    Examples:
      >>> import pathlib, tempfile
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "tiny.map.scen"
      >>> _ = p.write_text("version 1\\n0\\ttiny.map\\t3\\t2\\t0\\t0\\t2\\t1\\t2.41421356\\n")
      >>> s = read_scen(p)[0]
      >>> s.start, s.goal, s.start_cell, s.goal_cell
      ((0.5, 1.5), (2.5, 0.5), (0, 0), (1, 2))
    """
    name, lines = _lines(path)
    if not lines or not lines[0].strip():
        raise ValueError(f"{name}, line 1: expected 'version 1', got an empty line")
    head = lines[0].split()
    ok = len(head) == 2 and head[0].lower() == "version"
    if ok:
        try:
            float(head[1])
        except ValueError:
            ok = False
    if not ok:
        raise ValueError(f"{name}, line 1: expected 'version 1', got {lines[0]!r}")
    out = []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        out.append(_parse_scen_row(name, i, line))
    return out


def read_currents(source, *, time=0, depth=0, variables=None):
    """Reads ocean currents (HYCOM, Copernicus Marine, ROMS-like projected grids) into a chart.

    Velocities are found by CF ``standard_name`` first (``eastward_sea_water_velocity`` /
    ``northward_sea_water_velocity``, the ``surface_`` forms, ``x_``/``y_sea_water_velocity``
    on projected grids), then by the usual names (``water_u``/``water_v``, ``uo``/``vo``,
    ``u``/``v``). Packed values (``scale_factor``, ``_FillValue``) are unpacked; NaN, fill
    values and a land-mask variable mark land. Times that xarray cannot decode (HYCOM GLBy's
    ``hours since analysis``) are read raw; the time between steps comes from the unit word.

    Args:
      source: a file path (NetCDF4/HDF5 or NetCDF3) or an ``xarray.Dataset``.
      time: time-step index (default 0), a ``slice`` of steps, or ``None`` for every step
        (a chart with several steps gives scenes whose current changes with time).
      depth: depth-level index (default 0, the first level: the surface in HYCOM and
        Copernicus files; ``chart.depth`` reports the level read).
      variables: ``(u_name, v_name)`` to override the search.

    Returns:
      A :class:`jaxabc.ocean.Chart`: ``u``, ``v`` (m/s), ``land``, ``kind``, cell size,
      ``times``; ``chart.scene(start, goal, usv_speed=...)`` builds a scene.

    Raises:
      ImportError: xarray is not installed (``pip install 'jaxabc[ocean]'``).
      ValueError: no velocity variables (the message lists the file's variables), no water,
        irregular or missing coordinates, an index out of range.

    Examples:
      >>> import numpy as np, xarray as xr
      >>> ds = xr.Dataset({"uo": (("lat", "lon"), np.full((3, 4), 0.1)),
      ...                  "vo": (("lat", "lon"), np.zeros((3, 4)))},
      ...                 coords={"lat": [10.0, 10.1, 10.2], "lon": [50.0, 50.1, 50.2, 50.3]})
      >>> chart = read_currents(ds)
      >>> chart.kind, chart.shape, round(chart.dy, -1)
      ('lonlat', (3, 4), 11060.0)
    """
    from jaxabc import ocean

    return ocean.read_currents(source, time=time, depth=depth, variables=variables)


# Scene and result files (JSON / GeoJSON) and grids from images: see jaxabc.formats.
from jaxabc.formats import (  # noqa: E402
    load_config,
    load_result,
    load_scene,
    read_grid,
    read_image,
    save_result,
    save_scene,
)

__all__ += ["load_config", "load_result", "load_scene", "read_grid", "read_image",
            "save_result", "save_scene"]
