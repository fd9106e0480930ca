"""How the planner's cost grows with work: batch size, map size, colony size, iterations.

    python benchmarks/scaling.py [--max-batch 1024] [--repeats 3] [--md out.md] [--fig out.png]

Default config unless a series varies it, random solvable maps of density 0.2
(``jaxabc.scenes.random_batch``):

* batch size 1, 4, 16, 64, 256, 1024, 4096 on 20x20 maps (cut at ``--max-batch``, default
  1024; ``--max-batch 4096`` runs the last point). At most ``--pool`` (256) distinct scenes are
  generated per point and tiled to larger batches (generating scenes is slow and not timed);
* map size 20, 32, 64, 128 (square) at batch ``--grid-batch`` (16), ``K`` kept at its default
  (larger maps need more waypoints: a route needing more than ``K`` line-of-sight anchors starts
  infeasible, so the feasibility rate is reported too);
* colony size ``S`` 8, 16, 32, 64 and iterations ``T`` 50, 100, 200, 400 at batch
  ``--sweep-batch`` (64) on 20x20 maps.

Every point runs in its own subprocess, so its compile time and peak memory are its own:
compile = ``jit(...).lower(...).compile()`` wall time; run time = median of ``--repeats`` runs
of the compiled function after one warm-up run, each ended by ``block_until_ready``
(``benchmarks/_util.timed``); memory = the subprocess's peak resident set size
(``getrusage(RUSAGE_SELF).ru_maxrss``) and its growth from just before compilation (after
imports and scene generation) to the end. Identical points of different series (e.g. batch
64 at the default config) run once.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DENSITY = 0.2
SERIES = ("batch", "grid", "colony", "iterations")


def _ints(text):
    return [int(v) for v in text.split(",") if v.strip()]


def run_point(spec: dict, repeats: int, pool: int) -> dict:
    """Measures one point in this process (called in a fresh subprocess)."""
    import resource

    import jax
    import jax.numpy as jnp
    import numpy as np

    sys.path.insert(0, str(HERE))
    import _util

    import jaxabc

    def rss_mib():
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux

    b, g = spec["batch"], spec["grid"]
    cfg = jaxabc.Config(num_sources=spec["S"], iterations=spec["T"])
    t0 = time.perf_counter()
    n_unique = min(b, pool)
    scenes = jaxabc.scenes.random_batch(jax.random.key(spec["seed"]), n_unique, (g, g),
                                        DENSITY)
    if b > n_unique:
        reps = -(-b // n_unique)
        scenes = jax.tree_util.tree_map(lambda a: jnp.concatenate([a] * reps)[:b], scenes)
    keys = jax.random.split(jax.random.key(0), b)
    jax.block_until_ready(scenes)
    gen_s = time.perf_counter() - t0

    base = rss_mib()
    t0 = time.perf_counter()
    compiled = _util.jit(lambda s, k: jaxabc.solve_batch(s, k, cfg)).lower(scenes, keys).compile()
    compile_s = time.perf_counter() - t0
    after_compile = rss_mib()
    warm, med, res = _util.timed(compiled, scenes, keys, repeats=repeats)
    peak = rss_mib()
    return dict(
        spec, unique=n_unique, gen_s=gen_s, compile_s=compile_s, warm_s=warm, run_s=med,
        ms_per_scene=med / b * 1e3, scenes_per_s=b / med,
        feasible=float(np.mean(np.asarray(res.feasible))),
        evaluations=float(np.mean(np.asarray(res.evaluations))),
        rss_base_mib=base, rss_compile_mib=after_compile, rss_peak_mib=peak,
        rss_growth_mib=peak - base, repeats=repeats, machine=_util.machine())


def specs_from(args) -> list[tuple[str, int, dict]]:
    d = dict(batch=args.sweep_batch, grid=20, S=args.default_s, T=args.default_t,
             seed=args.seed)
    out = []
    if "batch" in args.series:
        for b in args.batches:
            if b <= args.max_batch:
                out.append(("batch", b, dict(d, batch=b)))
    if "grid" in args.series:
        for g in args.grids:
            out.append(("grid", g, dict(d, batch=args.grid_batch, grid=g)))
    if "colony" in args.series:
        for s in args.colonies:
            out.append(("colony", s, dict(d, S=s)))
    if "iterations" in args.series:
        for t in args.iterations:
            out.append(("iterations", t, dict(d, T=t)))
    return out


def measure(spec, args) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--point", json.dumps(spec),
           "--repeats", str(args.repeats), "--pool", str(args.pool)]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=args.point_timeout)
    except subprocess.TimeoutExpired:
        return dict(spec, error=f"timed out after {args.point_timeout} s")
    for line in reversed(r.stdout.splitlines()):
        if line.startswith("RESULT "):
            out = json.loads(line[len("RESULT "):])
            out["wall_s"] = time.perf_counter() - t0
            return out
    return dict(spec, error=f"exit {r.returncode}: {r.stderr.strip()[-400:]}")


def figure(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullLocator

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, series, xlabel in ((axes[0], "batch", "batch size (scenes, 20x20)"),
                               (axes[1], "grid", "map side H = W (cells)")):
        pts = sorted((v, r) for s, v, r in results if s == series and "error" not in r)
        if not pts:
            ax.set_visible(False)
            continue
        x = [v for v, _ in pts]
        y = [r["ms_per_scene"] for _, r in pts]
        ax.loglog(x, y, "o-")
        ax.set_xticks(x, [str(v) for v in x])
        ax.xaxis.set_minor_locator(NullLocator())
        lo, hi = min(y) / 1.5, max(y) * 1.5
        ticks = [m * 10.0 ** e for e in range(-3, 6) for m in (1, 2, 3, 5)
                 if lo <= m * 10.0 ** e <= hi]
        ax.set_ylim(lo, hi)
        ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
        ax.yaxis.set_minor_locator(NullLocator())
        for xi, yi, (_, r) in zip(x, y, pts, strict=True):
            ax.annotate(f"{r['scenes_per_s']:.0f}/s", (xi, yi), textcoords="offset points",
                        xytext=(4, 4), fontsize=7)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("time per scene (ms, median)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_title("amortised time per scene vs batch size")
    b = {r["batch"] for s, _, r in results if s == "grid" and "error" not in r}
    axes[1].set_title(f"time per scene vs map size (batch {', '.join(map(str, sorted(b)))})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-batch", type=int, default=1024,
                    help="largest batch of the batch series (4096 is possible)")
    ap.add_argument("--batches", type=_ints, default=[1, 4, 16, 64, 256, 1024, 4096])
    ap.add_argument("--grids", type=_ints, default=[20, 32, 64, 128])
    ap.add_argument("--colonies", type=_ints, default=[8, 16, 32, 64])
    ap.add_argument("--iterations", type=_ints, default=[50, 100, 200, 400])
    ap.add_argument("--grid-batch", type=int, default=16)
    ap.add_argument("--sweep-batch", type=int, default=64,
                    help="batch of the colony and iteration series")
    ap.add_argument("--series", type=lambda t: t.split(","), default=list(SERIES),
                    help=f"comma list of {', '.join(SERIES)}")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pool", type=int, default=256,
                    help="distinct scenes per point; larger batches tile them")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--point-timeout", type=int, default=1800, help="seconds per point")
    ap.add_argument("--md", default=None, help="also write the tables to this Markdown file")
    ap.add_argument("--fig", default=None, help="write the log-log figure to this PNG")
    ap.add_argument("--point", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.point:
        print("RESULT " + json.dumps(run_point(json.loads(args.point), args.repeats, args.pool)))
        return
    bad = [s for s in args.series if s not in SERIES]
    if bad:
        ap.error(f"--series: unknown {bad}; choose from {SERIES}")

    import jaxabc

    dflt = jaxabc.Config()
    args.default_s, args.default_t = dflt.num_sources, dflt.iterations
    specs = specs_from(args)
    cache, results = {}, []
    for series, value, spec in specs:
        key = json.dumps(spec, sort_keys=True)
        if key not in cache:
            print(f"[{len(cache) + 1}] {series}={value}: batch {spec['batch']}, "
                  f"{spec['grid']}x{spec['grid']}, S={spec['S']}, T={spec['T']} ...",
                  file=sys.stderr, flush=True)
            cache[key] = measure(spec, args)
            r = cache[key]
            msg = r.get("error") or (f"compile {r['compile_s']:.1f} s, "
                                     f"{r['ms_per_scene']:.2f} ms/scene")
            print(f"    {msg}", file=sys.stderr, flush=True)
        results.append((series, value, cache[key]))

    names = {"batch": "batch size", "grid": "map side (cells)", "colony": "colony size S",
             "iterations": "iterations T"}
    tables = []
    machine = next((r["machine"] for _, _, r in results if "machine" in r), "?")
    for series in SERIES:
        rows = []
        for s, v, r in results:
            if s != series:
                continue
            if "error" in r:
                rows.append([v, r["batch"], f"{r['grid']}x{r['grid']}", r["S"], r["T"],
                             f"FAILED: {r['error']}"] + [""] * 9)
                continue
            rows.append([
                v, r["batch"], f"{r['grid']}x{r['grid']}", r["S"], r["T"],
                f"{r['compile_s']:.1f}", f"{r['run_s'] * 1e3:.0f}", f"{r['ms_per_scene']:.2f}",
                f"{r['scenes_per_s']:.0f}", f"{r['evaluations']:.0f}",
                f"{r['feasible'] * 100:.0f} %", f"{r['rss_peak_mib']:.0f}",
                f"{r['rss_compile_mib'] - r['rss_base_mib']:.0f}",
                f"{r['rss_peak_mib'] - r['rss_compile_mib']:.0f}", r["unique"],
            ])
        if rows:
            tables.append(f"**{names[series]}**\n\n" + _table(
                [names[series], "batch", "map", "S", "T", "compile s", "batch ms (median)",
                 "ms / scene", "scenes / s", "evaluations / scene", "feasible",
                 "peak RSS MiB", "peak growth: compile MiB", "peak growth: runs MiB",
                 "distinct scenes"], rows))
    head = (f"machine: {machine}\n"
            f"random maps, density {DENSITY}; default config S={dflt.num_sources}, "
            f"K={dflt.waypoints}, T={dflt.iterations} unless varied; each point in its own "
            f"subprocess; run time = median of {args.repeats} runs after compilation and one "
            f"warm-up; peak RSS (ru_maxrss) of the point's process, and how much it grew during "
            f"compilation and then during the runs")
    text = head + "\n\n" + "\n\n".join(tables)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")
    if args.fig:
        figure(results, args.fig)
        print(f"figure: {args.fig}")
    if any("error" in r for _, _, r in results):
        sys.exit(1)


def _table(header, rows):
    sys.path.insert(0, str(HERE))
    import _util

    return _util.table(header, rows)


if __name__ == "__main__":
    main()
