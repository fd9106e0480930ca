"""Throughput of the batched planner on random 20x20 scenes, and where the time goes.

    python benchmarks/throughput.py [--batch 256] [--md out.md]

Prints compile time and scenes/s for one batch of random 20x20 scenes (10-30 % obstacles) at
the default config, then splits the time of one solve into its parts, each measured in this
process on the same batch:

* fixed part: grid search, seeding, certification and smoothing (``iterations=1``);
* colony bookkeeping: the same ``lax.scan`` of ABC phases on a trivial objective (random
  numbers included), and random numbers alone;
* cost evaluation: the rest.

It also times the colony loop alone (uniform start, the planner's path objective) twice: with
the incremental two-segment update of :func:`jaxabc.cost.path_objective` and with a naive
objective that re-evaluates the whole path after every move, as a ratio.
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sources", type=int, default=None, help="override Config.num_sources")
    ap.add_argument("--waypoints", type=int, default=None, help="override Config.waypoints")
    ap.add_argument("--iterations", type=int, default=None, help="override Config.iterations")
    ap.add_argument("--md", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args()
    b = args.batch
    cfg = jaxabc.Config(**_util.overrides(args))
    scenes = jaxabc.scenes.random_batch(jax.random.key(2024), b, (20, 20), (0.1, 0.3))
    keys = jax.random.split(jax.random.key(0), b)
    # waypoints="auto": the K (and seed window) that solve_batch picks for this batch, so that
    # the colony-only rows below run at the same size.
    cfg = jaxabc.size_config(scenes, cfg)

    def solve_fn(c):
        return lambda s, k: jaxabc.solve_batch(s, k, c)  # jit-compiled inside

    comp, full, res = _util.timed(solve_fn(cfg), scenes, keys, repeats=args.repeats)
    _, fixed, _ = _util.timed(solve_fn(cfg.replace(iterations=1)), scenes, keys,
                              repeats=args.repeats)

    s, d, t = cfg.num_sources, cfg.dim, cfg.iterations

    def trivial(x):
        return jnp.sum(x, -1)

    es = colony.ABC(num_sources=s, num_dims=d)

    def colony_loop(make_objective):
        """The planner's colony loop (ask/tell rounds) on each scene, from uniform sources."""
        @jax.jit
        def go(scenes, keys):
            def one(scene, k):
                ob = make_objective(scene)
                m = scene.margin
                h, w = scene.shape
                p = es.default_params(jnp.tile(jnp.stack([m, m]), cfg.waypoints),
                                      jnp.tile(jnp.stack([w - m, h - m]), cfg.waypoints),
                                      limit=cfg.abandon_limit)
                x0 = es.initial(k, p)
                c0, a0 = colony.as_objective(ob).full(x0)
                st = es.init(k, c0, x0, p, aux=a0)
                return colony.optimize(es, ob, st, k, p, iterations=t)[1]
            return jax.vmap(one)(scenes, keys)
        return go

    _, book, _ = _util.timed(
        colony_loop(lambda scene: trivial), scenes, keys, repeats=args.repeats)

    @jax.jit
    def rng_only(keys):
        def one(k):
            def body(c, kk):
                u = 0.0
                for k1 in jax.random.split(kk):  # the draws of two ask rounds
                    k2, k3 = jax.random.split(k1)
                    u = u + (jnp.sum(jax.random.uniform(k2, (4, s)))
                             + jnp.sum(jax.random.uniform(k3, (d,))))
                return c + u, None
            return jax.lax.scan(body, 0.0, jax.random.split(k, t))[0]
        return jax.vmap(one)(keys)

    _, rng, _ = _util.timed(rng_only, keys, repeats=args.repeats)

    # The colony loop with the incremental path objective, and with a naive one that
    # re-evaluates all K + 1 segments after every move (same moves, same costs).
    def incremental(scene):
        return jaxabc.cost.path_objective(scene, cfg.cost_params, waypoints=cfg.waypoints)

    def naive(scene):
        ob = incremental(scene)
        return colony.Objective(ob.full, lambda x, dims, aux: ob.full(x))

    nrep = max(1, args.repeats // 2)
    _, inc_loop, _ = _util.timed(colony_loop(incremental), scenes, keys, repeats=nrep)
    _, naive_loop, _ = _util.timed(colony_loop(naive), scenes, keys, repeats=nrep)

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
        ["colony loop alone, incremental path cost", f"{inc_loop * 1e3:.0f}",
         f"{inc_loop / b * 1e3:.2f}", f"{b / inc_loop:.0f}", f"{inc_loop / full * 100:.0f} %"],
        ["colony loop alone, naive: full path re-evaluation per move",
         f"{naive_loop * 1e3:.0f}", f"{naive_loop / b * 1e3:.2f}", f"{b / naive_loop:.0f}",
         f"{naive_loop / inc_loop:.2f}x incremental"],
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
