"""Scene and result files: a versioned JSON scene format, plan results as JSON or GeoJSON.

Everything here is host-side Python and numpy (file formats stay out of the jitted core).
The functions are re-exported by :mod:`jaxabc.io`; use them from there.

**Scene file** (``"format": "jaxabc-scene"``, ``"version": 1``), world coordinates in cells
(x east, y north; cell ``(r, c)`` has its centre at ``(c + 0.5, H - r - 0.5)``)::

    {
      "format": "jaxabc-scene",
      "version": 1,
      "grid": {"rows": ["..@..", "....."]},    // or {"file": "arena.map"} (relative path)
      "start": [0.5, 1.5],
      "goal": [4.5, 0.5],
      "margin": 0.1,
      "usv_speed": 1.0,
      "current": null,                         // or {"uniform": [u, v]}
                                               // or {"u": [[...]], "v": [[...]]}, (H, W) each
                                               // or {"times": [...], "u": ..., "v": ...},
                                               //    (T, H, W) each: changing with time
      "movers": [                              // one object per slot, [] for none
        {"pos": [2.5, 0.5], "vel": [0.3, 0.0], "radius": 0.3, "speed": 0.3,
         "turn_time": 2.0, "walk": true}      // "live": false marks a padding slot
      ]
    }

* ``grid.rows``: one string per grid row, row 0 (north) first; ``@`` (or any of ``@OTW``) is
  blocked, ``.`` (or ``G``, ``S``) free, as in MovingAI maps. ``grid.file`` names a MovingAI
  ``.map`` or an image (dark = blocked), relative to the scene file.
* ``current``: water velocity (u east, v north) in cells per unit time at cell centres,
  ``u[row][col]``; ``null`` is still water. With ``times`` (``T`` increasing times since the
  departure) ``u`` and ``v`` are ``(T, H, W)`` layers of a current that changes with time.
* ``movers``: moving obstacles (:class:`jaxabc.Movers`): ``walk`` true is a random walk of
  ``speed`` turning every ``turn_time`` on average, false a constant velocity ``vel``.

Numbers are written with the shortest decimal that reads back to the same float32, so a saved
scene loads bit for bit and :func:`jaxabc.solve` gives the identical result on it.

**Result file** (``"format": "jaxabc-result"``, ``"version": 1``): ``path`` (a list of
``[x, y]``), ``length``, ``feasible``, ``travel_time``, ``clearance``, ``cost``,
``grid_length``, ``evaluations``, ``waypoints`` and ``history``; infinite values (a path that
cannot be sailed, an unreachable goal) are written as ``null``. Optional: ``scene`` (an inline
scene object as above), ``scene_file`` (a scene file, relative to the result file), ``config``
(the :class:`jaxabc.Config` fields that differ from the defaults) and ``meta`` (free-form).
With a longitude/latitude ``chart`` the result is a GeoJSON ``Feature`` whose geometry is the
path as a ``LineString`` of ``[lon, lat]`` and whose ``properties`` are the fields above.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from pathlib import Path

import numpy as np

SCENE_FORMAT = "jaxabc-scene"
RESULT_FORMAT = "jaxabc-result"
VERSION = 1

__all__ = ["SCENE_FORMAT", "RESULT_FORMAT", "VERSION", "json_number", "json_numbers",
           "read_grid", "read_image", "save_scene",
           "load_scene", "scene_to_dict", "scene_from_dict", "save_result", "load_result",
           "result_to_dict", "load_config", "config_to_dict", "config_from_dict"]

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".gif", ".bmp", ".tif", ".tiff")


class _FileError(ValueError):
    """A ValueError that carries the field (and key) it is about, for the file's line."""

    def __init__(self, field: str, msg: str, key: str | None = None):
        super().__init__(f"{field}: {msg}")
        self.field = field
        self.key = key


# ---------------------------------------------------------------------------------------------
# grids from files


