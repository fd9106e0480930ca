"""Tests of ocean charts (jaxabc.ocean, jaxabc.io.read_currents) on synthetic NetCDF files and,
when present, the shared HYCOM files."""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import currents, ocean
from jaxabc import io as jio

try:
    from . import reference
except ImportError:  # tests/ is not a package: pytest puts tests/ itself on sys.path
    import reference

xr = pytest.importorskip("xarray")

CURRENTS = Path(__file__).resolve().parents[2] / "shared" / "data" / "currents"
GOM = CURRENTS / "gulf_of_mexico_2020-11-17_fixed_cur_small.nc"
GLBY = CURRENTS / "hycom_glby_930_2019030712_t003_uv3z.nc"

travel_time = jax.jit(currents.travel_time, static_argnames=("max_crab", "samples", "extra"))


def lonlat_ds(h=6, w=8, *, t=1, names=("water_u", "water_v"), std=True, ascending=True,
              land=((0, 0), (0, 1)), depth=2, u0=0.2, time_units="hours since 2020-01-01"):
    """A small lon/lat dataset (time, depth, lat, lon) with NaN land at ``land`` cells
    (given as (row-from-north, col))."""
    lat = 20.0 + 0.05 * np.arange(h)
    lon = -90.0 + 0.05 * np.arange(w)
    u = np.full((t, depth, h, w), u0)
    v = np.zeros((t, depth, h, w))
    u += 0.1 * np.arange(t)[:, None, None, None]  # the current strengthens with time
    v[:, 1] = 0.3  # the second level differs
    for r, c in land:
        u[..., h - 1 - r, c] = np.nan  # the dataset is south-first when ascending
        v[..., h - 1 - r, c] = np.nan
    if not ascending:
        lat, u, v = lat[::-1], u[..., ::-1, :], v[..., ::-1, :]
    attrs = [{"standard_name": "eastward_sea_water_velocity", "units": "m/s"},
             {"standard_name": "northward_sea_water_velocity", "units": "m/s"}]
    if not std:
        attrs = [{}, {}]
    dims = ("time", "depth", "lat", "lon")
    ds = xr.Dataset(
        {names[0]: (dims, u, attrs[0]), names[1]: (dims, v, attrs[1])},
        coords={"time": ("time", 3.0 * np.arange(t), {"units": time_units}),
                "depth": ("depth", np.arange(depth) * 10.0, {"axis": "Z"}),
                "lat": ("lat", lat, {"standard_name": "latitude", "units": "degrees_north"}),
                "lon": ("lon", lon, {"standard_name": "longitude", "units": "degrees_east"})})
    return ds


def write(ds, path, **kw):
    ds.to_netcdf(path, engine="h5netcdf", **kw)
    return path


def test_names_and_nan_land(tmp_path):
    for names, std in ((("water_u", "water_v"), True), (("uo", "vo"), False),
                       (("a", "b"), True), (("u", "v"), False)):
        p = write(lonlat_ds(names=names, std=std), tmp_path / f"{names[0]}.nc")
        c = jio.read_currents(p)
        assert c.names == names and c.kind == "lonlat" and c.shape == (6, 8)
        assert c.land[0, 0] and c.land[0, 1] and c.land.sum() == 2  # row 0 = north
        np.testing.assert_allclose(c.u[0][~c.land], 0.2, rtol=1e-6)
        # 0.05 deg of latitude is about 5.5 km; east-west shrinks with cos(lat0)
        assert 5500 < c.dy < 5560 and abs(c.dx / c.dy - math.cos(math.radians(20.125))) < 0.01


def test_missing_variables_lists_what_the_file_has(tmp_path):
    ds = lonlat_ds(names=("speed", "dir"), std=False)
    with pytest.raises(ValueError, match=r"no velocity variables.*speed.*dir"):
        jio.read_currents(write(ds, tmp_path / "bad.nc"))


def test_packed_int16_fill_values(tmp_path):
    ds = lonlat_ds(land=((2, 3),))
    enc = {n: {"dtype": "int16", "scale_factor": 0.001, "_FillValue": -30000}
           for n in ("water_u", "water_v")}
    p = write(ds, tmp_path / "packed.nc", encoding=enc)
    with xr.open_dataset(p, mask_and_scale=False) as raw:  # really stored packed
        assert raw["water_u"].dtype == np.int16 and int(raw["water_u"].min()) == -30000
    c = jio.read_currents(p)
    assert c.land.sum() == 1 and c.land[2, 3]
    np.testing.assert_allclose(c.u[0][~c.land], 0.2, atol=1e-6)


