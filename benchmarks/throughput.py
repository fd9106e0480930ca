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
objective that re-evaluates the whole path after every move, as a ratio; the stages of the
fixed part one by one (each jitted and vmapped alone over the batch); the previous default
numbers (``iterations=200, polish=0``) in the same process; the same solve with
``threads=1`` (one call, where the default splits the batch over the host threads); and a
batch of ``--large`` scenes (streamed in chunks) against batch ``--batch`` per scene.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402

import jaxabc  # noqa: E402
from jaxabc import clearance, colony, planner, smooth  # noqa: E402
from jaxabc.cost import polygon  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sources", type=int, default=None, help="override Config.num_sources")
    ap.add_argument("--waypoints", type=int, default=None, help="override Config.waypoints")
    ap.add_argument("--iterations", type=int, default=None, help="override Config.iterations")
    ap.add_argument("--polish", type=int, default=None, help="override Config.polish")
    ap.add_argument("--large", type=int, default=0,
                    help="also time a batch of this many scenes (streamed in chunks)")
    ap.add_argument("--previous", action=argparse.BooleanOptionalAction, default=True,
                    help="also time the previous default numbers (iterations=200, polish=0)")
    ap.add_argument("--md", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args()
    b = args.batch
    cfg = base_cfg = jaxabc.Config(**_util.overrides(args))
    scenes = jaxabc.scenes.random_batch(jax.random.key(2024), b, (20, 20), (0.1, 0.3))
    keys = jax.random.split(jax.random.key(0), b)
    # waypoints="auto": the K (and seed window) that solve_batch picks for this batch, so that
    # the colony-only rows below run at the same size.
    cfg = jaxabc.size_config(scenes, cfg)

    def solve_fn(c, threads=None):
        return lambda s, k: jaxabc.solve_batch(s, k, c, threads=threads)  # jit-compiled inside

    comp, full, res = _util.timed(solve_fn(cfg), scenes, keys, repeats=args.repeats)
    # The breakdown below is of one call (threads=1), as the stages and loops are timed: the
    # default splits the batch over the host threads (batching.map_batch).
    _, one, _ = _util.timed(solve_fn(cfg, 1), scenes, keys, repeats=args.repeats)
    # The polish is timed with the fixed stages below; here the fixed part is without it.
    _, fixed, _ = _util.timed(solve_fn(cfg.replace(iterations=1, polish=0), 1), scenes, keys,
                              repeats=args.repeats)

    s, d, t = cfg.num_sources, cfg.dim, cfg.iterations

    def trivial(x):
        return jnp.sum(x, -1)

    es = colony.ABC(num_sources=s, num_dims=d)

    def colony_loop(make_objective):
        """The planner's colony loop (ask/tell rounds) on each scene, from uniform sources."""
        @_util.jit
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

    @_util.jit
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

    old_default = None
    if args.previous:
        _, old_default, _ = _util.timed(solve_fn(cfg.replace(iterations=200, polish=0)),
                                        scenes, keys, repeats=max(1, args.repeats // 2))
    stages = _fixed_stages(scenes, keys, cfg, max(1, args.repeats // 2))
    large = None
    if args.large:
        lscenes = jaxabc.scenes.random_batch(jax.random.key(2025), args.large, (20, 20),
                                             (0.1, 0.3))
        lkeys = jax.random.split(jax.random.key(1), args.large)
        lcfg = base_cfg  # sized for its own batch
        _, lt, lres = _util.timed(solve_fn(lcfg), lscenes, lkeys, repeats=1)
        head = jax.tree_util.tree_map(lambda a: a[:b], lscenes)
        _, st, _ = _util.timed(solve_fn(lcfg), head, lkeys[:b], repeats=1)
        large = (lt, st, lres)

    pol = dict(stages).get("polish", 0.0)
    loop = one - fixed - pol
    cost_eval = max(loop - book, 0.0)
    feas = float(jnp.mean(res.feasible))
    nt = jaxabc.batching.host_threads()
    rows = [
        [f"full solve (default config; {nt} host threads)", f"{full * 1e3:.0f}",
         f"{full / b * 1e3:.2f}", f"{b / full:.0f}", f"{full / one * 100:.0f} %"],
        ["full solve, one call (threads=1): the breakdown below", f"{one * 1e3:.0f}",
         f"{one / b * 1e3:.2f}", f"{b / one:.0f}", "100 %"],
        ["  fixed: grid search, seeding, certification, smoothing", f"{fixed * 1e3:.0f}",
         f"{fixed / b * 1e3:.2f}", "", f"{fixed / one * 100:.0f} %"],
        ["  gradient polish (fixed stages table)", f"{pol * 1e3:.0f}", f"{pol / b * 1e3:.2f}", "",
         f"{pol / one * 100:.0f} %"],
        ["  colony loop: cost evaluation", f"{cost_eval * 1e3:.0f}",
         f"{cost_eval / b * 1e3:.2f}", "", f"{cost_eval / one * 100:.0f} %"],
        ["  colony loop: bookkeeping + random numbers", f"{book * 1e3:.0f}",
         f"{book / b * 1e3:.2f}", "", f"{book / one * 100:.0f} %"],
        ["    of which random numbers alone", f"{rng * 1e3:.0f}", f"{rng / b * 1e3:.2f}", "",
         f"{rng / one * 100:.0f} %"],
        ["colony loop alone, incremental path cost", f"{inc_loop * 1e3:.0f}",
         f"{inc_loop / b * 1e3:.2f}", f"{b / inc_loop:.0f}", f"{inc_loop / one * 100:.0f} %"],
        ["colony loop alone, naive: full path re-evaluation per move",
         f"{naive_loop * 1e3:.0f}", f"{naive_loop / b * 1e3:.2f}", f"{b / naive_loop:.0f}",
         f"{naive_loop / inc_loop:.2f}x incremental"],
    ]
    if old_default is not None:
        rows.append([f"previous default numbers: iterations=200, polish=0 (same process, "
                     f"{nt} host threads)",
                     f"{old_default * 1e3:.0f}", f"{old_default / b * 1e3:.2f}",
                     f"{b / old_default:.0f}", f"{old_default / one * 100:.0f} %"])
    print(f"machine: {_util.machine()}")
    print(f"batch: {b} random 20x20 scenes, density 10-30 %; config: S={s}, K={cfg.waypoints},"
          f" T={t}, smooth={cfg.smooth}; feasible {feas * 100:.1f} %")
    print(f"compile + first run: {comp:.1f} s; timings are medians of {args.repeats} runs")
    out = _util.table(["part", "batch ms", "ms / scene", "scenes / s",
                       "share of the one call"], rows)
    print(out)
    print()
    print(f"**Fixed stages one by one** (each jitted and vmapped alone over the batch, K = "
          f"{cfg.waypoints}; shares of the one call above)")
    print()
    names = {"polish": f"gradient polish ({cfg.polish} steps, {cfg.polish_samples} samples "
                       f"per segment)"}
    srows = [[names.get(name, name), f"{t * 1e3:.0f}", f"{t / b * 1e3:.2f}",
              f"{t / one * 100:.0f} %"] for name, t in stages]
    out2 = _util.table(["stage", "batch ms", "ms / scene", "share of the one call"], srows)
    print(out2)
    out += "\n\n" + out2
    if large is not None:
        lt, st, lres = large
        n = args.large
        print()
        out3 = _util.table(
            ["batch (another seed)", "K", "ms / scene", "scenes / s", "feasible"],
            [[b, "", f"{st / b * 1e3:.2f}", f"{b / st:.0f}", ""],
             [n, int(lres.waypoints.shape[-2]) - 2, f"{lt / n * 1e3:.2f}", f"{n / lt:.0f}",
              f"{float(jnp.mean(lres.feasible)) * 100:.1f} %"]])
        print(f"**Large batch**: {n} scenes streamed through chunks of "
              f"{jaxabc.batching.CHUNK_PER_DEVICE} per device, against its first {b} alone "
              f"(one run each)")
        print()
        print(out3)
        out += "\n\n" + out3
    if args.md:
        Path(args.md).write_text(out + "\n")


def _fixed_stages(scenes, keys, cfg, repeats):
    """``[(stage, median s)]`` of the fixed stages, each jitted and vmapped alone, written
    with the public building blocks the planner uses (same sizes and settings)."""
    del keys
    k, win = cfg.waypoints, cfg.window
    buffer, crab = cfg.penalty_buffer, cfg.max_crab

    def is_clear(s):
        return lambda q: jaxabc.cost.sdf_lookup(q, s.sdf, s.shape[0]) >= s.margin + buffer

    def route(s):
        h, w = s.shape
        r = jaxabc.gridsearch.grid_route(s.grid, s.start, s.goal, h * w)
        return r[0], jaxabc.gridsearch.anchors_needed(r[0], is_clear(s), window=win,
                                                      samples=4 * win)

    out = []
    _, t, routes = _util.timed(_util.jit(jax.vmap(route)), scenes, repeats=repeats)
    out.append(("grid route and anchor count (sizing K)", t))

    def seed(s, r):
        return polygon(jaxabc.gridsearch.string_pull(r, is_clear(s), k, window=win,
                                                     samples=4 * win), s)

    _, t, polys = _util.timed(_util.jit(jax.vmap(seed)), scenes, routes[0], repeats=repeats)
    out.append(("seeding: string pulling of the grid route", t))

    # As the planner does in still water: the time is the length over the speed.
    still = not np.any(np.asarray(scenes.current))

    def cert(s, q):
        h, w = s.shape
        extra = planner.certify_points(s.shape)
        return (clearance.certify_fast(q, clearance.pad_blocked(s.grid), h, w, extra),
                jaxabc.path_length(q) / s.usv_speed if still
                else jaxabc.currents.travel_time(q, s, max_crab=crab, extra=extra))

    _, t, _ = _util.timed(_util.jit(jax.vmap(cert)), scenes, polys, repeats=repeats)
    out.append(("certify one candidate polygon (clearance and sailability)", t))

    def smoothed(s, q):
        h, w = s.shape
        return smooth.safe_smooth(q, clearance.pad_blocked(s.grid), h, w, s.margin,
                                  cfg.smooth, spread=cfg.smooth_spread,
                                  rounds=cfg.smooth_rounds, order=cfg.bspline_order,
                                  samples=cfg.smooth_samples)[0]

    _, t, paths = _util.timed(_util.jit(jax.vmap(smoothed)), scenes, polys, repeats=repeats)
    out.append((f"collision-safe smoothing ({cfg.smooth}, {cfg.smooth_rounds} rounds)", t))
    _, t, _ = _util.timed(_util.jit(jax.vmap(cert)), scenes, paths, repeats=repeats)
    out.append(("certify the smoothed path (clearance and travel time)", t))
    if cfg.polish:
        cp = cfg.replace(penalty_samples=cfg.polish_samples).cost_params

        def polished(s, q):
            h, w = s.shape
            m = s.margin
            lo = jnp.tile(jnp.stack([m, m]), k)
            hi = jnp.tile(jnp.stack([w - m, h - m]), k)
            return jaxabc.polish.polish(
                lambda x: jaxabc.cost.gradient_cost(x, s, cp, waypoints=k),
                q[1:-1].reshape(-1), lo, hi, steps=cfg.polish,
                learning_rate=cfg.polish_rate)[0]

        _, t, _ = _util.timed(_util.jit(jax.vmap(polished)), scenes, polys, repeats=repeats)
        out.append(("polish", t))
    return out


if __name__ == "__main__":
    main()
