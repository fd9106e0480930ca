"""Path quality and speed on MovingAI benchmark maps (random-32-32-10, arena, room-64-64-8,
maze-128-128-10, Berlin_1_256).

    python benchmarks/movingai.py [--maps random-32-32-10,arena,room,maze,berlin]
                                  [--n 60] [--n-arena 130] [--n-large 16] [--skip 0]
                                  [--waypoints auto] [--iterations 200] [--sources 32]
                                  [--seed 0] [--md out.md]

The large maps (room-64-64-8, maze-128-128-10, Berlin_1_256) solve their ``--n-large``
longest scenarios (after skipping the ``--skip`` longest: ``--skip 16`` measures on other
scenario rows than the ones tuned on) in one batch each; ``ms / scene`` is the batch's time
divided by its size, ``K`` the waypoint count ``Config(waypoints="auto")`` chose for the
batch, and ``peak RSS`` the process's resident peak after the map (cumulative).

Reads the maps and scenarios with ``jaxabc.io`` from ``../shared/data/movingai`` (or
``--data``), takes the ``--n`` longest scenarios of random-32-32-10 (highest bucket, then
largest optimal length) and the ``--n-arena`` longest of arena (default: all 130), and solves
each map's scenarios in one batched ``solve_batch``. Every path is checked independently of
the library with ``tests/reference.py``: its exact clearance (``polyline_clearance``) against
the margin, its length against the file's 8-connected optimum (``optimal_length``: diagonals
cost sqrt(2), no corner cutting) and against the exact any-angle optimum
(``any_angle_shortest``, a visibility graph that ignores the margin, so a path that keeps the
margin is a little longer than it). Scenarios whose path is not feasible are listed with the
planner's diagnostics (its grid route length and cost, and whether the seed route fitted into
the given number of waypoints).

Defaults: ``jaxabc.Config()`` (``waypoints="auto"``, its iterations and polish, 32 sources). With
``--waypoints 12`` (the former default) the large maps get no certified path: their seed
routes need 18-34 line-of-sight anchors.
"""

from __future__ import annotations

import argparse
import resource
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402
import reference as ref  # noqa: E402

import jaxabc  # noqa: E402
from jaxabc import clearance, cost, gridsearch  # noqa: E402
from jaxabc import io as jio  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "movingai"
MAPS = {  # name: (map file, scen file)
    "random-32-32-10": ("random-32-32-10.map", "random-32-32-10-random-1.scen"),
    "arena": ("arena.map", "arena.map.scen"),
    "room": ("room-64-64-8.map", "room-64-64-8-even-1.scen"),
    "maze": ("maze-128-128-10.map", "maze-128-128-10-even-1.scen"),
    "berlin": ("Berlin_1_256.map", "Berlin_1_256-even-1.scen"),
}
DEFAULT_WAYPOINTS = "auto"  # = jaxabc.Config()
DEFAULT_ITERATIONS = jaxabc.Config().iterations  # = jaxabc.Config()


def longest(scen, n, skip=0):
    """The ``n`` longest scenarios (after the ``skip`` longest): highest bucket first, then
    largest optimal length."""
    order = sorted(range(len(scen)), key=lambda i: (-scen[i].bucket, -scen[i].optimal_length, i))
    return [scen[i] for i in order[skip: skip + min(n, len(scen))]]


