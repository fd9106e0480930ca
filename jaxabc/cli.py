"""The ``jaxabc`` command line: ``jaxabc plan``, ``jaxabc simulate``, ``jaxabc bench``.

Standard-library :mod:`argparse`. Conventions: ``--help`` on every command; exit status 0 on
success and 2 on a usage error or bad input, reported as one line on stderr without a
traceback; ``--seed`` for the random streams; ``--quiet`` / ``--verbose``; ``--json`` prints a
JSON document on stdout for scripts (progress bars and messages go to stderr). Progress bars
are on unless ``--quiet`` (they need tqdm, the ``progress`` extra; without it they are off).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time
from pathlib import Path

__all__ = ["main"]

PROG = "jaxabc"
_SCENE_SUFFIXES = (".json", ".geojson")
_CHART_SUFFIXES = (".nc", ".nc4", ".cdf", ".netcdf", ".h5", ".hdf5")


class UsageError(Exception):
    """Bad input from the user: reported as one line and exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, status 2 (argparse prints usage too)
        raise UsageError(f"{message} (see '{self.prog} --help')")


# ---------------------------------------------------------------------------------------------
# argument parsing helpers


def _point(text: str):
    parts = text.replace(" ", "").split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y (two numbers), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return (x, y)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _config(items):
    """``key=value`` strings to a :class:`jaxabc.Config` (values parsed by the field's type)."""
    from jaxabc.planner import Config

    fields = {f.name: f for f in dataclasses.fields(Config)}
    kw = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--config: expected key=value, got {item!r}")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in fields:
            raise UsageError(f"--config: {k!r} is not a Config field; choose from "
                             f"{', '.join(sorted(fields))}")
        typ = str(fields[k].type)
        try:
            if "None" in typ and v.lower() == "none":
                kw[k] = None
            elif "str" in typ and v == "auto":  # waypoints=auto
                kw[k] = v
            elif typ.startswith("int"):
                kw[k] = int(v)
            elif typ.startswith("float"):
                kw[k] = float(v)
            else:
                kw[k] = v
        except ValueError:
            raise UsageError(f"--config: {k} expects {typ}, got {v!r}") from None
    try:
        return Config(**kw)
    except ValueError as e:
        raise UsageError(f"--config: {e}") from None


def _progress(args) -> bool:
    if args.quiet:
        return False
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True


def _say(args, *lines):
    if not args.quiet and not args.json:
        for line in lines:
            print(line)


def _info(args, *lines):
    if args.verbose:
        for line in lines:
            print(line, file=sys.stderr)


def _num(x):
    """A float32 as the shortest decimal that reads back to it; inf/nan as null."""
    from jaxabc.formats import json_number

    return json_number(x)


def _nums(a):
    from jaxabc.formats import json_numbers

    return json_numbers(a)


def _fmt(x, unit=""):
    v = float(x)
    return f"{v:.3f}{unit}" if math.isfinite(v) else "inf"


# ---------------------------------------------------------------------------------------------
# plan


