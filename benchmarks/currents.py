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

The second part, **where the fastest route is not the shortest**, plans generated river and
gyre scenes (``river_scene``, ``gyre_scene``; seeds ``--seeds-fast``, default the held-out
200-211; seeds 0-5 and 100-111 were used to develop the seed search and the generator) with
``Config()`` and ``Config(objective="time")``, one key per scene (``solve_batch``,
``waypoints="auto"``), and compares both with an independent fine-lattice time optimum
(``tests/reference.py: time_optimal_lattice``: scipy Dijkstra on a half-cell lattice with 32
headings, the same heading-corrected motion model, crab limit and margin). All times are
integrated by ``tests/reference.py: sail``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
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


# The river/gyre scenes looked at while developing (100-111 led to the 16-move seed search).
TUNING_SEEDS = (*range(6), *range(100, 112))
RIVER_SHAPE = (24, 48)
GYRE_SHAPE = (32, 32)
LAMB_OSEEN_PEAK = 0.10157  # peak tangential speed of a Lamb-Oseen vortex, in G / rc


def _free_near(grid, p, r=1.5):
    h, w = grid.shape
    rr, cc = np.mgrid[:h, :w]
    near = np.hypot(cc + 0.5 - p[0], h - rr - 0.5 - p[1]) < r
    return not grid[near].any()


def river_scene(seed):
    rng = np.random.default_rng(seed)
    h, w = RIVER_SHAPE
    y0 = rng.uniform(8.0, 16.0)
    start = (rng.uniform(1.5, 3.5), y0 + rng.uniform(-1.0, 1.0))
    goal = (w - rng.uniform(1.5, 3.5), y0 + rng.uniform(-1.0, 1.0))
    speed = rng.uniform(0.15, 0.7)
    downstream = rng.random() < 0.6
    if downstream:  # a band beside the line, flowing the way the vehicle goes
        half = rng.uniform(2.5, 4.0)
        centre = y0 + rng.choice([-1, 1]) * rng.uniform(half, half + 4.0)
        direction = "E"
    else:  # the line is in the band, flowing against the vehicle
        half = rng.uniform(3.0, 5.0)
        centre = y0 + rng.choice([-1, 1]) * rng.uniform(0.0, half)
        direction = "W"
    if rng.random() < 0.5:  # sail west instead
        start, goal = goal, start
        direction = "W" if direction == "E" else "E"
    grid = np.zeros((h, w), bool)
    for _ in range(rng.integers(0, 4)):  # a few islands
        for _ in range(20):
            r0, c0 = rng.integers(0, h - 3), rng.integers(6, w - 9)
            g2 = grid.copy()
            g2[r0:r0 + rng.integers(1, 4), c0:c0 + rng.integers(2, 6)] = True
            if _free_near(g2, start) and _free_near(g2, goal):
                grid = g2
                break
    field = currents.shear(speed, direction=direction, centre=centre, half_width=half)
    kind = "downstream" if downstream else "upstream"
    name = (f"river {kind} {speed:.2f}, band {abs(centre - y0):.1f} off, "
            f"{int(grid.sum())} island cells")
    return name, jaxabc.Scene.from_grid(grid, start, goal, current=field)


def gyre_scene(seed):
    rng = np.random.default_rng(seed)
    h, w = GYRE_SHAPE
    cx, cy = rng.uniform(13.0, 19.0), rng.uniform(13.0, 19.0)
    a = rng.uniform(1.5, 3.5)  # island half-size
    rows, cols = np.mgrid[:h, :w]
    x, y = cols + 0.5, h - rows - 0.5
    grid = (np.abs(x - cx) <= a) & (np.abs(y - cy) <= a)
    rc = a + rng.uniform(1.0, 3.0)
    vmax = rng.uniform(0.15, 0.7)
    ccw = rng.random() < 0.5
    g_circ = (1 if ccw else -1) * vmax * rc / LAMB_OSEEN_PEAK
    # West to east past the island, a little to the side where the gyre runs against the
    # vehicle (north of a counter-clockwise gyre), so the shortest way is the slow one.
    off = (1 if ccw else -1) * rng.uniform(0.3, 1.5)
    start = (rng.uniform(1.5, 3.5), cy + off + rng.uniform(-2, 2))
    goal = (w - rng.uniform(1.5, 3.5), cy + off + rng.uniform(-2, 2))
    field = currents.vortex((cx, cy), g_circ, rc)
    if rng.random() < 0.5:
        start, goal = goal, start
        field = currents.vortex((cx, cy), -g_circ, rc)
    name = f"gyre {vmax:.2f} {'ccw' if (g_circ > 0) else 'cw'}, island {2 * a:.1f}"
    return name, jaxabc.Scene.from_grid(grid, start, goal, current=field)


def _seeds(text):
    a, _, b = text.partition(":")
    return list(range(int(a), int(b))) if b else [int(v) for v in text.split(",")]


