"""Figures of the documentation site: the coordinate conventions and a rollout GIF.

Run:  python examples/docs_figures.py [--only conventions|rollout]

Writes docs/figures/conventions.png and docs/figures/rollout.gif (built-in environment 3 with
its random-walk movers; the rollout animated is the first of 16 seeds in which an avoidance
rule acts, so that the rules are seen at work).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import matplotlib
import numpy as np

import jaxabc
from jaxabc import plot

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures"


def conventions(path):
    grid = np.zeros((4, 5), bool)
    grid[1, 3] = True
    h, w = grid.shape
    scene = jaxabc.Scene.from_grid(grid, (0.5, 0.5), (4.5, 3.5))
    fig, ax = plt.subplots(figsize=(6.2, 5.2))
    plot.plot(scene, ax=ax, title="grid[row, col], True = blocked; world x east, y north")
    for r in range(h):
        for c in range(w):
            x, y = c + 0.5, h - r - 0.5
            col = "w" if grid[r, c] else "0.2"
            ax.text(x, y + 0.22, f"cell ({r}, {c})", ha="center", va="center", fontsize=8,
                    color=col)
            ax.text(x, y - 0.22, f"({x:g}, {y:g})", ha="center", va="center", fontsize=7,
                    color="w" if grid[r, c] else "tab:blue")
            ax.plot(x, y, ".", color="tab:blue", ms=4)
    ax.annotate("", xy=(1.0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "lw": 2})
    ax.annotate("", xy=(0, 1.0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "lw": 2})
    ax.text(1.05, 0.05, "x (east)", fontsize=9)
    ax.text(0.06, 1.05, "y (north)", fontsize=9)
    ax.set_xlabel("x: column c covers [c, c + 1]")
    ax.set_ylabel("y: row r covers [H - r - 1, H - r]  (row 0 at the top)")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def rollout(path):
    scene = jaxabc.scenes.paper_movers(3)
    plan = jaxabc.solve(scene, key=jax.random.key(0), config=jaxabc.Config())
    keys = jax.random.split(jax.random.key(1), 16)
    runs = jax.jit(jax.vmap(lambda k: jaxabc.simulate(scene, plan, key=k)))(keys)
    acted = np.asarray((runs.rule != 0).sum(-1))
    i = int(np.argmax(acted > 0))
    one = jax.tree_util.tree_map(lambda a: np.asarray(a)[i], runs)
    plot.animate(scene, one, plan, path, fps=10, max_frames=150, dpi=70,
                 title=f"environment 3, seed {i}: "
                 f"{'reached' if bool(one.reached) and not bool(one.collided) else 'failed'}")
    print(f"rollout {i}: {int(acted[i])} steps with a rule acting, reached "
          f"{bool(one.reached)}, collided {bool(one.collided)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", choices=("conventions", "rollout"))
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    if args.only in (None, "conventions"):
        conventions(OUT / "conventions.png")
        print(f"wrote {OUT / 'conventions.png'}")
    if args.only in (None, "rollout"):
        rollout(OUT / "rollout.gif")
        print(f"wrote {OUT / 'rollout.gif'}")


if __name__ == "__main__":
    main()