def read_image(path, *, threshold: float = 0.5) -> np.ndarray:
    """Reads an image as an occupancy grid: dark pixels are blocked, one pixel per cell.

    Args:
      path: an image file (PNG is read by matplotlib itself; other formats need Pillow).
      threshold: grey level in ``[0, 1]`` below which a pixel is blocked. Transparent pixels
        count as white (free).

    Returns:
      ``(H, W)`` bool array, ``grid[row, col]``, row 0 the image's top row.

    Examples:
      >>> import pathlib, tempfile, numpy as np, matplotlib.pyplot as plt
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "map.png"
      >>> img = np.ones((2, 3)); img[0, 1] = 0.0
      >>> plt.imsave(p, img, cmap="gray", vmin=0, vmax=1)
      >>> read_image(p).astype(int)
      array([[0, 1, 0],
             [0, 0, 0]])
    """
    if not 0 < float(threshold) < 1:
        raise ValueError(f"threshold: expected a grey level in (0, 1), got {threshold!r}")
    import matplotlib.image as mpimg

    p = Path(os.fspath(path))
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    try:
        img = np.asarray(mpimg.imread(p))
    except Exception as e:  # matplotlib/Pillow raise many kinds for an unreadable image
        raise ValueError(f"{p}: not a readable image ({e})") from e
    if np.issubdtype(img.dtype, np.integer):
        img = img / float(np.iinfo(img.dtype).max)
    img = img.astype(np.float64)
    if img.ndim == 2:
        grey = img
    elif img.ndim == 3 and img.shape[2] in (3, 4):
        grey = img[..., :3] @ np.array([0.299, 0.587, 0.114])
        if img.shape[2] == 4:  # composite onto white
            grey = grey * img[..., 3] + (1.0 - img[..., 3])
    else:
        raise ValueError(f"{p}: expected a grey or RGB(A) image, got array shape {img.shape}")
    if grey.size == 0:
        raise ValueError(f"{p}: the image is empty")
    return grey < float(threshold)


def read_grid(path) -> np.ndarray:
    """Reads an occupancy grid from a MovingAI ``.map`` file or an image (dark = blocked).

    Examples:
      >>> import pathlib, tempfile
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "tiny.map"
      >>> _ = p.write_text("type octile\\nheight 1\\nwidth 3\\nmap\\n.@.\\n")
      >>> read_grid(p).astype(int).tolist()
      [[0, 1, 0]]
    """
    from jaxabc.io import read_map

    p = Path(os.fspath(path))
    suffix = p.suffix.lower()
    if suffix == ".map":
        return read_map(p)
    if suffix in _IMAGE_SUFFIXES:
        return read_image(p)
    raise ValueError(f"{p}: unknown grid file type {suffix or '(none)'!r}; expected a MovingAI "
                     f".map or an image ({', '.join(_IMAGE_SUFFIXES)})")


# ---------------------------------------------------------------------------------------------
# numbers


def json_number(x) -> float | None:
    """A float32 value as the shortest decimal that reads back to it; inf and nan as None.

    The numbers of the scene and result files are written this way.

    Examples:
      >>> json_number(0.1), json_number(float("inf"))
      (0.1, None)
    """
    v = np.float32(x)
    if not np.isfinite(v):
        return None
    return float(str(v))


def json_numbers(a):
    """:func:`json_number` of every element of ``a``, as nested lists (a number for a scalar).

    Examples:
      >>> json_numbers([[1.5, float("nan")], [2.0, 1 / 3]])
      [[1.5, None], [2.0, 0.33333334]]
    """
    a = np.asarray(a, np.float32)
    if a.ndim == 0:
        return json_number(a)
    return [json_numbers(b) for b in a]


_num, _nums = json_number, json_numbers


def _field_float(d, name, where, *, default=None, finite=True, allow_null=False):
    if name not in d:
        if default is not None:
            return default
        raise _FileError(f"{where}{name}", "missing (a number)", name)
    v = d[name]
    if v is None and allow_null:
        return math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _FileError(f"{where}{name}", f"expected a number, got {v!r}", name)
    if finite and not math.isfinite(v):
        raise _FileError(f"{where}{name}", f"must be finite, got {v!r}", name)
    return float(v)


