"""Plan across a real HYCOM forecast of the Gulf of Mexico: length vs time objectives.

Needs the optional ``ocean`` extra (``pip install 'jaxabc[ocean]'``) and the HYCOM file of
the project's shared data (``../shared/data/currents/`` next to the repository), or a path:

    python examples/gulf_of_mexico.py [FILE.nc] [--out FIGURE.png] [--iterations N]

Prints the travel time in hours of the path planned for the shortest length and of the path
planned for the shortest time, how long planning took, and saves a chart plot.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax

import jaxabc
from jaxabc import io

DEFAULT = (Path(__file__).resolve().parents[2] / "shared" / "data" / "currents"
           / "gulf_of_mexico_2020-11-17_fixed_cur_small.nc")
START = (-96.3, 21.1)  # lon, lat: open water in the south-east of the chart
GOAL = (-97.6, 22.9)  # near the Mexican coast in the north-west, across the coastal jet
SPEED = 0.5  # m/s through the water


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", default=str(DEFAULT), help="NetCDF currents file")
    ap.add_argument("--out", default="gulf_of_mexico.png", help="figure to write")
    ap.add_argument("--iterations", type=int, default=200, help="ABC cycles")
    ap.add_argument("--refine", type=int, default=1, help="scene cells per data cell")
    args = ap.parse_args(argv)
    path = Path(args.file)
    if not path.exists():
        print(f"gulf_of_mexico: {path} not found. This example needs the HYCOM file of the "
              "shared data (../shared/data/currents/ next to the repository) or a path to a "
              "NetCDF currents file as its argument.", file=sys.stderr)
        return 2
    chart = io.read_currents(path)
    print(chart)
    print(f"projection: equirectangular at {chart.lat0:.2f} N, length error <= "
          f"{100 * chart.scale_error:.2f} %")
    scene = chart.scene(START, GOAL, usv_speed=SPEED, refine=args.refine,
                        margin=0.2 * chart.cell_size(args.refine))
    print(f"scene {scene.shape}, cells of {chart.cell_size(args.refine):.0f} m, "
          f"vehicle {SPEED} m/s")
    results = {}
    for objective in ("length", "time"):
        cfg = jaxabc.Config(objective=objective, variant="iabc", iterations=args.iterations)
        t0 = time.perf_counter()
        r = jax.block_until_ready(jaxabc.solve(scene, config=cfg))
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = jax.block_until_ready(jaxabc.solve(scene, config=cfg))
        warm = time.perf_counter() - t0
        results[objective] = r
        km = float(r.length) * chart.cell_size(args.refine) / 1000
        hours = chart.seconds(float(r.travel_time)) / 3600
        print(f"objective={objective:6s}: feasible {bool(r.feasible)}, {km:6.1f} km, "
              f"{hours:5.2f} h; planning {warm:.2f} s (first call with compilation "
              f"{first:.1f} s)")
    gain = 1 - float(results["time"].travel_time) / float(results["length"].travel_time)
    print(f"the time objective saves {100 * gain:.1f} % of the travel time")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxabc import plot

        ax = plot.chart(chart, results, title="HYCOM GOMu0.04, 2020-11-17 11:00 UTC")
        ax.figure.savefig(args.out, dpi=120, bbox_inches="tight")
        plt.close(ax.figure)
        print(f"figure: {args.out}")
    except ImportError:
        print("matplotlib not installed: no figure")
    return 0


if __name__ == "__main__":
    sys.exit(main())