def _load_scene_for_plan(args):
    """``(scene, chart)`` for MAP (map, image, scene, result or chart file) with the CLI's
    overrides; ``chart`` is None unless MAP is an ocean chart."""
    import numpy as np

    from jaxabc import io
    from jaxabc.scene import DEFAULT_MARGIN, Scene

    p = Path(args.map)
    if not p.exists():
        raise UsageError(f"{p}: no such file")
    suffix = p.suffix.lower()
    if suffix in _CHART_SUFFIXES:
        missing = [n for n in ("start", "goal", "speed") if getattr(args, n) is None]
        if missing:
            raise UsageError(f"plan: --{missing[0]} is required when MAP is an ocean chart "
                             f"({p.name}; --start/--goal in the chart's coordinates, e.g. "
                             f"LON,LAT, and --speed in m/s)")
        chart = io.read_currents(p)
        departure = args.departure
        if departure is not None:
            try:
                departure = float(departure)
            except ValueError:
                pass  # a date, for charts with calendar times
        return chart.scene(args.start, args.goal, usv_speed=args.speed, margin=args.margin,
                           refine=args.refine, departure=departure), chart
    for name in ("speed", "departure"):
        if getattr(args, name) is not None:
            raise UsageError(f"plan: --{name} is for ocean charts (MAP {p.name} is not one)")
    if suffix in _SCENE_SUFFIXES:
        scene = io.load_scene(p)
        if args.start is None and args.goal is None and args.margin is None:
            return scene, None
        mv = scene.movers
        timed = scene.current_series is not None
        return Scene.from_grid(
            np.asarray(scene.grid),
            args.start if args.start is not None else np.asarray(scene.start),
            args.goal if args.goal is not None else np.asarray(scene.goal),
            margin=args.margin if args.margin is not None else float(scene.margin),
            current=np.asarray(scene.current_series if timed else scene.current),
            current_times=np.asarray(scene.current_times) if timed else None,
            usv_speed=float(scene.usv_speed),
            movers=type(mv)(*(np.asarray(a) for a in mv))), None
    grid = io.read_grid(p)
    missing = [n for n in ("start", "goal") if getattr(args, n) is None]
    if missing:
        raise UsageError(f"plan: --{missing[0]} X,Y is required when MAP is a grid file "
                         f"({p.name})")
    return Scene.from_grid(grid, args.start, args.goal,
                           margin=DEFAULT_MARGIN if args.margin is None else args.margin), None


def _cmd_plan(args) -> int:
    import jax
    import numpy as np

    from jaxabc import io, progress
    from jaxabc.planner import solve

    config = _config(args.config)
    scene, chart = _load_scene_for_plan(args)  # bad input fails here, before any progress
    with progress.bar(2, enabled=_progress(args), desc="plan", unit="step") as bar:
        bar.set_postfix_str("compiling and solving")
        t0 = time.perf_counter()
        result = jax.block_until_ready(solve(scene, key=jax.random.key(args.seed),
                                             config=config))
        seconds = time.perf_counter() - t0
        bar.update(1)
        bar.set_postfix_str("writing")
        meta = {"map": str(args.map), "seed": args.seed}
        geo = chart is not None and chart.kind == "lonlat"
        if chart is not None:
            meta["travel_time_s"] = _num(chart.seconds(result.travel_time))
            meta["time_unit"] = "hour"
        if args.out:
            # From a lon/lat chart the plan is a GeoJSON Feature (properties: the plan).
            io.save_result(result, args.out, scene=scene, config=config, meta=meta,
                           chart=chart if geo else None)
        if args.plot:
            _save_plot(scene, result, args.plot, title=Path(args.map).name, chart=chart)
        bar.update(1)
    h, w = scene.shape
    summary = {
        "map": str(args.map), "shape": [h, w], "seed": args.seed,
        "start": _nums(scene.start), "goal": _nums(scene.goal),
        "feasible": bool(result.feasible), "length": _num(result.length),
        "travel_time": _num(result.travel_time), "grid_length": _num(result.grid_length),
        "clearance": _num(result.clearance), "evaluations": int(result.evaluations),
        "seconds": seconds, "out": args.out, "plot": args.plot,
        "path": _nums(result.path),
    }
    if chart is not None:
        summary["travel_time_s"] = meta["travel_time_s"]
        summary["geo_path"] = np.asarray(chart.to_geo(np.asarray(result.path))).tolist()
    if args.json:
        print(json.dumps(summary))
    _say(args, f"{Path(args.map).name} ({h}x{w}): "
               f"{'feasible' if summary['feasible'] else 'NOT feasible'}, length "
               f"{_fmt(result.length)}, travel time {_fmt(result.travel_time)}, clearance "
               f"{_fmt(result.clearance)}")
    _info(args, f"config: {config}", f"solve incl. compilation: {seconds:.2f} s")
    for name in ("out", "plot"):
        if getattr(args, name):
            _say(args, f"wrote {getattr(args, name)}")
    return 0


