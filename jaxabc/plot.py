"""Plots of scenes and planned paths (matplotlib is imported lazily, only here)."""

from __future__ import annotations

import numpy as np


def plot(scene, result=None, *, ax=None, title=None, show_waypoints=True):
    """Draws the map, start, goal and (optionally) a :class:`jaxabc.Result`'s path.

    Args:
      scene: an unbatched :class:`jaxabc.Scene`.
      result: an unbatched :class:`jaxabc.Result` or ``None``.
      ax: a matplotlib axes; a new figure is made if ``None``.
      title: axes title.
      show_waypoints: also draw the optimised waypoint polygon (dashed).

    Returns:
      The matplotlib axes.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    grid = np.asarray(scene.grid)
    h, w = grid.shape
    ax.imshow(grid, cmap="Greys", vmin=0, vmax=1.4, extent=(0, w, 0, h), origin="upper",
              interpolation="nearest")
    ax.set_xticks(range(0, w + 1, max(1, w // 10)))
    ax.set_yticks(range(0, h + 1, max(1, h // 10)))
    ax.grid(True, color="0.85", linewidth=0.5)
    if result is not None:
        if show_waypoints:
            wp = np.asarray(result.waypoints)
            ax.plot(wp[:, 0], wp[:, 1], "--o", color="tab:red", ms=3, lw=1,
                    label="waypoint polygon")
        p = np.asarray(result.path)
        ok = bool(result.feasible)
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue" if ok else "tab:orange", lw=2,
                label=f"path {float(result.length):.2f} ({'feasible' if ok else 'INFEASIBLE'})")
        ax.legend(loc="upper right", fontsize=7)
    s, g = np.asarray(scene.start), np.asarray(scene.goal)
    ax.plot(*s, "s", color="gold", mec="k", ms=9)
    ax.plot(*g, "*", color="red", mec="k", ms=13)
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    return ax
