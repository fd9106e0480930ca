"""Scene and result files (jaxabc.formats, re-exported by jaxabc.io)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import tiny_grid

import jaxabc
from jaxabc import currents, io


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)  # bit for bit (inf == inf too)


@pytest.fixture(scope="module")
def rich_scene():
    """Tiny map with a non-uniform current, two movers and a padding slot, odd margin."""
    g = tiny_grid()
    movers = jaxabc.Movers.random_walk([[1.5, 5.5], [6.5, 1.7]], radius=[0.3, 0.45],
                                       step=0.37, key=jax.random.key(3))
    movers = movers.concat(jaxabc.Movers.constant_velocity([[6.3, 6.1]], [[0.1, -0.2]]))
    movers = movers.pad(4)
    return jaxabc.Scene.from_grid(g, (0.5, 7.5), (7.5, 0.5), margin=0.13,
                                  current=currents.vortex((4.0, 4.0), 0.3),
                                  usv_speed=1.3, movers=movers)


def test_scene_round_trip_is_bit_exact(rich_scene, tmp_path):
    p = tmp_path / "s.json"
    io.save_scene(rich_scene, p)
    loaded = io.load_scene(p)
    _leaves_equal(rich_scene, loaded)
    d = json.loads(p.read_text())
    assert d["format"] == "jaxabc-scene" and d["version"] == 1
    assert d["grid"]["rows"][4] == "@@@@@.@@"  # the wall with its gap at col 5, row 4
    assert len(d["movers"]) == 4 and d["movers"][3]["live"] is False
    assert d["margin"] == 0.13  # shortest float32 decimal, not 0.12999999523...


def test_time_varying_current_round_trips(tmp_path):
    g = tiny_grid()
    rng = np.random.default_rng(0)
    layers = rng.normal(0, 0.2, (3, 8, 8, 2)).astype(np.float32)
    scene = jaxabc.Scene.from_grid(g, (0.5, 7.5), (7.5, 0.5), current=layers,
                                   current_times=[-1.0, 2.5, 7.0])
    io.save_scene(scene, tmp_path / "t.json")
    d = json.loads((tmp_path / "t.json").read_text())
    assert d["current"]["times"] == [-1.0, 2.5, 7.0]
    assert np.asarray(d["current"]["u"]).shape == (3, 8, 8)
    loaded = io.load_scene(tmp_path / "t.json")
    _leaves_equal(scene, loaded)
    # The current at the departure (time 0) is 1/3.5 of the way from layer 0 to layer 1.
    np.testing.assert_allclose(np.asarray(loaded.current),
                               layers[0] + (layers[1] - layers[0]) / 3.5, atol=1e-6)


def test_saved_scene_solves_identically(tiny_scene, small_cfg, key, tmp_path):
    p = tmp_path / "tiny.json"
    io.save_scene(tiny_scene, p)
    a = jaxabc.solve(tiny_scene, key=key, config=small_cfg)
    b = jaxabc.solve(io.load_scene(p), key=key, config=small_cfg)
    _leaves_equal(a, b)


def test_map_file_reference_and_image_grid(tmp_path):
    g = tiny_grid()
    (tmp_path / "tiny.map").write_text(
        "type octile\nheight 8\nwidth 8\nmap\n"
        + "".join("".join("@" if b else "." for b in row) + "\n" for row in g))
    scene = jaxabc.Scene.from_grid(g, (0.5, 7.5), (7.5, 0.5))
    io.save_scene(scene, tmp_path / "s.json", map_file="tiny.map")
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["grid"] == {"file": "tiny.map"}
    _leaves_equal(scene, io.load_scene(tmp_path / "s.json"))
    with pytest.raises(ValueError, match="different grid"):
        io.save_scene(scene.replace(grid=~scene.grid), tmp_path / "t.json", map_file="tiny.map")

    # An image, built pixel by pixel (RGBA, dark = blocked), reads back as the same grid.
    import matplotlib.image as mpimg

    img = np.ones((8, 8, 4))
    img[g, :3] = 0.1
    mpimg.imsave(tmp_path / "tiny.png", img)
    np.testing.assert_array_equal(io.read_grid(tmp_path / "tiny.png"), g)


@pytest.mark.parametrize("over, pattern, needle", [
    ({"grid": {"rows": ["....", ".@@.", "..x.", "...."]}},
     r"grid.rows\[2\]: unknown character 'x' at column 2", '"..x."'),
    ({"grid": {"rows": ["....", ".@@", "....", "...."]}}, r"grid.rows\[1\]: has 3", '".@@"'),
    ({"start": [1.5, 2.5]}, r"start: .*blocked cell \(row 1, col 1\)", '"start"'),
    ({"version": 7}, r"version: this jaxabc reads version 1, got 7", '"version"'),
    ({"margin": "wide"}, r"margin: expected a number", '"margin"'),
    ({"movers": [{"pos": [0.5, 0.5], "vel": [0, 0], "radius": -1, "speed": 0,
                  "turn_time": 1, "walk": True}]}, r"movers\[0\].radius: must be >= 0", None),
    ({"current": {"u": [[0.0]], "v": [[0.0]]}}, r"current.u: expected shape \(4, 4\)", None),
    ({"colour": "blue"}, r"colour: unknown field", '"colour"'),
])
def test_malformed_scene_names_field_and_line(tmp_path, over, pattern, needle):
    from jaxabc import formats

    d = {"format": "jaxabc-scene", "version": 1,
         "grid": {"rows": ["....", ".@@.", "....", "...."]},
         "start": [0.5, 3.5], "goal": [3.5, 0.5], "margin": 0.1, "movers": []}
    d.update(over)
    p = tmp_path / "bad.json"
    p.write_text(formats._dumps(d))
    with pytest.raises(ValueError, match=pattern) as e:
        io.load_scene(p)
    assert str(e.value).startswith(str(p))
    if needle:  # the line named is the one that holds the offending field
        line = 1 + next(i for i, ln in enumerate(p.read_text().split("\n")) if needle in ln)
        assert f"{p}, line {line}: " in str(e.value)


def test_invalid_json_gives_line_and_column(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{\n  "format": "jaxabc-scene",\n  "version": 1\n  "grid": {}\n}')
    with pytest.raises(ValueError, match=r"line 4, column 3: not valid JSON"):
        io.load_scene(p)
    with pytest.raises(FileNotFoundError):
        io.load_scene(tmp_path / "missing.json")


def test_result_round_trip_scene_and_geojson(tiny_scene, small_cfg, key, tmp_path):
    r = jaxabc.solve(tiny_scene, key=key, config=small_cfg)
    r = r._replace(travel_time=jnp.asarray(jnp.inf, jnp.float32))  # not sailable -> null
    p = tmp_path / "plan.json"
    io.save_result(r, p, scene=tiny_scene, config=small_cfg, meta={"seed": 0})
    d = json.loads(p.read_text())
    assert d["travel_time"] is None and d["feasible"] is True
    assert d["config"] == {"num_sources": 12, "waypoints": 6, "iterations": 40, "polish": 0}
    np.testing.assert_array_equal(np.asarray(d["path"], np.float32), np.asarray(r.path))
    _leaves_equal(r, io.load_result(p))
    _leaves_equal(tiny_scene, io.load_scene(p))  # the plan carries its scene
    assert io.load_config(p) == small_cfg

    # By reference: scene_file relative to the plan's directory.
    (tmp_path / "sub").mkdir()
    io.save_scene(tiny_scene, tmp_path / "scene.json")
    io.save_result(r, tmp_path / "sub" / "plan.json", scene_file=tmp_path / "scene.json")
    assert json.loads((tmp_path / "sub" / "plan.json").read_text())["scene_file"] == \
        "../scene.json"
    _leaves_equal(tiny_scene, io.load_scene(tmp_path / "sub" / "plan.json"))

    class Chart:  # a lon/lat chart: 0.25 degree cells, south-west corner at (10E, 50N)
        def to_geo(self, pts):
            pts = np.asarray(pts)
            return np.stack([10 + 0.25 * pts[:, 0], 50 + 0.25 * pts[:, 1]], -1)

    g = tmp_path / "plan.geojson"
    io.save_result(r, g, chart=Chart())
    gd = json.loads(g.read_text())
    assert gd["type"] == "Feature" and gd["geometry"]["type"] == "LineString"
    path = np.asarray(r.path, np.float64)
    np.testing.assert_allclose(gd["geometry"]["coordinates"],
                               np.c_[10 + path[:, 0] / 4, 50 + path[:, 1] / 4])
    assert gd["properties"]["length"] == d["length"]
    _leaves_equal(r, io.load_result(g))
    with pytest.raises(TypeError, match="chart"):
        io.save_result(r, g, chart=object())


def test_malformed_result(tmp_path):
    p = tmp_path / "plan.json"
    p.write_text('{"format": "jaxabc-result", "version": 1,\n "path": [[0, 0]],\n'
                 ' "waypoints": [[0, 0], [1, 1]]}')
    with pytest.raises(ValueError, match=r"line 2: path: expected an \(M, 2\)"):
        io.load_result(p)
    with pytest.raises(ValueError, match="carries no scene"):
        io.load_scene(p)
