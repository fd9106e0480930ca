"""XLA's CPU compiler options: the planner's (jaxabc.xlaflags) against XLA's defaults.

    python benchmarks/xla_flags.py [--batch 256] [--large 16] [--rollouts 1000] [--rounds 2]
                                   [--repeats 3] [--data ../shared/data/movingai]
                                   [--workloads random,berlin] [--xla-flags FLAGS]

Each workload runs in fresh processes, alternating ``JAXABC_XLA_DEFAULTS=0`` (XLA's defaults)
and jaxabc's defaults, ``--rounds`` processes of each, with the persistent compilation cache
off so that every process compiles:

* ``solve_batch`` of ``--batch`` random 20x20 scenes with ``Config()``;
* ``solve_batch`` of the ``--large`` longest scenarios of the Berlin_1_256 map (skipped when
  the MovingAI files are absent);
* ``simulate_batch`` of ``--rollouts`` rollouts of ``jaxabc.scenes.paper_movers(3)``, with
  the options given to the whole process through ``XLA_FLAGS`` against none (``movers`` in
  ``--workloads``; the rollouts compile with XLA's defaults, because they ran slower with the
  options: this workload shows it).

Reported per workload and setting: compile + first call, the median of ``--repeats`` timed
calls (after compilation, ``block_until_ready``), the CPU seconds of one call, and what the
results say (feasible share and mean length; success share), so that a difference in speed
is not a difference in work.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def child(args):
    import jax
    import numpy as np

    import jaxabc

    def timed(fn):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        first = time.perf_counter() - t0
        runs, cpus = [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            out = fn()
            runs.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        return first, statistics.median(runs), statistics.median(cpus), out

    if args.workload == "random":
        scenes = jaxabc.scenes.random_batch(jax.random.key(2024), args.batch, (20, 20),
                                            (0.1, 0.3))
        keys = jax.random.split(jax.random.key(0), args.batch)
        first, run, cpu, r = timed(lambda: jax.block_until_ready(
            jaxabc.solve_batch(scenes, keys)))
        what = (f"feasible {100 * float(np.mean(r.feasible)):.1f} %, mean length "
                f"{float(np.mean(r.length)):.4f}")
        n = args.batch
    elif args.workload == "berlin":
        from jaxabc import io

        grid = io.read_map(Path(args.data) / "Berlin_1_256.map")
        scen = sorted(io.read_scen(Path(args.data) / "Berlin_1_256-even-1.scen"),
                      key=lambda s: -s.optimal_length)[: args.large]
        batch = jaxabc.stack_scenes([jaxabc.Scene.from_grid(grid, s.start, s.goal)
                                     for s in scen])
        keys = jax.random.split(jax.random.key(0), len(scen))
        first, run, cpu, r = timed(lambda: jax.block_until_ready(
            jaxabc.solve_batch(batch, keys)))
        what = (f"feasible {100 * float(np.mean(r.feasible)):.1f} %, mean length "
                f"{float(np.mean(r.length)):.3f}")
        n = len(scen)
    else:
        scene = jaxabc.scenes.paper_movers(3)
        plan = jaxabc.solve(scene, key=jax.random.key(0))
        keys = jax.random.split(jax.random.key(2024), args.rollouts)
        first, run, cpu, r = timed(lambda: jax.block_until_ready(
            jaxabc.simulate_batch(scene, plan.path, keys)))
        ok = np.asarray(r.reached) & ~np.asarray(r.collided)
        what = f"success {100 * float(np.mean(ok)):.1f} %"
        n = args.rollouts
    print(json.dumps({"first": first, "run": run, "cpu": cpu, "what": what, "n": n,
                      "flags": os.environ.get("XLA_FLAGS", "")}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--large", type=int, default=16)
    ap.add_argument("--rollouts", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", default=str(HERE.parent.parent / "shared" / "data" / "movingai"))
    ap.add_argument("--workloads", default="random,berlin,movers")
    ap.add_argument("--xla-flags", default=None,
                    help="XLA_FLAGS of the 'options' processes of the movers workload "
                         "(default: jaxabc.xlaflags.CPU_DEFAULTS as flags)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if min(args.batch, args.large, args.rollouts, args.rounds, args.repeats) < 1:
        ap.error("--batch, --large, --rollouts, --rounds and --repeats must be >= 1")
    if args.child:
        args.workload = args.child
        return child(args)

    sys.path.insert(0, str(HERE))
    import _util

    print(f"machine: {_util.machine()}  ")
    from jaxabc import xlaflags

    flags = ", ".join(f"{k}={v}" for k, v in xlaflags.CPU_DEFAULTS.items())
    print(f"the planner's compiler options on the CPU: {flags}  ")
    print(f"{args.rounds} fresh process(es) per workload and setting, alternating; each: "
          f"compile + first call, then the median of {args.repeats} calls; no persistent "
          "compilation cache  ")
    print()
    settings = [("XLA's defaults (JAXABC_XLA_DEFAULTS=0)", "0"), ("jaxabc's options", "1")]
    as_flags = args.xla_flags or " ".join(
        f"--{k}={str(v).lower()}" for k, v in xlaflags.CPU_DEFAULTS.items())
    names = {"random": f"solve_batch, {args.batch} random 20x20 scenes",
             "berlin": f"solve_batch, Berlin_1_256, {args.large} longest scenarios",
             "movers": f"simulate_batch, {args.rollouts} rollouts of paper_movers(3) (the "
                       "options through XLA_FLAGS)"}
    rows, ratio_rows = [], []
    for w in args.workloads.split(","):
        if w == "berlin" and not (Path(args.data) / "Berlin_1_256.map").exists():
            print(f"(skipped {names[w]}: no {args.data}/Berlin_1_256.map)  ")
            continue
        got = {s: [] for _, s in settings}
        for _ in range(args.rounds):
            for _, s in settings:
                env = dict(os.environ, JAXABC_XLA_DEFAULTS=s)
                env.pop("XLA_FLAGS", None)
                env.pop("JAX_COMPILATION_CACHE_DIR", None)
                if w == "movers" and s == "1":
                    env["XLA_FLAGS"] = as_flags
                cmd = [sys.executable, __file__, "--child", w, "--batch", str(args.batch),
                       "--large", str(args.large), "--rollouts", str(args.rollouts),
                       "--repeats", str(args.repeats), "--data", args.data]
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                got[s].append(json.loads(out.stdout.strip().splitlines()[-1]))
        med = {}
        for label, s in settings:
            g = got[s]
            med[s] = {k: statistics.median(x[k] for x in g) for k in ("first", "run", "cpu")}
            rows.append([names[w], label, f"{med[s]['first']:.1f} s",
                         " / ".join(f"{1e3 * x['run'] / x['n']:.2f}" for x in g),
                         f"{1e3 * med[s]['cpu'] / g[0]['n']:.2f}", g[0]["what"]])
        ratio_rows.append([names[w], f"{med['1']['first'] / med['0']['first']:.2f}",
                           f"{med['1']['run'] / med['0']['run']:.2f}",
                           f"{med['1']['cpu'] / med['0']['cpu']:.2f}"])
    print(_util.table(["workload", "setting", "compile + first call (median)",
                       "ms per scene or rollout (each process)", "CPU ms per scene or rollout",
                       "results"], rows))
    print()
    print(_util.table(["workload", "compile, options / XLA's defaults",
                       "run time, options / defaults", "CPU time, options / defaults"],
                      ratio_rows))


if __name__ == "__main__":
    main()
