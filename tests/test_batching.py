"""jaxabc.batching: chunked, padded, device-sharded batches give the one-call result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabc
from jaxabc import batching

ROOT = Path(__file__).resolve().parents[1]

# Written once and read by the two-device child process: the scenes and keys of the
# reference batch (built-in scenes 1-3, as in test_solve's batch, so one compilation serves).
_CHILD = textwrap.dedent("""
    import json, sys
    import jax, numpy as np, jaxabc
    assert len(jax.local_devices()) == 2, jax.local_devices()
    cfg = jaxabc.Config(**json.loads(sys.argv[1]))
    scenes = jaxabc.stack_scenes([jaxabc.scenes.paper(i) for i in (1, 2, 3)])
    keys = jax.random.split(jax.random.fold_in(jax.random.key(0), 7), 3)
    r = jaxabc.solve_batch(scenes, keys, cfg)
    np.savez(sys.argv[2], **{n: np.asarray(getattr(r, n)) for n in r._fields})
""")


def _np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


@pytest.fixture(scope="module")
def two_device_child(tmp_path_factory, small_cfg):
    """Starts the two-device solve in a child process; the tests below run meanwhile."""
    out = tmp_path_factory.mktemp("sharded") / "result.npz"
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    cfg = {f: getattr(small_cfg, f) for f in ("num_sources", "waypoints", "iterations")}
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, json.dumps(cfg), str(out)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield proc, out
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


@pytest.fixture(scope="module")
def reference(two_device_child, key, small_cfg):
    del two_device_child  # started first, so that it compiles while this process does
    scenes = jaxabc.stack_scenes([jaxabc.scenes.paper(i) for i in (1, 2, 3)])
    keys = jax.random.split(jax.random.fold_in(key, 7), 3)
    return scenes, keys, _np(jaxabc.solve_batch(scenes, keys, small_cfg))


def _assert_same(a, b, rtol=1e-5):
    """Same feasibility and evaluation counts, lengths and paths within ``rtol``."""
    np.testing.assert_array_equal(a.feasible, b.feasible)
    np.testing.assert_array_equal(a.evaluations, b.evaluations)
    np.testing.assert_allclose(a.length, b.length, rtol=rtol)
    np.testing.assert_allclose(a.path, b.path, rtol=rtol, atol=1e-4)
    np.testing.assert_allclose(a.history, b.history, rtol=rtol)


def test_chunked_solve_equals_one_call_and_reports_progress(reference, small_cfg, monkeypatch):
    scenes, keys, ref = reference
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
    # Five scenes (1, 2, 3, 1, 2) in chunks of three: two calls of the reference's compiled
    # size, the last one padded with a copy of the last scene.
    order = np.array([0, 1, 2, 0, 1])
    five = jax.tree_util.tree_map(lambda a: a[order], scenes)
    r = _np(jaxabc.solve_batch(five, keys[order], small_cfg, chunk=3, progress=True))
    assert r.length.shape == (5,) and r.path.shape[1:] == ref.path.shape[1:]
    _assert_same(r, jax.tree_util.tree_map(lambda a: a[order], ref))
    assert seen == [("total", 5), ("update", 3), ("update", 2), ("closed", 0)]


def test_two_devices_match_one(reference, two_device_child):
    proc, out = two_device_child
    log, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, log[-3000:]
    with np.load(out) as f:
        two = jaxabc.Result(**{n: f[n] for n in jaxabc.Result._fields})
    _, _, ref = reference
    assert two.length.shape == (3,)  # padding to a multiple of 2 devices is dropped
    _assert_same(two, ref)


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
