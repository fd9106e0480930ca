"""Moving obstacles: the speed of many rollouts, and success on generated scenes.

    python benchmarks/movers.py [--speed-rollouts 1000] [--envs 1,3] [--suite held-out]
                                [--scenes 50] [--rollouts 200] [--density 0.18]
                                [--shape 20x20 | --map random-32-32-10] [--tiny]
                                [--only judge --judge-scenes 1076:0.18,... --judge-rollouts 3]
                                [--only timed --timed-seeds 37000:37300 --density 0.28]

* **speed**: ``--speed-rollouts`` rollouts of ``jaxabc.simulate`` on the built-in mover scenes
  ``jaxabc.scenes.paper_movers(i)`` (plan: ``jaxabc.solve``), once as the single vmapped call
  of the code at revision ``--baseline`` (what ``simulate`` was before it was split into parts
  and ``simulate_batch`` existed), then with the ``simulate_batch`` of revision
  ``--pool-baseline`` and with today's ``jaxabc.simulate_batch``, in the same process, the last
  two alternately (twice each, medians). Times are after compilation (compile time
  separately).
* **suite**: ``--scenes`` scenes of ``jaxabc.scenes.random_movers`` (3-6 movers of radius
  0.3-0.5, some starting on the planned route) drawn from the tuning or the held-out seed set
  (``jaxabc.scenes.TUNING_SEEDS`` / ``HELD_OUT_SEEDS``), each planned with ``jaxabc.solve`` and
  executed ``--rollouts`` times with ``simulate_batch``: the worst scene, the 5th percentile
  and the mean success (``--density``: the maps' blocked fraction, to see the rules on
  denser maps than the ones they were tuned on; ``--shape``: their size; ``--map``: a
  MovingAI map of ``../shared/data`` instead, the movers placed by
  ``jaxabc.scenes.add_movers``). ``reached`` and ``collided`` are checked
  against an independent distance-to-goal and separation computation on the returned
  trajectories. Every rollout
  that did not succeed is judged by ``jaxabc.hindsight.can_get_through`` on the movers'
  trajectories regenerated from its key (``jaxabc.hindsight.mover_tracks``, checked against
  the rollout's): could any vehicle on that path, knowing the future, have reached the goal
  (with ``spare`` 0, and with the rules' buffer to spare)? Success is then also reported over
  the winnable rollouts only, and the collisions of the unwinnable ones.

* **plan**: ``jaxabc.solve`` with ``Config(variant="abc")`` and ``Config(variant="iabc")`` on
  the built-in mover scenes ``--plan-envs``, iabc once with the path cost of revision
  ``--plan-baseline`` (``jaxabc/cost.py`` as it was there, whose mover penalty re-evaluated the
  whole polygon with 16 samples per segment on every colony move) and once with today's, in
  the same process, interleaved: the minimum and the median of ``--plan-repeats`` runs after
  compilation each.

* **judge** (only with ``--only judge``, minutes per scene): the failed rollouts of the
  scenes ``--judge-scenes`` (the first ``--judge-rollouts`` of each) searched by
  ``jaxabc.hindsight.can_get_through`` without and with ``accel_limit``, at the spares 0, the
  patient buffer and the buffer of the rules: which of them a vehicle with the acceleration
  limit could have won.

* **timed** (only with ``--only timed``): the scenes of ``--timed-seeds`` (``lo:hi``, with
  ``--density`` and ``--shape``) on which ``jaxabc.hindsight.pass_table`` finds a trapped mover
  near the plan, each executed ``--rollouts`` times with the default rules and with
  ``AvoidParams(timed_pass=True)``: success, collisions and time-outs side by side.

``--tiny`` runs a minute-sized version (a check that the script works, not for quoting).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import jaxabc
from jaxabc import avoidance

try:
    from _util import jit, load_note, machine, table
except ImportError:  # run as a module
    from benchmarks._util import jit, load_note, machine, table

ROOT = Path(__file__).resolve().parents[1]


def _baseline(rev: str, module: str = "avoidance"):
    """``jaxabc/<module>.py`` as of git revision ``rev``, imported as a separate module."""
    src = subprocess.run(["git", "show", f"{rev}:jaxabc/{module}.py"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    f = Path(tempfile.mkdtemp()) / f"{module}_baseline.py"
    f.write_text(src)
    spec = importlib.util.spec_from_file_location(f"{module}_baseline", f)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def independent_check(scene, runs, dt):
    """Fractions of rollouts whose ``reached`` / ``collided`` agree with a NumPy recomputation:
    at the goal (within GOAL_TOLERANCE) at the last step; separation below a radius at a step
    up to arrival."""
    usv = np.asarray(runs.usv, np.float64)
    mov = np.asarray(runs.movers, np.float64)
    goal = np.asarray(scene.goal, np.float64)
    reached = np.linalg.norm(usv[:, -1] - goal, axis=-1) <= avoidance.GOAL_TOLERANCE
    reached &= np.isfinite(np.asarray(runs.arrival_time))
    t = dt * (np.arange(usv.shape[1]) + 1)
    underway = t[None] <= np.asarray(runs.arrival_time, np.float64)[:, None] + 0.5 * dt
    mask = np.asarray(scene.movers.mask, bool)
    rad = np.asarray(scene.movers.radius, np.float64)
    if mask.any():
        sep = np.linalg.norm(usv[:, :, None] - mov, axis=-1) - rad
        sep = np.where(underway[..., None] & mask, sep, np.inf).min(axis=(1, 2))
    else:
        sep = np.full(usv.shape[0], np.inf)
    return (float(np.mean(reached == np.asarray(runs.reached))),
            float(np.mean((sep < 0) == np.asarray(runs.collided))))


def _pct(x) -> str:
    """A share as a percentage; "-" where it is undefined (no rollout counted)."""
    return "-" if not np.isfinite(x) else f"{100 * x:.1f} %"


def speed(args, emit):
    old = _baseline(args.baseline)
    pool = _baseline(args.pool_baseline)
    keys = jax.random.split(jax.random.key(2024), args.speed_rollouts)
    rows = []
    for i in args.envs:
        scene = jaxabc.scenes.paper_movers(i)
        plan = jaxabc.solve(scene, key=jax.random.key(0))
        path = np.asarray(plan.path)
        f_old = jax.jit(jax.vmap(lambda k, s=scene, p=path: old.simulate(s, p, key=k)))
        k_old = keys[: args.before_rollouts]
        t0 = time.perf_counter()
        f_old = f_old.lower(k_old).compile()  # ahead of time: the slow batch runs once
        c_old = time.perf_counter() - t0
        t0 = time.perf_counter()
        r_old = jax.block_until_ready(f_old(k_old))
        # Scaled to the full count: the vmapped batch costs its size times its slowest
        # rollout's steps (the slowest of a subset is no slower than that of all).
        s_old = (time.perf_counter() - t0) * len(keys) / len(k_old)
        # The previous simulate_batch and this one: compiled, then run alternately twice each.
        t0 = time.perf_counter()
        pool.simulate_batch(scene, path, keys)
        c_pool = time.perf_counter() - t0
        t0 = time.perf_counter()
        jaxabc.simulate_batch(scene, path, keys)
        c_new = time.perf_counter() - t0
        jaxabc.simulate_batch(scene, path, keys, threads=1)
        t_pool, t_new, t_one = [], [], []
        for _ in range(2):
            t0 = time.perf_counter()
            r_pool = pool.simulate_batch(scene, path, keys)
            t_pool.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            r_new = jaxabc.simulate_batch(scene, path, keys)
            t_new.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            r_one = jaxabc.simulate_batch(scene, path, keys, threads=1)
            t_one.append(time.perf_counter() - t0)
        s_pool, s_new = float(np.median(t_pool)), float(np.median(t_new))
        s_one = float(np.median(t_one))
        same_one = all(np.array_equal(np.asarray(a), np.asarray(b))
                       for a, b in zip(r_one, r_new, strict=True))
        same_pool = np.mean((np.asarray(r_pool.reached) == np.asarray(r_new.reached))
                            & (np.asarray(r_pool.collided) == np.asarray(r_new.collided)))
        n_old = len(k_old)
        same = np.mean((np.asarray(r_old.reached) == np.asarray(r_new.reached)[:n_old])
                       & (np.asarray(r_old.collided) == np.asarray(r_new.collided)[:n_old]))
        du = float(np.max(np.abs(np.asarray(r_old.usv) - np.asarray(r_new.usv)[:n_old])))
        ok_r, ok_c = independent_check(scene, r_new, 0.1)
        at = np.asarray(r_new.arrival_time)
        at = at[np.isfinite(at)]
        rows.append([f"env. {i}", scene.movers.count, f"{np.median(at):.1f} / {at.max():.1f}",
                     f"{s_old:.1f} s", f"{s_pool:.2f} s", f"{s_one:.2f} s",
                     f"{s_new:.2f} s ({'same' if same_one else 'not the same'} rollouts)",
                     f"{s_old / s_new:.1f}x", f"{s_pool / s_new:.2f}x",
                     f"{c_old:.0f} s / {c_pool - s_pool:.0f} s / {c_new - s_new:.0f} s",
                     f"{100 * same:.1f} %", f"{100 * same_pool:.2f} %",
                     f"{du:.1e}", f"{100 * ok_r:.0f} % / {100 * ok_c:.0f} %"])
    emit(f"### Speed: {args.speed_rollouts} rollouts of jaxabc.scenes.paper_movers(i)\n")
    scaled = (f" 'before' ran the first {args.before_rollouts} keys and its time is scaled by "
              f"{args.speed_rollouts}/{args.before_rollouts} (a vmapped batch costs its size "
              "times the steps of its slowest rollout, and the slowest of a subset is no "
              "slower, so the scaled figure favours 'before'); the agreement columns compare "
              "those rollouts." if args.before_rollouts < args.speed_rollouts else "")
    emit(table(["scene", "movers", "arrival median / max", f"before ({args.baseline}), "
                "vmapped simulate", f"simulate_batch of {args.pool_baseline}",
                "simulate_batch, threads=1",
                f"simulate_batch ({jaxabc.batching.host_threads()} host threads, the default)",
                "speed-up", f"speed-up on {args.pool_baseline}",
                f"compile before / {args.pool_baseline} / after",
                "same reached & collided", f"same as {args.pool_baseline}",
                "max |usv| difference", "reached / collided agree with NumPy"], rows))
    emit("")
    emit("Both measured in one process, one after the other, on a machine shared with other "
         "jobs (so quote the ratio, not the seconds). 'before' is the vmapped simulate of "
         f"revision {args.baseline} (one batch that runs until its slowest rollout has arrived,"
         " every step computing the rules' prediction for every rollout); simulate_batch "
         "keeps 128 rollouts in flight, refills the slots of arrived rollouts every 100 steps"
         " and computes the prediction only for rollouts with a mover within the safety "
         "distance (its reductions over time samples written as elementwise minima, which "
         "XLA on CPU runs vectorised); for those it first predicts the rule's own action "
         "alone and only where that does not keep the buffer every candidate action (the "
         f"simulate_batch of {args.pool_baseline} predicted every candidate for each of them;"
         " it ran alternately with this one and with threads=1, twice each, medians quoted; "
         "by default simulate_batch splits the keys over the host threads, one pool each). "
         "Compile 'before': "
         "ahead of time; the others: first call minus a later one. The usv difference is "
         "the largest over the rollouts compared with 'before' "
         "(float32 rounding where the rules are those of 'before'; since then the rules have "
         "changed, e.g. backing off faster, and so have some trajectories)." + scaled)
    emit("")


def _solver(scene, config, cost_module=None):
    """``jaxabc.solve`` of ``scene`` compiled ahead of time as ``f(key) -> Result``, its path
    objective taken from ``cost_module`` (default: today's ``jaxabc.cost``)."""
    from jaxabc import planner

    config = jaxabc.size_config(scene, config)  # K from the seed route, before tracing

    def run(sc, key):  # the scene traced, as solve has it (not folded in as a constant)
        return jaxabc.solve(sc, key=key, config=config)

    def compiled():
        f = jit(run).lower(scene, jax.random.key(0)).compile()
        return lambda key: f(scene, key)

    if cost_module is None:
        return compiled()
    saved = planner.path_objective
    planner.path_objective = cost_module.path_objective  # what solve builds its cost with
    try:
        return compiled()
    finally:
        planner.path_objective = saved
        jax.clear_caches()  # so that nothing traced with the old cost is reused


def plan(args, emit):
    old = _baseline(args.plan_baseline, "cost")
    rows = []
    for i in args.plan_envs:
        scene = jaxabc.scenes.paper_movers(i)
        # abc and iabc: jaxabc.solve as it is called. 'before' and 'after': the same solve
        # compiled ahead of time inside jit, with the old and with today's cost.
        configs = [("iabc before", "iabc", old), ("iabc after", "iabc", None),
                   ("abc", "abc", None), ("iabc", "iabc", None)]
        runs, compile_s, res = {}, {}, {}
        for name, variant, module in configs:
            t0 = time.perf_counter()
            if name in ("abc", "iabc"):
                cfg = jaxabc.Config(variant=variant)
                runs[name] = (lambda key, c=cfg, sc=scene: jaxabc.solve(sc, key=key, config=c))
            else:
                runs[name] = _solver(scene, jaxabc.Config(variant=variant), module)
            res[name] = jax.block_until_ready(runs[name](jax.random.key(0)))
            compile_s[name] = time.perf_counter() - t0
        times = {k: [] for k in runs}
        for r in range(args.plan_repeats):  # interleaved, so that load hits all alike
            for name, f in runs.items():
                t0 = time.perf_counter()
                jax.block_until_ready(f(jax.random.key(1 + r)))
                times[name].append(time.perf_counter() - t0)
        same = np.allclose(np.asarray(res["iabc after"].path), np.asarray(res["iabc"].path))
        mn = {k: min(v) for k, v in times.items()}
        md = {k: float(np.median(v)) for k, v in times.items()}

        def ms(k, md=md, mn=mn):
            return f"{1e3 * md[k]:.1f} / {1e3 * mn[k]:.1f} ms"

        rows.append([
            f"env. {i}", scene.movers.count, ms("abc"), ms("iabc"),
            f"{md['iabc'] / md['abc']:.1f}x", ms("iabc before"), ms("iabc after"),
            f"{md['iabc before'] / md['abc']:.1f}x",
            f"{md['iabc before'] / md['iabc after']:.1f}x",
            f"{float(res['iabc before'].cost):.3f} / {float(res['iabc'].cost):.3f}",
            f"{float(res['iabc before'].length):.2f} / {float(res['iabc'].length):.2f}",
            f"{bool(res['iabc before'].feasible)} / {bool(res['iabc'].feasible)}",
            " / ".join(f"{compile_s[k]:.0f}" for k in ("abc", "iabc", "iabc before")) + " s",
            same])
    emit("### Planning with movers: iabc against abc, before and after\n")
    emit(table(["scene", "movers", "abc (median / min)", "iabc", "iabc / abc",
                f"iabc before ({args.plan_baseline}), in jit", "iabc after, in jit",
                "iabc before / abc", "iabc speed-up (in jit)", "iabc cost before / after",
                "iabc length before / after", "feasible before / after",
                "compile abc / iabc / before", "same plan in jit"], rows))
    emit("")
    d = jaxabc.Config()
    emit(f"abc, iabc: jaxabc.solve with the default Config(variant=...) ({d.iterations} "
         f"iterations, {d.num_sources} sources, polish {d.polish}). 'in jit': the same solve's "
         "compiled program with the scene and key traced, compiled "
         "ahead of time, with today's cost ('after') and with jaxabc/cost.py of revision "
         f"{args.plan_baseline} ('before'). Key 0 for compilation, then {args.plan_repeats} "
         "runs of each (keys 1..) interleaved in one process on a machine shared with other "
         "jobs: quote the ratios. The old mover penalty "
         "sampled every segment 16 times against every mover and re-evaluated the whole "
         "polygon on every colony move. Now the penalty is integrated in closed form per "
         "segment and mover (jaxabc.cost.disc_intrusion), a move updates the static part and "
         "the durations of its two segments, and the penalty of the whole polygon is "
         "re-evaluated at the new times. The two penalties agree to 0.1 % once the old one "
         "samples densely (256 per segment); with its 16 samples the plans differ slightly "
         "(cost, length).")
    emit("")


def _movingai():
    """benchmarks/movingai.py (its MAPS and DATA: the MovingAI files of ../shared/data)."""
    try:
        import movingai
    except ImportError:  # run as a module
        from benchmarks import movingai
    return movingai


def _scene_maker(args):
    """``(seed -> scene, how the scenes are made)`` for the suite: jaxabc.scenes.random_movers
    on generated maps of ``--shape``, or with ``--map`` jaxabc.scenes.add_movers on a MovingAI
    map, the start and goal of one of its longer scenario rows (those of at least half the
    longest optimal length; row ``seed mod count`` of them, in file order)."""
    if args.map is None:
        def make(seed):
            return jaxabc.scenes.random_movers(jax.random.key(seed), args.shape,
                                               density=args.density)

        return make, (f"jaxabc.scenes.random_movers(jax.random.key(seed), "
                      f"{tuple(args.shape)}, density={args.density:g})")
    from jaxabc import io as jio

    mai = _movingai()
    map_file, scen_file = mai.MAPS[args.map]
    if not (mai.DATA / map_file).exists():
        sys.exit(f"--map {args.map}: {mai.DATA / map_file} not found (../shared/data)")
    grid = jio.read_map(mai.DATA / map_file)
    scen = jio.read_scen(mai.DATA / scen_file)
    top = max(s.optimal_length for s in scen)
    rows = [s for s in scen if s.optimal_length >= 0.5 * top]

    def make(seed):
        s = rows[seed % len(rows)]
        base = jaxabc.Scene.from_grid(grid, s.start, s.goal)
        return jaxabc.scenes.add_movers(jax.random.key(seed), base)

    return make, (f"jaxabc.scenes.add_movers(jax.random.key(seed), scene) on the MovingAI map "
                  f"{map_file} ({grid.shape[0]}x{grid.shape[1]}), its start and goal those of "
                  f"row seed mod {len(rows)} of the {len(rows)} rows of {scen_file} whose "
                  f"optimal length is at least half the longest ({top:.1f}), default margin")


def suite(args, emit):
    from jaxabc import hindsight

    pool = (jaxabc.scenes.HELD_OUT_SEEDS if args.suite == "held-out"
            else jaxabc.scenes.TUNING_SEEDS)
    if args.seeds:  # an explicit range, e.g. the later tuning seeds 500:600
        lo, hi = (int(x) for x in args.seeds.split(":"))
        pool = tuple(range(lo, hi))
    seeds = pool[args.first: args.first + args.scenes]
    keys = jax.random.split(jax.random.key(77), args.rollouts)
    params = avoidance.AvoidParams()
    spares = (0.0, params.buffer)
    rows, succ, coll = [], [], []
    agree_r, agree_c, agree_m = [], [], []
    avoidable = []  # per scene: collided rollouts in which some motion kept clear
    win_succ = {sp: [] for sp in spares}  # per scene: success over its winnable rollouts
    n_unwin = {sp: 0 for sp in spares}
    unwin_coll = {sp: 0 for sp in spares}
    t_all = time.perf_counter()
    t_judge = 0.0
    make_scene, scenes_note = _scene_maker(args)
    for seed in seeds:
        scene = make_scene(seed)
        plan = jaxabc.solve(scene, key=jax.random.key(0))
        untrapped = jaxabc.block_trapped(scene)
        blocked = scene.movers.count - untrapped.movers.count
        corridor = int(np.sum(np.asarray(jaxabc.block_corridors(untrapped).grid)
                              != np.asarray(untrapped.grid)))
        runs = jaxabc.simulate_batch(scene, plan.path, keys)
        ok_r, ok_c = independent_check(scene, runs, 0.1)
        agree_r.append(ok_r)
        agree_c.append(ok_c)
        reached = np.asarray(runs.reached)
        collided = np.asarray(runs.collided)
        good = reached & ~collided
        s = float(np.mean(good))
        succ.append(s)
        coll.append(float(np.mean(collided)))
        t0 = time.perf_counter()
        steps = runs.usv.shape[1]
        tracks = np.asarray(hindsight.mover_tracks(scene, keys, steps=steps))
        n_ran = np.where(np.isfinite(np.asarray(runs.arrival_time)),
                         np.round(np.asarray(runs.arrival_time) / 0.1), steps)
        ran = np.arange(steps)[None] < n_ran[:, None]
        agree_m.append(bool(np.array_equal(tracks[ran], np.asarray(runs.movers)[ran])))
        bad = np.nonzero(~good)[0]
        hit = np.nonzero(collided)[0]
        if hit.size:  # could the rollouts that collided have kept clear, waiting or not?
            avoidable.append(int(np.sum(np.asarray(hindsight.could_stay_clear(
                scene, plan.path, tracks[hit], params=params)))))
        else:
            avoidable.append(0)
        wins = {}
        for sp in spares:
            win = np.ones(len(good), bool)
            if bad.size:
                first = np.asarray(hindsight.can_get_through(scene, plan.path, tracks[bad],
                                                             spare=sp, params=params))
                win[bad] = first >= 0
            wins[sp] = win
            if win.any():
                win_succ[sp].append(float(np.mean(good[win])))
            n_unwin[sp] += int(np.sum(~win))
            unwin_coll[sp] += int(np.sum(collided & ~win))
        t_judge += time.perf_counter() - t0
        rows.append((seed, scene.movers.count, int(np.sum(np.asarray(scene.movers.walk)
                                                          & np.asarray(scene.movers.mask))),
                     blocked, corridor, bool(plan.feasible), s, float(np.mean(collided)),
                     float(np.mean(~reached & ~collided)),
                     *[float(np.mean(wins[sp])) for sp in spares],
                     *[float(np.mean(good[wins[sp]])) if wins[sp].any() else float("nan")
                       for sp in spares]))
    wall = time.perf_counter() - t_all
    succ = np.array(succ)
    where = ("generated scenes" if args.map is None
             else f"MovingAI's {args.map} with generated movers")
    emit(f"### Success on {where}: {args.suite} seeds, {len(seeds)} scenes x "
         f"{args.rollouts} rollouts\n")

    def stats(x):
        x = np.asarray(x)
        return [f"{100 * x.min():.1f} %", f"{100 * np.percentile(x, 5):.1f} %",
                f"{100 * x.mean():.2f} %", f"{int(np.sum(x >= 0.995))} / {len(x)}"]

    head = ["rollouts counted", "worst scene", "5th percentile", "mean", "scenes >= 99.5 %",
            "collisions there (mean / worst scene)"]
    body = [["all"] + stats(succ) + [f"{100 * np.mean(coll):.2f} % / {100 * np.max(coll):.1f} %"]]
    for sp in spares:
        body.append([f"winnable (spare {sp:g})"] + stats(win_succ[sp])
                     + [f"{unwin_coll[sp]} of {n_unwin[sp]} unwinnable collided"])
    emit(table(head, body))
    emit("")
    n_coll = int(round(np.sum(coll) * args.rollouts))
    emit(table(["reached agrees with NumPy", "collided agrees with NumPy",
                "regenerated movers agree", "collided rollouts that could have stayed clear"],
               [[f"{100 * np.min(agree_r):.0f} %", f"{100 * np.min(agree_c):.0f} %",
                 f"{int(np.sum(agree_m))} / {len(agree_m)} scenes",
                 f"{int(np.sum(avoidable))} of {n_coll}"]]))
    emit("")
    worst = sorted(rows, key=lambda r: r[6])[:8]
    emit(table(["seed", "movers", "random walkers", "trapped, planned round",
                "walker corridor cells blocked", "plan feasible", "success", "collided",
                "not reached, no collision", "winnable (spare 0 / 0.1)",
                "success on winnable (spare 0 / 0.1)"],
               [[r[0], r[1], r[2], r[3], r[4], r[5], f"{100 * r[6]:.1f} %",
                 f"{100 * r[7]:.1f} %", f"{100 * r[8]:.1f} %",
                 f"{100 * r[9]:.1f} % / {100 * r[10]:.1f} %",
                 f"{_pct(r[11])} / {_pct(r[12])}"] for r in worst]))
    n_bt = sum(r[3] > 0 for r in rows)
    n_bc = sum(r[4] > 0 for r in rows)
    emit("")
    emit(f"The plan went round trapped constant-velocity movers (jaxabc.block_trapped, on by "
         f"default: Config.block_trapped) in {n_bt} of {len(rows)} scenes, and round one-cell "
         f"corridors held by random walkers (jaxabc.block_corridors, on by default: "
         f"Config.block_corridors) in {n_bc} of {len(rows)} scenes.")
    emit("")
    which = ("HELD_OUT_SEEDS, never used for tuning (one exception: seed 10023 at density "
             "0.28 was looked into once, see docs/algorithm.md, 'Stepping aside')"
             if args.suite == "held-out"
             else "TUNING_SEEDS, used for tuning the avoidance")
    if args.seeds:
        which = (f"--seeds {args.seeds}, counted as {args.suite} seeds by the caller"
                 + (" (jaxabc.scenes names the seeds used for tuning; these are not among "
                    "them)" if args.suite == "held-out" else ""))
    emit(f"The {len(worst)} worst scenes above. success = reached the goal and never closer "
         "than a mover's radius. Winnable: jaxabc.hindsight.can_get_through finds a motion "
         "along the planned path (forward up to fast_factor, backwards up to -back_factor "
         "times the nominal speed, both rounded down to whole corridor samples, sideways at "
         "aside_speed inside the corridor; knowing the "
         "movers' future, no acceleration limit) that reaches the goal within the rollout's "
         "steps, at every step at least spare beyond every mover's radius; only the "
         "rollouts that did not succeed are searched (a success is winnable). Could have stayed "
         "clear: jaxabc.hindsight.could_stay_clear finds such a motion that keeps the "
         "separation for the whole rollout, arriving or not (waiting included). 'worst scene' "
         "etc. of a winnable row are over the scenes with a winnable rollout ('-' in the "
         f"last column: none of the scene's rollouts was winnable). Scenes: {scenes_note}; "
         "seeds: "
         f"{which}, {len(seeds)} of them ({seeds[0]}..{seeds[-1]}). Plans: jaxabc.solve, "
         f"default Config. Wall time of the suite: {wall:.0f} s, of which the hindsight "
         f"search {t_judge:.0f} s (shared machine).")
    emit("")


JUDGE_SCENES = ("1076:0.18,549:0.28,683:0.28,20000:0.28,30006:0.28")


def _med_s(x):
    return f"{np.median(x):.2f} s" if x else "-"


def _judge_scenes(text):
    """``[(seed, density), ...]`` of ``--judge-scenes``, or None if it is malformed."""
    try:
        out = [(int(a), float(b)) for a, b in (item.split(":") for item in text.split(","))]
    except ValueError:
        return None
    return out if all(0 <= d < 1 for _, d in out) else None


def judge(args, emit):
    """The hindsight search with and without the acceleration limit on the failed rollouts of
    the scenes ``--judge-scenes`` (``seed:density``), the first ``--judge-rollouts`` of each."""
    from jaxabc import hindsight

    keys = jax.random.split(jax.random.key(77), args.rollouts)
    params = avoidance.AvoidParams()
    spares = (0.0, params.patient_buffer, params.buffer)
    rows, per_free, per_accel = [], [], []
    t_all = time.perf_counter()
    for seed, dens in _judge_scenes(args.judge_scenes):
        scene = jaxabc.scenes.random_movers(jax.random.key(seed), args.shape, density=dens)
        plan = jaxabc.solve(scene, key=jax.random.key(0))
        runs = jaxabc.simulate_batch(scene, plan.path, keys)
        good = np.asarray(runs.reached) & ~np.asarray(runs.collided)
        bad = np.nonzero(~good)[0][: args.judge_rollouts]
        tracks = np.asarray(hindsight.mover_tracks(scene, keys[bad], steps=runs.usv.shape[1]))
        cells = []
        firsts = {}
        for accel in (False, True):
            left = np.arange(bad.size)  # winnable at the smaller spare (a larger one can only
            for sp in spares:          # lose rollouts): the ones searched at this spare
                first = np.full(bad.size, -1)
                if left.size:
                    t0 = time.perf_counter()
                    first[left] = np.asarray(hindsight.can_get_through(
                        scene, plan.path, tracks[left], spare=sp, params=params,
                        accel_limit=accel))
                    (per_accel if accel else per_free).append(
                        (time.perf_counter() - t0) / left.size)
                firsts[accel, sp] = first
                cells.append(f"{int(np.sum(first >= 0))} / {bad.size}")
                left = np.nonzero(first >= 0)[0]
        f0, a0 = firsts[False, 0.0], firsts[True, 0.0]
        both = (f0 >= 0) & (a0 >= 0)
        rows.append([seed, f"{dens:g}", f"{int(np.sum(~good))} of {len(good)}", *cells,
                     f"{np.median(f0[both]):.0f} / {np.median(a0[both]):.0f}"
                     if both.any() else "-"])
    wall = time.perf_counter() - t_all
    emit(f"### The hindsight search with the acceleration limit: {len(rows)} scene(s), the first "
         f"{args.judge_rollouts} failed rollouts of {args.rollouts} each\n")
    emit(table(["seed", "density", "failed rollouts"]
               + [f"winnable, no limit, spare {x:g}" for x in spares]
               + [f"winnable, acceleration limit, spare {x:g}" for x in spares]
               + ["first step at the goal, spare 0 (median: no limit / limit)"], rows))
    emit("")
    emit(f"Scenes: jaxabc.scenes.random_movers(jax.random.key(seed), {args.shape}, density); "
         "plans jaxabc.solve(key=jax.random.key(0)); rollouts jaxabc.simulate_batch over "
         f"jax.random.split(jax.random.key(77), {args.rollouts}); the failed ones (not reached, "
         "or collided) judged by jaxabc.hindsight.can_get_through on their regenerated mover "
         "tracks, without and with accel_limit, at each spare (a rollout not winnable at one "
         "spare is not searched at the larger ones). "
         + ("Seeds 1076 (0.18) and 549, 683 (0.28) are tuning seeds; 20000 and 30006 (0.28) "
            "held-out seeds looked into after they were measured (docs/algorithm.md). "
            if args.judge_scenes == JUDGE_SCENES else "")
         + "Search time per rollout (median): "
         f"{_med_s(per_free)} without the limit, {_med_s(per_accel)} with it; wall time "
         f"{wall:.0f} s (shared machine).")
    emit("")


TIMED_SEEDS = "37000:37300"  # held out: never tuned on, first measured by this table


def timed(args, emit):
    """The rules with and without the timed pass of trapped movers
    (``AvoidParams(timed_pass=True)``, jaxabc.hindsight.pass_table) on the scenes of
    ``--timed-seeds`` where it has a window (a trapped mover near the plan); it changes
    nothing elsewhere."""
    from jaxabc import hindsight

    lo, hi = (int(x) for x in args.timed_seeds.split(":"))
    keys = jax.random.split(jax.random.key(77), args.rollouts)
    on = avoidance.AvoidParams(timed_pass=True)
    rows, agree, t_tab, t_run = [], [], [], {False: 0.0, True: 0.0}
    res = {False: [], True: []}
    t_all = time.perf_counter()
    n_seen = 0
    for seed in range(lo, hi):
        scene = jaxabc.scenes.random_movers(jax.random.key(seed), args.shape,
                                            density=args.density)
        plan = jaxabc.solve(scene, key=jax.random.key(0))
        n_seen += 1
        t0 = time.perf_counter()
        tab = hindsight.pass_table(scene, plan.path, params=on)
        t_tab.append(time.perf_counter() - t0)
        if tab is None:
            continue
        row = [seed, scene.movers.count, f"{float(tab.length) * float(tab.spacing):.1f}"]
        for m in (False, True):
            t0 = time.perf_counter()
            runs = jaxabc.simulate_batch(scene, plan.path, keys,
                                         params=on if m else avoidance.AvoidParams())
            t_run[m] += time.perf_counter() - t0
            agree.append(min(independent_check(scene, runs, 0.1)))
            reached, collided = np.asarray(runs.reached), np.asarray(runs.collided)
            good = reached & ~collided
            res[m].append((float(np.mean(good)), int(np.sum(collided)),
                           int(np.sum(~reached & ~collided))))
            row += [f"{100 * np.mean(good):.1f} %", int(np.sum(collided)),
                    int(np.sum(~reached & ~collided))]
            if m:
                used = float(np.mean(np.any(np.asarray(runs.rule) == avoidance.TIMED, 1)))
                bad = np.nonzero(~good)[0]
                win = np.ones(len(good), bool)
                if bad.size:  # the judge without the limit (as the suites): winnable?
                    tracks = np.asarray(hindsight.mover_tracks(scene, keys[bad],
                                                               steps=runs.usv.shape[1]))
                    win[bad] = np.asarray(hindsight.can_get_through(scene, plan.path,
                                                                    tracks)) >= 0
                row += [f"{100 * used:.0f} %",
                        f"{_pct(np.mean(good[win]) if win.any() else np.nan)}"]
        rows.append(row)
    wall = time.perf_counter() - t_all
    emit(f"### The timed pass of trapped movers: the {len(rows)} of {n_seen} scenes with a "
         f"window, {args.rollouts} rollouts each\n")

    def summary(m):
        x = np.array([r[0] for r in res[m]])
        if not x.size:
            return ["-"] * 5
        return [f"{int(np.sum(x >= 0.995))} / {x.size}", f"{100 * x.mean():.2f} %",
                f"{100 * x.min():.1f} %", sum(r[1] for r in res[m]),
                sum(r[2] for r in res[m])]
    emit(table(["rules", "scenes >= 99.5 %", "mean success", "worst scene",
                "collided rollouts", "not reached, no collision"],
               [["without the timed pass (default)"] + summary(False),
                ["with timed_pass=True"] + summary(True)]))
    emit("")
    emit(table(["seed", "movers", "window (cells of path)", "success without",
                "collided", "not reached", "success with", "collided", "not reached",
                "rollouts the pass acted in", "success on winnable, with (spare 0)"],
               sorted(rows, key=lambda r: float(r[3].split()[0]))))
    emit("")
    emit(f"Scenes: jaxabc.scenes.random_movers(jax.random.key(seed), {tuple(args.shape)}, "
         f"density={args.density:g}), seeds {lo}..{hi - 1}"
         + (" (held out: never tuned on; measured first by this table)"
            if args.timed_seeds == TIMED_SEEDS else "")
         + "; plans jaxabc.solve(key=jax.random.key(0)); rollouts jaxabc.simulate_batch over "
         f"jax.random.split(jax.random.key(77), {args.rollouts}), default AvoidParams and "
         "AvoidParams(timed_pass=True). Only the scenes where jaxabc.hindsight.pass_table finds a "
         "trapped mover near the plan are listed: elsewhere the two are the same. Winnable: "
         "jaxabc.hindsight.can_get_through (no acceleration limit, spare 0) on the failed "
         "rollouts with the pass. reached and collided agree with the NumPy check in "
         f"{100 * min(agree, default=1.0):.0f} % of the rollouts. pass_table per scene: "
         f"median {_med_s(t_tab)}, most {max(t_tab, default=0.0):.1f} s (compilation "
         "included where a table's shape is new); rollouts "
         f"{t_run[False]:.0f} s without, {t_run[True]:.0f} s with the pass; wall time "
         f"{wall:.0f} s (shared machine).")
    emit("")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed-rollouts", type=int, default=1000)
    ap.add_argument("--envs", default="1,3", help="built-in mover scenes for the speed table")
    ap.add_argument("--before-rollouts", type=int, default=None,
                    help="rollouts of the 'before' run, its time scaled (default: all)")
    ap.add_argument("--baseline", default="44fd291", help="git revision for 'before'")
    ap.add_argument("--pool-baseline", default="5ec8dc2",
                    help="git revision of the earlier simulate_batch to compare with")
    ap.add_argument("--suite", choices=("held-out", "tuning"), default="held-out")
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--first", type=int, default=0, help="index of the first seed in the set")
    ap.add_argument("--seeds", default=None,
                    help="seeds lo:hi instead of the set (say which kind they are: the tuning "
                         "seeds of jaxabc.scenes include 200-499, 1000-1299 and 500-699)")
    ap.add_argument("--rollouts", type=int, default=200)
    ap.add_argument("--density", type=float, default=0.18,
                    help="blocked fraction of the suite's maps (random_movers' default 0.18)")
    ap.add_argument("--shape", default="20x20",
                    help="HxW of the suite's generated maps (random_movers' default 20x20)")
    ap.add_argument("--map", default=None, choices=list(_movingai().MAPS),
                    help="a MovingAI map of ../shared/data for the suite instead of generated "
                         "ones (jaxabc.scenes.add_movers places the movers)")
    ap.add_argument("--plan-envs", default="1,2,3,4", help="built-in mover scenes to plan")
    ap.add_argument("--plan-baseline", default="8ba02d9",
                    help="git revision of jaxabc/cost.py for 'iabc before'")
    ap.add_argument("--plan-repeats", type=int, default=9)
    ap.add_argument("--judge-scenes", default=JUDGE_SCENES,
                    help="seed:density,... of the judge table (generated 20x20 scenes)")
    ap.add_argument("--judge-rollouts", type=int, default=3,
                    help="failed rollouts per scene searched for the judge table")
    ap.add_argument("--timed-seeds", default=TIMED_SEEDS,
                    help="seeds lo:hi of the timed-pass table (--only timed)")
    ap.add_argument("--only", choices=("speed", "suite", "plan", "judge", "timed"),
                    default=None)
    ap.add_argument("--tiny", action="store_true", help="minute-sized run (not for quoting)")
    args = ap.parse_args()
    args.envs = [int(x) for x in args.envs.split(",")]
    args.plan_envs = [int(x) for x in args.plan_envs.split(",")]
    try:
        shape = tuple(int(x) for x in args.shape.lower().split("x"))
    except ValueError:
        shape = ()
    if len(shape) != 2:
        ap.error(f"--shape: expected HxW, e.g. 32x32, got {args.shape!r}")
    args.shape = shape
    if args.tiny:
        args.speed_rollouts, args.envs, args.scenes, args.rollouts = 16, [3], 2, 8
        args.plan_envs, args.plan_repeats = [3], 2
        args.judge_scenes, args.judge_rollouts = "1076:0.18", 1
        args.timed_seeds = "1076:1077"
    if _judge_scenes(args.judge_scenes) is None:
        ap.error(f"--judge-scenes: expected seed:density,... (density in [0, 1)), got "
                 f"{args.judge_scenes!r}")
    if args.only == "judge" and args.map is not None:
        ap.error("--map: the judge table uses generated scenes (--judge-scenes), not a map")
    try:
        t_lo, t_hi = (int(x) for x in args.timed_seeds.split(":"))
    except ValueError:
        t_lo, t_hi = 0, 0
    if t_hi <= t_lo:
        ap.error(f"--timed-seeds: expected lo:hi with lo < hi, got {args.timed_seeds!r}")
    if args.judge_rollouts < 1:
        ap.error("--judge-rollouts must be >= 1")
    args.before_rollouts = min(args.before_rollouts or args.speed_rollouts,
                               args.speed_rollouts)
    if min(args.speed_rollouts, args.scenes, args.rollouts, args.plan_repeats,
           args.before_rollouts) < 1:
        ap.error("--speed-rollouts, --scenes, --rollouts and --plan-repeats must be >= 1")

    def emit(s=""):
        print(s, flush=True)

    emit(f"Machine: {machine()} ({load_note()}).\n")
    if args.only in (None, "speed"):
        speed(args, emit)
    if args.only in (None, "plan"):
        plan(args, emit)
    if args.only in (None, "suite"):
        suite(args, emit)
    if args.only == "judge":  # not part of a plain run: minutes per scene
        judge(args, emit)
    if args.only == "timed":
        timed(args, emit)


if __name__ == "__main__":
    sys.exit(main())