def _save_plot(scene, result, path, title=None, chart=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxabc import plot

    if chart is not None:
        ax = plot.chart(chart, result, title=title)
    else:
        ax = plot.plot(scene, result, title=title)
    try:
        ax.figure.savefig(path, dpi=120, bbox_inches="tight")
    finally:
        plt.close(ax.figure)


# ---------------------------------------------------------------------------------------------
# simulate


def _cmd_simulate(args) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxabc import io, progress
    from jaxabc.avoidance import RULES, simulate

    p = Path(args.plan)
    if not p.exists():
        raise UsageError(f"{p}: no such file")
    scene = io.load_scene(p)
    result = io.load_result(p)
    n = args.rollouts
    chunk = min(args.chunk, n)
    keys = jax.random.split(jax.random.key(args.seed), n)
    pad = -n % chunk  # run whole chunks so that one compilation serves all
    keys_p = jnp.concatenate([keys, keys[:pad]]) if pad else keys

    run = jax.jit(jax.vmap(lambda k: simulate(scene, result, key=k, dt=args.dt,
                                              rules=not args.no_rules)))
    outs = []
    t0 = time.perf_counter()
    with progress.bar(n, enabled=_progress(args), desc="simulate", unit="rollout") as bar:
        for i in range(0, n + pad, chunk):
            out = jax.block_until_ready(run(keys_p[i:i + chunk]))
            outs.append(jax.tree_util.tree_map(np.asarray, out))
            bar.update(min(chunk, n - i))
    seconds = time.perf_counter() - t0
    runs = jax.tree_util.tree_map(lambda *a: np.concatenate(a)[:n], *outs)
    ok = runs.reached & ~runs.collided
    arrived = runs.arrival_time[runs.reached]
    # Steps of the mission itself (after arrival the rows repeat the final state).
    t_steps = runs.rule.shape[1]
    last = np.where(runs.reached, np.ceil(runs.arrival_time / args.dt), t_steps)
    live = np.arange(t_steps)[None, :] < np.minimum(last, t_steps)[:, None]
    counts = np.bincount(runs.rule[live].reshape(-1), minlength=len(RULES))
    summary = {
        "plan": str(p), "rollouts": n, "seed": args.seed, "rules": not args.no_rules,
        "success_rate": float(ok.mean()), "reached_rate": float(runs.reached.mean()),
        "collision_rate": float(runs.collided.mean()),
        "mean_arrival_time": _num(arrived.mean()) if arrived.size else None,
        "min_separation": _num(runs.min_separation.min()),  # null: no movers
        "min_clearance": _num(runs.min_clearance.min()),
        "rule_steps": {r: int(c) for r, c in zip(RULES, counts, strict=True)},
        "seconds": seconds, "gif": args.gif,
    }
    if args.gif:
        from jaxabc import plot

        # Show a failure if there is one: that is the rollout worth watching.
        i = int(np.argmax(~ok)) if not ok.all() else 0
        one = jax.tree_util.tree_map(lambda a: a[i], runs)
        plot.animate(scene, one, result, args.gif, dt=args.dt, fps=args.fps,
                     max_frames=max(args.frames, 2), progress=_progress(args))
        summary["gif_rollout"] = i
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=2) + "\n")
    if args.json:
        print(json.dumps(summary))
    _say(args, f"{n} rollouts: success {summary['success_rate'] * 100:.1f} %, collided "
               f"{summary['collision_rate'] * 100:.1f} %, reached "
               f"{summary['reached_rate'] * 100:.1f} %; min separation "
               f"{_fmt(runs.min_separation.min())}")
    _info(args, f"rule steps: {summary['rule_steps']}", f"time incl. compilation: "
                f"{seconds:.2f} s")
    for name in ("gif", "out"):
        if getattr(args, name):
            _say(args, f"wrote {getattr(args, name)}")
    return 0


# ---------------------------------------------------------------------------------------------
# bench


def _sizes(text: str):
    try:
        out = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected sizes like 20,32, got {text!r}") from None
    if not out or any(s < 4 for s in out):
        raise argparse.ArgumentTypeError(f"expected map sizes >= 4, got {text!r}")
    return out


