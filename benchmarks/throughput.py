"""Throughput of the batched planner on random 20x20 scenes, and where the time goes.

    python benchmarks/throughput.py [--batch 256] [--md out.md]

Prints compile time and scenes/s for one batch of random 20x20 scenes (10-30 % obstacles) at
the default config, then splits the time of one solve into its parts, each measured in this
process on the same batch:

* fixed part: grid search, seeding, certification and smoothing (``iterations=1``);
* colony bookkeeping: the same ``lax.scan`` of ABC phases on a trivial objective (random
  numbers included), and random numbers alone;
* cost evaluation: the rest.

It also times a naive variant that re-evaluates the whole path after every move (no
incremental two-segment update), as a ratio against the default.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402

import jaxabc  # noqa: E402
from jaxabc import colony  # noqa: E402
from jaxabc import planner as solve_mod  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--md", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args()
    b = args.batch
    cfg = jaxabc.Config()
    scenes = jaxabc.scenes.random_batch(jax.random.key(2024), b, (20, 20), (0.1, 0.3))
    keys = jax.random.split(jax.random.key(0), b)

    def solve_fn(c):
        return jax.jit(lambda s, k: jaxabc.solve_batch(s, k, c))

    comp, full, res = _util.timed(solve_fn(cfg), scenes, keys, repeats=args.repeats)
    _, fixed, _ = _util.timed(solve_fn(cfg.replace(iterations=1)), scenes, keys,
                              repeats=args.repeats)

    s, d, t = cfg.num_sources, cfg.dim, cfg.iterations
    lo = jnp.zeros(d)
    hi = jnp.ones(d) * 20

    def trivial(x):
        return jnp.sum(x, -1)

    @jax.jit
    def bookkeeping(keys):
        def one(k):
            st = colony.init(k, trivial, lo, hi, s)
            st, h = colony.run(st, k, trivial, lo, hi, iterations=t, limit=cfg.abandon_limit)
            return h
        return jax.vmap(one)(keys)

    _, book, _ = _util.timed(bookkeeping, keys, repeats=args.repeats)

    @jax.jit
    def rng_only(keys):
        def one(k):
            def body(c, kk):
                k1, k2, k3 = jax.random.split(kk, 3)
                u = (jnp.sum(jax.random.uniform(k1, (3, s))) + jnp.sum(
                    jax.random.uniform(k2, (4, s))) + jnp.sum(jax.random.uniform(k3, (d,))))
                return c + u, None
            return jax.lax.scan(body, 0.0, jax.random.split(k, t))[0]
        return jax.vmap(one)(keys)

    _, rng, _ = _util.timed(rng_only, keys, repeats=args.repeats)

    # Naive variant: every move re-evaluates all K + 1 segments.
    orig = solve_mod._path_objective

    def naive_objective(scene, c):
        ob = orig(scene, c)
        return colony.Objective(ob.full, lambda x, dims, aux: ob.full(x))

    solve_mod._path_objective = naive_objective
    try:
        _, naive, _ = _util.timed(solve_fn(cfg.replace(num_sources=s + 0)), scenes, keys,
                                  repeats=max(1, args.repeats // 2))
    finally:
        solve_mod._path_objective = orig

    loop = full - fixed
    cost_eval = max(loop - book, 0.0)
    feas = float(jnp.mean(res.feasible))
    rows = [
        ["full solve (default config)", f"{full * 1e3:.0f}", f"{full / b * 1e3:.2f}",
         f"{b / full:.0f}", "100 %"],
        ["  fixed: grid search, seeding, certification, smoothing", f"{fixed * 1e3:.0f}",
         f"{fixed / b * 1e3:.2f}", "", f"{fixed / full * 100:.0f} %"],
        ["  colony loop: cost evaluation", f"{cost_eval * 1e3:.0f}",
         f"{cost_eval / b * 1e3:.2f}", "", f"{cost_eval / full * 100:.0f} %"],
        ["  colony loop: bookkeeping + random numbers", f"{book * 1e3:.0f}",
         f"{book / b * 1e3:.2f}", "", f"{book / full * 100:.0f} %"],
        ["    of which random numbers alone", f"{rng * 1e3:.0f}", f"{rng / b * 1e3:.2f}", "",
         f"{rng / full * 100:.0f} %"],
        ["naive: full path re-evaluation per move", f"{naive * 1e3:.0f}",
         f"{naive / b * 1e3:.2f}", f"{b / naive:.0f}", f"{naive / full:.2f}x default"],
    ]
    print(f"machine: {_util.machine()}")
    print(f"batch: {b} random 20x20 scenes, density 10-30 %; config: S={s}, K={cfg.waypoints},"
          f" T={t}, smooth={cfg.smooth}; feasible {feas * 100:.1f} %")
    print(f"compile + first run: {comp:.1f} s; timings are medians of {args.repeats} runs")
    out = _util.table(["part", "batch ms", "ms / scene", "scenes / s", "share"], rows)
    print(out)
    if args.md:
        Path(args.md).write_text(out + "\n")


if __name__ == "__main__":
    main()