def _field_point(d, name, where):
    if name not in d:
        raise _FileError(f"{where}{name}", "missing (an [x, y] pair)", name)
    v = d[name]
    if (not isinstance(v, list) or len(v) != 2
            or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in v)):
        raise _FileError(f"{where}{name}", f"expected [x, y] numbers, got {v!r}", name)
    return [float(c) for c in v]


def _array(v, name, shape_desc, key=None, *, allow_null=False):
    try:
        if allow_null:
            v = _nulls_to_inf(v)
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise _FileError(name, f"expected {shape_desc} of numbers", key) from None
    if a.dtype == object:
        raise _FileError(name, f"expected {shape_desc} of numbers (ragged lists)", key)
    return a


def _nulls_to_inf(v):
    if v is None:
        return math.inf
    if isinstance(v, list):
        return [_nulls_to_inf(x) for x in v]
    return v


# ---------------------------------------------------------------------------------------------
# scenes


def _rows(grid: np.ndarray) -> list[str]:
    return ["".join("@" if b else "." for b in row) for row in np.asarray(grid, bool)]


def scene_to_dict(scene, *, map_file=None, base=None) -> dict:
    """The JSON object of a scene (see the module docs for the format).

    Args:
      scene: an unbatched :class:`jaxabc.Scene`.
      map_file: write ``{"file": map_file}`` instead of the inline grid (the file's grid must
        equal the scene's); relative paths are relative to ``base``.
      base: the directory the scene file will be in (to check ``map_file``).

    Examples:
      >>> import numpy as np, jaxabc
      >>> s = jaxabc.Scene.from_grid(np.eye(3, dtype=bool)[::-1], (0.5, 2.5), (2.5, 0.5))
      >>> scene_to_dict(s)["grid"]
      {'rows': ['..@', '.@.', '@..']}
    """
    from jaxabc.scene import Scene

    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a jaxabc.Scene, got {type(scene).__name__}")
    grid = np.asarray(scene.grid)
    if grid.ndim != 2:
        raise ValueError(f"scene: expected one scene with a (H, W) grid, got grid shape "
                         f"{grid.shape}; save the scenes of a batch one by one")
    if map_file is not None:
        mp = Path(os.fspath(map_file))
        full = mp if mp.is_absolute() or base is None else Path(base) / mp
        other = read_grid(full)
        if other.shape != grid.shape or np.any(other != grid):
            raise ValueError(f"map_file: {full} holds a different grid from the scene's")
        grid_obj = {"file": mp.as_posix()}
    else:
        grid_obj = {"rows": _rows(grid)}
    cur = np.asarray(scene.current, np.float32)
    if getattr(scene, "current_series", None) is not None:
        ser = np.asarray(scene.current_series, np.float32)
        current = {"times": _nums(scene.current_times), "u": _nums(ser[..., 0]),
                   "v": _nums(ser[..., 1])}
    elif not np.any(cur):
        current = None
    elif np.all(cur == cur[:1, :1]):
        current = {"uniform": _nums(cur[0, 0])}
    else:
        current = {"u": _nums(cur[..., 0]), "v": _nums(cur[..., 1])}
    mv = scene.movers
    movers = []
    for i in range(np.asarray(mv.pos).shape[0]):
        m = {"pos": _nums(mv.pos[i]), "vel": _nums(mv.vel[i]), "radius": _num(mv.radius[i]),
             "speed": _num(mv.speed[i]), "turn_time": _num(mv.turn_time[i]),
             "walk": bool(mv.walk[i])}
        if not bool(mv.mask[i]):
            m["live"] = False
        movers.append(m)
    return {"format": SCENE_FORMAT, "version": VERSION, "grid": grid_obj,
            "start": _nums(scene.start), "goal": _nums(scene.goal),
            "margin": _num(scene.margin), "usv_speed": _num(scene.usv_speed),
            "current": current, "movers": movers}


def _check_header(d, fmt, where=""):
    if not isinstance(d, dict):
        raise _FileError(where.rstrip(".") or "file", f"expected a JSON object, got "
                         f"{type(d).__name__}")
    f = d.get("format")
    if f != fmt:
        raise _FileError(f"{where}format", f"expected {fmt!r}, got {f!r}", "format")
    v = d.get("version")
    if v != VERSION:
        raise _FileError(f"{where}version", f"this jaxabc reads version {VERSION}, got {v!r}",
                         "version")


