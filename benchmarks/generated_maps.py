"""Path quality and speed on generated maps that nothing in the library was tuned on.

    python benchmarks/generated_maps.py [--maps rooms-64,...] [--n 16] [--seed 0]
                                        [--repeats 2] [--no-any-angle NAME,...] [--md out.md]

The defaults of ``jaxabc.Config()`` (``waypoints="auto"``, its iterations, polish and seed
search) were chosen on the paper's 20x20 scenes, the seed-7 random quality set and the 16
longest scenario rows of the MovingAI maps. This script builds other maps, of other kinds and
sizes, from its own seeded generators (NumPy only; nothing here is in the library):

* ``rooms-W``: rooms of random size (5-14 cells) with one-cell walls and a door of 1-3 cells
  in each wall between neighbouring rooms (like, but not, room-64-64-8);
* ``maze-W``: a depth-first maze with corridors 2-4 cells wide and a few walls knocked out;
* ``city-HxW``: street blocks of random size with streets 1-4 cells wide, some blocks
  split by alleys, some left open as squares (like, but not, Berlin_1_256);
* ``caves-W``: a cellular automaton (45 % fill, 5 rounds of the 4-5 rule), its largest
  open region kept;
* ``city-512``: a 512x512 city, for the seed search at twice Berlin's size;
* ``maze-w1-64``, ``maze-w2-64``: the maze with corridors one and two cells wide (like
  MovingAI's maze-*-1 and maze-*-2), routes with a corner every few cells.

``--fig`` draws each map with the planned path of its first scenario.

Each map gets ``--n`` scenarios: random goal cells in the largest free region, each with the
free cell farthest from it (8-connected, no corner cutting) as the start, so the routes cross
most of the map. All scenarios of a map are solved in one ``solve_batch`` with ``Config()``
and one key per scene. Every path is checked independently of the library with
``tests/reference.py``: exact clearance against the margin, length against the octile optimum
(a NumPy Dijkstra) and against the exact any-angle optimum (a visibility graph that ignores
the margin, so a path that keeps the margin is a little longer than it; skipped for the maps
named in ``--no-any-angle``) and against the any-angle optimum among the blocked cells grown
by the margin as squares ("any-angle, margin": a route keeping the margin exists at that
length, so the ratio leaves out what the margin itself costs on routes with many corners;
the disc-shaped margin the planner keeps allows slightly shorter routes) and, as "margin's
least cost", the any-angle optimum among the cells grown as squares by ``margin / sqrt(2)``
over the one that ignores the margin: those squares fit inside the discs of the margin, so no
route that keeps the margin is shorter, whatever the planner (up to the reference's corner
points, 1.001 times the growth off each cell corner). ``sizing`` is the
``size_config`` call (seed routes and line-of-sight anchors) that ``solve_batch`` runs before
the solve, timed on its own after compilation; its share is of the whole ``solve_batch``.
"""

from __future__ import annotations

import argparse
import functools
import resource
import sys
import time
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import _util  # noqa: E402
import reference as ref  # noqa: E402

import jaxabc  # noqa: E402


def _walls(rng, n, lo, hi):
    """Wall positions 0 < p < n splitting ``[0, n)`` into stretches of ``lo..hi`` cells."""
    out, p = [], 0
    while True:
        p += int(rng.integers(lo, hi + 1)) + 1
        if p >= n - lo:
            return out
        out.append(p)


def rooms(rng, h, w):
    g = np.zeros((h, w), bool)
    rows, cols = _walls(rng, h, 5, 14), _walls(rng, w, 5, 14)
    g[rows, :] = True
    g[:, cols] = True
    rb, cb = [0] + [r + 1 for r in rows], rows + [h]
    for r0, r1 in zip(rb, cb, strict=True):  # doors in the vertical walls of this band
        for c in cols:
            d = int(rng.integers(1, min(3, r1 - r0) + 1))
            s = int(rng.integers(r0, r1 - d + 1))
            g[s:s + d, c] = False
    cb0, cb1 = [0] + [c + 1 for c in cols], cols + [w]
    for c0, c1 in zip(cb0, cb1, strict=True):  # doors in the horizontal walls of this column
        for r in rows:
            d = int(rng.integers(1, min(3, c1 - c0) + 1))
            s = int(rng.integers(c0, c1 - d + 1))
            g[r, s:s + d] = False
    return g