def seed_diagnosis(scene, cfg):
    """How the planner's ``init="grid"`` seed fares: ``(anchors_needed, seed_clear)``.

    ``anchors_needed`` is the number of interior waypoints the greedy line-of-sight
    shortcutting of the shortest 8-connected grid route needs to reach the goal with every
    chord checked (the same greedy step, window and test as ``gridsearch.string_pull``, which
    ends with an unchecked chord to the goal when it has fewer waypoints than that);
    ``seed_clear`` says whether the seed polygon the planner builds with ``cfg.waypoints``
    waypoints is certified clear of the margin. ``(None, False)`` when the goal is unreachable.
    """
    h, w = scene.shape
    route, _, ok = gridsearch.grid_route(scene.grid, scene.start, scene.goal, h * w)
    if not bool(ok):
        return None, False
    thresh = scene.margin + cfg.penalty_buffer

    def is_clear(p):
        return cost.sdf_lookup(p, scene.sdf, h) >= thresh

    window = jaxabc.size_config(scene, cfg).window  # as the planner calls string_pull
    samples = 4 * window
    route_np = np.asarray(route)
    n = len(route_np)
    t = (jnp.arange(samples, dtype=route.dtype) + 0.5) / samples
    offs = np.arange(1, window + 1)
    a, anchors = 0, 0
    while not np.all(route_np[a] == route_np[-1]):
        j = np.minimum(a + offs, n - 1)
        p, q = route[a], route[j]
        pts = p[None, None] + t[None, :, None] * (q - p[None])[:, None]
        clear = np.asarray(jnp.all(is_clear(pts), -1)) | (offs == 1)
        a = int(min(np.max(np.where(clear, j, a + 1)), n - 1))
        anchors += 1
    anchors -= 1  # the last step lands on the goal, which is not an interior waypoint
    cfg = jaxabc.size_config(scene, cfg)
    seed = gridsearch.string_pull(route, is_clear, cfg.waypoints, window=cfg.window,
                                  samples=4 * cfg.window)
    poly = jnp.concatenate([scene.start[None], seed, scene.goal[None]], 0)
    c = float(clearance.certify(poly[None], clearance.pad_blocked(scene.grid), h, w,
                                3 * (h + w))[0])
    return anchors, c >= float(scene.margin) and c > 0


def run_map(name, grid, scen, cfg, margin, seed, repeats):
    scenes = [jaxabc.Scene.from_grid(grid, s.start, s.goal, margin=margin) for s in scen]
    batch = jaxabc.stack_scenes(scenes)
    n = len(scen)
    keys = jax.random.split(jax.random.key(seed), n)
    first, run, res = _util.timed(lambda s, k: jaxabc.solve_batch(s, k, cfg), batch, keys,
                                  repeats=repeats)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20  # GiB (Linux: KiB)
    recs = []
    for b, s in enumerate(scen):
        path = np.asarray(res.path[b], float)
        clear = ref.polyline_clearance(grid, path)
        aa = ref.any_angle_shortest(grid, s.start, s.goal)
        length = float(res.length[b])
        recs.append(dict(
            scen=s, feasible=bool(res.feasible[b]), clear=clear, ok=clear >= margin,
            length=length, oc=s.optimal_length, aa=aa, grid_length=float(res.grid_length[b]),
            cost=float(res.cost[b]), lib_clear=float(res.clearance[b]), scene=scenes[b]))
    return dict(name=name, n=n, first=first, run=run, recs=recs,
                k=int(res.waypoints.shape[1]) - 2, rss=rss)


def profile(name, grid, scen, cfg, margin, seed, repeats):
    """Times the stages of ``solve_batch`` on one batch, each jitted and vmapped on its own,
    after compilation (``block_until_ready``): rows ``[stage, ms / scene, share]``."""
    from jaxabc import planner

    scenes = jaxabc.stack_scenes([jaxabc.Scene.from_grid(grid, s.start, s.goal, margin=margin)
                                  for s in scen])
    n = len(scen)
    keys = jax.random.split(jax.random.key(seed), n)
    h, w = grid.shape
    sized = jaxabc.size_config(scenes, cfg)
    win = sized.window
    buffer = jnp.asarray(cfg.penalty_buffer, jnp.float32)

    def field(s):
        return gridsearch.distance_field(s.grid, gridsearch.cell_of(s.goal, h, w))

    def route(s):
        return gridsearch.grid_route(s.grid, s.start, s.goal, h * w)

    def seed_is_clear(s, i):  # the seed's line-of-sight test (clearance >= margin + buffer),
        # reading scene i's sdf from the batch in place, as the sizing does
        return lambda q: jaxabc.cost.sdf_lookup(q, scenes.sdf, h, index=i) >= s.margin + buffer

    def anchors(s, r, i):
        return gridsearch.anchor_indices(r, seed_is_clear(s, i), window=win,
                                         samples=4 * win, max_anchors=planner.SEED_ANCHORS)

    def one_by_one(f):  # on one core, one scene after another, as each sizing thread runs
        return _util.jit(lambda *a: jax.lax.map(lambda x: f(*x), a))

    routes = one_by_one(route)(scenes)[0]
    stages = [
        ("distance field (Gauss-Seidel sweeps)", one_by_one(field), (scenes,)),
        ("grid route (field + walk to the goal)", one_by_one(route), (scenes,)),
        ("line-of-sight anchors (greedy, window "
         f"{win}, {4 * win} samples per chord)", one_by_one(anchors),
         (scenes, routes, jnp.arange(n))),
        ("sizing: route + anchors (size_config)",
         lambda s: jaxabc.size_config(s, cfg), (scenes,)),
        (f"solve_batch, all stages (K = {sized.waypoints})",
         lambda s, k: jaxabc.solve_batch(s, k, cfg), (scenes, keys)),
    ]
    times = [1000 * _util.timed(f, *a, repeats=repeats)[1] / n for _, f, a in stages]
    total = times[-1]
    rows = [[label + (" (1 core)" if k < 3 else ""), f"{t:.1f}",
             f"{100 * t / total:.0f} %" if k >= 3 else "-"]
            for k, ((label, _, _), t) in enumerate(zip(stages, times, strict=True))]
    rows.append(["rest of the solve (colony, certification, smoothing)",
                 f"{total - times[3]:.1f}", f"{100 * (total - times[3]) / total:.0f} %"])
    return f"{name}, batch of {n}", rows