def _grid_from(obj, base, where):
    from jaxabc.io import BLOCKED, PASSABLE

    if not isinstance(obj, dict) or ("rows" in obj) == ("file" in obj):
        raise _FileError(f"{where}grid", 'expected {"rows": [...]} or {"file": "name.map"}',
                         "grid")
    if "file" in obj:
        f = obj["file"]
        if not isinstance(f, str) or not f:
            raise _FileError(f"{where}grid.file", f"expected a file name, got {f!r}", "file")
        p = Path(f)
        if not p.is_absolute() and base is not None:
            p = Path(base) / p
        if not p.exists():
            raise _FileError(f"{where}grid.file", f"{p}: no such file", "file")
        return read_grid(p)
    rows = obj["rows"]
    if not isinstance(rows, list) or not rows or not all(isinstance(r, str) for r in rows):
        raise _FileError(f"{where}grid.rows", "expected a non-empty list of strings", "rows")
    w = len(rows[0])
    g = np.zeros((len(rows), w), bool)
    for r, row in enumerate(rows):
        if len(row) != w:
            raise _FileError(f"{where}grid.rows[{r}]", f"has {len(row)} characters, row 0 has "
                             f"{w}", ("row", r))
        for c, ch in enumerate(row):
            if ch in BLOCKED:
                g[r, c] = True
            elif ch not in PASSABLE:
                raise _FileError(f"{where}grid.rows[{r}]", f"unknown character {ch!r} at "
                                 f"column {c}; use '.' (free) or '@' (blocked)", ("row", r))
    return g


def _current_from(obj, shape, where):
    """``(current, current_times)`` for Scene.from_grid."""
    if obj is None:
        return None, None
    name = f"{where}current"
    if isinstance(obj, dict) and "times" in obj:
        t = _array(obj["times"], f"{name}.times", "a list", "times")
        if t.ndim != 1 or t.size < 1:
            raise _FileError(f"{name}.times", "expected a non-empty list of times", "times")
        out = []
        for k in ("u", "v"):
            if k not in obj:
                raise _FileError(name, f'with "times", expected "u" and "v" of shape '
                                 f"{(t.size,) + shape}", "current")
            a = _array(obj[k], f"{name}.{k}", f"a {(t.size,) + shape} array", k)
            if a.shape != (t.size,) + shape:
                raise _FileError(f"{name}.{k}", f"expected shape {(t.size,) + shape} (times, "
                                 f"then the grid's), got {a.shape}", k)
            out.append(a.astype(np.float32))
        return np.stack(out, -1), t.astype(np.float32)
    if not isinstance(obj, dict):
        raise _FileError(name, 'expected null, {"uniform": [u, v]} or {"u": ..., "v": ...}',
                         "current")
    if "uniform" in obj:
        uv = _array(obj["uniform"], f"{name}.uniform", "[u, v]", "uniform")
        if uv.shape != (2,):
            raise _FileError(f"{name}.uniform", f"expected [u, v], got shape {uv.shape}",
                             "uniform")
        return np.broadcast_to(uv.astype(np.float32), shape + (2,)).copy(), None
    if "u" not in obj or "v" not in obj:
        raise _FileError(name, 'expected {"uniform": [u, v]} or both "u" and "v"', "current")
    out = []
    for k in ("u", "v"):
        a = _array(obj[k], f"{name}.{k}", f"an {shape} array", k)
        if a.shape != shape:
            raise _FileError(f"{name}.{k}", f"expected shape {shape} (the grid's), got "
                             f"{a.shape}", k)
        out.append(a.astype(np.float32))
    return np.stack(out, -1), None


