"""jaxabc against a peer ABC implementation (MealPy's ``OriginalABC``) and exact references.

    python benchmarks/peers.py [--seeds 3] [--batch 64] [--md out.md]
                               [--peers-python ../venv-peers/bin/python]

On the four built-in 20x20 scenes (``jaxabc.scenes.paper(1..4)``), with the same path
objective and the same number of cost evaluations per run:

* jaxabc, default config (colony seeded from a grid route) and ``Config(init="uniform")``
  (uniform random sources, the paper's Eq. 2, as MealPy starts): time per scene solved alone
  (median of ``--repeats`` runs after compilation, averaged over the 4 scenes) and amortised
  in one batch (the 4 scenes tiled to ``--batch`` scenes, batch time / batch size);
* MealPy 3.0.3 ``OriginalABC`` on a NumPy port of jaxabc's path cost (segment lengths plus
  ``weight * length * mean(relu(margin + buffer - sdf))`` at ``penalty_samples`` points per
  segment, bilinear in ``scene.sdf``; checked here against ``jaxabc.path_cost``), bounds
  ``[margin, W - margin] x [margin, H - margin]`` per waypoint, dimension ``2K``,
  ``pop_size = S``, ``n_limits`` = jaxabc's abandonment limit, and exactly as many evaluations
  as jaxabc (``init="uniform"``) counted for the same scene and seed. MealPy's ABC costs
  ``pop_size`` evaluations for the initial population, then ``2 * pop_size`` per epoch plus
  one per abandoned source; the run stops (``termination={"max_fe": budget}``) at the end of
  the epoch that reaches the budget, and the objective stops computing once the budget is
  spent (later calls of that last epoch return ``inf`` without being counted), so the
  number of computed evaluations equals the budget exactly; the calls are counted in the
  objective and checked against MealPy's own ``nfe_counter``;
* the 8-connected grid optimum and the exact any-angle optimum (``tests/reference.py``).

Feasibility of every returned path is decided by the same exact certificate
(``jaxabc.clearance.certify`` with the planner's densification, clearance >= the scene's
margin): jaxabc's returned (smoothed) path and its waypoint polygon, and MealPy's best
polygon ``start -> waypoints -> goal``.

MealPy pins ``numpy<=1.26.0`` and jax needs ``numpy>=2``, so MealPy runs in its own
interpreter (``benchmarks/requirements-peers.txt``): this script calls itself there with
``--mealpy-worker`` (numpy and mealpy only) and exchanges ``.npz`` files with it. Without an
interpreter that can import mealpy, the MealPy row is left out and the script says so.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent


# --------------------------------------------------------------------------------------------
# The path cost in NumPy (no jax: it also runs in MealPy's interpreter)
# --------------------------------------------------------------------------------------------


def make_numpy_cost(sdf, height, start, goal, margin, *, weight, buffer, samples, sdf_res):
    """NumPy port of ``jaxabc.path_cost`` for one scene: ``f(x (2K,)) -> float``.

    ``x = (x1, y1, ..., xK, yK)`` are the interior waypoints; start and goal are fixed.
    """
    sdf = np.asarray(sdf, np.float64)
    ni, nj = sdf.shape
    start = np.asarray(start, np.float64).reshape(1, 2)
    goal = np.asarray(goal, np.float64).reshape(1, 2)
    t = ((np.arange(samples) + 0.5) / samples)[None, :, None]
    thresh = float(margin) + float(buffer)

    def lookup(pts):
        u = np.clip(pts[..., 0] * sdf_res, 0.0, nj - 1.0)
        v = np.clip((height - pts[..., 1]) * sdf_res, 0.0, ni - 1.0)
        j0 = np.clip(np.floor(u).astype(np.int64), 0, nj - 2)
        i0 = np.clip(np.floor(v).astype(np.int64), 0, ni - 2)
        fu = u - j0
        fv = v - i0
        s00, s01 = sdf[i0, j0], sdf[i0, j0 + 1]
        s10, s11 = sdf[i0 + 1, j0], sdf[i0 + 1, j0 + 1]
        top = s00 + fu * (s01 - s00)
        bot = s10 + fu * (s11 - s10)
        return top + fv * (bot - top)

    def cost(x):
        poly = np.concatenate([start, np.asarray(x, np.float64).reshape(-1, 2), goal])
        a = poly[:-1]
        d = poly[1:] - a
        length = np.sqrt(np.sum(d * d, -1) + 1e-12)
        pts = a[:, None, :] + t * d[:, None, :]
        viol = np.maximum(thresh - lookup(pts), 0.0)
        return float(np.sum(length + weight * length * viol.mean(-1)))

    return cost


# --------------------------------------------------------------------------------------------
# MealPy worker (runs in the peers interpreter: numpy + mealpy only)
# --------------------------------------------------------------------------------------------


def mealpy_worker(inp: str, out: str) -> int:
    try:
        import mealpy
        from mealpy import FloatVar
        from mealpy.swarm_based.ABC import OriginalABC
    except Exception as e:  # reported by the parent
        print(f"cannot import mealpy in {sys.executable}: {e!r}", file=sys.stderr)
        return 3
    d = np.load(inp)
    n_scenes, n_seeds = d["budgets"].shape
    k, s, limit = int(d["waypoints"]), int(d["num_sources"]), int(d["limit"])
    seeds = d["seeds"]
    best_x = np.zeros((n_scenes, n_seeds, 2 * k))
    best_cost = np.zeros((n_scenes, n_seeds))
    secs = np.zeros((n_scenes, n_seeds))
    computed = np.zeros((n_scenes, n_seeds), np.int64)
    calls = np.zeros((n_scenes, n_seeds), np.int64)
    nfe = np.zeros((n_scenes, n_seeds), np.int64)
    epochs = np.zeros((n_scenes, n_seeds), np.int64)
    for i in range(n_scenes):
        h, w = d["grid"][i].shape
        m = float(d["margin"][i])
        cost = make_numpy_cost(d["sdf"][i], h, d["start"][i], d["goal"][i], m,
                               weight=float(d["weight"]), buffer=float(d["buffer"]),
                               samples=int(d["samples"]), sdf_res=int(d["sdf_res"]))
        lb = np.tile([m, m], k)
        ub = np.tile([w - m, h - m], k)
        for j in range(n_seeds):
            budget = int(d["budgets"][i, j])
            count = {"calls": 0, "computed": 0}

            def objective(x, count=count, budget=budget, cost=cost):
                count["calls"] += 1
                if count["computed"] >= budget:
                    return math.inf  # budget spent: not computed, not counted
                count["computed"] += 1
                return cost(x)

            # Enough epochs never to stop early; max_fe ends the run at the budget.
            max_epochs = math.ceil(max(budget - s, 0) / (2 * s)) + 2
            model = OriginalABC(epoch=max_epochs, pop_size=s, n_limits=limit)
            problem = {"bounds": FloatVar(lb=lb.tolist(), ub=ub.tolist(), name="waypoints"),
                       "minmax": "min", "obj_func": objective, "log_to": None}
            t0 = time.perf_counter()
            g = model.solve(problem, termination={"max_fe": budget}, seed=int(seeds[j]))
            secs[i, j] = time.perf_counter() - t0
            best_x[i, j] = g.solution
            best_cost[i, j] = g.target.fitness
            computed[i, j] = count["computed"]
            calls[i, j] = count["calls"]
            nfe[i, j] = model.nfe_counter
            epochs[i, j] = len(model.history.list_global_best_fit)
    np.savez(out, best_x=best_x, best_cost=best_cost, secs=secs, computed=computed,
             calls=calls, nfe=nfe, epochs=epochs,
             version=np.array(f"mealpy {mealpy.__version__}, numpy {np.__version__}, "
                              f"python {sys.version.split()[0]}"))
    return 0


def find_peers_python(explicit: str | None) -> tuple[str | None, list[str]]:
    """The first interpreter that can import mealpy, and what was tried."""
    if explicit:
        cands = [explicit]
    else:
        cands = [os.environ.get("JAXABC_PEERS_PYTHON", ""), str(ROOT / ".venv-peers/bin/python"),
                 str(ROOT.parent / "venv-peers/bin/python"), sys.executable]
    tried = []
    for c in cands:
        if not c or c in tried:
            continue
        tried.append(c)
        if not Path(c).exists():
            continue
        r = subprocess.run([c, "-c", "import mealpy"], capture_output=True, text=True)
        if r.returncode == 0:
            return c, tried
    return None, tried


# --------------------------------------------------------------------------------------------
# Main (jax side)
# --------------------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="runs per scene and method")
    ap.add_argument("--batch", type=int, default=64,
                    help="batch for the amortised timing (the 4 scenes tiled)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of a single-scene solve")
    ap.add_argument("--batch-repeats", type=int, default=3, help="timed runs of the batch")
    ap.add_argument("--peers-python", default=None,
                    help="interpreter with mealpy (default: $JAXABC_PEERS_PYTHON, "
                         ".venv-peers/, ../venv-peers/, then this one)")
    ap.add_argument("--mealpy-limit", type=int, default=None,
                    help="MealPy n_limits (default: jaxabc's abandonment limit S*2K/2)")
    ap.add_argument("--md", default=None, help="also write the tables to this Markdown file")
    ap.add_argument("--mealpy-worker", nargs=2, metavar=("IN", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.mealpy_worker:
        sys.exit(mealpy_worker(*args.mealpy_worker))
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")

    import jax
    import jax.numpy as jnp

    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(HERE))
    import _util
    import reference as ref

    import jaxabc
    from jaxabc import clearance, planner
    from jaxabc.scene import SDF_RES

    scenes = [jaxabc.scenes.paper(i) for i in range(1, 5)]
    # One K for the four scenes (what solve_batch's waypoints="auto" picks), so that MealPy
    # searches the same dimension.
    cfg = jaxabc.size_config(jaxabc.stack_scenes(scenes), jaxabc.Config())
    configs = {"jaxabc default (init=grid)": cfg,
               "jaxabc init=uniform": cfg.replace(init="uniform")}
    n_seeds = args.seeds
    ns = len(scenes)
    bsz = -(-max(args.batch, ns * n_seeds) // ns) * ns  # a multiple of 4, >= 4 * seeds
    batch = jaxabc.stack_scenes([scenes[b % ns] for b in range(bsz)])
    # Element b is scene b % 4 with key(b // 4): the first 4 * seeds are the runs we report,
    # and element (seed 0) equals the single-scene solve with key(0).
    keys = jax.vmap(jax.random.key)(jnp.arange(bsz) // ns)
    k = cfg.waypoints
    extra = planner.certify_points(scenes[0].shape)

    @jax.jit
    def certify_polys(polys, grid, margin):
        h, w = grid.shape
        c = clearance.certify(polys, clearance.pad_blocked(grid), h, w, extra)
        return (c >= margin) & (c > 0)

    def polygons(x, scene):
        x = np.asarray(x, np.float64).reshape(-1, k, 2)
        n = x.shape[0]
        st = np.broadcast_to(np.asarray(scene.start, np.float64), (n, 1, 2))
        go = np.broadcast_to(np.asarray(scene.goal, np.float64), (n, 1, 2))
        return np.concatenate([st, x, go], 1)

    def poly_len(p):
        return np.sum(np.linalg.norm(np.diff(p, axis=-2), axis=-1), -1)

    # References.
    aa, oc = [], []
    for sc in scenes:
        g = np.asarray(sc.grid)
        st, go = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        aa.append(ref.any_angle_shortest(g, st, go))
        oc.append(ref.octile_dijkstra(g, ref.xy_to_cell(g.shape, *st),
                                      ref.xy_to_cell(g.shape, *go)))
    aa, oc = np.array(aa), np.array(oc)

    # jaxabc runs.
    methods = {}
    for name, c in configs.items():
        def alone(s, kk, c=c):
            return jaxabc.solve(s, key=kk, config=c)

        per_scene, compile_s = [], None
        for i, sc in enumerate(scenes):
            first, med, _ = _util.timed(alone, sc, jax.random.key(0), repeats=args.repeats)
            if i == 0:
                compile_s = first
            per_scene.append(med)

        def batched(s, kk, c=c):
            return jaxabc.solve_batch(s, kk, c)

        bfirst, bmed, res = _util.timed(batched, batch, keys, repeats=args.batch_repeats)
        idx = np.array([[j * ns + i for j in range(n_seeds)] for i in range(ns)])  # (4, N)
        length = np.asarray(res.length)[idx]
        feas = np.asarray(res.feasible)[idx]
        wps = np.asarray(res.waypoints)[idx]  # (4, N, K + 2, 2)
        poly_ok = np.stack([np.asarray(certify_polys(jnp.asarray(wps[i], jnp.float32),
                                                     scenes[i].grid, scenes[i].margin))
                            for i in range(ns)])
        methods[name] = dict(
            alone=float(np.mean(per_scene)), batched=bmed / bsz, compile=compile_s,
            batch_compile=bfirst, length=length, feasible=feas, poly_feasible=poly_ok,
            poly_length=poly_len(wps), evals=np.asarray(res.evaluations)[idx],
            cost=np.asarray(res.cost)[idx], wps=wps)

    # The NumPy port of the cost against jaxabc.path_cost.
    port_err = 0.0
    rng = np.random.default_rng(0)
    params = cfg.cost_params
    for i, sc in enumerate(scenes):
        h, w = sc.shape
        m = float(sc.margin)
        f = make_numpy_cost(np.asarray(sc.sdf), h, np.asarray(sc.start), np.asarray(sc.goal), m,
                            weight=params.weight, buffer=params.buffer, samples=params.samples,
                            sdf_res=SDF_RES)
        xs = [rng.uniform([m, m], [w - m, h - m], (k, 2)) for _ in range(32)]
        xs += [wp[1:-1] for wp in methods["jaxabc default (init=grid)"]["wps"][i]]
        xs = np.stack(xs)
        jc = np.asarray(jaxabc.path_cost(jnp.asarray(xs, jnp.float32), sc, params))
        nc = np.array([f(x.reshape(-1)) for x in xs])
        port_err = max(port_err, float(np.max(np.abs(nc - jc) / np.maximum(1.0, np.abs(jc)))))

    # MealPy, in its own interpreter.
    budgets = methods["jaxabc init=uniform"]["evals"]
    limit = cfg.abandon_limit if args.mealpy_limit is None else args.mealpy_limit
    py, tried = find_peers_python(args.peers_python)
    mealpy_note, mp = None, None
    if py is None:
        mealpy_note = ("MealPy NOT RUN: no interpreter could import mealpy (tried: "
                       + ", ".join(tried) + "). mealpy pins numpy<=1.26.0 and jax needs "
                       "numpy>=2; install it in a separate venv: see "
                       "benchmarks/requirements-peers.txt, then pass --peers-python.")
    else:
        with tempfile.TemporaryDirectory() as tmp:
            inp, out = os.path.join(tmp, "in.npz"), os.path.join(tmp, "out.npz")
            np.savez(inp, grid=np.stack([np.asarray(s.grid) for s in scenes]),
                     sdf=np.stack([np.asarray(s.sdf, np.float64) for s in scenes]),
                     start=np.stack([np.asarray(s.start, np.float64) for s in scenes]),
                     goal=np.stack([np.asarray(s.goal, np.float64) for s in scenes]),
                     margin=np.array([float(s.margin) for s in scenes]),
                     weight=params.weight, buffer=params.buffer, samples=params.samples,
                     sdf_res=SDF_RES, waypoints=k, num_sources=cfg.num_sources, limit=limit,
                     seeds=np.arange(n_seeds), budgets=budgets)
            r = subprocess.run([py, str(Path(__file__).resolve()), "--mealpy-worker", inp, out],
                               capture_output=True, text=True)
            if r.returncode != 0 or not os.path.exists(out):
                mealpy_note = (f"MealPy NOT RUN: the worker in {py} failed (exit {r.returncode})"
                               f": {r.stderr.strip()[-600:]}")
            else:
                mp = dict(np.load(out))
    if mp is not None:
        bx = mp["best_x"]
        polys = np.stack([polygons(bx[i], scenes[i]) for i in range(ns)])  # (4, N, K + 2, 2)
        ok = np.stack([np.asarray(certify_polys(jnp.asarray(polys[i], jnp.float32),
                                                scenes[i].grid, scenes[i].margin))
                       for i in range(ns)])
        jc = np.stack([np.asarray(jaxabc.path_cost(jnp.asarray(bx[i].reshape(-1, k, 2),
                                                               jnp.float32), scenes[i], params))
                       for i in range(ns)])
        cost_err = float(np.max(np.abs(jc - mp["best_cost"]) / np.maximum(1, np.abs(jc))))
        per_scene_med = [statistics.median(mp["secs"][i]) for i in range(ns)]
        length = poly_len(polys)
        methods["MealPy OriginalABC (init uniform)"] = dict(
            alone=float(np.mean(per_scene_med)), batched=None, length=length, feasible=ok,
            poly_feasible=ok, poly_length=length, evals=mp["computed"], cost=mp["best_cost"])
        mealpy_note = (
            f"MealPy: {mp['version']} in {py}; n_limits={limit}; evaluations computed = "
            f"jaxabc(init=uniform) budget in {int(np.sum(mp['computed'] == budgets))}/"
            f"{budgets.size} runs; objective calls - computed (uncounted inf tail of the last "
            f"epoch): {int(np.min(mp['calls'] - mp['computed']))}.."
            f"{int(np.max(mp['calls'] - mp['computed']))}; MealPy nfe_counter == calls in "
            f"{int(np.sum(mp['nfe'] == mp['calls']))}/{budgets.size} runs; epochs "
            f"{int(mp['epochs'].min())}..{int(mp['epochs'].max())}; its best cost vs "
            f"jaxabc.path_cost of its best: max rel. diff {cost_err:.1e}")

    # Tables.
    n_runs = ns * n_seeds
    ratio_aa = {nm: np.median(d["length"] / aa[:, None]) for nm, d in methods.items()}
    mp_d = methods.get("MealPy OriginalABC (init uniform)")

    def fmt_ms(v):
        return "—" if v is None else f"{v * 1e3:.1f}"

    def speedup(v):
        if mp_d is None or v is None:
            return "—"
        return f"{mp_d['alone'] / v:.0f}x"

    rows = []
    for nm, d in methods.items():
        feas = int(np.sum(d["feasible"]))
        pf = int(np.sum(d["poly_feasible"]))
        fl = d["length"][d["feasible"]]
        feas_s = f"{feas}/{n_runs}" if d is mp_d else f"{feas}/{n_runs} (polygon {pf}/{n_runs})"
        rows.append([
            nm, f"{np.mean(d['evals']):.0f}", fmt_ms(d["alone"]), fmt_ms(d["batched"]),
            f"{np.median(d['length']):.3f}", f"{np.median(d['poly_length']):.3f}",
            f"{np.median(fl):.3f}" if fl.size else "—", feas_s, f"{ratio_aa[nm]:.3f}",
            f"{np.median(d['cost']):.3f}",
            speedup(d["alone"]), speedup(d["batched"]),
            "—" if mp_d is None else f"{np.median(d['length']) / np.median(mp_d['length']):.3f}",
        ])
    for nm, ref_len in (("8-connected grid optimum (Dijkstra)", oc),
                        ("any-angle optimum (visibility graph, margin 0)", aa)):
        vs_mp = "—" if mp_d is None else f"{np.median(ref_len) / np.median(mp_d['length']):.3f}"
        rows.append([nm, "—", "—", "—", f"{np.median(ref_len):.3f}", "—", "—", "—",
                     f"{np.median(ref_len / aa):.3f}", "—", "—", "—", vs_mp])
    t1 = _util.table(
        ["method", "evaluations / run", "ms / scene (alone)", f"ms / scene (batch {bsz})",
         "median length", "median polygon length", "median length (feasible runs)",
         "feasible (certified)", "median length / any-angle", "median cost",
         "MealPy time / time (alone)", "MealPy time / time (batched)",
         "median length / MealPy's"], rows)

    rows2 = []
    for i in range(ns):
        row = [f"paper({i + 1})", f"{aa[i]:.3f}", f"{oc[i]:.3f}"]
        for d in methods.values():
            row.append(f"{np.median(d['length'][i]):.3f} ({int(np.sum(d['feasible'][i]))}/"
                       f"{n_seeds})")
        rows2.append(row)
    t2 = _util.table(["scene", "any-angle opt.", "8-conn. opt."]
                     + [f"{nm}: median length (feasible)" for nm in methods], rows2)

    head = [
        f"machine: {_util.machine()}",
        f"scenes: paper(1..4), {n_seeds} run(s) each (keys / seeds 0..{n_seeds - 1}); config: "
        f"S={cfg.num_sources}, K={k} (dim {2 * k}), T={cfg.iterations}, "
        f"limit={cfg.abandon_limit}, penalty w={params.weight} buffer={params.buffer} "
        f"samples={params.samples}; margin {float(scenes[0].margin):g}",
        "timings: single-scene solve = mean over the 4 scenes of the median of "
        f"{args.repeats} runs after compilation; batch = median of {args.batch_repeats} runs "
        f"of {bsz} scenes / {bsz}; MealPy = mean over scenes of the median run over seeds",
        "compile + first run: " + "; ".join(
            f"{nm}: alone {d['compile']:.1f} s, batch {d['batch_compile']:.1f} s"
            for nm, d in methods.items() if "compile" in d),
        f"NumPy port of the cost vs jaxabc.path_cost: max rel. diff {port_err:.1e} "
        f"({ns} scenes x {32 + n_seeds} waypoint sets)",
        mealpy_note,
        "lengths: returned path (jaxabc: smoothed; MealPy: its best polygon); ratios are "
        "medians over the runs; the any-angle optimum has no margin (a lower bound)",
    ]
    text = "\n".join(head) + "\n\n" + t1 + "\n\n" + t2
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")


if __name__ == "__main__":
    main()
