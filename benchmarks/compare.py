"""This tree against an earlier revision, side by side in one run: quality and speed.

    python benchmarks/compare.py [--rev 44fd291] [--n 100] [--seed 11] [--batch 256]

The earlier revision is exported with ``git archive`` into a temporary folder. Each tree is
then probed in its own Python process (``PYTHONPATH`` set to that tree), twice, alternating
(old, new, old, new), so that both see the same machine load. A probe plans the quality set
(the four built-in scenes and ``--n`` random 20x20 maps, one batched ``solve_batch``) and
times ``solve_batch`` on ``--batch`` random 20x20 scenes (medians after compilation). Both
trees run the same ``Config(waypoints=K)`` with K the earlier default (12), so that the
comparison isolates the code from the later change of the default to ``waypoints="auto"``.
Quality is judged here with the independent references of ``tests/reference.py``.

The default revision 44fd291 is the last one before the static/traced split of the
settings, the ask/tell colony, the shared segment-motion model and the split ``simulate``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(HERE))
import _util  # noqa: E402
import reference as ref  # noqa: E402

PROBE = r"""
import dataclasses, json, statistics, sys, time
import jax, numpy as np
import jaxabc
a = json.loads(sys.argv[1])
known = {f.name for f in dataclasses.fields(jaxabc.Config)}
cfg = jaxabc.Config(**{k: v for k, v in a["fields"].items() if k in known})
paper = [jaxabc.scenes.paper(i) for i in range(1, 5)]
rnd = jaxabc.scenes.random_batch(jax.random.key(a["seed"]), a["n"], (20, 20), (0.1, 0.3))
parts = [jax.tree_util.tree_map(lambda x, i=i: x[i], rnd) for i in range(a["n"])]
qs = jaxabc.stack_scenes(paper + parts)
qk = jax.random.split(jax.random.key(0), a["n"] + 4)
r = jax.block_until_ready(jaxabc.solve_batch(qs, qk, cfg))
tb = jaxabc.scenes.random_batch(jax.random.key(a["seed"] + 1), a["batch"], (20, 20), (0.1, 0.3))
tk = jax.random.split(jax.random.key(1), a["batch"])
t0 = time.perf_counter()
jax.block_until_ready(jaxabc.solve_batch(tb, tk, cfg))
first = time.perf_counter() - t0
runs = []
for _ in range(a["repeats"]):
    t0 = time.perf_counter()
    jax.block_until_ready(jaxabc.solve_batch(tb, tk, cfg))
    runs.append(time.perf_counter() - t0)
np.savez(a["out"], path=np.asarray(r.path), length=np.asarray(r.length),
         feasible=np.asarray(r.feasible), grid=np.asarray(qs.grid), start=np.asarray(qs.start),
         goal=np.asarray(qs.goal), runs=np.asarray(runs), first=first)
"""


def _export(rev: str, dest: Path) -> str:
    full = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()
    arch = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True,
                          capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return full


def _probe(tree: Path, args, fields: dict, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    spec = {"fields": fields, "seed": args.seed, "n": args.n, "batch": args.batch,
            "repeats": args.repeats, "out": str(out)}
    subprocess.run([sys.executable, "-c", PROBE, json.dumps(spec)], env=env, check=True,
                   cwd=str(tree))
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def _quality(r: dict):
    ratios, clear = [], []
    for b in range(len(r["length"])):
        g, st, go = r["grid"][b], r["start"][b].astype(float), r["goal"][b].astype(float)
        path = r["path"][b].astype(float)
        clear.append(ref.polyline_clearance(g, path))
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        ratios.append(length / ref.any_angle_shortest(g, st, go))
    return np.asarray(ratios), np.asarray(clear)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rev", default="44fd291")
    ap.add_argument("--n", type=int, default=100, help="random scenes in the quality set")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--waypoints", type=int, default=12)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "old").mkdir()
        rev = _export(args.rev, tmp / "old")
        k = {"waypoints": args.waypoints}
        # "new": this tree with the earlier default numbers (200 iterations, no polish);
        # "new, defaults": this tree's own defaults (fewer iterations and the polish).
        runs = {"old": (tmp / "old", k),
                "new": (ROOT, {**k, "iterations": 200, "polish": 0}),
                "new, defaults": (ROOT, k)}
        got = {name: [] for name in runs}
        for rnd in range(2):
            for i, (name, (tree, fields)) in enumerate(runs.items()):
                got[name].append(_probe(tree, args, fields, tmp / f"{i}-{rnd}.npz"))

    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                          capture_output=True, text=True).stdout.strip() or "?"
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()
    print(f"machine: {_util.machine()}; load average {os.getloadavg()[0]:.1f} at the end  ")
    print(f"old = revision {rev}; new = this tree ({head}{' with local changes' if dirty else ''})"
          f"; Config(waypoints={args.waypoints}) with the earlier defaults' numbers (200 "
          "iterations, no polish) for old and new, and this tree's defaults for 'new, "
          "defaults'  ")
    print(f"quality set: 4 built-in scenes + {args.n} random 20x20 maps (seed {args.seed}, "
          f"10-30 %); speed: solve_batch of {args.batch} random 20x20 scenes (seed "
          f"{args.seed + 1}), median of {args.repeats} runs per process, 2 processes per tree, "
          "alternating the runs  ")
    rows, stats = [], {}
    for name in got:
        r = got[name][0]
        ratios, clear = _quality(r)
        ms = [1e3 * statistics.median(g["runs"]) / args.batch for g in got[name]]
        stats[name] = (r, statistics.median(ms))
        rows.append([name, f"{100 * r['feasible'].mean():.1f} %",
                     f"{100 * np.mean(clear >= 0.1 - 1e-6):.1f} %",
                     f"{np.median(ratios):.4f}", f"{ratios.max():.4f}", f"{clear.min():.3f}",
                     " / ".join(f"{m:.2f}" for m in ms), f"{1e3 / stats[name][1]:.0f}",
                     " / ".join(f"{float(g['first']):.1f}" for g in got[name])])
    print()
    print(_util.table(["tree", "feasible", "clearance >= margin (ref.)",
                       "median length / any-angle", "max", "min clearance (ref.)",
                       "ms / scene (process 1 / 2)", "scenes / s (median)",
                       "compile + first run s"], rows))
    old, new = stats["old"][0], stats["new"][0]
    same = np.all(old["path"] == new["path"], axis=(1, 2))
    rel = np.abs(new["length"] - old["length"]) / old["length"]
    print()
    print(f"time per scene, new / old: {stats['new'][1] / stats['old'][1]:.3f}; new, defaults / "
          f"old: {stats['new, defaults'][1] / stats['old'][1]:.3f}. New against old: "
          f"identical paths: "
          f"{same.sum()} of {len(same)}; feasibility equal in "
          f"{np.sum(old['feasible'] == new['feasible'])} of {len(same)}; max relative length "
          f"difference {rel.max():.1e}  ")


if __name__ == "__main__":
    main()