def fast_routes(seeds, repeats_key=0):
    """The river/gyre table: rows, and a summary of the criteria."""
    rows, summary = [], []
    for family in (river_scene, gyre_scene):
        named = [family(s) for s in seeds]
        batch = jaxabc.stack_scenes([sc for _, sc in named])
        keys = jax.random.split(jax.random.key(repeats_key), len(seeds))
        runs = {}
        for obj in ("length", "time"):
            cfg = jaxabc.Config(objective=obj)
            t0 = time.perf_counter()
            r = jax.device_get(jaxabc.solve_batch(batch, keys, config=cfg))
            runs[obj] = (r, time.perf_counter() - t0, r.waypoints.shape[1] - 2)
        for b, (seed, (name, sc)) in enumerate(zip(seeds, named, strict=True)):
            field, speed = np.asarray(sc.current), float(sc.usv_speed)
            t_ref, ref_path = ref.time_optimal_lattice(
                np.asarray(sc.grid), np.asarray(sc.start, np.float64),
                np.asarray(sc.goal, np.float64), field, speed, margin=float(sc.margin),
                max_crab=MAX_CRAB)
            t_ref_sailed = sail(ref_path, field, speed)[0]
            t_len = sail(runs["length"][0].path[b], field, speed)[0]
            t_time = sail(runs["time"][0].path[b], field, speed)[0]
            feas = (bool(runs["length"][0].feasible[b]), bool(runs["time"][0].feasible[b]))
            saved = 1 - t_time / t_len
            rows.append([f"{seed}", name, f"{t_len:.2f}", f"{t_time:.2f}",
                         f"{100 * saved:.1f} %", f"{t_ref_sailed:.2f}",
                         f"{t_time / t_ref_sailed:.3f}", f"{t_len / t_ref_sailed:.3f}",
                         f"{float(runs['time'][0].length[b]):.1f}",
                         "yes" if all(feas) else f"length {feas[0]}, time {feas[1]}"])
            summary.append((family.__name__, t_time / t_ref_sailed, saved,
                            1 - t_ref_sailed / t_len, all(feas)))
        for obj in ("length", "time"):
            r, took, k = runs[obj]
            print(f"{family.__name__} {obj}: K = {k}, solve_batch of {len(seeds)} "
                  f"{took:.1f} s including compilation")
    return rows, summary


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="planning seeds per scene and config")
    ap.add_argument("--seeds-fast", default="200:212",
                    help="scene seeds of the river/gyre part, 'a:b' or 'a,b,c' (0-5 and "
                         "100-111 were used for tuning)")
    ap.add_argument("--only", choices=("objectives", "fast"), default=None,
                    help="run one part only")
    args = ap.parse_args()
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    try:
        fast_seeds = _seeds(args.seeds_fast)
    except ValueError:
        ap.error(f"--seeds-fast: expected 'a:b' or 'a,b,c', got {args.seeds_fast!r}")
    if not fast_seeds:
        ap.error("--seeds-fast: no seeds")
    print(f"machine: {_util.machine()}")
    print()
    if args.only in (None, "objectives"):
        objectives(args.seeds)
    if args.only in (None, "fast"):
        if args.only is None:
            print()
        fast_part(fast_seeds)


def objectives(seeds):
    cfgs = {
        "length (abc)": jaxabc.Config(),
        "time (iabc)": jaxabc.Config(variant="iabc", objective="time"),
        "energy (iabc)": jaxabc.Config(variant="iabc", objective="energy"),
    }
    print(f"usv_speed 1.0; crab limit {math.degrees(MAX_CRAB):.0f} deg; median over "
          f"{seeds} seeds; travel time integrated independently (NumPy, ds = 0.01)")
    print()
    rows, bad = [], 0
    for name, scene in scenes():
        base, first = None, True
        for label, cfg in cfgs.items():
            res = []
            for s in range(seeds):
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
                         f"{crab:.1f}", f"{slow:.2f}", f"{feas}/{seeds}"])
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



def fast_part(seeds):
    held = "held out" if not set(seeds) & set(TUNING_SEEDS) else "NOT held out"
    print("**Where the fastest route is not the shortest** (generated river and gyre scenes, "
          f"seeds {', '.join(map(str, seeds))}, {held}: the seed search and the generator were "
          "developed on seeds 0-5 and 100-111). `Config()` (length) against "
          "`Config(objective=\"time\")`, one key per scene, solve_batch with "
          "waypoints=\"auto\"; every time integrated by "
          "tests/reference.py (NumPy, ds = 0.01). Reference: the fastest route on a half-cell "
          "lattice with 32 headings (scipy Dijkstra, same motion model, crab limit and "
          "margin; an upper bound on the optimum, so a ratio may be below 1).")
    print()
    rows, summary = fast_routes(seeds)
    print()
    print(_util.table(
        ["seed", "scene", "time, objective length", "time, objective time", "time saved",
         "lattice optimum", "time / optimum", "length plan / optimum", "path length (time)",
         "feasible"], rows))
    print()
    for fam in ("river_scene", "gyre_scene"):
        part = [x for x in summary if x[0] == fam]
        ratio = np.array([x[1] for x in part])
        saved = np.array([x[2] for x in part])
        room = np.array([x[3] for x in part])
        print(f"{fam}: {len(part)} scenes, feasible {sum(x[4] for x in part)}/{len(part)}; "
              f"time / optimum median {np.median(ratio):.3f}, max {ratio.max():.3f} "
              f"(<= 1.02: {int((ratio <= 1.02).sum())}/{len(part)}); time saved against the "
              f"length objective median {100 * np.median(saved):.1f} %, min "
              f"{100 * saved.min():.1f} %; where the optimum saves >= 3 % "
              f"({int((room >= 0.03).sum())} scenes) the time objective saves >= 3 % in "
              f"{int(((saved >= 0.03) & (room >= 0.03)).sum())}; elsewhere it saves "
              f"{_range(saved[room < 0.03])} (the optimum {_range(room[room < 0.03])})")


def _range(x):
    if not x.size:
        return "-"
    return f"{100 * x.min():.1f} .. {100 * x.max():.1f} %"


if __name__ == "__main__":
    main()
