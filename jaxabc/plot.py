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


def rollout(scene, run, result=None, *, ax=None, title=None):
    """Draws one :func:`jaxabc.simulate` rollout: the vehicle's executed track (marked where
    an avoidance rule other than *keep* acted), the movers' tracks with their discs at the
    closest approach, and that closest approach.

    Args:
      scene: the unbatched :class:`jaxabc.Scene` that was simulated.
      run: one :class:`jaxabc.Rollout` (index a vmapped one first).
      result: the planned :class:`jaxabc.Result`, drawn underneath, or ``None``.
      ax: a matplotlib axes; a new figure is made if ``None``.
      title: axes title.

    Returns:
      The matplotlib axes.
    """
    import matplotlib.patches as mpatches

    from jaxabc.avoidance import KEEP

    ax = plot(scene, result, ax=ax, title=title, show_waypoints=False)
    usv = np.asarray(run.usv)
    movers = np.asarray(run.movers)
    mask = np.asarray(scene.movers.mask, bool)
    radius = np.asarray(scene.movers.radius)
    n = usv.shape[0]
    if bool(run.reached):  # after arrival the vehicle stays at the goal: cut there
        at_goal = np.all(usv == usv[-1], -1)
        n = n - int(np.argmax(~at_goal[::-1])) + 1 if not at_goal.all() else 1
    usv, movers, rule = usv[:n], movers[:n], np.asarray(run.rule)[:n]
    ok = bool(run.reached) and not bool(run.collided)
    ax.plot(usv[:, 0], usv[:, 1], "-", color="tab:green" if ok else "tab:red", lw=1.5,
            label=("executed" if ok else "executed (FAILED)")
            + f", min sep. {float(run.min_separation):.2f}")
    acted = rule != KEEP
    if acted.any():
        ax.plot(usv[acted, 0], usv[acted, 1], ".", color="tab:purple", ms=3,
                label="avoidance rule acting")
    if movers.shape[1] and mask.any():
        d = np.linalg.norm(usv[:, None] - movers, axis=-1) - radius
        d = np.where(mask[None], d, np.inf)
        k, j = np.unravel_index(np.argmin(d), d.shape)
        for m in np.nonzero(mask)[0]:
            ax.plot(movers[:, m, 0], movers[:, m, 1], "-", color="tab:red", lw=0.6, alpha=0.6)
            ax.add_patch(mpatches.Circle(movers[k, m], radius[m], color="tab:red", alpha=0.5))
        ax.plot([usv[k, 0], movers[k, j, 0]], [usv[k, 1], movers[k, j, 1]], "k:", lw=1)
        ax.plot(*usv[k], "o", color="k", ms=4, label="closest approach")
    ax.legend(loc="upper right", fontsize=7)
    return ax


