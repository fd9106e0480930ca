"""jaxabc.distributed: two local processes under jax.distributed, with two host devices each,
solve a scene file in two shards (each shard sharded over its process's two devices);
gathered, they equal one process's single-device solve_batch."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxabc
from jaxabc import distributed

ROOT = Path(__file__).resolve().parents[1]
SEED = 5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenes") / "scenes.npz"
    distributed.save_scenes(path, jaxabc.stack_scenes([jaxabc.scenes.paper(i)
                                                       for i in (1, 2, 3)]))
    return path


@pytest.fixture(scope="module")
def two_processes(scene_file, tmp_path_factory, small_cfg):
    """Starts processes 0 and 1 (coordinator on 127.0.0.1); the reference runs meanwhile."""
    out = tmp_path_factory.mktemp("shards")
    cfg = {f: getattr(small_cfg, f) for f in ("num_sources", "waypoints", "iterations", "polish")}
    port = _free_port()
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env["XLA_FLAGS"] = " ".join([env.get("XLA_FLAGS", ""),
                                 "--xla_force_host_platform_device_count=2"]).strip()
    procs = [subprocess.Popen(
        [sys.executable, "-m", "jaxabc.distributed", "--scenes", str(scene_file),
         "--out", str(out / "shards"), "--coordinator", f"127.0.0.1:{port}",
         "--num-processes", "2", "--process-id", str(i), "--config", json.dumps(cfg),
         "--seed", str(SEED), "--gather", str(out / "all.npz")],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for i in (0, 1)]
    yield procs, out
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.communicate()


@pytest.fixture(scope="module")
def reference(two_processes, small_cfg):
    del two_processes  # started first, so that they compile while this process does
    scenes = jaxabc.stack_scenes([jaxabc.scenes.paper(i) for i in (1, 2, 3)])
    keys = jax.random.split(jax.random.key(SEED), 3)
    return jax.tree_util.tree_map(np.asarray, jaxabc.solve_batch(scenes, keys, small_cfg))


def test_two_processes_of_two_devices_gather_to_the_one_device_result(two_processes,
                                                                      reference):
    """Same feasibility and evaluation counts; lengths and paths within rtol 1e-5."""
    procs, out = two_processes
    for i, p in enumerate(procs):
        log, _ = p.communicate(timeout=300)
        assert p.returncode == 0, f"process {i}:\n{log[-3000:]}"
    files = sorted(p.name for p in (out / "shards").iterdir())
    assert files == ["shard-00000-of-00002.npz", "shard-00001-of-00002.npz"]
    with np.load(out / "shards" / files[1]) as f:
        assert f["index"].tolist() == [2]  # process 1 solved only the third scene
        assert int(f["devices"]) == 2  # ... padded to two and sharded over two devices
    for got in (distributed.gather(out / "shards"), distributed.load_result(out / "all.npz")):
        np.testing.assert_array_equal(got.feasible, reference.feasible)
        np.testing.assert_array_equal(got.evaluations, reference.evaluations)
        np.testing.assert_allclose(got.length, reference.length, rtol=1e-5)
        np.testing.assert_allclose(got.path, reference.path, rtol=1e-5, atol=1e-4)
    assert reference.feasible.all()


def test_gather_refuses_incomplete_runs(tmp_path, scene_file, two_processes):
    procs, out = two_processes
    for p in procs:
        p.wait(timeout=300)
    assert all(p.returncode == 0 for p in procs)
    (tmp_path / "s").mkdir()
    src = out / "shards" / "shard-00000-of-00002.npz"
    (tmp_path / "s" / src.name).write_bytes(src.read_bytes())
    with pytest.raises(ValueError, match="missing shards"):
        distributed.gather(tmp_path / "s")
    with pytest.raises(ValueError, match="no shard"):
        distributed.gather(tmp_path / "empty")


def test_scene_file_round_trip_and_shards(scene_file):
    scenes = distributed.load_scenes(scene_file)
    again = jaxabc.stack_scenes([jaxabc.scenes.paper(i) for i in (1, 2, 3)])
    for a, b in zip(jax.tree_util.tree_leaves(scenes), jax.tree_util.tree_leaves(again),
                    strict=True):
        np.testing.assert_array_equal(a, np.asarray(b))
    assert distributed.load_scenes(scene_file, slice(1, 3)).grid.shape == (2, 20, 20)
    for total in (0, 1, 5, 100):
        for n in (1, 2, 3, 7):
            blocks = [distributed.shard_range(total, i, n) for i in range(n)]
            assert [j for b in blocks for j in b] == list(range(total))
    with pytest.raises(ValueError, match="process_index"):
        distributed.shard_range(5, 2, 2)
    with pytest.raises(ValueError, match="scenes"):
        distributed.save_scenes(scene_file.parent / "x.npz", jaxabc.scenes.paper(1))
