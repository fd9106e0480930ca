"""Ocean charts: plans on real HYCOM files and on generated charts, checked independently.

    python benchmarks/ocean.py [--pairs N] [--iterations N] [--steps T] [--seed S]

For each chart and start/goal pair, plans with ``objective="length"`` and ``"time"`` (iabc)
and checks each plan against the file's own data, without the scene: the path sampled every
~50 m must stay out of the chart's land/no-data cells, start and end at the requested
coordinates, and its reported travel time must match ``tests/reference.py``'s
``chart_time`` (local WGS84 metric, bilinear current between water cells, linear in time).

Charts: the two shared HYCOM files (when ``../shared/data/currents`` exists) and generated
projected x/y charts (3 km cells, a coast, islands, ~28 % land, ``--steps`` hourly steps of
a tidal current over eddies, stored as packed int16 with fill values) that nothing was tuned
on. Water points are drawn at random (``--seed``) at least a third of the chart apart.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import _util  # noqa: E402
import reference as ref  # noqa: E402

import jaxabc  # noqa: E402
from jaxabc import io  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "currents"


def synthetic(path, seed, steps, h=60, w=80, cell=3000.0):
    """Writes a projected chart: polar-stereographic-like x/y metres, packed velocities."""
    import xarray as xr

    rng = np.random.default_rng(seed)
    x = -1.2e6 + cell * np.arange(w)
    y = -2.4e6 + cell * np.arange(h)
    xx, yy = np.meshgrid(np.arange(w), np.arange(h))
    coast = 0.22 * w + 4 * np.sin(yy / 6.0 + rng.uniform(0, 6)) + 3 * np.sin(yy / 2.3)
    land = xx < coast
    for _ in range(9):  # islands
        cx, cy, r = rng.uniform(0.35 * w, w), rng.uniform(0, h), rng.uniform(1.5, 4.5)
        land |= (xx - cx) ** 2 + (yy - cy) ** 2 < r * r
    # Eddies (stream function) plus a tide along the coast, hourly.
    psi = np.zeros((h, w))
    for _ in range(5):
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        psi += rng.uniform(-1, 1) * 6.0 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 120.0)
    ue = -np.gradient(psi, axis=0)
    ve = np.gradient(psi, axis=1)
    t = np.arange(steps)
    tide = 0.35 * np.sin(2 * np.pi * t / 12.42 + rng.uniform(0, 6))
    u = ue[None] * (1 + 0.3 * np.sin(2 * np.pi * t / 30))[:, None, None] + 0.1 * tide[:, None,
                                                                                       None]
    v = ve[None] + tide[:, None, None]
    u[:, land] = np.nan
    v[:, land] = np.nan
    ds = xr.Dataset(
        {"u_x": (("time", "y", "x"), u, {"standard_name": "x_sea_water_velocity",
                                          "units": "m s-1"}),
         "v_y": (("time", "y", "x"), v, {"standard_name": "y_sea_water_velocity",
                                          "units": "m s-1"})},
        coords={"time": ("time", t.astype(float), {"units": "hours since 2024-01-01"}),
                "x": ("x", x / 1000, {"standard_name": "projection_x_coordinate",
                                      "units": "km"}),
                "y": ("y", y / 1000, {"standard_name": "projection_y_coordinate",
                                      "units": "km"})})
    enc = {n: {"dtype": "int16", "scale_factor": 0.001, "_FillValue": -32767}
           for n in ("u_x", "v_y")}
    ds.to_netcdf(path, engine="h5netcdf", encoding=enc)
    return path


def water_pairs(chart, n, rng, speed):
    """``n`` start/goal pairs in water, away from land, at least a third of the chart apart."""
    h, w = chart.shape
    near = np.zeros_like(chart.land)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= np.roll(np.roll(chart.land, dr, 0), dc, 1)
    free = np.argwhere(~near & (chart.speed_at(0) < 0.8 * speed))
    free = free[(free[:, 0] > 0) & (free[:, 0] < h - 1) & (free[:, 1] > 0) & (free[:, 1] < w - 1)]
    out = []
    while len(out) < n:
        a, b = free[rng.integers(len(free), size=2)]
        if np.hypot(*(a - b)) >= max(h, w) / 3:
            out.append(tuple((chart.x[p[1]], chart.y[p[0]]) for p in (a, b)))
    return out


def check(chart, scene, r, start, goal, speed):
    path = chart.to_geo(np.asarray(r.path, np.float64))
    step = 50.0 / chart.cell_size()  # ~50 m in scene cells
    sc = np.asarray(r.path, np.float64)
    dense = np.concatenate([np.linspace(a, b, max(2, int(np.hypot(*(b - a)) / step)))
                            for a, b in zip(sc[:-1], sc[1:], strict=True)])
    crossed = int(chart.on_land(chart.to_geo(dense)).sum())
    end_err = max(float(np.abs(path[0] - start).max()), float(np.abs(path[-1] - goal).max()))
    hours = chart.seconds(float(r.travel_time)) / 3600
    indep = ref.chart_time(chart, path, speed) / 3600
    return crossed, end_err, hours, indep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--synthetic", type=int, default=2, help="generated charts")
    ap.add_argument("--steps", type=int, default=72, help="time steps of generated charts")
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    tmp = Path(tempfile.mkdtemp())
    charts = []
    # Vehicle speeds: 0.5 m/s in the Gulf of Mexico (currents up to 0.64 m/s), 2 m/s in the
    # Gulf Stream off Cape Hatteras (up to 1.57 m/s).
    for name, speed in (("gulf_of_mexico_2020-11-17_fixed_cur_small.nc", 0.5),
                        ("hycom_glby_930_2019030712_t003_uv3z.nc", 2.0)):
        if (SHARED / name).exists():
            charts.append((name.split("_20")[0], io.read_currents(SHARED / name), speed))
    for i in range(args.synthetic):
        p = synthetic(tmp / f"synthetic{i}.nc", args.seed + 100 + i, args.steps)
        charts.append((f"generated x/y #{i} ({args.steps} h)", io.read_currents(p, time=None),
                       1.0))
    rows = []
    worst = 0.0
    plans = infeasible = pairs = faster = landed = 0
    for name, chart, speed in charts:
        for start, goal in water_pairs(chart, args.pairs, rng, speed):
            scene = chart.scene(start, goal, usv_speed=speed,
                                margin=0.2 * chart.cell_size())
            res = {}
            for obj in ("length", "time"):
                cfg = jaxabc.Config(objective=obj, variant="iabc", iterations=args.iterations)
                t0 = time.perf_counter()
                r = jax.block_until_ready(jaxabc.solve(scene, config=cfg))
                first = time.perf_counter() - t0
                t0 = time.perf_counter()
                r = jax.block_until_ready(jaxabc.solve(scene, config=cfg, key=jax.random.key(0)))
                warm = time.perf_counter() - t0
                crossed, end_err, hours, indep = check(chart, scene, r, start, goal, speed)
                err = abs(hours / indep - 1) if math.isfinite(indep) else math.inf
                plans += 1
                landed += crossed > 0 and bool(r.feasible)
                if bool(r.feasible) and math.isfinite(hours):
                    worst = max(worst, err)
                else:
                    infeasible += 1
                res[obj] = hours
                rows.append((name, f"{scene.shape[0]}x{scene.shape[1]}", obj,
                             "yes" if bool(r.feasible) else "NO", crossed, f"{end_err:.1e}",
                             f"{hours:.2f}", f"{indep:.2f}", f"{100 * err:.2f}",
                             f"{warm:.2f}", f"{first:.1f}"))
            both = all(math.isfinite(h) for h in res.values())
            pairs += both
            faster += both and res["time"] <= res["length"]
            rows[-1] = rows[-1][:2] + (rows[-1][2] + (" (<= length)" if res["time"]
                                                      <= res["length"] else " (SLOWER)"),) \
                + rows[-1][3:]
    print(f"Machine: {_util.machine()} (shared with other work while measured). "
          f"`Config(variant='iabc', iterations={args.iterations})`, margin 0.2 cell; vehicle "
          "0.5 m/s (Gulf of Mexico), 2 m/s (GLBy, Gulf Stream), 1 m/s (generated). "
          f"{args.pairs} random water pairs per chart (seed {args.seed}).\n")
    for name, chart, _ in charts:
        print(f"- {name}: {chart!r}; projection error <= {100 * chart.scale_error:.2f} %")
    print()
    print(_util.table(["chart", "scene", "objective", "feasible", "samples on land",
                       "start/goal error", "travel h", "independent h", "diff %",
                       "plan s (warm)", "first call s (with compile)"], rows))
    print(f"\n{plans} plans, {infeasible} not certified feasible; over the feasible ones the "
          f"largest difference from the independent integration is {100 * worst:.2f} %, and "
          f"{landed} entered a land/no-data cell of its file's mask. objective='time' was no "
          f"slower than 'length' in {faster} of the {pairs} pairs where both were feasible.")


if __name__ == "__main__":
    main()