def chart(chart, result=None, *, ax=None, step: int = 0, title=None, arrows: int = 18,
          refine: int | None = None):
    """Draws an ocean chart (:class:`jaxabc.ocean.Chart`): land, the current speed as a colour
    map with arrows, and planned paths, on longitude/latitude axes (degrees) or x/y (km).

    Args:
      chart: the chart the scene was built from.
      result: a :class:`jaxabc.Result`, a ``{label: Result}`` dict of several, or ``None``.
      ax: a matplotlib axes; a new figure is made if ``None``.
      step: the chart's time step to show.
      title: axes title.
      arrows: about this many current arrows along the longer side.
      refine: the scenes' ``refine`` (default: that of the chart's last scene).

    Returns:
      The matplotlib axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    if ax is None:
        h, w = chart.shape
        aspect = (h * chart.dy) / (w * chart.dx)
        _, ax = plt.subplots(figsize=(7, max(3.0, min(10.0, 6.0 * aspect))))
    lonlat = chart.kind == "lonlat"
    k = 1.0 if lonlat else 1e-3  # projected axes in km
    x, y = chart.x * k, chart.y * k
    hx, hy = (x[1] - x[0]) / 2, (y[0] - y[1]) / 2
    extent = (x[0] - hx, x[-1] + hx, y[-1] - hy, y[0] + hy)
    speed = chart.speed_at(step)
    im = ax.imshow(np.ma.masked_invalid(speed), cmap="viridis", extent=extent, origin="upper",
                   interpolation="nearest", vmin=0)
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label="current speed (m/s)")
    ax.imshow(np.where(chart.land, 1.0, np.nan), cmap=ListedColormap(["#c8b88a"]),
              extent=extent, origin="upper", interpolation="nearest")
    stride = max(1, max(chart.shape) // max(arrows, 1))
    xx, yy = np.meshgrid(x[::stride], y[::stride])
    u = chart.u[step, ::stride, ::stride]
    v = chart.v[step, ::stride, ::stride]
    # angles="uv" draws (east, north) in screen space, which shows equal metres on both axes
    ax.quiver(xx, yy, u, v, color="white", alpha=0.8, width=0.0025)
    if result is not None:
        runs = result if isinstance(result, dict) else {"path": result}
        colours = ["tab:red", "tab:orange", "tab:pink", "tab:cyan"]
        for i, (label, r) in enumerate(runs.items()):
            p = chart.to_geo(np.asarray(r.path), refine=refine) * k
            ok = bool(r.feasible)
            hours = chart.seconds(float(r.travel_time)) / 3600
            ax.plot(p[:, 0], p[:, 1], "-", color=colours[i % len(colours)], lw=2,
                    label=f"{label}: {hours:.1f} h" + ("" if ok else " (INFEASIBLE)"))
        first = chart.to_geo(np.asarray(next(iter(runs.values())).path), refine=refine) * k
        ax.plot(*first[0], "s", color="gold", mec="k", ms=9)
        ax.plot(*first[-1], "*", color="red", mec="k", ms=13)
        ax.legend(loc="best", fontsize=8, framealpha=0.85)
    ax.set_xlim(extent[0], extent[1])
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.yaxis.set_major_locator(MaxNLocator(6))
    ax.set_ylim(extent[2], extent[3])
    if lonlat:
        ax.xaxis.set_major_formatter(FuncFormatter(
            lambda v, _: f"{abs(v):g}°{'W' if v < 0 else 'E'}"))
        ax.yaxis.set_major_formatter(FuncFormatter(
            lambda v, _: f"{abs(v):g}°{'S' if v < 0 else 'N'}"))
        ax.set_xlabel("longitude")
        ax.set_ylabel("latitude")
        # equal metres on both axes (equirectangular at the chart's latitude)
        ax.set_aspect((chart.ddeg_x / chart.dx) / (chart.ddeg_y / chart.dy))
    else:
        ax.set_xlabel("x (km)")
        ax.set_ylabel("y (km)")
        ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    return ax


def _arrival_cut(run) -> int:
    """Steps up to and including arrival (after it the rollout repeats its final state)."""
    usv = np.asarray(run.usv)
    n = usv.shape[0]
    if bool(run.reached):
        at_goal = np.all(usv == usv[-1], -1)
        n = n - int(np.argmax(~at_goal[::-1])) + 1 if not at_goal.all() else 1
    return n


def animate(scene, run, result=None, path="rollout.gif", *, dt: float = 0.1, fps: int = 12,
            max_frames: int = 120, dpi: int = 80, title=None, progress: bool = False):
    """Writes an animation of one :func:`jaxabc.simulate` rollout: the vehicle and its track,
    the movers as discs of their radii, the planned path, and the avoidance rule in force.

    Args:
      scene: the unbatched :class:`jaxabc.Scene` that was simulated.
      run: one :class:`jaxabc.Rollout` (index a vmapped one first).
      result: the planned :class:`jaxabc.Result` (its path is drawn), or ``None``.
      path: output file: ``.gif`` (Pillow) or ``.mp4`` (needs ``ffmpeg`` on the PATH).
      dt: the time step the rollout was simulated with (for the clock shown).
      fps: frames per second.
      max_frames: at most this many frames (steps are subsampled evenly); the rollout is cut
        at arrival.
      dpi: resolution of the frames.
      title: figure title (default: the outcome).
      progress: show a progress bar while frames are rendered (:func:`jaxabc.progress.bar`).

    Returns:
      The path written, as a :class:`pathlib.Path`.

    Raises:
      ValueError: for an unknown file type, or ``.mp4`` without ffmpeg.

    Examples:
      A hand-made three-step rollout (usually it comes from ``jaxabc.simulate``):

      >>> import pathlib, tempfile, numpy as np, jaxabc
      >>> scene = jaxabc.Scene.from_grid(np.zeros((4, 4), bool), (0.5, 0.5), (3.5, 3.5))
      >>> run = jaxabc.Rollout(usv=np.array([[1.5, 1.5], [2.5, 2.5], [3.5, 3.5]]),
      ...     movers=np.zeros((3, 0, 2)), rule=np.array([0, 1, 0]), speed=np.ones(3),
      ...     reached=True, collided=False, arrival_time=0.3, min_separation=np.inf,
      ...     min_clearance=0.5)
      >>> animate(scene, run, path=pathlib.Path(tempfile.mkdtemp()) / "run.gif").suffix
      '.gif'
    """
    from pathlib import Path

    import matplotlib.animation as manim
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    from jaxabc import progress as _progress
    from jaxabc.avoidance import KEEP, RULES

    out = Path(path)
    suffix = out.suffix.lower()
    if suffix == ".gif":
        writer = manim.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not manim.writers.is_available("ffmpeg"):
            raise ValueError(f"path: writing {out.name} needs ffmpeg on the PATH; write a "
                             ".gif instead")
        writer = manim.FFMpegWriter(fps=fps)
    else:
        raise ValueError(f"path: expected a .gif or .mp4 file, got {out.name!r}")
    if np.ndim(run.reached) != 0:
        raise ValueError("run: expected one rollout; index a vmapped Rollout first (run[i])")
    if max_frames < 2:
        raise ValueError(f"max_frames: expected at least 2, got {max_frames!r}")

    n = _arrival_cut(run)
    usv = np.asarray(run.usv)[:n]
    movers = np.asarray(run.movers)[:n]
    rule = np.asarray(run.rule)[:n]
    speed = np.asarray(run.speed)[:n]
    mask = np.asarray(scene.movers.mask, bool)
    radius = np.asarray(scene.movers.radius)
    live = np.nonzero(mask)[0] if movers.ndim == 3 else np.zeros(0, int)
    frames = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))

    ax = plot(scene, result, show_waypoints=False)
    fig = ax.figure
    ok = bool(run.reached) and not bool(run.collided)
    fig.suptitle(title or ("reached the goal" if ok else
                           "collided" if bool(run.collided) else "did not arrive"), fontsize=10)
    track, = ax.plot([], [], "-", color="tab:green" if ok else "tab:red", lw=1.5)
    acted, = ax.plot([], [], ".", color="tab:purple", ms=3, label="avoidance rule acting")
    vehicle, = ax.plot([], [], "o", color="k", mfc="gold", ms=8, label="vehicle")
    discs = [ax.add_patch(mpatches.Circle(movers[0, m], radius[m], color="tab:red", alpha=0.55))
             for m in live]
    label = ax.text(0.02, 0.02, "", transform=ax.transAxes, fontsize=9, family="monospace",
                    bbox={"boxstyle": "round", "fc": "white", "alpha": 0.85})
    ax.legend(loc="upper right", fontsize=7)

    def draw(k):
        track.set_data(usv[:k + 1, 0], usv[:k + 1, 1])
        a = np.nonzero(rule[:k + 1] != KEEP)[0]
        acted.set_data(usv[a, 0], usv[a, 1])
        vehicle.set_data([usv[k, 0]], [usv[k, 1]])
        for d, m in zip(discs, live, strict=True):
            d.center = tuple(movers[k, m])
        label.set_text(f"t = {k * dt:5.1f}  rule: {RULES[int(rule[k])]:<5}  "
                       f"speed x{float(speed[k]):.2f}")
        return [track, acted, vehicle, label, *discs]

    anim = manim.FuncAnimation(fig, draw, frames=frames, blit=False)
    try:
        with _progress.bar(len(frames), enabled=progress, desc="animate", unit="frame") as bar:
            anim.save(out, writer=writer, dpi=dpi,
                      progress_callback=lambda i, total: bar.update(1))
    finally:
        plt.close(fig)
    return out