def _cmd_bench(args) -> int:
    import jax
    import numpy as np

    from jaxabc import progress, scenes
    from jaxabc.planner import solve_batch

    config = _config(args.config)
    rows = []
    with progress.bar(len(args.sizes) * (args.repeats + 1), enabled=_progress(args),
                      desc="bench", unit="run") as bar:
        for n in args.sizes:
            batch = scenes.random_batch(jax.random.key(args.seed), args.batch, (n, n),
                                        (0.1, 0.3))
            keys = jax.random.split(jax.random.key(args.seed + 1), args.batch)
            t0 = time.perf_counter()
            res = jax.block_until_ready(solve_batch(batch, keys, config))
            first = time.perf_counter() - t0
            bar.update(1)
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(solve_batch(batch, keys, config))
                times.append(time.perf_counter() - t0)
                bar.update(1)
            med = statistics.median(times)
            rows.append({"size": f"{n}x{n}", "batch": args.batch, "compile_s": first - med,
                         "batch_s": med, "plans_per_s": args.batch / med,
                         "feasible": float(np.mean(res.feasible))})
    doc = {"backend": jax.default_backend(), "devices": len(jax.devices()),
           "config": {f.name: getattr(config, f.name) for f in dataclasses.fields(config)},
           "repeats": args.repeats, "rows": rows}
    if args.json:
        print(json.dumps(doc))
    if not args.quiet and not args.json:
        print(f"random maps, 10-30 % blocked; {jax.default_backend()}, "
              f"{len(jax.devices())} device(s); median of {args.repeats} runs after "
              f"compilation")
        print(f"| {'map':>7} | {'batch':>5} | {'compile s':>9} | {'batch ms':>9} | "
              f"{'plans/s':>8} | {'feasible':>8} |")
        print("|" + "|".join("-" * (w + 2) for w in (7, 5, 9, 9, 8, 8)) + "|")
        for r in rows:
            print(f"| {r['size']:>7} | {r['batch']:>5} | {r['compile_s']:>9.1f} | "
                  f"{r['batch_s'] * 1e3:>9.1f} | {r['plans_per_s']:>8.1f} | "
                  f"{r['feasible'] * 100:>7.1f}% |")
    return 0


# ---------------------------------------------------------------------------------------------
# the parser