PROFILE_HEADER = ["stage", "ms / scene", "share of solve_batch"]


def summary_row(out):
    recs = out["recs"]
    n = out["n"]
    good = [r for r in recs if r["feasible"] and r["ok"]]
    ro = np.array([r["length"] / r["oc"] for r in good]) if good else np.array([np.nan])
    ra = np.array([r["length"] / r["aa"] for r in good]) if good else np.array([np.nan])
    n_feas = sum(r["feasible"] for r in recs)
    n_ok = sum(r["ok"] for r in recs)
    lied = sum(r["feasible"] and not r["ok"] for r in recs)
    compile_s = max(out["first"] - out["run"], 0.0)
    return [
        out["name"], n, f"{n_feas} ({100 * n_feas / n:.0f} %)",
        f"{n_ok} ({100 * n_ok / n:.0f} %)", lied,
        f"{np.median(ro):.3f}", f"{ro.max():.3f}", f"{np.mean(ro < 1) * 100:.0f} %",
        f"{np.median(ra):.3f}", f"{ra.max():.3f}",
        f"{min(r['clear'] for r in recs):.3f}",
        f"{compile_s:.1f}", f"{1000 * out['run'] / n:.1f}", out["k"], f"{out['rss']:.2f}",
    ]


SUMMARY_HEADER = [
    "map", "scenes", "flagged feasible", "clearance >= margin (ref.)", "flagged but not clear",
    "median length / 8-conn. opt.", "max length / 8-conn.", "shorter than 8-conn.",
    "median length / any-angle", "max length / any-angle", "min clearance (ref.)",
    "compile s", "ms / scene", "K", "peak RSS GiB",
]


def failure_rows(out, cfg, diagnose):
    rows = []
    for r in out["recs"]:
        if r["feasible"] and r["ok"]:
            continue
        s = r["scen"]
        need, seed_ok = seed_diagnosis(r["scene"], cfg) if diagnose else ("-", "-")
        rows.append([
            out["name"], f"{s.start_cell} -> {s.goal_cell}", s.bucket, f"{s.optimal_length:.2f}",
            f"{r['grid_length']:.2f}", f"{r['cost']:.2f}", f"{r['length']:.2f}",
            f"{r['aa']:.2f}", f"{r['lib_clear']:.3f}", f"{r['clear']:.3f}", r["feasible"],
            need if need is not None else "unreachable", seed_ok,
        ])
    return rows