def _movers_from(lst, where):
    from jaxabc.movers import Movers

    if lst is None:
        return None
    if not isinstance(lst, list):
        raise _FileError(f"{where}movers", "expected a list of mover objects", "movers")
    cols = {k: [] for k in Movers._fields}
    for i, m in enumerate(lst):
        w = f"{where}movers[{i}]."
        if not isinstance(m, dict):
            raise _FileError(w[:-1], "expected an object", "movers")
        cols["pos"].append(_field_point(m, "pos", w))
        cols["vel"].append(_field_point(m, "vel", w))
        for k in ("radius", "speed", "turn_time"):
            v = _field_float(m, k, w)
            if v < 0:
                raise _FileError(f"{w}{k}", f"must be >= 0, got {v!r}", k)
            cols[k].append(v)
        for k, default in (("walk", None), ("live", True)):
            v = m.get(k, default)
            if not isinstance(v, bool):
                raise _FileError(f"{w}{k}", f"expected true or false, got {v!r}", k)
            cols["mask" if k == "live" else k].append(v)
    if not lst:
        return Movers.none()
    f32 = {k: np.asarray(cols[k], np.float32) for k in ("pos", "vel", "radius", "speed",
                                                        "turn_time")}
    return Movers(f32["pos"], f32["vel"], f32["radius"], f32["speed"], f32["turn_time"],
                  np.asarray(cols["walk"], bool), np.asarray(cols["mask"], bool))


def scene_from_dict(d: dict, *, base=None, where: str = ""):
    """Builds a validated :class:`jaxabc.Scene` from its JSON object.

    Args:
      d: the object (as written by :func:`scene_to_dict`).
      base: directory that a relative ``grid.file`` is relative to.
      where: prefix of field names in error messages (for scenes inside a result file).

    Raises:
      ValueError: naming the field (``movers[2].radius``, ``grid.rows[5]``, ...).

    Examples:
      >>> s = scene_from_dict({"format": "jaxabc-scene", "version": 1,
      ...                      "grid": {"rows": ["..", ".@"]}, "start": [0.5, 1.5],
      ...                      "goal": [1.5, 1.5]})
      >>> s.shape, bool(s.margin == np.float32(0.1))
      ((2, 2), True)
    """
    from jaxabc.scene import DEFAULT_MARGIN, Scene

    _check_header(d, SCENE_FORMAT, where)
    known = {"format", "version", "grid", "start", "goal", "margin", "usv_speed", "current",
             "movers"}
    extra = sorted(set(d) - known)
    if extra:
        raise _FileError(f"{where}{extra[0]}", f"unknown field; expected one of "
                         f"{sorted(known)}", extra[0])
    if "grid" not in d:
        raise _FileError(f"{where}grid", "missing", "grid")
    grid = _grid_from(d["grid"], base, where)
    start = _field_point(d, "start", where)
    goal = _field_point(d, "goal", where)
    margin = _field_float(d, "margin", where, default=DEFAULT_MARGIN)
    speed = _field_float(d, "usv_speed", where, default=1.0)
    current, times = _current_from(d.get("current"), grid.shape, where)
    movers = _movers_from(d.get("movers"), where)
    try:
        return Scene.from_grid(grid, start, goal, margin=margin, current=current,
                               usv_speed=speed, movers=movers, current_times=times)
    except ValueError as e:  # Scene's messages start with the field name
        field = str(e).split(":", 1)[0]
        raise _FileError(f"{where}{field}", str(e).split(":", 1)[1].strip(), field) from None


