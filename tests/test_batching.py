"""jaxabc.batching: chunked, padded batches give the one-call result.

Sharding over two devices is tested in test_distributed.py, whose two processes have two
host devices each (one child compilation serves both checks)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import batching


def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


@pytest.fixture(scope="module")
def reference(key, small_cfg):
    # test_solve's batch (built-in scenes 1-3, small_cfg): one compilation serves both.
    scenes = jaxabc.stack_scenes([jaxabc.scenes.paper(i) for i in (1, 2, 3)])
    keys = jax.random.split(jax.random.fold_in(key, 7), 3)
    return scenes, keys, _np(jaxabc.solve_batch(scenes, keys, small_cfg))


@pytest.fixture
def progress_log(monkeypatch):
    """What the progress bars of a test were told: ``(event, number)`` pairs."""
    seen = []

    class Recorder:
        def __init__(self, total, **kw):
            seen.append(("total", total))

        def update(self, n=1):
            seen.append(("update", n))

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            seen.append(("closed", 0))

    monkeypatch.setattr(batching._progress, "bar", lambda total, **kw: Recorder(total, **kw))
    return seen


def _assert_same(a, b, rtol=1e-5):
    """Same feasibility and evaluation counts, lengths and paths within ``rtol``."""
    np.testing.assert_array_equal(a.feasible, b.feasible)
    np.testing.assert_array_equal(a.evaluations, b.evaluations)
    np.testing.assert_allclose(a.length, b.length, rtol=rtol)
    np.testing.assert_allclose(a.path, b.path, rtol=rtol, atol=1e-4)
    np.testing.assert_allclose(a.history, b.history, rtol=rtol)


def test_chunked_solve_equals_one_call_and_reports_progress(reference, small_cfg,
                                                               progress_log):
    scenes, keys, ref = reference
    seen = progress_log
    # Five scenes (1, 2, 3, 1, 2) in chunks of three: two calls of the reference's compiled
    # size, the last one padded with a copy of the last scene.
    order = np.array([0, 1, 2, 0, 1])
    five = jax.tree_util.tree_map(lambda a: a[order], scenes)
    r = _np(jaxabc.solve_batch(five, keys[order], small_cfg, chunk=3, progress=True))
    assert r.length.shape == (5,) and r.path.shape[1:] == ref.path.shape[1:]
    _assert_same(r, jax.tree_util.tree_map(lambda a: a[order], ref))
    assert seen == [("total", 5), ("update", 3), ("update", 2), ("closed", 0)]


def test_layout_pads_to_equal_device_multiple_chunks():
    for total in (1, 5, 255, 256, 257, 1000, 10_000):
        for chunk in (1, 3, 256):
            for nd in (1, 2, 3):
                n, size = batching.chunk_layout(total, chunk, nd)
                assert size % nd == 0
                assert size <= max(chunk, nd) + nd - 1
                assert (n - 1) * size < total <= n * size  # no chunk of padding only
    with pytest.raises(ValueError, match="chunk"):
        batching.chunk_layout(10, 0)


def test_map_batch_keeps_order_under_padding_and_outer_jit():
    def f(x, k):
        return {"x": x * 10, "u": jax.vmap(jax.random.uniform)(k)}

    x = jnp.arange(7.0)
    keys = jax.random.split(jax.random.key(3), 7)
    whole = batching.map_batch(f, x, keys)
    for chunk in (1, 2, 3, 7, 100):
        part = batching.map_batch(f, x, keys, chunk=chunk)
        np.testing.assert_array_equal(part["x"], np.arange(7.0) * 10)
        np.testing.assert_array_equal(part["u"], whole["u"])
    traced = jax.jit(lambda a, k: batching.map_batch(f, a, k, chunk=2))(x, keys)
    np.testing.assert_array_equal(traced["u"], whole["u"])
    raw = batching.map_batch(f, x, jax.random.key_data(keys), chunk=3)  # uint32 keys
    np.testing.assert_array_equal(raw["x"], np.arange(7.0) * 10)


def test_nearby_batch_sizes_share_one_compilation():
    # Sizes below a chunk are padded to a call size (1, 2, 3, 4, 6, 8, 12, ...): batches of 5
    # and 6, and the thread shares of 9 (5) and 11 or 12 (6), all run one compiled size.
    traced = []

    def f(x, k):
        traced.append(x.shape[0])  # runs once per trace, that is per compilation
        return x * 10 + 0 * jax.vmap(jax.random.uniform)(k)

    for total, threads in ((5, 1), (6, 1), (9, 2), (11, 2), (12, 2)):
        keys = jax.random.split(jax.random.key(1), total)
        y = batching.map_batch(f, jnp.arange(float(total)), keys, threads=threads)
        np.testing.assert_array_equal(np.asarray(y), np.arange(float(total)) * 10)
    assert traced == [6]
    # A batch the size of a full chunk is not padded beyond it.
    batching.map_batch(f, jnp.arange(5.0), jax.random.split(jax.random.key(1), 5), chunk=5)
    assert traced == [6, 5]
    with pytest.raises(ValueError, match="n"):
        batching.call_size(0)
    # Outputs are trimmed and joined on the host, typed keys included.
    keys = jax.random.split(jax.random.key(2), 9)
    x, k = batching.map_batch(lambda x, k: (x + 1, k), jnp.arange(9.0), keys, threads=2)
    np.testing.assert_array_equal(np.asarray(x), np.arange(9.0) + 1)
    np.testing.assert_array_equal(jax.random.key_data(k), jax.random.key_data(keys))


def test_bad_arguments(tiny_scene):
    keys = jax.random.split(jax.random.key(0), 3)
    with pytest.raises(ValueError, match="keys"):
        batching.map_batch(lambda x, k: x, jnp.zeros(4), keys)
    with pytest.raises(TypeError, match="progress"):
        batching.map_batch(lambda x, k: x, jnp.zeros(3), keys, progress=1)
    with pytest.raises(ValueError, match="devices"):
        batching.local_mesh(len(jax.local_devices()) + 1)
    with pytest.raises(TypeError, match="devices"):
        batching.local_mesh("all")
    batch = jaxabc.stack_scenes([tiny_scene, tiny_scene])
    with pytest.raises(TypeError, match="config"):
        jaxabc.solve_batch(batch, config={"iterations": 3})


def test_threads_give_the_one_call_result(reference, small_cfg):
    # Two host threads on six scenes (1, 2, 3, 1, 2, 3): chunks of ceil(6 / 2) = 3, the
    # reference's compiled size, run side by side; the same scenes, keys and numbers.
    scenes, keys, ref = reference
    order = np.array([0, 1, 2, 0, 1, 2])
    six = jax.tree_util.tree_map(lambda a: a[order], scenes)
    r = _np(jaxabc.solve_batch(six, keys[order], small_cfg, threads=2))
    _assert_same(r, jax.tree_util.tree_map(lambda a: a[order], ref))
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            jaxabc.solve_batch(scenes, keys, small_cfg, threads=bad)


def test_map_batch_threads_keep_order_and_report_progress(progress_log):
    seen = progress_log

    def f(x, k):
        return {"x": x * 10, "u": jax.vmap(jax.random.uniform)(k)}

    x = jnp.arange(7.0)
    keys = jax.random.split(jax.random.key(3), 7)
    whole = batching.map_batch(f, x, keys)
    seen.clear()
    for threads, chunk in ((2, None), (3, None), (2, 2), (7, None), (50, None)):
        part = batching.map_batch(f, x, keys, chunk=chunk, threads=threads, progress=True)
        np.testing.assert_array_equal(part["x"], np.arange(7.0) * 10)
        np.testing.assert_array_equal(part["u"], whole["u"])
    # threads=2: chunks of 4 and 3 (padded to 4), progress in order.
    assert seen[:4] == [("total", 7), ("update", 4), ("update", 3), ("closed", 0)]
    with pytest.raises(ValueError, match="threads"):
        batching.map_batch(f, x, keys, threads=0)
    assert batching.host_threads() >= 1


def test_host_threads_from_the_environment(monkeypatch):
    monkeypatch.setenv("JAXABC_THREADS", "3")
    assert batching.host_threads() == 3
    for bad in ("0", "two"):
        monkeypatch.setenv("JAXABC_THREADS", bad)
        with pytest.raises(ValueError, match="JAXABC_THREADS"):
            batching.host_threads()
    monkeypatch.delenv("JAXABC_THREADS")
    assert batching.host_threads() >= 1


def _rowsum(batch, i, k):  # a loop of its own per element, as the route searches are
    x = batching.element(batch, i)
    return {"s": jax.lax.fori_loop(0, 3, lambda _, a: a + x.sum() * k, 0.0), "x": x[::-1]}


def test_map_indexed_runs_every_element_in_order():
    x = jnp.arange(14.0).reshape(7, 2)
    want = {"s": 3 * 2.0 * np.arange(14.0).reshape(7, 2).sum(1),
            "x": np.arange(14.0).reshape(7, 2)[:, ::-1]}
    for threads in (1, 2, 3, 7, 50):  # shares of 7, 4 (+ 1 padded), 3, 1, 1
        out = batching.map_indexed(_rowsum, x, shared=(2.0,), threads=threads)
        np.testing.assert_allclose(out["s"], want["s"])
        np.testing.assert_array_equal(out["x"], want["x"])
    traced = jax.jit(lambda a: batching.map_indexed(_rowsum, a, shared=(2.0,), threads=2))(x)
    np.testing.assert_allclose(traced["s"], want["s"])
    with pytest.raises(ValueError, match="threads"):
        batching.map_indexed(_rowsum, x, shared=(2.0,), threads=0)


def test_auto_sizing_on_threads_gives_the_one_thread_result():
    # waypoints="auto" sizes the batch from its seed routes, searched from host threads
    # (batching.map_indexed); one thread or two, the same K and the same plans.
    # Both solve in chunks of 2 scenes (one compilation of the colony); the sizing searches
    # the 4 scenes in one call, or in two calls of 2 side by side.
    batch = jaxabc.scenes.random_batch(jax.random.key(5), 4)
    cfg = jaxabc.Config(num_sources=8, iterations=6, polish=0)
    one = jaxabc.solve_batch(batch, config=cfg, threads=1, chunk=2)
    two = jaxabc.solve_batch(batch, config=cfg, threads=2)
    assert one.waypoints.shape == two.waypoints.shape
    np.testing.assert_allclose(np.asarray(two.length), np.asarray(one.length), rtol=1e-3)
    np.testing.assert_array_equal(np.asarray(two.feasible), np.asarray(one.feasible))
    assert jaxabc.size_config(batch, cfg).waypoints + 2 == one.waypoints.shape[-2]  # K + ends