FAILURE_HEADER = [
    "map", "start -> goal (row, col)", "bucket", "8-conn. opt.", "result.grid_length",
    "result.cost", "length", "any-angle opt.", "result.clearance", "clearance (ref.)",
    "flagged feasible", "anchors the seed route needs", "seed clear with the given waypoints",
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA, help="folder with the MovingAI files")
    ap.add_argument("--maps", default=",".join(MAPS), help="comma-separated: " + ", ".join(MAPS))
    ap.add_argument("--n", type=int, default=60,
                    help="longest random-32-32-10 scenarios to solve (default 60)")
    ap.add_argument("--n-arena", type=int, default=130,
                    help="longest arena scenarios to solve (default 130 = all)")
    ap.add_argument("--n-large", type=int, default=16,
                    help="longest scenarios of each large map (room, maze, berlin)")
    ap.add_argument("--skip", type=int, default=0,
                    help="skip this many longest scenarios first (held-out rows)")
    ap.add_argument("--waypoints", default=DEFAULT_WAYPOINTS, help="'auto' or an integer K")
    ap.add_argument("--iterations", type=int, default=DEFAULT_ITERATIONS)
    ap.add_argument("--sources", type=int, default=jaxabc.Config().num_sources)
    ap.add_argument("--margin", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed of the per-scene keys")
    ap.add_argument("--repeats", type=int, default=2,
                    help="timed runs after the compiling one (median reported)")
    ap.add_argument("--no-diagnose", action="store_true",
                    help="skip the seed-route diagnosis of failed scenarios")
    ap.add_argument("--profile", default="berlin",
                    help="map whose --n-profile longest scenarios get a stage profile "
                         "('' = none)")
    ap.add_argument("--n-profile", type=int, default=16)
    ap.add_argument("--md", default=None, help="also write the tables to this Markdown file")
    args = ap.parse_args(argv)

    if not args.data.is_dir():
        sys.exit(f"MovingAI data not found at {args.data}; pass --data")
    names = [m.strip() for m in args.maps.split(",") if m.strip()]
    for m in names:
        if m not in MAPS:
            sys.exit(f"--maps: unknown map {m!r}; choose from {', '.join(MAPS)}")
    wp = args.waypoints if args.waypoints == "auto" else int(args.waypoints)
    cfg = jaxabc.Config(num_sources=args.sources, waypoints=wp, iterations=args.iterations)
    counts = {"random-32-32-10": args.n, "arena": args.n_arena, "room": args.n_large,
              "maze": args.n_large, "berlin": args.n_large}

    outs = []
    for m in names:
        map_file, scen_file = MAPS[m]
        grid = jio.read_map(args.data / map_file)
        scen = longest(jio.read_scen(args.data / scen_file), counts[m], args.skip)
        if not scen:
            continue
        outs.append(run_map(f"{m} ({grid.shape[0]}x{grid.shape[1]})", grid, scen, cfg,
                            args.margin, args.seed, args.repeats))

    buckets = {o["name"]: (min(r["scen"].bucket for r in o["recs"]),
                           max(r["scen"].bucket for r in o["recs"]),
                           min(r["oc"] for r in o["recs"])) for o in outs}
    head = [
        f"machine: {_util.machine()}",
        f"config: waypoints {cfg.waypoints}, iterations {cfg.iterations}, sources "
        f"{cfg.num_sources}, margin {args.margin}, seed {args.seed}; one batched solve per map",
        "length ratios over the paths flagged feasible and clear (ref.); compile s = first call "
        f"minus the median of {args.repeats} timed call(s)",
    ]
    head += [f"{k}: buckets {lo}-{hi}, optimal length >= {mn:.2f}"
             for k, (lo, hi, mn) in buckets.items()]
    t1 = _util.table(SUMMARY_HEADER, [summary_row(o) for o in outs])
    fails = [row for o in outs for row in failure_rows(o, cfg, not args.no_diagnose)]
    text = "\n".join(head) + "\n\n" + t1 + "\n"
    if fails:
        text += "\nScenarios without a clear path:\n\n" + _util.table(FAILURE_HEADER, fails) + "\n"
    else:
        text += "\nEvery path is flagged feasible and independently clear of the margin.\n"
    if args.profile:
        map_file, scen_file = MAPS[args.profile]
        grid = jio.read_map(args.data / map_file)
        scen = longest(jio.read_scen(args.data / scen_file), args.n_profile, args.skip)
        title, rows = profile(f"{args.profile} ({grid.shape[0]}x{grid.shape[1]})", grid, scen,
                              cfg, args.margin, args.seed, max(args.repeats, 1))
        text += (f"\nWhere the time goes: {title} (timed after compilation, median of "
                 f"{max(args.repeats, 1)}). The sizing is what solve_batch runs before the "
                 "solve: its seed searches, one scene after another from each of the host "
                 "threads (`threads=`, default all cores). The first three stages are its "
                 "parts, each jitted on its own and run on one core (the grid route includes "
                 "the field), so route plus anchors is about the sizing time times the "
                 "cores; the shares are of solve_batch on all cores:\n\n"
                 + _util.table(PROFILE_HEADER, rows) + "\n")
    print(text)
    if args.md:
        Path(args.md).write_text(text)
    return outs


if __name__ == "__main__":
    main()