def _dumps(obj, indent: int = 0) -> str:
    """JSON with one line per object field and per row of a nested list (readable grids)."""
    pad = "  " * (indent + 1)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        if all(not isinstance(v, (dict, list)) or _flat(v) for v in obj.values()) and \
                len(json.dumps(obj)) <= 88 - 2 * indent:
            return json.dumps(obj)
        items = [f"{pad}{json.dumps(k)}: {_dumps(v, indent + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(obj, list):
        if _flat(obj):
            return json.dumps(obj)
        items = [pad + _dumps(v, indent + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + "  " * indent + "]"
    return json.dumps(obj)


def _flat(v) -> bool:
    return isinstance(v, list) and all(not isinstance(x, (dict, list)) for x in v)


def _write(path, obj):
    p = Path(os.fspath(path))
    p.write_text(_dumps(obj) + "\n", encoding="utf-8")


def save_scene(scene, path, *, map_file=None) -> None:
    """Saves a scene as a JSON scene file (format ``jaxabc-scene``, version 1).

    Args:
      scene: an unbatched :class:`jaxabc.Scene`.
      path: the file to write.
      map_file: refer to this MovingAI ``.map`` (or image) for the grid instead of writing it
        inline; relative to the scene file's directory. Its grid must equal the scene's.

    Examples:
      >>> import pathlib, tempfile, jaxabc
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "env1.json"
      >>> save_scene(jaxabc.scenes.paper(1), p)
      >>> s = load_scene(p)
      >>> bool((s.grid == jaxabc.scenes.paper(1).grid).all())
      True
    """
    p = Path(os.fspath(path))
    _write(p, scene_to_dict(scene, map_file=map_file, base=p.parent))


def _read_json(path):
    p = Path(os.fspath(path))
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(f"{p}: not a text file ({e})") from e
    try:
        return p, text, json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}, line {e.lineno}, column {e.colno}: not valid JSON ({e.msg})") \
            from None


def _line_of(text: str, key) -> int | None:
    """Line (1-based) where a field is written: the first ``"key":``, or an inline grid row."""
    if key is None:
        return None
    lines = text.split("\n")
    if isinstance(key, tuple):  # ("row", r): the r-th string after "rows"
        start = next((i for i, ln in enumerate(lines) if '"rows"' in ln), None)
        if start is None:
            return None
        seen = 0
        for i in range(start, len(lines)):
            part = lines[i].split('"rows"', 1)[-1] if i == start else lines[i]
            seen += len(re.findall(r'"(?:[^"\\]|\\.)*"', part))
            if seen > key[1]:
                return i + 1
        return None
    pat = re.compile(r'"' + re.escape(key) + r'"\s*:')
    for i, ln in enumerate(lines):
        if pat.search(ln):
            return i + 1
    return None


def _reraise(p, text, e: _FileError):
    line = _line_of(text, e.key)
    where = f"{p}, line {line}" if line else str(p)
    raise ValueError(f"{where}: {e}") from None


def load_scene(path):
    """Loads a scene file (or the scene carried by a result file from :func:`save_result`).

    Args:
      path: a ``jaxabc-scene`` JSON file, or a ``jaxabc-result`` file (JSON or GeoJSON) with a
        ``scene`` or ``scene_file`` field.

    Returns:
      A validated :class:`jaxabc.Scene`, identical (bit for bit) to the one saved.

    Raises:
      ValueError: naming the file, the field and, where it can be found, the line; for
        invalid JSON the line and column.
      FileNotFoundError: the file (or a referenced map or scene file) does not exist.

    Examples:
      >>> import pathlib, tempfile
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "bad.json"
      >>> _ = p.write_text('{"format": "jaxabc-scene", "version": 1,\\n "grid": {"rows": ["."]},'
      ...                  '\\n "start": [0.5, "a"], "goal": [0.5, 0.5]}')
      >>> load_scene(p)
      Traceback (most recent call last):
      ...
      ValueError: .../bad.json, line 3: start: expected [x, y] numbers, got [0.5, 'a']
    """
    p, text, d = _read_json(path)
    try:
        if isinstance(d, dict) and d.get("type") == "Feature":
            d = d.get("properties") or {}
        if isinstance(d, dict) and d.get("format") == RESULT_FORMAT:
            if "scene" in d:
                return scene_from_dict(d["scene"], base=p.parent, where="scene.")
            if "scene_file" in d:
                f = d["scene_file"]
                if not isinstance(f, str):
                    raise _FileError("scene_file", f"expected a file name, got {f!r}",
                                     "scene_file")
                sp = Path(f) if Path(f).is_absolute() else p.parent / f
                return load_scene(sp)
            raise _FileError("scene", "this result file carries no scene (no 'scene' or "
                             "'scene_file' field)", None)
        return scene_from_dict(d, base=p.parent)
    except _FileError as e:
        _reraise(p, text, e)


# ---------------------------------------------------------------------------------------------
# configs


def config_to_dict(config) -> dict:
    """The :class:`jaxabc.Config` fields that differ from the defaults.

    Examples:
      >>> import jaxabc
      >>> config_to_dict(jaxabc.Config(iterations=100))
      {'iterations': 100}
    """
    from jaxabc.planner import Config

    default = Config()
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(Config)
            if getattr(config, f.name) != getattr(default, f.name)}


def config_from_dict(d: dict, where: str = "config"):
    """A :class:`jaxabc.Config` from a dict of fields (unknown names are an error)."""
    from jaxabc.planner import Config

    if not isinstance(d, dict):
        raise _FileError(where, "expected an object of Config fields", "config")
    names = {f.name for f in dataclasses.fields(Config)}
    for k in d:
        if k not in names:
            raise _FileError(f"{where}.{k}", f"not a Config field; expected one of "
                             f"{sorted(names)}", k)
    try:
        return Config(**d)
    except (ValueError, TypeError) as e:
        raise _FileError(where, str(e), "config") from None


# ---------------------------------------------------------------------------------------------
# results

_SCALARS = ("length", "feasible", "travel_time", "clearance", "cost", "grid_length",
            "evaluations")


def result_to_dict(result, *, scene=None, scene_file=None, config=None, meta=None) -> dict:
    """The JSON object of a :class:`jaxabc.Result` (see :func:`save_result`)."""
    from jaxabc.planner import Result

    if not isinstance(result, Result):
        raise TypeError(f"result: expected a jaxabc.Result, got {type(result).__name__}")
    if np.ndim(result.length) != 0:
        raise ValueError("result: expected one result, got a batch; save them one by one")
    out = {"format": RESULT_FORMAT, "version": VERSION,
           "path": _nums(result.path), "length": _num(result.length),
           "feasible": bool(result.feasible), "travel_time": _num(result.travel_time),
           "clearance": _num(result.clearance), "cost": _num(result.cost),
           "grid_length": _num(result.grid_length), "evaluations": int(result.evaluations),
           "waypoints": _nums(result.waypoints), "history": _nums(result.history)}
    if scene is not None and scene_file is not None:
        raise ValueError("scene, scene_file: give at most one")
    if scene is not None:
        out["scene"] = scene_to_dict(scene)
    if scene_file is not None:
        out["scene_file"] = Path(os.fspath(scene_file)).as_posix()
    if config is not None:
        out["config"] = config_to_dict(config)
    if meta is not None:
        json.dumps(meta)  # fail here, not half-way through writing
        out["meta"] = meta
    return out


def save_result(result, path, *, scene=None, scene_file=None, config=None, chart=None,
                meta=None) -> None:
    """Saves a plan as JSON, or as GeoJSON when the scene comes from a lon/lat chart.

    Args:
      result: an unbatched :class:`jaxabc.Result`.
      path: the file to write.
      scene: also write this scene inline (so that the file alone can be simulated).
      scene_file: or refer to a scene file (written relative to ``path``'s directory).
      config: also record the :class:`jaxabc.Config` (its non-default fields).
      chart: an object with ``to_geo(points) -> (N, 2) [lon, lat]`` (an ocean chart): the
        file becomes a GeoJSON ``Feature`` with the path as a ``LineString`` geometry and the
        plan's fields as ``properties``.
      meta: a JSON-serialisable dict recorded as ``meta``.

    The file holds ``path`` (a list of ``[x, y]`` world points), ``length``, ``feasible``,
    ``travel_time`` (``null`` when the path cannot be sailed), ``clearance``, ``cost``,
    ``grid_length``, ``evaluations``, ``waypoints`` and ``history``.

    Examples:
      >>> import json, pathlib, tempfile, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> r = jaxabc.solve(scene, config=jaxabc.Config(iterations=20))
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "plan.json"
      >>> save_result(r, p, scene=scene)
      >>> d = json.loads(p.read_text())
      >>> d["feasible"], d["path"][0], round(d["length"], 3) == round(float(r.length), 3)
      (True, [0.5, 19.5], True)
    """
    p = Path(os.fspath(path))
    sf = scene_file
    if scene_file is not None:
        try:
            sf = os.path.relpath(Path(os.fspath(scene_file)).resolve(), p.parent.resolve())
        except ValueError:  # another drive: keep it absolute
            sf = Path(os.fspath(scene_file)).resolve()
    d = result_to_dict(result, scene=scene, scene_file=sf, config=config, meta=meta)
    if chart is not None:
        if not callable(getattr(chart, "to_geo", None)):
            raise TypeError(f"chart: expected an object with a to_geo(points) method, got "
                            f"{type(chart).__name__}")
        geo = np.asarray(chart.to_geo(np.asarray(result.path, np.float64)), np.float64)
        if geo.shape != np.shape(result.path):
            raise ValueError(f"chart: to_geo returned shape {geo.shape} for a path of shape "
                             f"{np.shape(result.path)}")
        d = {"type": "Feature",
             "geometry": {"type": "LineString", "coordinates": geo.tolist()},
             "properties": d}
    _write(p, d)


def load_result(path):
    """Loads a result file written by :func:`save_result` (JSON or GeoJSON).

    Returns:
      The :class:`jaxabc.Result`, with the saved values (``null`` read as infinity).

    Raises:
      ValueError: naming the file, the field and, where it can be found, the line.

    Examples:
      >>> import pathlib, tempfile, jaxabc
      >>> scene = jaxabc.scenes.paper(1)
      >>> r = jaxabc.solve(scene, config=jaxabc.Config(iterations=20))
      >>> p = pathlib.Path(tempfile.mkdtemp()) / "plan.json"
      >>> save_result(r, p)
      >>> bool((load_result(p).path == r.path).all())
      True
    """
    import jax.numpy as jnp

    from jaxabc.planner import Result

    p, text, d = _read_json(path)
    try:
        if isinstance(d, dict) and d.get("type") == "Feature":
            d = d.get("properties")
        _check_header(d, RESULT_FORMAT)
        vals = {}
        for name, shape in (("path", "an (M, 2) list of [x, y]"),
                            ("waypoints", "a (K + 2, 2) list of [x, y]")):
            if name not in d:
                raise _FileError(name, "missing", name)
            a = _array(d[name], name, shape, name)
            if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
                raise _FileError(name, f"expected {shape} (at least 2 points), got shape "
                                 f"{a.shape}", name)
            if not np.all(np.isfinite(a)):
                raise _FileError(name, "points must be finite", name)
            vals[name] = jnp.asarray(a, jnp.float32)
        for name in ("length", "clearance", "cost", "grid_length", "travel_time"):
            vals[name] = jnp.asarray(_field_float(d, name, "", finite=False, allow_null=True),
                                     jnp.float32)
        if not isinstance(d.get("feasible"), bool):
            raise _FileError("feasible", f"expected true or false, got {d.get('feasible')!r}",
                             "feasible")
        vals["feasible"] = jnp.asarray(d["feasible"])
        ev = d.get("evaluations", 0)
        if isinstance(ev, bool) or not isinstance(ev, int) or ev < 0:
            raise _FileError("evaluations", f"expected an integer >= 0, got {ev!r}",
                             "evaluations")
        vals["evaluations"] = jnp.asarray(ev, jnp.int32)
        hist = _array(d.get("history", []), "history", "a list", "history", allow_null=True)
        if hist.ndim != 1:
            raise _FileError("history", f"expected a list of numbers, got shape {hist.shape}",
                             "history")
        vals["history"] = jnp.asarray(hist, jnp.float32)
        return Result(**vals)
    except _FileError as e:
        _reraise(p, text, e)


def load_config(path):
    """The :class:`jaxabc.Config` recorded in a result file (defaults if none)."""
    from jaxabc.planner import Config

    p, text, d = _read_json(path)
    if isinstance(d, dict) and d.get("type") == "Feature":
        d = d.get("properties")
    try:
        if not isinstance(d, dict) or "config" not in d:
            return Config()
        return config_from_dict(d["config"])
    except _FileError as e:
        _reraise(p, text, e)
