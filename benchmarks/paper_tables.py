"""The analogue of the DOASO-IABC paper's Tables 1-2 and Figs. 16-17 on the built-in scenes.

    python benchmarks/paper_tables.py [--seeds 5] [--rollouts 1000] [--batch 64]
                                      [--fig paper_convergence.png] [--md out.md]

Compares ``Config(variant="abc")`` (the traditional colony) and ``Config(variant="iabc")``
(the improved colony) at equal cost evaluations (same ``num_sources`` and ``iterations``;
``result.evaluations`` is checked and printed) on ``jaxabc.scenes.paper(1..4)``:

* Table 1 analogue: optimisation time per scene, one scene alone (``jaxabc.solve``, median of
  ``--repeats`` runs after compilation; compilation reported separately) and amortised in a
  batch (the four scenes tiled to ``--batch`` and solved by one ``jaxabc.solve_batch``);
* Table 2 analogue: path length (``result.length`` and the waypoint polygon), feasibility;
* Figs. 16-17 analogue: iterations to converge (first iteration whose best cost is within 1 %
  of the final one, and the iteration of the last improvement), mean over ``--seeds`` seeds,
  and the median convergence curves as a PNG (``--fig``);
* smoothness of ``result.path``: largest heading change between consecutive segments and total
  absolute turning, in degrees (zero-length segments ignored);
* moving obstacles: on ``jaxabc.scenes.paper_movers(i)`` (same maps, 3-6 random-walk movers)
  each variant plans, then ``--rollouts`` seeded rollouts execute the path with the
  avoidance rules (``jaxabc.simulate_batch``) and without them (``jaxabc.simulate``);
  success = reached and never collided; the arrival-time overhead is against the same path
  sailed on the map without movers.

The paper's own numbers are printed beside ours, labelled "paper (reported)". The paper's maps
are not published: the built-in scenes are analogues, not the same maps, and the paper's times
come from a different implementation on a different machine.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402

import jaxabc  # noqa: E402

VARIANTS = ("abc", "iabc")
SCENES = (1, 2, 3, 4)
# The paper's Table 1 (optimisation time, s), Table 2 (path length, grid units) and the
# iterations to the shortest path in environment 1 (Figs. 16-17).
PAPER_TIME = {"abc": (1.10, 1.34, 0.85, 1.03), "iabc": (0.65, 0.66, 0.60, 0.63)}
PAPER_LENGTH = {"abc": (35.62, 37.85, 34.72, 33.38), "iabc": (33.04, 33.55, 30.79, 29.73)}
PAPER_ITERS_ENV1 = {"abc": 87, "iabc": 80}
LABEL = {"abc": "ABC", "iabc": "IABC"}
PAPER_LABEL = {"abc": "ABC", "iabc": "DOASO-IABC"}
NOTE = ("Note: the paper's maps are not published; jaxabc.scenes.paper(1..4) are analogues "
        "(same size, start and goal, similar clutter), not the same maps, and the paper's "
        "times come from another implementation on another machine.")


def polygon_length(p) -> float:
    p = np.asarray(p, float)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def turning(path, eps: float = 1e-6):
    """``(largest heading change, total absolute turning)`` of a polyline, in degrees."""
    d = np.diff(np.asarray(path, float), axis=0)
    d = d[np.linalg.norm(d, axis=1) > eps]
    if len(d) < 2:
        return 0.0, 0.0
    h = np.arctan2(d[:, 1], d[:, 0])
    dh = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
    return float(np.degrees(dh.max())), float(np.degrees(dh.sum()))


def converge_iters(history, tols=(0.01, 0.001)):
    """1-based iterations at which the best cost is first within each of ``tols`` of its
    final value, then the iteration of the last improvement (first reaching the final
    value)."""
    h = np.asarray(history, float)
    final = h[-1]
    return tuple(int(np.argmax(h <= final + t * abs(final))) + 1 for t in (*tols, 0.0))


def fmt_time(s: float) -> str:
    return f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.2f} s"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds per scene and variant")
    ap.add_argument("--rollouts", type=int, default=1000, help="rollouts per scene and variant")
    ap.add_argument("--batch", type=int, default=64, help="batch size for amortised time")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs after compilation")
    ap.add_argument("--iterations", type=int, default=None, help="override Config.iterations")
    ap.add_argument("--sources", type=int, default=None, help="override Config.num_sources")
    ap.add_argument("--init", default=None, help="override Config.init (grid/uniform/line)")
    ap.add_argument("--fig", default="paper_convergence.png", help="convergence figure (PNG)")
    ap.add_argument("--rollout-fig", default=None,
                    help="figure (PNG) of env. 3's iabc rollouts: one typical, the closest call")
    ap.add_argument("--md", default=None, help="also write the tables to this Markdown file")
    args = ap.parse_args()
    if args.seeds < 1 or args.rollouts < 1 or args.batch < 1 or args.repeats < 1:
        ap.error("--seeds, --rollouts, --batch and --repeats must be >= 1")

    over = {}
    if args.iterations is not None:
        over["iterations"] = args.iterations
    if args.sources is not None:
        over["num_sources"] = args.sources
    if args.init is not None:
        over["init"] = args.init
    cfgs = {v: jaxabc.Config(variant=v, **over) for v in VARIANTS}
    scenes = [jaxabc.scenes.paper(i) for i in SCENES]
    evals = {v: set() for v in VARIANTS}
    out = []  # Markdown blocks, in print order

    def emit(text=""):
        print(text, flush=True)
        out.append(text)

    c0 = cfgs["abc"]
    emit(f"machine: {_util.machine()}")
    emit(f"config (both variants): num_sources={c0.num_sources}, iterations={c0.iterations}, "
         f"waypoints={c0.waypoints}, init={c0.init!r}, smooth={c0.smooth!r}; "
         f"seeds={args.seeds}, rollouts={args.rollouts}, batch={args.batch}")
    emit(NOTE)
    emit()

    # ---- Table 1 analogue: optimisation time --------------------------------------------
    key0 = jax.random.key(0)
    single = {v: [] for v in VARIANTS}
    compile_s = {}
    for v, cfg in cfgs.items():
        def one(s, k, cfg=cfg):
            return jaxabc.solve(s, key=k, config=cfg)

        for j, sc in enumerate(scenes):
            first, run, res = _util.timed(one, sc, key0, repeats=args.repeats)
            if j == 0:
                compile_s[v] = first - run
            single[v].append(run)
            evals[v].add(int(res.evaluations))

    tiled = jaxabc.stack_scenes([scenes[b % len(scenes)] for b in range(args.batch)])
    bkeys = jax.random.split(key0, args.batch)
    batch_run, batch_compile, batch_feas = {}, {}, {}
    for v, cfg in cfgs.items():
        def many(s, k, cfg=cfg):
            return jaxabc.solve_batch(s, k, cfg)

        first, run, res = _util.timed(many, tiled, bkeys, repeats=max(1, args.repeats // 2))
        batch_run[v], batch_compile[v] = run, first - run
        batch_feas[v] = int(np.sum(np.asarray(res.feasible)))
        evals[v].update(int(e) for e in np.unique(np.asarray(res.evaluations)))

    rows = []
    for j, i in enumerate(SCENES):
        rows.append([f"env. {i}"]
                    + [fmt_time(single[v][j]) for v in VARIANTS]
                    + [fmt_time(batch_run[v] / args.batch) for v in VARIANTS]
                    + [f"{PAPER_TIME[v][j]:.2f} s" for v in VARIANTS])
    rows.append(["mean"]
                + [fmt_time(float(np.mean(single[v]))) for v in VARIANTS]
                + [fmt_time(batch_run[v] / args.batch) for v in VARIANTS]
                + [f"{np.mean(PAPER_TIME[v]):.2f} s" for v in VARIANTS])
    emit("### Table 1 analogue: optimisation time per scene")
    emit()
    emit(_util.table(
        ["scene"] + [f"{LABEL[v]} alone" for v in VARIANTS]
        + [f"{LABEL[v]} in batch of {args.batch} (/{args.batch})" for v in VARIANTS]
        + [f"paper (reported) {PAPER_LABEL[v]}" for v in VARIANTS], rows))
    emit()
    emit(f"Alone: jaxabc.solve, median of {args.repeats} runs after compilation. Batch: the four "
         f"scenes tiled to {args.batch} in one jaxabc.solve_batch (vmap runs them in lock step, "
         f"so every scene costs the same), median of {max(1, args.repeats // 2)} runs / "
         f"{args.batch}. Compilation (first call minus a run): alone "
         + ", ".join(f"{LABEL[v]} {compile_s[v]:.1f} s" for v in VARIANTS) + "; batch "
         + ", ".join(f"{LABEL[v]} {batch_compile[v]:.1f} s" for v in VARIANTS)
         + ". Feasible in the batch: "
         + ", ".join(f"{LABEL[v]} {batch_feas[v]}/{args.batch}" for v in VARIANTS) + ".")
    emit()

    # ---- seeds: length, feasibility, convergence, smoothness ----------------------------
    rec = {(v, i): [] for v in VARIANTS for i in SCENES}
    for v, cfg in cfgs.items():
        for sc, i in zip(scenes, SCENES, strict=True):
            for s in range(args.seeds):
                r = jax.device_get(jaxabc.solve(sc, key=jax.random.key(s), config=cfg))
                evals[v].add(int(r.evaluations))
                within, within01, last = converge_iters(r.history)
                mx, tot = turning(r.path)
                rec[v, i].append(dict(
                    length=float(r.length), poly=polygon_length(r.waypoints),
                    feasible=bool(r.feasible), history=np.asarray(r.history, float),
                    within=within, within01=within01, last=last, max_turn=mx, total_turn=tot,
                    clearance=float(r.clearance)))

    def mean(v, i, f):
        return float(np.mean([x[f] for x in rec[v, i]]))

    def feas(v, i):
        return f"{sum(x['feasible'] for x in rec[v, i])}/{len(rec[v, i])}"

    rows = []
    for j, i in enumerate(SCENES):
        row = [f"env. {i}"]
        for v in VARIANTS:
            row += [f"{mean(v, i, 'length'):.2f}", f"{mean(v, i, 'poly'):.2f}", feas(v, i)]
        row += [f"{PAPER_LENGTH[v][j]:.2f}" for v in VARIANTS]
        rows.append(row)
    emit(f"### Table 2 analogue: path length (grid units), mean over {args.seeds} seeds")
    emit()
    hdr = ["scene"]
    for v in VARIANTS:
        hdr += [f"{LABEL[v]} path", f"{LABEL[v]} polygon", f"{LABEL[v]} feasible"]
    hdr += [f"paper (reported) {PAPER_LABEL[v]}" for v in VARIANTS]
    emit(_util.table(hdr, rows))
    emit()
    emit("path = result.length (the smoothed, certified path); polygon = length of "
         "result.waypoints; feasible = certified seeds / seeds.")
    emit()

    rows = []
    for i in SCENES:
        row = [f"env. {i}"]
        for v in VARIANTS:
            row += [f"{mean(v, i, f):.1f}" for f in ("within", "within01", "last")]
        row += [str(PAPER_ITERS_ENV1[v]) if i == 1 else "-" for v in VARIANTS]
        rows.append(row)
    emit(f"### Figs. 16-17 analogue: iterations to converge (of {c0.iterations}), "
         f"mean over {args.seeds} seeds")
    emit()
    hdr = ["scene"]
    for v in VARIANTS:
        hdr += [f"{LABEL[v]} to 1 %", f"{LABEL[v]} to 0.1 %", f"{LABEL[v]} last improvement"]
    hdr += [f"paper (reported) {PAPER_LABEL[v]}, to shortest" for v in VARIANTS]
    emit(_util.table(hdr, rows))
    emit()
    emit("to 1 % (0.1 %) = first iteration whose best cost (result.history) is within 1 % "
         "(0.1 %) of its final value; last improvement = first iteration reaching the final "
         "value. The paper counts iterations to its shortest path.")
    emit()

    rows = []
    for i in SCENES:
        row = [f"env. {i}"]
        for v in VARIANTS:
            row += [f"{mean(v, i, 'max_turn'):.1f}", f"{mean(v, i, 'total_turn'):.1f}"]
        rows.append(row)
    emit(f"### Smoothness of result.path (degrees), mean over {args.seeds} seeds")
    emit()
    hdr = ["scene"]
    for v in VARIANTS:
        hdr += [f"{LABEL[v]} max heading change", f"{LABEL[v]} total turning"]
    emit(_util.table(hdr, rows))
    emit()

    if args.fig:
        _figure(rec, args.fig, args.seeds)
        emit(f"convergence curves (median over {args.seeds} seeds, 25-75 % band): {args.fig}")
        emit()

    # ---- moving obstacles -----------------------------------------------------------------
    def summary(ro):
        return ro.reached, ro.collided, ro.arrival_time, ro.min_separation

    blind = jax.jit(lambda sc, p, ks: jax.vmap(
        lambda k: summary(jaxabc.simulate(sc, p, key=k, rules=False)))(ks))
    nominal_sim = jax.jit(lambda sc, p, k: summary(jaxabc.simulate(sc, p, key=k)))
    rkeys = jax.random.split(jax.random.key(12345), args.rollouts)

    rows = []
    for i in SCENES:
        mscene = jaxabc.scenes.paper_movers(i)
        n_movers = mscene.movers.count
        # The same map and path without movers.
        still = jaxabc.scenes.paper(i)
        for v, cfg in cfgs.items():
            def one(s, k, cfg=cfg):
                return jaxabc.solve(s, key=k, config=cfg)

            _, plan_s, r = _util.timed(one, mscene, key0, repeats=max(1, args.repeats // 2))
            evals[v].add(int(r.evaluations))
            path = r.path
            # With the rules: simulate_batch (a pool of rollouts in flight, split over the
            # host threads), timed on a second call, after its compilation.
            jaxabc.simulate_batch(mscene, path, rkeys)
            t0 = time.perf_counter()
            reached, collided, arrive, sep = jax.device_get(
                summary(jaxabc.simulate_batch(mscene, path, rkeys)))
            sim_s = time.perf_counter() - t0
            b_reached, b_collided, _, b_sep = jax.device_get(blind(mscene, path, rkeys))
            t_nom = float(jax.device_get(nominal_sim(still, path, key0))[2])
            ok = reached & ~collided
            b_ok = b_reached & ~b_collided
            if args.rollout_fig and i == 3 and v == "iabc":
                _rollout_figure(args.rollout_fig, mscene, r, rkeys, sep)
                emit(f"rollouts of env. 3 (iabc), a typical one and the closest call of the "
                     f"{args.rollouts}: {args.rollout_fig}")
                emit()
            over_t = arrive[reached] - t_nom
            med = float(np.median(over_t)) if over_t.size else math.nan
            rows.append([
                f"env. {i}", n_movers, LABEL[v], fmt_time(plan_s), f"{float(r.length):.2f}",
                bool(r.feasible), f"{100 * ok.mean():.1f} %", f"{100 * b_ok.mean():.1f} %",
                f"{100 * reached.mean():.1f} %", f"{t_nom:.2f}",
                f"{med:+.2f} ({100 * med / t_nom:+.1f} %)",
                f"{float(np.min(sep)):.3f}", f"{float(np.median(sep)):.3f}",
                f"{float(np.min(b_sep)):.3f}", f"{sim_s:.1f} s"])
    emit(f"### Moving obstacles: jaxabc.scenes.paper_movers(i), {args.rollouts} rollouts "
         "per scene and variant")
    emit()
    emit(_util.table(
        ["scene", "movers", "variant", "plan time", "length", "feasible", "success, rules",
         "success, no rules", "reached, rules", "arrival, no movers",
         "median overhead, rules", "min sep., rules", "median min sep., rules",
         "min sep., no rules", f"{args.rollouts} rollouts, rules"], rows))
    emit()
    emit("success = reached and never closer than a mover's radius (jaxabc.simulate); 'no "
         "rules' follows the same path blindly. Overhead = arrival time with the rules minus "
         "the same path on the same map without movers, median over the rollouts "
         "that reached the goal. min sep. = smallest vehicle-mover distance minus the mover's "
         "radius over all rollouts (median min sep.: median over rollouts of each rollout's "
         "minimum). Plan time: jaxabc.solve alone on the mover scene, after compilation (iabc "
         "adds the mover penalty of Eq. 7 along the timed path). Rollouts with the rules: "
         "jaxabc.simulate_batch, wall time of one call after compilation (a pool of rollouts "
         "in flight on each host thread, refilled as rollouts arrive); 'no rules': the "
         "vmapped jaxabc.simulate with rules=False.")
    emit()

    ev = {v: sorted(evals[v]) for v in VARIANTS}
    same = ev["abc"] == ev["iabc"]
    emit("cost evaluations per solve (result.evaluations): "
         + ", ".join(f"{LABEL[v]} {ev[v]}" for v in VARIANTS)
         + (" - equal" if same else " - NOT EQUAL"))
    if not same:
        print("warning: the variants did not use the same number of evaluations",
              file=sys.stderr)

    if args.md:
        Path(args.md).write_text("\n".join(out) + "\n")


def _rollout_figure(path, scene, result, keys, sep):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxabc.plot

    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    worst = int(np.argmin(sep))
    for ax, b, name in ((axes[0], 0, "rollout 0"), (axes[1], worst, f"closest call: {worst}")):
        run = jaxabc.simulate(scene, result, key=keys[b])
        jaxabc.plot.rollout(scene, run, result, ax=ax, title=f"env. 3, iabc plan, {name}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _figure(rec, path, seeds):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), constrained_layout=True)
    colours = {"abc": "tab:blue", "iabc": "tab:red"}
    for ax, i in zip(axes.ravel(), SCENES, strict=True):
        for v in VARIANTS:
            h = np.stack([x["history"] for x in rec[v, i]])
            it = np.arange(1, h.shape[1] + 1)
            med = np.median(h, 0)
            ax.plot(it, med, color=colours[v], label=f"{LABEL[v]} (median of {seeds})")
            ax.fill_between(it, np.percentile(h, 25, 0), np.percentile(h, 75, 0),
                            color=colours[v], alpha=0.2, lw=0)
            w = np.mean([x["within"] for x in rec[v, i]])
            ax.axvline(w, color=colours[v], ls="--", lw=0.8)
        ax.set_title(f"env. {i}")
        ax.set_xlabel("iteration")
        ax.set_ylabel("best cost")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Convergence (analogue of Figs. 16-17; dashed: mean iteration to within 1 %)")
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
