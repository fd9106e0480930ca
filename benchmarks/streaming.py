"""Streaming a large batch through fixed-size chunks: speed and resident memory.

    python benchmarks/streaming.py [--n 10000] [--unique 500] [--chunk 256] [--md out.md]

Builds ``--unique`` random 20x20 scenes (10-30 % obstacles), tiles them to ``--n`` scenes
(distinct arrays in memory, one key per scene) and solves them with one
``jaxabc.solve_batch(..., chunk=--chunk)`` at the default config. Reports the throughput of
one call of ``--chunk`` scenes and of the whole stream (both after compilation), the
fraction of certified paths, and the process's peak resident memory (``ru_maxrss``, which
includes Python, JAX, the compiled program and the scenes themselves).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402

import jaxabc  # noqa: E402


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")  # pragma: no cover


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--unique", type=int, default=500)
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--md", default=None)
    args = ap.parse_args()
    cfg = jaxabc.Config()
    base = jaxabc.scenes.random_batch(jax.random.key(args.seed), args.unique, (20, 20),
                                      (0.1, 0.3))
    reps = -(-args.n // args.unique)
    scenes = jax.tree_util.tree_map(
        lambda a: np.ascontiguousarray(np.concatenate([np.asarray(a)] * reps)[:args.n]), base)
    del base
    keys = jax.random.split(jax.random.key(0), args.n)
    nbytes = sum(a.nbytes for a in jax.tree_util.tree_leaves(scenes))
    rss_scenes = _rss_mib()

    # One chunk-sized call: compile, then time it (the stream reuses this compilation).
    n_chunks, size = jaxabc.batching.chunk_layout(args.n, args.chunk)
    first = jax.tree_util.tree_map(lambda a: a[:size], scenes)
    comp, one, _ = _util.timed(lambda s, k: jaxabc.solve_batch(s, k, cfg), first, keys[:size],
                               repeats=2)
    t0 = time.perf_counter()
    res = jax.block_until_ready(jaxabc.solve_batch(scenes, keys, cfg, chunk=args.chunk))
    stream = time.perf_counter() - t0
    peak = _peak_mib()
    feas = float(np.mean(np.asarray(res.feasible)))
    res_bytes = sum(np.asarray(a).nbytes for a in res)

    print(f"machine: {_util.machine()} ({_util.load_note()})")
    print(f"{args.n} scenes of 20x20 ({args.unique} distinct random maps tiled, one key per "
          f"scene), default config; {n_chunks} chunks of {size}; compile + first chunk "
          f"{comp:.1f} s")
    rows = [
        [f"one call of {size} scenes", f"{one:.2f}", f"{size / one:.0f}", "", ""],
        [f"{args.n} scenes streamed", f"{stream:.1f}", f"{args.n / stream:.0f}",
         f"{feas * 100:.1f} %", f"{peak:.0f}"],
    ]
    out = _util.table(["run", "seconds", "scenes / s", "feasible", "peak RSS MiB"], rows)
    print(f"scenes in memory: {nbytes / 2**20:.0f} MiB (RSS {rss_scenes:.0f} MiB after "
          f"building them); results: {res_bytes / 2**20:.0f} MiB")
    print(out)
    if args.md:
        Path(args.md).write_text(out + "\n")


if __name__ == "__main__":
    main()