def test_netcdf3_and_descending_latitude(tmp_path):
    a = jio.read_currents(write(lonlat_ds(), tmp_path / "a.nc"))
    ds = lonlat_ds(ascending=False)
    ds.to_netcdf(tmp_path / "b.nc", engine="scipy", format="NETCDF3_64BIT")
    b = jio.read_currents(tmp_path / "b.nc")
    np.testing.assert_array_equal(a.land, b.land)
    np.testing.assert_array_equal(a.y, b.y)
    assert a.y[0] > a.y[-1]


def test_undecodable_times_and_stacks(tmp_path):
    ds = lonlat_ds(t=4, time_units="hours since analysis")
    p = write(ds, tmp_path / "tau.nc")
    with pytest.raises(ValueError):
        xr.open_dataset(p)  # xarray alone cannot decode it
    c = jio.read_currents(p, time=None)
    np.testing.assert_allclose(c.t_seconds, [0, 3 * 3600, 6 * 3600, 9 * 3600])
    assert c.time_units == "hours since analysis"
    c2 = jio.read_currents(p, time=slice(1, 3))
    np.testing.assert_allclose(c2.t_seconds, [0, 3 * 3600])
    np.testing.assert_allclose(c2.u[:, 3, 3], [0.3, 0.4], rtol=1e-6)
    one = jio.read_currents(p, time=2)
    np.testing.assert_allclose(one.u[0, 3, 3], 0.4, rtol=1e-6)
    with pytest.raises(ValueError, match="time: index 9"):
        jio.read_currents(p, time=9)
    # Calendar times decode.
    d = jio.read_currents(write(lonlat_ds(t=2), tmp_path / "cal.nc"), time=None)
    assert str(d.times[1]).startswith("2020-01-01T03")


def test_depth_levels(tmp_path):
    p = write(lonlat_ds(), tmp_path / "z.nc")
    assert np.nanmax(np.abs(jio.read_currents(p).v)) == 0
    c = jio.read_currents(p, depth=1)
    assert c.depth == 10.0 and np.allclose(c.v[0][~c.land], 0.3)


def projected_ds(h=10, w=12, *, frac_land=0.0, seed=0, t=1, km=False):
    rng = np.random.default_rng(seed)
    x = np.arange(w) * 2000.0 + 5e5
    y = np.arange(h) * 2000.0 - 3e6
    u = np.full((t, h, w), 0.3)
    v = np.full((t, h, w), -0.1)
    mask = rng.random((h, w)) < frac_land
    u[:, mask] = np.nan
    v[:, mask] = np.nan
    s = 1e-3 if km else 1.0
    return xr.Dataset(
        {"ux": (("time", "y", "x"), u, {"standard_name": "x_sea_water_velocity"}),
         "vy": (("time", "y", "x"), v, {"standard_name": "y_sea_water_velocity"})},
        coords={"time": ("time", np.arange(t) * 1.0, {"units": "days since 2000-01-01"}),
                "x": ("x", x * s, {"standard_name": "projection_x_coordinate",
                                   "units": "km" if km else "m"}),
                "y": ("y", y * s, {"standard_name": "projection_y_coordinate",
                                   "units": "km" if km else "m"})}), mask


def test_projected_grid_in_km(tmp_path):
    ds, _ = projected_ds(km=True)
    c = jio.read_currents(write(ds, tmp_path / "xy.nc"))
    assert c.kind == "xy" and c.dx == pytest.approx(2000) and c.dy == pytest.approx(2000)
    assert c.scale_error == 0 and c.x[0] == pytest.approx(5e5)
    s = c.scene((5e5 + 1000, -3e6 + 1000), (5e5 + 21000, -3e6 + 17000), usv_speed=1.0)
    assert s.shape == (10, 12)
    np.testing.assert_allclose(np.asarray(s.start), [1.0, 1.0], atol=1e-6)
    # 0.3 m/s east in 2 km cells = 0.54 cells per hour
    assert ocean.TIME_UNIT == 3600
    np.testing.assert_allclose(np.asarray(s.current)[3, 3], [0.54, -0.18], rtol=1e-5)
    np.testing.assert_allclose(c.to_geo(np.asarray(s.goal)), (5e5 + 21000, -3e6 + 17000),
                               atol=0.05)


