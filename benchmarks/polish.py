"""Gradient polish: path quality against time per scene, with and without fewer iterations.

    python benchmarks/polish.py [--random 100] [--seed 1234]
                                [--runs 200:0,30:0,200:150,30:150,30:400] [--md out.md]

Random 20x20 maps (10-30 % obstacles) of ``--seed``; for every pair ``iterations:polish``
(colony iterations, polish steps) one batched ``solve_batch`` at the default config
otherwise. The polish's step size was tuned on 16 maps of seed 7, and the defaults
(``iterations=30, polish=150, polish_samples=16``; before, 50, 100 and 24) were chosen on 100
maps of seed 7 (the quality set of benchmarks/quality.py), the polish's closest-approach
penalty and ``polish_buffer`` on those and on seed-0 maps of benchmarks/generated_maps.py; the
default seed here is another.
Each path is checked independently of the library (tests/reference.py): clearance by the exact
polyline-to-box distance, length against the exact any-angle optimum. Time per scene is the
median batch time after compilation divided by the batch size.

The any-angle optimum has zero clearance, while every path here keeps the scenes' margin of
0.1 cells. The last two columns price that margin. ``lower bound`` is
``tests/reference.py``'s ``margin_length_bound``: no path that keeps the margin is shorter
(it keeps an L-infinity distance of margin / sqrt(2) from every blocked cell, and the
shortest path among the cells inflated by that much is computed exactly). ``clearance ~0.1``
is the any-angle optimum among the blocked cells inflated by 0.05 with its bends 0.14 cells
off each corner (``any_angle_shortest(eps=0.05)``), close to, but not a bound on, the
shortest path that keeps 0.1.
"""

from __future__ import annotations

import argparse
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--random", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--runs", default="200:0,30:0,200:150,30:150,30:400")
    ap.add_argument("--rate", type=float, default=None, help="polish_rate (default Config's)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--md", default=None)
    args = ap.parse_args()
    n = args.random
    scenes = jaxabc.scenes.random_batch(jax.random.key(args.seed), n, (20, 20), (0.1, 0.3))
    keys = jax.random.split(jax.random.key(0), n)
    grids = np.asarray(scenes.grid)
    starts = np.asarray(scenes.start, float)
    goals = np.asarray(scenes.goal, float)
    aa = np.array([ref.any_angle_shortest(grids[b], starts[b], goals[b]) for b in range(n)])
    aa_m = np.array([ref.any_angle_shortest(grids[b], starts[b], goals[b], eps=0.05)
                     for b in range(n)])
    lb = np.array([ref.margin_length_bound(grids[b], starts[b], goals[b], 0.1)
                   for b in range(n)])

    rows = []
    for it, p in ((int(a), int(b)) for a, b in (r.split(":") for r in args.runs.split(","))):
        cfg = jaxabc.Config(iterations=it, polish=p)
        if args.rate is not None:
            cfg = cfg.replace(polish_rate=args.rate)
        comp, run, res = _util.timed(lambda s, k, c=cfg: jaxabc.solve_batch(s, k, c),
                                     scenes, keys, repeats=args.repeats)
        length = np.asarray(res.length, float)
        paths = np.asarray(res.path, float)
        clear = np.array([ref.polyline_clearance(grids[b], paths[b]) for b in range(n)])
        ok = clear >= 0.1 - 1e-5
        r = length / aa
        rows.append([it, p, f"{np.mean(np.asarray(res.feasible)) * 100:.0f} %",
                     f"{np.mean(ok) * 100:.0f} %", f"{np.median(r):.4f}",
                     f"{np.percentile(r, 90):.4f}", f"{r.max():.3f}",
                     f"{run / n * 1e3:.2f}", f"{comp:.0f}", f"{np.median(length / aa_m):.4f}",
                     f"{np.median(length / lb):.4f}"])
        print(" | ".join(str(c) for c in rows[-1]), file=sys.stderr, flush=True)
    print(f"machine: {_util.machine()}")
    print(f"{n} random 20x20 scenes (seed {args.seed}, 10-30 % obstacles), one batched "
          f"solve_batch per row, default config otherwise; polish_rate "
          f"{cfg.polish_rate}, polish_samples {cfg.polish_samples}; median (any-angle "
          f"optimum with clearance ~0.1) / any-angle optimum: {np.median(aa_m / aa):.4f}; "
          f"median lower bound for a margin of 0.1 / any-angle optimum: "
          f"{np.median(lb / aa):.4f} (min {np.min(lb / aa):.4f}), so no planner that keeps the "
          f"margin gets a median below {np.median(lb / aa):.4f}x the any-angle optimum here")
    t = _util.table(["iterations", "polish steps", "feasible", "clearance >= margin (ref.)",
                     "median length / any-angle", "90th pct.", "max", "ms / scene",
                     "compile s", "median length / any-angle at clearance ~0.1",
                     "median length / lower bound"], rows)
    print(t)
    if args.md:
        Path(args.md).write_text(t + "\n")


if __name__ == "__main__":
    main()
