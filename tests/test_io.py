"""Tests of the MovingAI readers (jaxabc.io) on hand-made files and, when present, real data."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from jaxabc import io as jio

try:
    from . import reference as ref
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference as ref

MOVINGAI = Path(__file__).resolve().parents[2] / "shared" / "data" / "movingai"
SQRT2 = math.sqrt(2.0)

TINY_MAP = """type octile
height 3
width 5
map
.@.GT
.S.OW
.....
"""


def _write(tmp_path, name, text, newline="\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode())
    return p


def _raises_at(path, line, match):
    """``pytest.raises`` for a ValueError that names ``path`` and ``line`` and matches."""
    pattern = re.escape(str(path))
    if line is not None:
        pattern += re.escape(f", line {line}")
    return pytest.raises(ValueError, match=f"(?s){pattern}.*{match}")


# --------------------------------------------------------------------------------------------
# read_map
# --------------------------------------------------------------------------------------------


def test_read_map_values_by_hand(tmp_path):
    g = jio.read_map(_write(tmp_path, "tiny.map", TINY_MAP))
    assert g.dtype == bool and g.shape == (3, 5)
    expect = np.array([[0, 1, 0, 0, 1],
                       [0, 0, 0, 1, 1],
                       [0, 0, 0, 0, 0]], bool)
    np.testing.assert_array_equal(g, expect)
    # grid[row, col]: row 0 is the file's first map row (north), col 1 the second character.
    assert g[0, 1] and not g[0, 3] and g[0, 4] and not g[1, 1] and g[1, 4]


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_read_map_line_endings_and_missing_final_newline(tmp_path, newline):
    a = jio.read_map(_write(tmp_path, "a.map", TINY_MAP, newline))
    b = jio.read_map(_write(tmp_path, "b.map", TINY_MAP.rstrip("\n"), newline))
    c = jio.read_map(_write(tmp_path, "c.map", TINY_MAP + "\n\n", newline))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_read_map_accepts_str_path_and_width_before_height(tmp_path):
    text = TINY_MAP.replace("height 3\nwidth 5", "width 5\nheight 3")
    p = _write(tmp_path, "swapped.map", text)
    assert jio.read_map(str(p)).shape == (3, 5)


def _bad_map(text_from, text_to, count=1):
    return TINY_MAP.replace(text_from, text_to, count)


@pytest.mark.parametrize("text, line, match", [
    ("type octile\nheight 3\n", None, "header incomplete"),
    ("", None, "header incomplete"),
    (_bad_map("type octile", "typ octile"), 1, "expected 'type octile'"),
    (_bad_map("type octile", "type hex"), 1, "unsupported map type 'hex'"),
    (_bad_map("height 3", "height three"), 2, "height must be an integer"),
    (_bad_map("height 3", "height 3.0"), 2, "height must be an integer"),
    (_bad_map("width 5", "width 5x"), 3, "width must be an integer"),
    (_bad_map("width 5", "width 0"), 3, "width must be at least 1"),
    (_bad_map("height 3", "depth 3"), 2, "expected 'height H' and 'width W'"),
    (_bad_map("width 5", "height 5"), 3, "expected 'height H' and 'width W'"),
    (_bad_map("map\n", "mop\n"), 4, "expected 'map'"),
    (_bad_map(".....\n", ""), 7, "height 3 but the file has 2 map row"),
    (TINY_MAP + ".....\n", 8, "height 3 but the file has 4 map row"),
    (_bad_map(".@.GT", ".@.G"), 5, "map row 0 has 4 characters, header says width 5"),
    (_bad_map(".S.OW", ".S.OW."), 6, "map row 1 has 6 characters"),
    (_bad_map(".S.OW", ".S.XW"), 6, "unknown map character 'X' at column 3"),
    (_bad_map(".....", ". ..."), 7, "unknown map character ' ' at column 1"),
])
def test_read_map_malformed(tmp_path, text, line, match):
    p = _write(tmp_path, "bad.map", text)
    with _raises_at(p, line, match):
        jio.read_map(p)


# --------------------------------------------------------------------------------------------
# read_scen
# --------------------------------------------------------------------------------------------

# On the 3 x 5 TINY_MAP: (x=0, y=0) -> (x=4, y=2), 4 + sqrt2 via cells (1,0) (2,1) .. (2,4);
# (x=2, y=1) -> (x=3, y=0), 2: the diagonal (1,2) -> (0,3) would cut the corner of the O at (1,3).
TINY_SCEN = ("version 1\n"
             "1\ttiny.map\t5\t3\t0\t0\t4\t2\t5.41421356\n"
             "0\ttiny.map\t5\t3\t2\t1\t3\t0\t2.00000000\n")


def test_read_scen_world_coordinates_by_hand(tmp_path):
    scen = jio.read_scen(_write(tmp_path, "tiny.map.scen", TINY_SCEN))
    assert len(scen) == 2
    a, b = scen
    assert isinstance(a, jio.Scenario)
    assert a.bucket == 1 and a.map_name == "tiny.map" and (a.width, a.height) == (5, 3)
    # x = column, y = row from the top-left; world (col + 0.5, H - row - 0.5).
    assert a.start == (0.5, 2.5) and a.start_cell == (0, 0)
    assert a.goal == (4.5, 0.5) and a.goal_cell == (2, 4)
    assert a.optimal_length == pytest.approx(4 + SQRT2, abs=1e-8)
    assert b.start == (2.5, 1.5) and b.start_cell == (1, 2)
    assert b.goal == (3.5, 2.5) and b.goal_cell == (0, 3)
    assert all(isinstance(v, float) for v in a.start + a.goal)
    assert all(isinstance(v, int) for v in a.start_cell + a.goal_cell)
    # The world point lies in the cell named by start_cell, the same convention as the reference.
    for s in scen:
        assert ref.xy_to_cell((s.height, s.width), *s.start) == s.start_cell
        assert ref.xy_to_cell((s.height, s.width), *s.goal) == s.goal_cell
        assert ref.cell_centre((s.height, s.width), *s.goal_cell) == s.goal


def test_read_scen_agrees_with_the_map(tmp_path):
    grid = jio.read_map(_write(tmp_path, "tiny.map", TINY_MAP))
    for s in jio.read_scen(_write(tmp_path, "tiny.map.scen", TINY_SCEN)):
        assert not grid[s.start_cell] and not grid[s.goal_cell]
        assert ref.octile_dijkstra(grid, s.start_cell, s.goal_cell) == pytest.approx(
            s.optimal_length, abs=1e-6)


@pytest.mark.parametrize("text", [
    TINY_SCEN.replace("version 1\n", "version 1.0\n"),
    TINY_SCEN.replace("\t", " "),  # space-separated fields
    TINY_SCEN.replace("\t", " \t"),  # mixed whitespace
    TINY_SCEN.replace("\n", "\r\n"),
    TINY_SCEN + "\n\n",  # trailing blank lines
    TINY_SCEN.rstrip("\n"),  # no final newline
])
def test_read_scen_whitespace_variants(tmp_path, text):
    expect = jio.read_scen(_write(tmp_path, "a.scen", TINY_SCEN))
    assert jio.read_scen(_write(tmp_path, "b.scen", text)) == expect


def test_read_scen_header_only(tmp_path):
    assert jio.read_scen(_write(tmp_path, "empty.scen", "version 1\n")) == []


ROW = "1\ttiny.map\t5\t3\t0\t0\t4\t2\t5.41421356"


@pytest.mark.parametrize("text, line, match", [
    ("", 1, "expected 'version 1'"),
    ("\n" + ROW + "\n", 1, "expected 'version 1'"),
    (ROW + "\n", 1, "expected 'version 1'"),
    ("version one\n" + ROW + "\n", 1, "expected 'version 1'"),
    ("version 1\n" + ROW + "\t7\n", 2, "expected 9 tab-separated fields .* got 10"),
    ("version 1\n" + ROW + "\n1\ttiny.map\t5\t3\t0\t0\n", 3, "got 6"),
    ("version 1\n" + ROW.replace("\t4\t2\t", "\tfour\t2\t"), 2, "goal_x must be an integer"),
    ("version 1\n" + ROW.replace("1\t", "b\t", 1), 2, "bucket must be an integer"),
    ("version 1\n" + ROW.replace("\t5\t3\t", "\t5\t3.5\t"), 2, "height must be an integer"),
    ("version 1\n" + ROW.replace("5.41421356", "n/a"), 2, "optimal_length must be a number"),
    ("version 1\n" + ROW.replace("5.41421356", "nan"), 2, "optimal_length must be finite"),
    ("version 1\n" + ROW.replace("\t5\t3\t", "\t0\t3\t"), 2, "width and height must be"),
    ("version 1\n" + ROW.replace("\t0\t0\t", "\t5\t0\t"), 2, r"start_x=5 is outside the map"),
    ("version 1\n" + ROW.replace("\t0\t0\t", "\t0\t-1\t"), 2, r"start_y=-1 is outside"),
    ("version 1\n" + ROW.replace("\t4\t2\t", "\t4\t3\t"), 2, r"goal_y=3 is outside .*height 3"),
    ("version 1\n\n" + ROW.replace("\t4\t2\t", "\t9\t2\t"), 3, r"goal_x=9 is outside"),
])
def test_read_scen_malformed(tmp_path, text, line, match):
    p = _write(tmp_path, "bad.scen", text)
    with _raises_at(p, line, match):
        jio.read_scen(p)


def test_missing_file_raises_oserror(tmp_path):
    with pytest.raises(FileNotFoundError):
        jio.read_map(tmp_path / "nope.map")


# --------------------------------------------------------------------------------------------
# Real MovingAI data (skipped when ../shared/data is absent)
# --------------------------------------------------------------------------------------------

REAL = [  # map, scen, shape, scenario count
    ("random-32-32-10.map", "random-32-32-10-random-1.scen", (32, 32), 461),
    ("arena.map", "arena.map.scen", (49, 49), 130),
]


@pytest.fixture(scope="module")
def movingai():
    if not MOVINGAI.is_dir():
        pytest.skip(f"MovingAI data not found at {MOVINGAI}")
    return MOVINGAI


@pytest.mark.parametrize("map_file, scen_file, shape, count", REAL)
def test_real_movingai_files(movingai, map_file, scen_file, shape, count):
    grid = jio.read_map(movingai / map_file)
    scen = jio.read_scen(movingai / scen_file)
    assert grid.shape == shape and grid.dtype == bool
    assert 0 < grid.sum() < grid.size
    assert len(scen) == count
    h, w = shape
    for s in scen:
        assert s.map_name == map_file and (s.height, s.width) == shape
        assert not grid[s.start_cell] and not grid[s.goal_cell]
        assert s.start == ref.cell_centre(shape, *s.start_cell)
        assert s.goal == ref.cell_centre(shape, *s.goal_cell)
        assert 0 < s.start[0] < w and 0 < s.start[1] < h
    # Roughly 20 scenarios in all (10 per map, spread over the buckets) against the reference.
    rng = np.random.default_rng(0)
    for i in rng.choice(len(scen), size=10, replace=False):
        s = scen[i]
        d = ref.octile_dijkstra(grid, s.start_cell, s.goal_cell)
        assert d == pytest.approx(s.optimal_length, abs=1e-4), (scen_file, i, s)


def test_real_arena_border_and_first_row(movingai):
    # arena.map: a ring of trees 'T' around the map; the first scenario is (19, 26) -> (19, 29).
    grid = jio.read_map(movingai / "arena.map")
    assert grid[0].all() and grid[-1].all()
    s = jio.read_scen(movingai / "arena.map.scen")[0]
    assert s.start_cell == (26, 19) and s.goal_cell == (29, 19)
    assert s.start == (19.5, 49 - 26 - 0.5) and s.goal == (19.5, 49 - 29 - 0.5)
    assert s.optimal_length == pytest.approx(3.0)


def test_read_map_byte_order_mark_and_missing_type_line(tmp_path):
    want = jio.read_map(_write(tmp_path, "plain.map", TINY_MAP))
    bom = tmp_path / "bom.map"
    bom.write_bytes(b"\xef\xbb\xbf" + TINY_MAP.encode())
    np.testing.assert_array_equal(jio.read_map(bom), want)
    no_type = TINY_MAP.replace("type octile\n", "")
    np.testing.assert_array_equal(jio.read_map(_write(tmp_path, "nt.map", no_type)), want)
    # Line numbers in messages follow the file as written (the map's first row is line 4).
    with _raises_at(tmp_path / "nt2.map", 4, "map row 0 has 4 characters"):
        jio.read_map(_write(tmp_path, "nt2.map", no_type.replace(".@.GT", ".@.G")))