def _common(p):
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bars and no summary (files and --json still written)")
    g.add_argument("-v", "--verbose", action="store_true",
                   help="also print the configuration and timings (on stderr)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON document on stdout instead of the summary")


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxabc`` argument parser (subcommands ``plan``, ``simulate``, ``bench``)."""
    from jaxabc import __version__

    ap = _Parser(prog=PROG, description="JAX-accelerated bee colony path planning for "
                 "unmanned surface vehicles.",
                 epilog="Run 'jaxabc COMMAND --help' for the options of each command.")
    ap.add_argument("--version", action="version", version=f"jaxabc {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser(
        "plan", help="plan a path on a map and save it (plan.json) and a picture",
        description="Plan a collision-checked path from --start to --goal. Coordinates are "
        "world x east, y north, in cells (cell (row, col) has its centre at (col + 0.5, "
        "H - row - 0.5)).",
        epilog="MAP is a MovingAI .map, an image (dark pixels blocked, one pixel per cell), "
        "a jaxabc scene file (.json; --start/--goal/--margin then override it), a plan "
        "file written by --out, or an ocean chart (NetCDF, read by jaxabc.io.read_currents; "
        "--start/--goal then in its coordinates, e.g. LON,LAT, --speed in m/s, and --out "
        "writes GeoJSON for a lon/lat chart). Example: jaxabc plan arena.map --start "
        "3.5,45.5 --goal 45.5,3.5 --out plan.json --plot plan.png")
    p.add_argument("map", metavar="MAP", help="map, image or scene file")
    p.add_argument("--start", type=_point, metavar="X,Y", help="start point (world cells)")
    p.add_argument("--goal", type=_point, metavar="X,Y", help="goal point (world cells)")
    p.add_argument("--margin", type=float, metavar="M",
                   help="clearance to keep from blocked cells, cells (default 0.1; metres "
                   "for an ocean chart)")
    p.add_argument("--speed", type=float, metavar="V",
                   help="ocean charts: the vehicle's speed through the water, m/s (required)")
    p.add_argument("--refine", type=_positive_int, default=1, metavar="R",
                   help="ocean charts: scene cells per data cell (default 1)")
    p.add_argument("--departure", metavar="T",
                   help="ocean charts: departure, seconds after the first time step or a date")
    p.add_argument("--config", nargs="+", metavar="KEY=VALUE", action="extend",
                   help="planner settings (jaxabc.Config fields), e.g. iterations=100 "
                   "variant=iabc")
    p.add_argument("--out", metavar="PLAN.json",
                   help="write the plan with its scene (input of 'jaxabc simulate')")
    p.add_argument("--plot", metavar="PLAN.png", help="save a picture of the plan")
    _common(p)
    p.set_defaults(fn=_cmd_plan)

    p = sub.add_parser(
        "simulate", help="execute a saved plan among the scene's movers (Monte Carlo)",
        description="Simulate the vehicle following a plan written by 'jaxabc plan --out', "
        "with the avoidance rules, over many random-walk rollouts; report success rates.")
    p.add_argument("plan", metavar="PLAN.json", help="a plan file that carries its scene")
    p.add_argument("--rollouts", type=_positive_int, default=100,
                   help="number of rollouts (default 100)")
    p.add_argument("--chunk", type=_positive_int, default=100,
                   help="rollouts per compiled batch (default 100)")
    p.add_argument("--dt", type=float, default=0.1, help="time step (default 0.1)")
    p.add_argument("--no-rules", action="store_true",
                   help="follow the path blindly (no avoidance rules)")
    p.add_argument("--gif", metavar="RUN.gif",
                   help="animate one rollout (the first failure, else the first) as GIF "
                   "(or .mp4 with ffmpeg)")
    p.add_argument("--fps", type=_positive_int, default=12, help="frames per second of --gif")
    p.add_argument("--frames", type=_positive_int, default=120,
                   help="at most this many frames in --gif (default 120)")
    p.add_argument("--out", metavar="SIM.json", help="write the summary as JSON")
    _common(p)
    p.set_defaults(fn=_cmd_simulate)

    p = sub.add_parser(
        "bench", help="quick throughput table of batched planning on random maps",
        description="Time solve_batch on random maps (10-30 %% blocked) after compilation "
        "and print plans per second. Small by default; the full benchmarks are in "
        "benchmarks/.")
    p.add_argument("--sizes", type=_sizes, default=[20, 32], metavar="N,N",
                   help="square map sizes (default 20,32)")
    p.add_argument("--batch", type=_positive_int, default=16,
                   help="scenes per batch (default 16)")
    p.add_argument("--repeats", type=_positive_int, default=3,
                   help="timed runs per size (default 3)")
    p.add_argument("--config", nargs="+", metavar="KEY=VALUE", action="extend",
                   help="planner settings (jaxabc.Config fields)")
    _common(p)
    p.set_defaults(fn=_cmd_bench)
    return ap


def _glue_points(argv):
    """``--start -96.3,21.1`` -> ``--start=-96.3,21.1``: argparse would take a value that starts
    with '-' and is not a plain number (western longitudes) for an option."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a in ("--start", "--goal") and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and "," in argv[i + 1]:
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv=None) -> int:
    """Runs the command line; returns the exit status (0 ok, 2 usage error or bad input).

    Examples:
      >>> from jaxabc.cli import main
      >>> main(["plan", "no-such.map", "--start", "1,1", "--goal", "2,2"])
      2
    """
    parser = build_parser()
    argv = _glue_points(sys.argv[1:] if argv is None else list(argv))
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        if getattr(args, "margin", None) is not None and not math.isfinite(args.margin):
            raise UsageError("--margin: expected a finite number")
        return args.fn(args)
    except SystemExit as e:  # --help and --version
        return e.code if isinstance(e.code, int) else 0
    except UsageError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        msg = " ".join(str(e).split())  # one line
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