def test_bad_charts_and_points(tmp_path):
    ds = lonlat_ds()
    all_land = ds.copy(deep=True)
    all_land["water_u"][:] = np.nan
    with pytest.raises(ValueError, match="land: every cell"):
        jio.read_currents(write(all_land, tmp_path / "land.nc"))
    c = jio.read_currents(write(ds, tmp_path / "ok.nc"))
    west, north = c.x[0], c.y[0]
    with pytest.raises(ValueError, match="start: .* on land"):
        c.scene((west, north), (c.x[5], c.y[4]), usv_speed=1.0)
    with pytest.raises(ValueError, match="goal: .* outside the chart"):
        c.scene((c.x[5], c.y[4]), (west - 1, north), usv_speed=1.0)
    with pytest.raises(ValueError, match="usv_speed: 0.1 m/s is not faster"):
        c.scene((c.x[5], c.y[4]), (c.x[2], c.y[2]), usv_speed=0.1)
    with pytest.raises(ValueError, match="margin"):
        c.scene((c.x[5], c.y[4]), (c.x[2], c.y[2]), usv_speed=1.0, margin=1e5)
    with pytest.raises(ValueError, match="refine"):
        c.scene((c.x[5], c.y[4]), (c.x[2], c.y[2]), usv_speed=1.0, refine=0)


def free_cells_avoid_land(chart, scene, refine, n=5):
    """Independent check: points spread over every free scene cell (edges included) lie in
    water cells of the chart's own mask."""
    grid = np.asarray(scene.grid)
    h, w = grid.shape
    rr, cc = np.nonzero(~grid)
    f = np.linspace(0, 1, n)
    fx, fy = np.meshgrid(f, f)
    x = cc[:, None] + fx.reshape(-1)[None]
    y = (h - rr - 1)[:, None] + fy.reshape(-1)[None]
    geo = chart.to_geo(np.stack([x, y], -1), refine=refine)
    # Points exactly on a chart cell edge may count to either side: nudge inwards.
    return not np.any(chart.on_land(geo + 1e-9 * (0.5 - np.stack([fx, fy], -1).reshape(1, -1, 2))))


def test_scene_blocks_land_with_refine(tmp_path):
    ds, mask = projected_ds(h=9, w=11, frac_land=0.28, seed=3)
    c = jio.read_currents(write(ds, tmp_path / "xy.nc"))
    assert np.array_equal(c.land, mask[::-1])
    water = np.argwhere(~c.land)
    (r0, c0), (r1, c1) = water[0], water[-1]
    for refine in (1, 3):
        s = c.scene((c.x[c0], c.y[r0]), (c.x[c1], c.y[r1]), usv_speed=1.0, refine=refine)
        assert s.shape == (9 * refine, 11 * refine)
        assert free_cells_avoid_land(c, s, refine)
        assert np.asarray(s.grid).sum() == c.land.sum() * refine ** 2


def test_lonlat_scene_round_trip_and_blocking(tmp_path):
    c = jio.read_currents(write(lonlat_ds(h=6, w=8, land=((0, 0), (2, 4), (5, 7))),
                                tmp_path / "a.nc"))
    start, goal = (c.x[1], c.y[4]), (c.x[6], c.y[1])
    for refine in (1, 2):
        s = c.scene(start, goal, usv_speed=1.0, refine=refine)
        np.testing.assert_allclose(c.to_geo(np.asarray(s.start)), start, atol=1e-6)
        np.testing.assert_allclose(c.to_geo(np.asarray(s.goal)), goal, atol=1e-6)
        assert free_cells_avoid_land(c, s, refine)
        # cells are square: the scene spans the chart in metres
        hh, ww = s.shape
        size = c.cell_size(refine)
        assert 0 <= ww * size - 8 * c.dx < size and 0 <= hh * size - 6 * c.dy < size


def reference_time(path, series, times, speed, ds=0.005):
    """Independent integration: sample the path finely, step in time with the current
    interpolated (bilinear, linear in time, clamped) at the current position and time."""
    path = np.asarray(path, np.float64)
    series = np.asarray(series, np.float64)
    times = np.asarray(times, np.float64)
    nt, h, w = series.shape[:3]

    def cur(p, t):
        gx = min(max(p[0] - 0.5, 0), w - 1)
        gy = min(max(h - 0.5 - p[1], 0), h - 1)
        c0, r0 = min(int(gx), w - 2), min(int(gy), h - 2)
        fx, fy = gx - c0, gy - r0
        k = int(np.clip(np.searchsorted(times, t, "right") - 1, 0, nt - 2))
        ft = min(max((t - times[k]) / (times[k + 1] - times[k]), 0), 1)
        out = 0
        for kk, wt in ((k, 1 - ft), (k + 1, ft)):
            f = series[kk]
            out = out + wt * ((1 - fy) * ((1 - fx) * f[r0, c0] + fx * f[r0, c0 + 1])
                              + fy * ((1 - fx) * f[r0 + 1, c0] + fx * f[r0 + 1, c0 + 1]))
        return out

    t = 0.0
    for a, b in zip(path[:-1], path[1:], strict=True):
        d = b - a
        length = math.hypot(*d)
        e = d / length
        n = max(2, int(math.ceil(length / ds)))
        for i in range(n):
            c = cur(a + (i + 0.5) / n * d, t)
            cross = c[0] * e[1] - c[1] * e[0]
            s = c @ e + math.sqrt(speed ** 2 - cross ** 2)
            t += length / n / s
    return t


