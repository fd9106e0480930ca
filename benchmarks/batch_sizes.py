"""Batches of different sizes, one after another: how often ``solve_batch`` compiles.

    python benchmarks/batch_sizes.py [--side 64] [--sizes 16,17,20,23,24,15,13] [--repeats 3]
                                     [--auto]

One process solves batches of the given sizes in turn (the first ``n`` scenes of one batch of
random ``side x side`` scenes, ``jaxabc.scenes.random_batch``, with one config sized for all
of them by ``jaxabc.size_config``, so that ``K`` stays the same; with ``--auto``, ``Config()``
as it is, sized by ``solve_batch`` batch by batch). A batch smaller than a chunk,
or each host thread's share of it, is padded to ``jaxabc.batching.call_size``; a size whose
call size was already compiled reuses that compilation. For each batch: the first call (with
any compilation), the median of ``--repeats`` further calls, and their difference. What a new
batch size still compiles at a reused call size is the gather of each thread's scenes (one
small program per batch shape). With ``waypoints="auto"`` left to ``solve_batch`` (not sized
first, as here), the seed search of the sizing compiles once per batch shape as well.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import jaxabc
from jaxabc import batching

try:
    from _util import machine, table
except ImportError:  # run as a module
    from benchmarks._util import machine, table


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=64)
    ap.add_argument("--sizes", default="16,17,20,23,24,15,13")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--auto", action="store_true",
                    help="pass Config() as it is (waypoints='auto', sized by each solve_batch)")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    key = jax.random.key(0)
    big = jaxabc.scenes.random_batch(key, max(sizes), (args.side, args.side))
    cfg = jaxabc.Config() if args.auto else jaxabc.size_config(big, jaxabc.Config())
    threads = batching.default_threads()
    seen, rows = set(), []
    t_all = time.perf_counter()
    for n in sizes:
        scenes = jax.tree_util.tree_map(lambda a, n=n: a[:n], big)
        keys = jax.random.split(key, n)
        t0 = time.perf_counter()
        res = jax.block_until_ready(jaxabc.solve_batch(scenes, keys, cfg))
        first = time.perf_counter() - t0
        runs = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(jaxabc.solve_batch(scenes, keys, cfg).path)
            runs.append(time.perf_counter() - t0)
        med = float(np.median(runs))
        share = -(-n // min(threads, n))
        size = batching.call_size(share)
        k = res.waypoints.shape[-2] - 2  # the polygon holds start and goal too
        new = (size, k) not in seen
        seen.add((size, k))
        rows.append([n, k, share, size, "yes" if new else "no", f"{first:.2f}",
                     f"{1000 * med:.0f}", f"{1000 * med / n:.1f}", f"{max(first - med, 0.0):.2f}",
                     f"{int(np.sum(np.asarray(res.feasible)))} / {n}"])
    wall = time.perf_counter() - t_all
    print(f"machine: {machine()}  ")
    print(f"{args.side}x{args.side} random scenes (jaxabc.scenes.random_batch, key 0), "
          + ("Config() as it is, each batch sized by solve_batch (waypoints='auto')"
             if args.auto else f"Config() sized once for all (K = {cfg.waypoints})")
          + f", {threads} host thread(s); "
          f"medians of {args.repeats} calls after the first  ")
    print("")
    print(table(["batch", "K", "scenes per thread", "call size", "new (call size, K)",
                 "first call s", "median ms", "ms / scene", "first minus median s",
                 "feasible"], rows))
    print("")
    print(f"{len(seen)} distinct (call size, K) for {len(sizes)} batch sizes (a new one "
          f"compiles: see 'first minus median'). All batches together, first calls "
          f"included: {wall:.1f} s. At a reused call size and K, what is left of 'first minus "
          f"median' is the gather of each thread's scenes"
          + (" and the sizing's seed search" if args.auto else "")
          + ", compiled once per batch shape.")


if __name__ == "__main__":
    main()
