"""Resident memory of one large batch: 64 scenes of 256x256 in one ``solve_batch``.

    python benchmarks/memory.py [--batch 64] [--maps berlin,city-256,caves-256]

Each map runs in its own subprocess, so the peak resident set size (``ru_maxrss``) is that of
one batch: the scenes are built, the whole batch is solved with ``jaxabc.Config()`` (one key
per scene, ``solve_batch`` with its default chunking), and the child reports its peak RSS, the
wall time of the call (compilation included) and how many paths were certified. The target is
4 GiB. ``berlin`` is Berlin_1_256 from ``../shared/data/movingai`` (its ``--batch`` longest
scenarios; skipped when the data is absent); ``city-256`` and ``caves-256`` are the generated
maps of ``benchmarks/generated_maps.py`` (seed 0) with far-apart start and goal.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import _util  # noqa: E402

LIMIT_GIB = 4.0


def scenes_of(name, n):
    import numpy as np

    import jaxabc

    if name == "berlin":
        import movingai

        from jaxabc import io as jio
        map_file, scen_file = movingai.MAPS["berlin"]
        grid = jio.read_map(movingai.DATA / map_file)
        pairs = [(s.start, s.goal) for s in
                 movingai.longest(jio.read_scen(movingai.DATA / scen_file), n)]
    else:
        import generated_maps as gm
        gen, shape = gm.MAPS[name]
        rng = np.random.default_rng([0, list(gm.MAPS).index(name)])
        grid = gen(rng, *shape)
        pairs = [(s, g) for s, g, _ in gm.scenarios(rng, grid, n)]
    return grid, jaxabc.stack_scenes([jaxabc.Scene.from_grid(grid, s, g) for s, g in pairs])


def child(name, n):
    import jax
    import numpy as np

    import jaxabc

    grid, batch = scenes_of(name, n)
    rss_scenes = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    keys = jax.random.split(jax.random.key(0), n)
    t0 = time.perf_counter()
    res = jax.block_until_ready(jaxabc.solve_batch(batch, keys, jaxabc.Config()))
    took = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    print(json.dumps({"shape": list(grid.shape), "scenes": int(res.length.shape[0]),
                      "K": int(res.waypoints.shape[-2]),
                      "feasible": int(np.sum(np.asarray(res.feasible))),
                      "rss_scenes": rss_scenes, "rss": rss, "wall": took}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--maps", default="berlin,city-256,caves-256")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.batch < 1:
        ap.error("--batch must be >= 1")
    if args.child:
        return child(args.child, args.batch)
    import movingai

    print(f"Machine: {_util.machine()}.\n")
    rows, missing = [], []
    for name in args.maps.split(","):
        if name == "berlin" and not (movingai.DATA / movingai.MAPS["berlin"][0]).exists():
            missing.append(name)
            continue
        proc = subprocess.run([sys.executable, __file__, "--child", name, "--batch",
                               str(args.batch)], capture_output=True, text=True)
        if proc.returncode != 0:
            print(proc.stderr[-3000:], file=sys.stderr)
            raise SystemExit(f"{name}: the child process failed")
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append([f"{name} ({r['shape'][0]}x{r['shape'][1]})", r["scenes"], r["K"],
                     f"{r['feasible']} / {r['scenes']}", f"{r['rss_scenes']:.2f}",
                     f"{r['rss']:.2f}", "yes" if r["rss"] <= LIMIT_GIB else "**no**",
                     f"{r['wall']:.0f}"])
    print(_util.table(["map", "scenes in the batch", "K", "certified",
                       "RSS after building the scenes (GiB)", "peak RSS (GiB)",
                       f"within {LIMIT_GIB:g} GiB", "wall s (with compilation)"], rows))
    print()
    print(f"One solve_batch(scenes, keys, Config()) of {args.batch} scenes per map, each map in "
          "its own process (peak RSS = ru_maxrss of that process)."
          + (f" Skipped (no ../shared/data): {', '.join(missing)}." if missing else ""))


if __name__ == "__main__":
    sys.exit(main())