def test_time_varying_travel_time_matches_reference():
    rng = np.random.default_rng(1)
    h, w = 6, 7
    series = rng.normal(0, 0.25, (3, h, w, 2)).astype(np.float32)
    times = np.array([-1.0, 2.0, 5.0], np.float32)
    s = jaxabc.Scene.from_grid(np.zeros((h, w), bool), (0.5, 0.5), (6.5, 5.5),
                               current=series, current_times=times, usv_speed=1.0)
    assert s.current_series.shape == (3, h, w, 2)
    np.testing.assert_allclose(np.asarray(s.current), series[0] * 2 / 3 + series[1] / 3,
                               rtol=1e-5, atol=1e-6)
    path = jnp.asarray([[0.5, 0.5], [3.0, 4.0], [6.5, 5.5]])
    got = float(travel_time(path, s, samples=4, extra=60))
    want = reference_time(path, series, times, 1.0, ds=0.02)
    assert got == pytest.approx(want, rel=2e-3)
    # A stack of identical layers sails like the snapshot.
    same = jaxabc.Scene.from_grid(np.zeros((h, w), bool), (0.5, 0.5), (6.5, 5.5),
                                  current=np.stack([series[0]] * 2), current_times=[0, 1])
    snap = s.replace(current=jnp.asarray(series[0]), current_series=None, current_times=None)
    assert float(travel_time(path, same)) == pytest.approx(float(travel_time(path, snap)),
                                                           rel=1e-5)


def test_time_stack_scene_from_chart(tmp_path):
    p = write(lonlat_ds(t=3, land=()), tmp_path / "t.nc")
    c = jio.read_currents(p, time=None)
    s = c.scene((c.x[1], c.y[3]), (c.x[6], c.y[3]), usv_speed=1.0, departure=3 * 3600.0)
    np.testing.assert_allclose(np.asarray(s.current_times), [-3, 0, 3])
    scale = 3600 / c.cell_size()
    np.testing.assert_allclose(np.asarray(s.current)[2, 2, 0], 0.3 * scale, rtol=1e-5)
    s2 = c.scene((c.x[1], c.y[3]), (c.x[6], c.y[3]), usv_speed=1.0,
                 departure="2020-01-01T03:00")
    np.testing.assert_array_equal(np.asarray(s2.current_times), np.asarray(s.current_times))
    with pytest.raises(ValueError, match="departure"):
        c.scene((c.x[1], c.y[3]), (c.x[6], c.y[3]), usv_speed=1.0, departure=1e6)


@pytest.mark.skipif(not GOM.exists(), reason="shared HYCOM data not available")
def test_shared_files_open():
    g = jio.read_currents(GOM)
    assert g.kind == "lonlat" and g.shape == (51, 51) and g.names == ("water_u", "water_v")
    assert 0.17 < g.land.mean() < 0.21 and g.depth == 0.0
    sp = g.speed_at(0)
    assert 0.002 < np.nanmin(sp) and np.nanmax(sp) < 0.7
    b = jio.read_currents(GLBY)  # NetCDF3, undecodable 'tau'
    assert b.shape == (33, 18) and not b.land.any() and 1.5 < np.nanmax(b.speed_at(0)) < 1.6
    assert str(b.times[0]).startswith("2019-03-07T15")


