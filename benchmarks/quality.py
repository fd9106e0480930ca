"""Path quality against exact references: the built-in scenes and random 20x20 maps.

    python benchmarks/quality.py [--random 100] [--md out.md]

For each scene the planner's path (default config, one batched solve) is checked
independently of the library: its clearance by the exact polyline-to-box distance of
``tests/reference.py``, its length against the exact any-angle optimum (visibility graph over
obstacle corners) and the 8-connected grid optimum (Dijkstra, no corner cutting).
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
    ap.add_argument("--random", type=int, default=100, help="number of random scenes")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--md", default=None)
    ap.add_argument("--sources", type=int, default=None, help="override Config.num_sources")
    ap.add_argument("--waypoints", type=int, default=None, help="override Config.waypoints")
    ap.add_argument("--iterations", type=int, default=None, help="override Config.iterations")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cfg = jaxabc.Config(**_util.overrides(args))

    paper = [jaxabc.scenes.paper(i) for i in range(1, 5)]
    rnd = jaxabc.scenes.random_batch(jax.random.key(args.seed), args.random, (20, 20),
                                     (0.1, 0.3))
    rnd_list = [jax.tree_util.tree_map(lambda a, i=i: a[i], rnd) for i in range(args.random)]
    batch = jaxabc.stack_scenes(paper + rnd_list)
    n = len(paper) + args.random
    keys = jax.random.split(jax.random.key(0), n)
    comp, run, res = _util.timed(lambda s, k: jaxabc.solve_batch(s, k, cfg), batch, keys,
                                 repeats=args.repeats)

    rows = []
    stats = {"paper": [], "random": []}
    for b in range(n):
        g = np.asarray(batch.grid[b])
        st = np.asarray(batch.start[b], float)
        go = np.asarray(batch.goal[b], float)
        path = np.asarray(res.path[b], float)
        clear = ref.polyline_clearance(g, path)
        aa = ref.any_angle_shortest(g, st, go)
        oc = ref.octile_dijkstra(g, ref.xy_to_cell(g.shape, *st), ref.xy_to_cell(g.shape, *go))
        length = float(res.length[b])
        rec = dict(feasible=bool(res.feasible[b]), clear=clear, ok=clear >= 0.1,
                   length=length, aa=aa, oc=oc)
        stats["paper" if b < 4 else "random"].append(rec)
        if b < 4:
            rows.append([f"paper({b + 1})", f"{length:.2f}", f"{aa:.2f}", f"{oc:.2f}",
                         f"{length / aa:.3f}", f"{clear:.3f}", rec["feasible"]])

    def summary(name, recs):
        r = np.array([x["length"] / x["aa"] for x in recs])
        o = np.array([x["length"] / x["oc"] for x in recs])
        return [name, len(recs), f"{sum(x['feasible'] for x in recs)}",
                f"{sum(x['ok'] for x in recs)}", f"{np.median(r):.3f}", f"{r.max():.3f}",
                f"{np.median(o):.3f}", f"{np.mean(o < 1) * 100:.0f} %",
                f"{min(x['clear'] for x in recs):.3f}"]

    print(f"machine: {_util.machine()}")
    print(f"one batched solve of {n} scenes: compile {comp:.1f} s, run {run:.2f} s "
          f"({n / run:.0f} scenes/s); margin 0.1")
    t1 = _util.table(["scene", "length", "any-angle opt.", "8-conn. opt.", "ratio to any-angle",
                      "clearance (ref.)", "feasible"], rows)
    t2 = _util.table(["set", "scenes", "flagged feasible", "clearance >= margin (ref.)",
                      "median length / any-angle", "max length / any-angle",
                      "median length / 8-conn.", "shorter than 8-conn.", "min clearance"],
                     [summary("built-in 1-4", stats["paper"]),
                      summary(f"random 20x20, 10-30 % (seed {args.seed})", stats["random"])])
    print(t1)
    print()
    print(t2)
    if args.md:
        Path(args.md).write_text(t1 + "\n\n" + t2 + "\n")


if __name__ == "__main__":
    main()
