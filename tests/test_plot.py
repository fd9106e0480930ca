"""The matplotlib plot of a scene and a planned path."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import jax  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jaxabc  # noqa: E402
import jaxabc.plot  # noqa: E402


@pytest.fixture(scope="module")
def solved(small_cfg, key):
    scene = jaxabc.scenes.paper(1)
    return scene, jaxabc.solve(scene, key=key, config=small_cfg)


def test_plot_returns_axes_and_saves_png(solved, tmp_path):
    scene, result = solved
    ax = jaxabc.plot.plot(scene, result, title="paper 1")
    try:
        assert isinstance(ax, matplotlib.axes.Axes)
        assert ax.get_title() == "paper 1"
        assert ax.get_xlim() == (0.0, 20.0) and ax.get_ylim() == (0.0, 20.0)
        # The drawn path is the result's path.
        lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(result.path)]
        assert lines
        np.testing.assert_allclose(lines[0].get_xdata(), np.asarray(result.path)[:, 0])
        np.testing.assert_allclose(lines[0].get_ydata(), np.asarray(result.path)[:, 1])
        assert "feasible" in ax.get_legend().get_texts()[-1].get_text()
        out = tmp_path / "plot.png"
        ax.figure.savefig(out)
        data = out.read_bytes()
        assert len(data) > 1000
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
    finally:
        plt.close(ax.figure)


def test_plot_scene_only_on_given_axes(tiny_scene, tmp_path):
    fig, ax = plt.subplots()
    try:
        got = jaxabc.plot.plot(tiny_scene, ax=ax, show_waypoints=False)
        assert got is ax
        assert ax.get_legend() is None
        assert ax.get_xlim() == (0.0, 8.0)
        fig.savefig(tmp_path / "scene.png")
        assert (tmp_path / "scene.png").stat().st_size > 500
    finally:
        plt.close(fig)


@pytest.fixture(scope="module")
def head_on():
    path = np.array([[2.0, 10.0], [18.0, 10.0]], np.float32)
    mv = jaxabc.Movers.constant_velocity([[12.0, 10.0]], [[-0.5, 0.0]], radius=0.3)
    scene = jaxabc.Scene.from_grid(np.zeros((20, 20), bool), (2.0, 10.0), (18.0, 10.0),
                                   movers=mv)
    return scene, path, jaxabc.simulate(scene, path, key=jax.random.key(0), steps=300)


def test_plot_rollout_draws_the_executed_track(head_on, tmp_path):
    scene, _, run = head_on
    assert bool(run.reached)
    ax = jaxabc.plot.rollout(scene, run, title="head-on")
    try:
        n_arrive = int(round(float(run.arrival_time) / 0.1))
        track = next(ln for ln in ax.get_lines() if ln.get_label().startswith("executed"))
        # The executed track stops at arrival (not 300 steps of standing at the goal).
        assert abs(len(track.get_xdata()) - n_arrive) <= 1
        np.testing.assert_allclose(track.get_xdata(), np.asarray(run.usv)[:len(
            track.get_xdata()), 0])
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any("avoidance rule acting" in t for t in labels)
        assert any(f"min sep. {float(run.min_separation):.2f}" in t for t in labels)
        ax.figure.savefig(tmp_path / "rollout.png")
        assert (tmp_path / "rollout.png").stat().st_size > 1000
    finally:
        plt.close(ax.figure)


def test_animate_writes_a_gif_cut_at_arrival(head_on, tmp_path):
    from PIL import Image

    scene, path, run = head_on
    n_arrive = int(round(float(run.arrival_time) / 0.1))
    assert 100 < n_arrive < 300
    # Cut at arrival: the steps after it repeat the final state.
    assert abs(jaxabc.plot._arrival_cut(run) - n_arrive) <= 2
    out = jaxabc.plot.animate(scene, run, None, tmp_path / "run.gif", max_frames=12, dpi=40)
    with Image.open(out) as im:
        assert im.n_frames == 12
        first = np.asarray(im.convert("RGB"), float)
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"), float)
    assert np.abs(first - last).mean() > 0.5  # the vehicle and the mover moved
    with pytest.raises(ValueError, match="gif or .mp4"):
        jaxabc.plot.animate(scene, run, None, tmp_path / "run.avi")
    batched = jax.tree_util.tree_map(lambda a: np.stack([a, a]), run)
    with pytest.raises(ValueError, match="one rollout"):
        jaxabc.plot.animate(scene, batched, None, tmp_path / "b.gif")


def test_plot_is_an_attribute_without_importing_matplotlib_at_import():
    import subprocess
    import sys

    code = ("import sys, jaxabc; a = 'matplotlib' in sys.modules; p = jaxabc.plot; "
            "print(a, p.__name__, callable(p.plot))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "jaxabc.plot", "True"]
