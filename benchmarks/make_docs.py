"""Regenerates docs/benchmarks.md by running every benchmark script in this folder.

    python benchmarks/make_docs.py [--quick] [--only NAME,...] [--peers-python PATH]

Each script runs in its own process; what it prints becomes a section of the page, so no
number on the page is typed by hand. ``--quick`` runs smaller versions (for a check that the
scripts work, not for quoting). ``--only`` reruns the named sections and keeps the others of
the existing page as they are (each section says when it was generated).
"""

from __future__ import annotations

import argparse
import datetime
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FIG = Path("docs") / "figures"  # relative to ROOT, where the scripts run


def sections(quick: bool, peers_python: str | None):
    q = quick
    peers = ["--seeds", "1", "--batch", "8", "--repeats", "2"] if q else []
    if peers_python:
        peers += ["--peers-python", peers_python]
    small = ["--scenes", "3", "--rollouts", "20"] if q else []  # the mover suites' quick sizes
    return [
        ("throughput", "Throughput and where the time goes", "throughput.py",
         ["--batch", "32", "--repeats", "2"] if q else ["--repeats", "3", "--large", "1024"]),
        ("xla_flags", "XLA compiler options on the CPU: the planner's against XLA's defaults",
         "xla_flags.py", ["--batch", "16", "--large", "2", "--rollouts", "50", "--rounds", "1",
                          "--repeats", "1"] if q else []),
        ("quality", "Path quality against exact references", "quality.py",
         ["--random", "20"] if q else []),
        ("compare", "Side by side with revision 44fd291 (before the settings split and "
         "ask/tell colony)", "compare.py",
         ["--n", "6", "--batch", "16", "--repeats", "1"] if q else []),
        ("paper_tables", "The paper's Tables 1-2 and Figs. 16-17, abc vs iabc",
         "paper_tables.py",
         (["--seeds", "2", "--rollouts", "50"] if q else [])
         + ["--fig", str(FIG / "convergence.png"),
            "--rollout-fig", str(FIG / "rollout.png")]),
        ("currents", "Water currents: the time and energy objectives", "currents.py",
         ["--seeds", "1"] if q else []),
        ("ocean", "Ocean charts: real HYCOM files and generated projected charts", "ocean.py",
         ["--pairs", "1", "--synthetic", "1", "--steps", "12", "--iterations", "50"]
         if q else []),
        ("peers", "Against MealPy's OriginalABC and the grid / any-angle optima", "peers.py",
         peers),
        ("movingai", "MovingAI benchmark maps", "movingai.py",
         ["--n", "10", "--n-arena", "10", "--n-large", "8"] if q
         else ["--n-large", "16", "--skip", "16"]),
        ("memory", "Resident memory: 64 scenes of 256x256 in one solve_batch", "memory.py",
         ["--maps", "city-256", "--batch", "8"] if q else []),
        ("batch_sizes", "Batches of different sizes: compilations reused", "batch_sizes.py",
         ["--side", "20", "--sizes", "3,4", "--repeats", "1"] if q else []),
        ("batch_sizes_auto", "Batches of different sizes, each sized by solve_batch",
         "batch_sizes.py", ["--side", "20", "--sizes", "3,4", "--repeats", "1", "--auto"] if q
         else ["--auto"]),
        ("generated_maps", "Generated maps nothing was tuned on: rooms, mazes, caves, cities "
         "up to 512x512", "generated_maps.py",
         ["--maps", "rooms-64,maze-64", "--n", "4", "--repeats", "1"] if q
         else ["--no-any-angle", "caves-256,city-512", "--fig", str(FIG / "generated_maps.png")]),
        ("generated_maps_seed7", "Generated maps nothing was tuned on, another seed: new maps "
         "and scenarios", "generated_maps.py",
         ["--maps", "rooms-64", "--n", "4", "--repeats", "1", "--seed", "7"] if q
         else ["--seed", "7", "--no-any-angle", "caves-256,city-512"]),
        ("generated_maps_margin0", "Generated mazes without a margin: what the planner loses "
         "itself", "generated_maps.py",
         ["--maps", "maze-w1-64", "--n", "4", "--repeats", "1", "--margin", "0"] if q
         else ["--maps", "maze-w1-64,maze-w2-64,maze-64,rooms-64", "--margin", "0"]),
        ("movers_speed", "Moving obstacles: 1000 rollouts, before and after", "movers.py",
         ["--only", "speed"] + (["--speed-rollouts", "50"] if q
                                else ["--envs", "3", "--before-rollouts", "100"])),
        ("movers_plan", "Moving obstacles: iabc planning time against abc, before and after",
         "movers.py", ["--only", "plan"] + (["--plan-envs", "3", "--plan-repeats", "2"]
                                           if q else ["--plan-envs", "1,3"])),
        ("movers_suite", "Moving obstacles: generated scenes, held-out seeds", "movers.py",
         ["--only", "suite"] + small),
        ("movers_suite_2", "Moving obstacles: generated scenes, the second 50 held-out seeds",
         "movers.py", ["--only", "suite", "--first", "50"] + small),
        ("movers_suite_dense", "Moving obstacles: denser generated maps than the tuned ones, "
         "held-out seeds", "movers.py", ["--only", "suite", "--density", "0.28"] + small),
        ("movers_suite_fresh", "Moving obstacles: 100 more held-out seeds, measured once",
         "movers.py", ["--only", "suite", "--seeds", "31000:31100"]
         + (small or ["--scenes", "100"])),
        ("movers_suite_fresh_dense", "Moving obstacles: 100 more held-out seeds on denser "
         "maps, measured once", "movers.py", ["--only", "suite", "--seeds", "32000:32100"]
         + (small or ["--scenes", "100"]) + ["--density", "0.28"]),
        ("movers_suite_32", "Moving obstacles: larger generated maps (32x32), held-out "
         "seeds, measured once", "movers.py", ["--only", "suite", "--seeds", "33000:33050",
                                               "--shape", "32x32"] + small),
        ("movers_suite_movingai", "Moving obstacles: a MovingAI map (random-32-32-10), "
         "held-out seeds, measured once", "movers.py",
         ["--only", "suite", "--seeds", "34000:34050", "--map", "random-32-32-10"] + small),
        ("movers_suite_arena", "Moving obstacles: a MovingAI map (arena, 49x49), held-out "
         "seeds, measured once", "movers.py",
         ["--only", "suite", "--seeds", "36000:36050", "--map", "arena"] + small),
        ("movers_suite_room", "Moving obstacles: a MovingAI map of rooms and one-cell doors "
         "(room-64-64-8), held-out seeds, measured once", "movers.py",
         ["--only", "suite", "--seeds", "35000:35030", "--map", "room"]
         + (small or ["--scenes", "30"])),
        ("movers_judge", "Moving obstacles: could a vehicle with the acceleration limit have "
         "got through?", "movers.py",
         ["--only", "judge"] + (["--tiny"] if q else [])),
        ("movers_timed", "Moving obstacles: the timed pass of trapped movers, held-out "
         "seeds, measured once", "movers.py",
         ["--only", "timed", "--density", "0.28"] + (["--tiny"] if q else [])),
        ("streaming", "Streaming 10,000 scenes through fixed-size chunks", "streaming.py",
         ["--n", "1000", "--unique", "100"] if q else []),
        ("devices", "solve_batch sharded over 1 and 2 devices", "devices.py",
         ["--batch", "32", "--repeats", "1"] if q else []),
        ("polish", "Gradient polish: quality against time, fewer colony iterations",
         "polish.py", ["--random", "16", "--runs", "50:0,50:20"] if q else []),
        ("scaling", "Scaling with batch, grid, colony and iterations", "scaling.py",
         (["--max-batch", "16", "--grids", "20,32", "--colonies", "8,16",
           "--iterations", "50,100", "--repeats", "1"] if q else [])
         + ["--fig", str(FIG / "scaling.png")]),
    ]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated section names")
    ap.add_argument("--peers-python", default=None)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    (ROOT / FIG).mkdir(parents=True, exist_ok=True)
    only = set(args.only.split(",")) if args.only else None
    parts = [
        "# Benchmarks",
        "",
        "Generated by `python benchmarks/make_docs.py` (which runs each script below in its own "
        "process and pastes what it prints); nothing on this page is typed by hand. Timings "
        "are medians after compilation; compile time is reported separately. Machines are "
        "noisy: compare ratios measured in one run, not absolute times across runs.",
        "",
        "Each section says when it was generated"
        + (" (this page with `--quick`: small sizes, not for quoting)." if args.quick
           else "."),
        "",
    ]
    done = {}  # title -> lines, of the sections run here
    for name, title, script, extra in sections(args.quick, args.peers_python):
        if only and name not in only:
            continue
        lines = []
        cmd = [sys.executable, str(HERE / script)] + extra
        shown = " ".join(["python", f"benchmarks/{script}"] + extra)
        print(f"== {name}: {shown}", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        took = time.perf_counter() - t0
        stamp = f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC"
        lines += [f"## {title}", "", f"Command: `{shown}` ({took:.0f} s, generated {stamp}).",
                  ""]
        if proc.returncode != 0:
            lines += ["**The script failed:**", "", "```", proc.stderr[-3000:], "```", ""]
            print(proc.stderr[-3000:], file=sys.stderr)
        out = proc.stdout.rstrip().splitlines()
        for line in out:
            lines.append(line if line.startswith("|") else line + "  ")
        lines.append("")
        for fig in (a for a in extra if a.endswith(".png")):
            shown_fig = any(line.lstrip().startswith("![") and f"figures/{Path(fig).name}"
                            in line for line in out)
            if (ROOT / fig).exists() and not shown_fig:
                lines += [f"![{Path(fig).stem}](figures/{Path(fig).name})", ""]
        done[title] = lines
        # Written after each section, and the other sections re-read from the page just
        # before, so an interrupted run keeps what it finished and runs of different
        # sections side by side do not undo each other.
        _write(Path(args.out), parts, done, only, args.quick, peers_python=args.peers_python)
    _write(Path(args.out), parts, done, only, args.quick, peers_python=args.peers_python)
    print(f"wrote {args.out}")


def _write(out: Path, head, done, only, quick, *, peers_python):
    old = _sections_of(out) if only else {}
    parts = list(head)
    for _, title, _, _ in sections(quick, peers_python):
        if title in done:
            parts += done[title]
        elif title in old:
            parts += old[title]
    out.write_text("\n".join(parts) + "\n")


def _sections_of(path: Path) -> dict[str, list[str]]:
    """The ``## title`` sections of an existing page, each as its list of lines."""
    if not path.exists():
        return {}
    out, cur = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            cur = line[3:]
            out[cur] = []
        if cur is not None:
            out[cur].append(line)
    return out


if __name__ == "__main__":
    main()
