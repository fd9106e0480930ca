"""Planning in water currents: the length-optimal path against ``objective="time"`` and
``objective="energy"``.

    python benchmarks/currents.py [--seeds 3]

For each scene the length-optimal plan (``Config()``) and the current-aware plans
(``Config(variant="iabc", objective=...)``) are sailed by the independent NumPy integrator of
``tests/reference.py``: bilinear current between cell centres, ground speed
``s = c.e + sqrt(V^2 - (c x e)^2)`` every 0.01 cells, time = ``sum ds / s``. It also reports
the largest crab angle ``asin(|c x e| / V)`` and the slowest ground speed along the path. Every
path reported feasible must stay within the crab limit (60 degrees) with positive ground speed;
the script says so if one does not.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402
import reference as ref  # noqa: E402

import jaxabc  # noqa: E402
from jaxabc import currents  # noqa: E402

MAX_CRAB = math.pi / 3


def sail(path, field, speed):
    """``(time, largest crab angle in degrees, slowest ground speed)`` by
    ``tests/reference.py``; time is inf if a stretch is beyond the crab limit or has no ground
    speed."""
    t, worst, slowest = ref.sail(path, field, speed, ds=0.01, max_crab=MAX_CRAB)
    return t, math.degrees(math.asin(min(worst, 1.0))), slowest


def scenes():
    empty = np.zeros((20, 20), bool)
    river = currents.shear(0.8, direction="E")
    return [
        ("river, downstream (empty 20x20, shear 0.8 E)",
         jaxabc.Scene.from_grid(empty, (0.5, 2.5), (19.5, 2.5), current=river)),
        ("river, upstream (empty 20x20, shear 0.8 E)",
         jaxabc.Scene.from_grid(empty, (19.5, 2.5), (0.5, 2.5), current=river)),
        ("env. 1, shear 0.8 E",
         jaxabc.Scene.from_grid(jaxabc.scenes.paper_grid(1), (0.5, 19.5), (19.5, 0.5),
                                current=river)),
        ("vortex (empty 20x20, G=25 at (10, 10))",
         jaxabc.Scene.from_grid(empty, (0.5, 10.0), (19.5, 10.0),
                                current=currents.vortex((10.0, 10.0), 25.0, 3.0))),
    ]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="planning seeds per scene and config")
    args = ap.parse_args()
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    cfgs = {
        "length (abc)": jaxabc.Config(),
        "time (iabc)": jaxabc.Config(variant="iabc", objective="time"),
        "energy (iabc)": jaxabc.Config(variant="iabc", objective="energy"),
    }
    print(f"machine: {_util.machine()}")
    print(f"usv_speed 1.0; crab limit {math.degrees(MAX_CRAB):.0f} deg; median over "
          f"{args.seeds} seeds; travel time integrated independently (NumPy, ds = 0.01)")
    print()
    rows, bad = [], 0
    for name, scene in scenes():
        base, first = None, True
        for label, cfg in cfgs.items():
            res = []
            for s in range(args.seeds):
                r = jax.device_get(jaxabc.solve(scene, key=jax.random.key(s), config=cfg))
                t, crab, slow = sail(r.path, scene.current, float(scene.usv_speed))
                e = float(currents.energy(r.path, scene))
                if bool(r.feasible) and not (math.isfinite(t) and crab <= 60 + 1e-4
                                             and slow > 0):
                    bad += 1
                res.append((float(r.length), t, e, crab, slow, bool(r.feasible),
                            float(r.travel_time)))
            length, t, e, crab, slow, _, t_jax = (float(np.median([x[k] for x in res]))
                                                  for k in (0, 1, 2, 3, 4, 5, 6))
            feas = sum(x[5] for x in res)
            if base is None:
                base = (t, e)
            rows.append([name if first else "", label,
                         f"{length:.2f}", f"{t:.2f}", f"{100 * (t / base[0] - 1):+.1f} %",
                         f"{t_jax:.2f}", f"{e:.2f}", f"{100 * (e / base[1] - 1):+.1f} %",
                         f"{crab:.1f}", f"{slow:.2f}", f"{feas}/{args.seeds}"])
            first = False
    print(_util.table(
        ["scene", "objective", "length", "travel time (NumPy)", "vs length-optimal",
         "Result.travel_time", "energy", "vs length-optimal", "max crab (deg)",
         "min ground speed", "feasible"], rows))
    print()
    print("energy = jaxabc.currents.energy: integral of |v_through_water|^3 dt at constant ground "
          "speed (see docs/algorithm.md). Medians per column, so a row's numbers may come from "
          "different seeds.")
    print(f"feasible paths beyond the crab limit or without ground speed: {bad}")
    if bad:
        print("warning: a feasible path broke the motion limits", file=sys.stderr)


if __name__ == "__main__":
    main()