def maze(rng, h, w, width=None):
    """A depth-first maze with one-cell walls and a few more walls knocked out; corridors
    ``width`` cells wide (default: drawn from 2-4)."""
    if width is None:
        width = int(rng.integers(2, 5))
    step = width + 1
    nr, nc = (h - 1) // step, (w - 1) // step
    g = np.ones((h, w), bool)

    def carve(r, c):
        g[1 + r * step:1 + r * step + width, 1 + c * step:1 + c * step + width] = False

    seen = np.zeros((nr, nc), bool)
    stack = [(int(rng.integers(nr)), int(rng.integers(nc)))]
    seen[stack[0]] = True
    carve(*stack[0])
    while stack:
        r, c = stack[-1]
        nbrs = [(r + dr, c + dc) for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0))
                if 0 <= r + dr < nr and 0 <= c + dc < nc and not seen[r + dr, c + dc]]
        if not nbrs:
            stack.pop()
            continue
        r2, c2 = nbrs[int(rng.integers(len(nbrs)))]
        seen[r2, c2] = True
        carve(r2, c2)
        top, left = 1 + min(r, r2) * step, 1 + min(c, c2) * step
        if r2 != r:  # open the wall row between the two cells
            g[top + width, left:left + width] = False
        else:
            g[top:top + width, left + width] = False
        stack.append((r2, c2))
    # Knock out a few more walls, so that some routes have alternatives.
    for _ in range(nr * nc // 12):
        r, c = int(rng.integers(nr)), int(rng.integers(nc))
        top, left = 1 + r * step, 1 + c * step
        if rng.random() < 0.5 and r + 1 < nr:
            g[top + width, left:left + width] = False
        elif c + 1 < nc:
            g[top:top + width, left + width] = False
    return g


def city(rng, h, w):
    g = np.zeros((h, w), bool)

    def cuts(n):
        out, p = [], int(rng.integers(0, 4))
        while p < n:
            street = int(rng.integers(1, 5))
            block = int(rng.integers(6, 31))
            out.append((p + street, min(p + street + block, n)))
            p += street + block
        return out

    for r0, r1 in cuts(h):
        for c0, c1 in cuts(w):
            if r1 - r0 < 2 or c1 - c0 < 2 or rng.random() < 0.08:
                continue  # a square
            g[r0:r1, c0:c1] = True
            if rng.random() < 0.35:  # an alley through the block
                if rng.random() < 0.5 and r1 - r0 > 6:
                    a = int(rng.integers(r0 + 2, r1 - 2))
                    g[a:a + int(rng.integers(1, 3)), c0:c1] = False
                elif c1 - c0 > 6:
                    a = int(rng.integers(c0 + 2, c1 - 2))
                    g[r0:r1, a:a + int(rng.integers(1, 3))] = False
    return g


def caves(rng, h, w):
    g = rng.random((h, w)) < 0.45
    for _ in range(5):
        p = np.pad(g, 1, constant_values=True)
        n = sum(p[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
                for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))
        g = np.where(g, n >= 4, n >= 5)
    return g


MAPS = {  # name: (generator, (H, W))
    "rooms-64": (rooms, (64, 64)),
    "rooms-128": (rooms, (128, 128)),
    "maze-64": (maze, (64, 64)),
    "maze-128": (maze, (128, 128)),
    "caves-128": (caves, (128, 128)),
    "city-256": (city, (256, 256)),
    "city-257x256": (city, (257, 256)),
    "caves-256": (caves, (256, 256)),
    "city-512": (city, (512, 512)),
    # Narrower corridors than maze-W (like MovingAI's maze-*-1 and maze-*-2): routes of many
    # corners, where keeping the margin at each costs the most length.
    "maze-w1-64": (functools.partial(maze, width=1), (64, 64)),
    "maze-w2-64": (functools.partial(maze, width=2), (64, 64)),
}


def largest_region(grid):
    """The largest 8-connected (no corner cutting) free region, as a bool mask."""
    h, w = grid.shape
    label = -np.ones((h, w), int)
    best, best_n = -1, 0
    for r0, c0 in zip(*np.nonzero(~grid), strict=True):
        if label[r0, c0] >= 0:
            continue
        k = label.max() + 1
        d = ref.octile_distances(grid, (r0, c0))
        region = np.isfinite(d)
        label[region] = k
        if region.sum() > best_n:
            best, best_n = k, int(region.sum())
        if best_n > (~grid).sum() / 2:
            break
    return label == best


def scenarios(rng, grid, n):
    """``n`` (start, goal, octile optimum): a random goal cell of the largest free region and
    the cell of that region farthest from it (8-connected distance) as the start."""
    h, w = grid.shape
    region = largest_region(grid)
    cells = np.argwhere(region)
    out = []
    for i in rng.choice(len(cells), size=n, replace=False):
        goal = tuple(int(v) for v in cells[i])
        d = ref.octile_distances(grid, goal)
        d = np.where(region, d, -np.inf)
        start = tuple(int(v) for v in np.unravel_index(np.argmax(d), d.shape))
        out.append((ref.cell_centre(grid.shape, *start), ref.cell_centre(grid.shape, *goal),
                    float(d[start])))
    return out


HEADER = ["map", "free cells", "scenes", "flagged feasible", "clearance >= margin (ref.)",
          "median length / octile opt.", "median / any-angle", "max / any-angle",
          "median / any-angle, margin", "margin's least cost: median bound / any-angle",
          "min clearance (ref.)", "K", "compile s", "ms / scene", "sizing ms / scene",
          "sizing share", "peak RSS GiB"]


def run(name, args, cfg):
    gen, shape = MAPS[name]
    rng = np.random.default_rng([args.seed, list(MAPS).index(name)])
    grid = gen(rng, *shape)
    scen = scenarios(rng, grid, args.n)
    scenes = jaxabc.stack_scenes([jaxabc.Scene.from_grid(grid, s, g, margin=args.margin)
                                  for s, g, _ in scen])
    keys = jax.random.split(jax.random.key(args.seed), len(scen))
    first, t, res = _util.timed(lambda s, k: jaxabc.solve_batch(s, k, cfg), scenes, keys,
                                repeats=args.repeats)
    _, t_size, sized = _util.timed(lambda s: jaxabc.size_config(s, cfg), scenes,
                                   repeats=args.repeats)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    n = len(scen)
    clear = np.array([ref.polyline_clearance(grid, np.asarray(res.path[b], float))
                      for b in range(n)])
    ok = clear >= args.margin
    good = np.asarray(res.feasible) & ok
    length = np.asarray(res.length, float)
    octile = np.array([o for _, _, o in scen])
    t0 = time.perf_counter()
    if name in args.no_any_angle:
        aa = am = lo = np.full(n, np.nan)
    else:
        aa = np.array([ref.any_angle_shortest(grid, s, g) for s, g, _ in scen])

        def grown(eps):  # the any-angle optimum among the blocked cells grown as squares
            eps = max(eps, 1e-6)  # margin 0: the reference's own smallest growth
            return np.array([ref.any_angle_shortest(grid, s, g, eps=eps, push=eps * 1.001)
                             for s, g, _ in scen])

        # Grown by the margin (not discs): a route that keeps the margin exists at this
        # length, so the margin's own cost is left out.
        am = grown(args.margin)
        # A lower bound on the length of any route keeping the margin: the blocked cells
        # grown by margin / sqrt(2), which lie inside the cells grown by discs of the margin
        # (up to the reference's push of the corners, 1e-3 of the growth). At margin 0 both
        # growths are the reference's smallest, the same computation.
        lo = am if args.margin == 0 else grown(args.margin / np.sqrt(2))
    t_ref = time.perf_counter() - t0
    ra = (length / aa)[good] if good.any() else np.array([np.nan])
    ro = (length / octile)[good] if good.any() else np.array([np.nan])
    rm = (length / am)[good] if good.any() else np.array([np.nan])
    row = [f"{name} ({shape[0]}x{shape[1]})", int((~grid).sum()), n,
           f"{int(np.sum(res.feasible))} ({100 * np.mean(res.feasible):.0f} %)",
           f"{int(ok.sum())} ({100 * ok.mean():.0f} %)", f"{np.median(ro):.3f}",
           "-" if np.isnan(ra).all() else f"{np.median(ra):.3f}",
           "-" if np.isnan(ra).all() else f"{np.max(ra):.3f}",
           "-" if np.isnan(rm).all() else f"{np.median(rm):.3f}",
           "-" if np.isnan(lo).all() else f"{np.median(lo / aa):.3f}", f"{clear.min():.3f}",
           sized.waypoints, f"{max(first - t, 0):.1f}", f"{1000 * t / n:.1f}",
           f"{1000 * t_size / n:.1f}", f"{100 * t_size / t:.0f} %", f"{rss:.2f}"]
    print(" | ".join(str(c) for c in row), f"(references {t_ref:.0f} s)", file=sys.stderr,
          flush=True)
    return row, (grid, np.asarray(res.path[0], float))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", default=",".join(MAPS), help="comma-separated: " + ", ".join(MAPS))
    ap.add_argument("--n", type=int, default=16, help="scenarios per map (one batch)")
    ap.add_argument("--seed", type=int, default=0, help="map, scenario and key seed")
    ap.add_argument("--margin", type=float, default=0.1)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-any-angle", default="city-512",
                    help="maps whose any-angle reference is skipped (its visibility graph "
                         "is slow in pure Python)")
    ap.add_argument("--fig", default=None, help="save a figure of the maps to this file")
    ap.add_argument("--md", default=None)
    args = ap.parse_args(argv)
    names = [m.strip() for m in args.maps.split(",") if m.strip()]
    for m in names:
        if m not in MAPS:
            sys.exit(f"--maps: unknown map {m!r}; choose from {', '.join(MAPS)}")
    args.no_any_angle = {m.strip() for m in args.no_any_angle.split(",") if m.strip()}
    cfg = jaxabc.Config()
    rows, grids = [], []
    for m in names:
        row, drawn = run(m, args, cfg)
        rows.append(row)
        grids.append((m, *drawn))
    text = (f"machine: {_util.machine()}  \n"
            f"config: jaxabc.Config() (waypoints auto), margin {args.margin}, seed "
            f"{args.seed}, {args.n} scenarios per map in one solve_batch; compile s = first "
            f"call minus the median of {args.repeats}; peak RSS is the process's, "
            "cumulative; any-angle: the exact shortest route ignoring the margin; any-angle, "
            "margin: the same among the blocked cells grown by the margin as squares (a route "
            "that keeps the margin exists at that length); margin's least cost: the same among the "
            "cells grown as squares by margin / sqrt(2), which fit inside the discs of the "
            "margin, so no route that keeps the margin is shorter than this bound, whatever "
            "the planner (up to the reference's corner points, set 1.001 times the growth off "
            "each cell corner: a few 1e-4 of a cell per corner)\n\n"
            + _util.table(HEADER, rows) + "\n")
    if args.fig:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(grids), figsize=(2.2 * len(grids), 2.4))
        for ax, (m, g, path) in zip(np.atleast_1d(axes), grids, strict=True):
            h, w = g.shape
            ax.imshow(g, cmap="gray_r", interpolation="nearest", extent=(0, w, 0, h))
            ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=0.8)
            ax.set_title(m, fontsize=8)
            ax.set_axis_off()
        fig.tight_layout()
        fig.savefig(args.fig, dpi=110)
        text += f"\n![the generated maps]({Path(args.fig).relative_to('docs')})\n" \
            if args.fig.startswith("docs/") else ""
    print(text)
    if args.md:
        Path(args.md).write_text(text)


if __name__ == "__main__":
    main()
