"""The ``jaxabc`` command line, called in-process (main(argv)), plus one run of the entry point.

The configs match tests/conftest.py's small_cfg and shapes, so the solves reuse compilations.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from conftest import tiny_grid

import jaxabc
from jaxabc import io
from jaxabc.cli import main

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--config", "num_sources=12", "waypoints=6", "iterations=40", "polish=0"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    g = tiny_grid()
    (d / "tiny.map").write_text("type octile\nheight 8\nwidth 8\nmap\n" + "".join(
        "".join("@" if b else "." for b in row) + "\n" for row in g))
    import matplotlib.image as mpimg

    img = np.ones((8, 8, 3))
    img[g] = 0.0
    mpimg.imsave(d / "tiny.png", img)
    return d


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def planned(files):
    out = files / "plan.json"
    code = main(["plan", str(files / "tiny.map"), "--start", "0.5,7.5", "--goal", "7.5,0.5",
                 *SMALL, "--out", str(out), "--plot", str(files / "plan.png"), "-q"])
    return code, out


def test_plan_writes_plan_and_picture(planned, files, small_cfg, tiny_scene, capsys):
    code, out = planned
    assert code == 0
    d = json.loads(out.read_text())
    assert d["feasible"] is True and d["path"][0] == [0.5, 7.5] and d["path"][-1] == [7.5, 0.5]
    # The file's length is the length of its own path (summed here independently).
    p = np.asarray(d["path"])
    assert abs(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() - d["length"]) < 1e-3
    assert d["config"] == {"num_sources": 12, "waypoints": 6, "iterations": 40, "polish": 0}
    np.testing.assert_array_equal(np.asarray(io.load_scene(out).grid), tiny_grid())
    assert (files / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The same map as an image (dark = blocked) plans the same path; --json for scripts.
    code, stdout, err = _run(capsys, ["plan", str(files / "tiny.png"), "--start", "0.5,7.5",
                                      "--goal", "7.5,0.5", *SMALL, "--json", "-q"])
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["path"] == d["path"] and doc["feasible"] is True and doc["shape"] == [8, 8]
    # A scene file works as MAP, and --start overrides it (same grid, same solve shape).
    io.save_scene(tiny_scene, files / "scene.json")
    code, stdout, _ = _run(capsys, ["plan", str(files / "scene.json"), "--start", "0.5,5.5",
                                    *SMALL, "--json", "-q"])
    assert code == 0 and json.loads(stdout)["path"][0] == [0.5, 5.5]


def test_simulate_reads_the_plan(planned, files, capsys):
    # The plan written by `jaxabc plan` carries its scene. (Still water and no movers keep the
    # compilation cheap; the rules and movers are tested in test_avoidance.py.)
    plan = planned[1]
    code, stdout, err = _run(capsys, ["simulate", str(plan), "--rollouts", "3", "--chunk", "2",
                                      "--gif", str(files / "run.gif"), "--frames", "8", "--json",
                                      "-q"])
    assert code == 0, err
    d = json.loads(stdout)
    assert d["rollouts"] == 3 and d["gif"] == str(files / "run.gif")
    assert d["success_rate"] == 1.0 and d["collision_rate"] == 0.0
    # Nominal speed 1 in still water: the mission takes the path's length (within a step).
    length = json.loads(plan.read_text())["length"]
    assert abs(d["mean_arrival_time"] - length) <= 0.1 + 1e-3
    assert d["rule_steps"]["keep"] == sum(d["rule_steps"].values()) > 0
    assert d["min_separation"] is None  # no movers
    from PIL import Image

    with Image.open(files / "run.gif") as im:
        assert im.n_frames == 8


def test_plan_on_a_lonlat_chart_writes_geojson(files, capsys):
    xr = pytest.importorskip("xarray")  # the ocean extra
    pytest.importorskip("h5netcdf")
    # An 8x8 chart near the equator (square cells) whose land is tiny_grid, in still water, so
    # that the scene has the tiny scene's shape (the solve is already compiled).
    g = tiny_grid()
    lat = 0.01 * (np.arange(8)[::-1] - 3.5)  # north first, centred on the equator
    u = np.where(g, np.nan, 0.0)[None, None]

    def write(lon_step):
        ds = xr.Dataset({"water_u": (("time", "depth", "lat", "lon"), u),
                         "water_v": (("time", "depth", "lat", "lon"), u.copy())},
                        coords={"lat": lat, "lon": -30.0 + lon_step * np.arange(8),
                                "depth": [0.0], "time": [0.0]})
        ds["water_u"].attrs["standard_name"] = "eastward_sea_water_velocity"
        ds["water_v"].attrs["standard_name"] = "northward_sea_water_velocity"
        ds.to_netcdf(files / "tiny.nc", engine="h5netcdf")
        return io.read_currents(files / "tiny.nc")

    c = write(0.01)
    chart = write(0.01 * c.dy / c.dx * (1 + 1e-9))  # square data cells: one scene cell each
    start, goal = chart.to_geo([[0.5, 7.5], [7.5, 0.5]])
    out = files / "route.geojson"
    code, stdout, err = _run(capsys, [
        "plan", str(files / "tiny.nc"), "--start", f"{start[0]},{start[1]}", "--goal",
        f"{goal[0]},{goal[1]}", "--speed", "1.0", *SMALL, "--out", str(out), "--json", "-q"])
    assert code == 0, err
    doc = json.loads(stdout)
    assert doc["shape"] == [8, 8] and doc["feasible"] is True
    gj = json.loads(out.read_text())
    assert gj["type"] == "Feature" and gj["geometry"]["type"] == "LineString"
    coords = np.asarray(gj["geometry"]["coordinates"])
    np.testing.assert_allclose(coords[0], start, atol=1e-9)
    np.testing.assert_allclose(coords[-1], goal, atol=1e-9)
    assert np.all((coords[:, 0] >= -30.0 - 1e-9) & (coords[:, 0] <= -29.92))  # degrees east
    # Western longitudes (a leading '-') work without '='; simulate reads the GeoJSON plan.
    assert doc["start"] == [0.5, 7.5] and io.load_scene(out).shape == (8, 8)
    code, _, err = _run(capsys, ["plan", str(files / "tiny.nc"), "--start", "0,0", "--goal",
                                 "1,1"])
    assert code == 2 and "--speed is required" in err


def test_bench_prints_a_table(capsys):
    # The shapes of tests/test_solve.py's batch (3 scenes of 20x20, small_cfg).
    code, stdout, err = _run(capsys, ["bench", "--sizes", "20", "--batch", "3", "--repeats",
                                      "1", *SMALL, "-q", "--json"])
    assert code == 0, err
    d = json.loads(stdout)
    (row,) = d["rows"]
    assert row["size"] == "20x20" and row["batch"] == 3
    assert row["plans_per_s"] == pytest.approx(3 / row["batch_s"])
    code, stdout, _ = _run(capsys, ["bench", "--sizes", "20", "--batch", "3", "--repeats", "1",
                                    *SMALL, "--quiet"])
    assert code == 0 and stdout == ""


@pytest.mark.parametrize("argv, pattern", [
    (["plan", "MAP", "--start", "1,2"], "MAP: no such file"),
    (["plan", "{d}/tiny.map", "--start", "0.5"], "argument --start: expected X,Y"),
    (["plan", "{d}/tiny.map", "--start", "0.5,7.5"], "--goal X,Y is required"),
    (["plan", "{d}/tiny.map", "--start", "2.5,5.5", "--goal", "7.5,0.5"],
     r"start: \(2.5, 5.5\) lies in blocked cell \(row 2, col 2\)"),
    (["plan", "{d}/tiny.map", "--start", "0.5,7.5", "--goal", "7.5,0.5", "--config", "bees=3"],
     "'bees' is not a Config field"),
    (["plan", "{d}/tiny.map", "--start", "0.5,7.5", "--goal", "7.5,0.5", "--config",
      "variant=best"], "Config.variant"),
    (["plan", "{d}/bad.json"], r"bad.json, line 2, column \d+: not valid JSON"),
    (["simulate", "{d}/tiny.map"], "not valid JSON"),
    (["simulate", "x.json", "--rollouts", "0"], "--rollouts: expected a positive integer"),
    (["bench", "--sizes", "a"], "--sizes: expected sizes"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["plan", "--quiet", "--verbose", "m"], "not allowed with argument"),
])
def test_user_errors_are_one_line_and_status_2(files, capsys, argv, pattern):
    import re

    (files / "bad.json").write_text('{\n  "format" "jaxabc-scene"\n}')
    code, out, err = _run(capsys, [a.format(d=files) for a in argv])
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("jaxabc: error: "), err
    assert re.search(pattern, err), err


def test_help_everywhere(capsys):
    for argv in (["--help"], ["plan", "--help"], ["simulate", "--help"], ["bench", "--help"]):
        code, out, _ = _run(capsys, argv)
        assert code == 0 and out.startswith("usage: jaxabc")
    assert _run(capsys, ["--version"])[1].strip() == f"jaxabc {jaxabc.__version__}"
    code, out, _ = _run(capsys, [])
    assert code == 2 and "plan" in out


def test_installed_entry_point():
    """One subprocess: the console script pyproject.toml declares (or, where this checkout is
    not the installed one, its target run the same way pip's wrapper does)."""
    text = (ROOT / "pyproject.toml").read_text()
    assert 'jaxabc = "jaxabc.cli:main"' in text.split("[project.scripts]")[1].split("[")[0]
    script = Path(sys.executable).parent / "jaxabc"
    installed = script.exists() and str(ROOT) in subprocess.run(
        [sys.executable, "-c", "import jaxabc; print(jaxabc.__file__)"], capture_output=True,
        text=True, env=dict(os.environ, PYTHONPATH="")).stdout
    cmd = [str(script)] if installed else [
        sys.executable, "-c", "import sys; from jaxabc.cli import main; sys.exit(main())"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(cmd + ["plan", "nowhere.map", "--start", "1,1", "--goal", "2,2"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr == "jaxabc: error: nowhere.map: no such file\n"
    assert "Traceback" not in proc.stderr