@pytest.mark.skipif(not GOM.exists(), reason="shared HYCOM data not available")
def test_gulf_of_mexico_plans(small_cfg):
    chart = jio.read_currents(GOM)
    start, goal, speed = (-96.3, 21.1), (-97.6, 22.9), 0.5
    scene = chart.scene(start, goal, usv_speed=speed, margin=0.2 * chart.cell_size())
    runs = {}
    for objective in ("length", "time"):
        r = jaxabc.solve(scene, config=small_cfg.replace(objective=objective))
        assert bool(r.feasible)
        path = chart.to_geo(np.asarray(r.path, np.float64))
        np.testing.assert_allclose(path[0], start, atol=1e-5)
        np.testing.assert_allclose(path[-1], goal, atol=1e-5)
        # never in a land/no-data cell of the file's own mask (dense sampling)
        dense = np.concatenate([np.linspace(a, b, 50) for a, b in zip(path[:-1], path[1:],
                                                                     strict=True)])
        assert not chart.on_land(dense).any()
        hours = chart.seconds(float(r.travel_time)) / 3600
        ref = reference.chart_time(chart, path, speed) / 3600
        assert hours == pytest.approx(ref, rel=0.02)
        runs[objective] = hours
    assert runs["time"] <= runs["length"]


def test_plot_chart(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxabc import plot

    c = jio.read_currents(write(lonlat_ds(land=((0, 0), (1, 1))), tmp_path / "p.nc"))
    ax = plot.chart(c, title="t")
    ax.figure.canvas.draw()
    labels = [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels()]
    assert any("°W" in s for s in labels) and any("°N" in s for s in labels)
    assert len(ax.images) == 2 and len(ax.collections) == 1  # speed, land; arrows
    plt.close(ax.figure)


def test_solve_in_a_time_varying_current(small_cfg):
    from conftest import tiny_grid

    g = tiny_grid()
    h, w = g.shape
    xx = np.arange(w) + 0.5
    # An eastward current that turns westward over the voyage.
    layers = np.zeros((3, h, w, 2), np.float32)
    layers[..., 0] = np.array([0.6, 0.0, -0.6])[:, None, None] * np.sin(xx / w * np.pi)
    times = np.array([0.0, 8.0, 16.0], np.float32)
    s = jaxabc.Scene.from_grid(g, (0.5, 7.5), (7.5, 0.5), current=layers, current_times=times)
    r = jaxabc.solve(s, config=small_cfg.replace(objective="time"))
    assert bool(r.feasible)
    want = reference_time(np.asarray(r.path), layers, times, 1.0, ds=0.01)
    assert float(r.travel_time) == pytest.approx(want, rel=0.02)


def test_example_says_when_the_file_is_absent(tmp_path):
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(root / "examples" / "gulf_of_mexico.py"),
                           str(tmp_path / "missing.nc")], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2
    assert "not found" in proc.stderr and "../shared/data/currents" in proc.stderr


def test_point_in_water_next_to_land_names_the_problem(tmp_path):
    c = jio.read_currents(write(lonlat_ds(land=((2, 3),)), tmp_path / "n.nc"))
    # just east of the land cell's edge, in water, inside the scene's margin
    p = (c.x[3] + c.ddeg_x / 2 + 1e-4, c.y[2])
    assert not c.on_land(p)
    with pytest.raises(ValueError, match="start: .*too close to land"):
        c.scene(p, (c.x[7], c.y[5]), usv_speed=1.0, margin=0.3 * c.cell_size())


def test_current_along_a_coast_is_the_waters():
    """A uniform 0.3 m/s east current with a block of land: inside the scene the current is
    bilinear between cell centres, and within half a cell of the coast it is still the
    water's 0.3 m/s (bilinear between water cells alone, as tests/reference.py's chart_time
    takes it): a land cell's centre carries the mean of its water neighbours, not 0."""
    h, w = 8, 10
    u = np.full((h, w), 0.3)
    v = np.zeros((h, w))
    u[3:5, 4:7] = np.nan  # land, rows from the north
    v[3:5, 4:7] = np.nan
    chart = ocean.Chart(u, v, 1000.0 * np.arange(w), 1000.0 * np.arange(h)[::-1], kind="xy")
    scene = chart.scene((500.0, 6500.0), (8500.0, 500.0), usv_speed=1.0)
    g = np.asarray(scene.grid)
    hh, ww = g.shape
    pts = []
    for r in range(hh):  # water cells with land 4-adjacent: 0.4 cells from the centre towards it
        for c in range(ww):
            if g[r, c]:
                continue
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                if 0 <= r + dr < hh and 0 <= c + dc < ww and g[r + dr, c + dc]:
                    pts.append((c + 0.5 + 0.4 * dc, hh - r - 0.5 - 0.4 * dr))
    assert len(pts) >= 10
    got = np.asarray(currents.current_at(jnp.asarray(pts, jnp.float32), scene.current))
    got = got * chart.cell_size() / ocean.TIME_UNIT  # cells per hour -> m/s
    np.testing.assert_allclose(got[:, 0], 0.3, atol=1e-5)
    np.testing.assert_allclose(got[:, 1], 0.0, atol=1e-6)
