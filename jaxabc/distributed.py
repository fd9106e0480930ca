"""Many hosts: one process per host, each solving its shard of a scene file.

Scenes are independent, so hosts never need to exchange arrays while they plan: process
``i`` of ``n`` (``jax.distributed``) takes a contiguous block of the file's scenes, solves
it with :func:`jaxabc.solve_batch` on its own local devices (chunked and sharded there) and
writes ``shard-<i>-of-<n>.npz``; :func:`gather` reassembles the shards in the file's order.
Scene ``b`` always gets key ``b`` of ``jax.random.split(jax.random.key(seed), B)``, so the
gathered result does not depend on the number of hosts.

On every host, with the same arguments apart from the process id::

    python -m jaxabc.distributed --scenes scenes.npz --out results/ \\
        --coordinator HOST0:1234 --num-processes N --process-id I [--gather all.npz]

``--gather`` makes process 0 wait for every shard (a barrier through the coordinator) and
write the whole batch to one file. The scene file is a stacked batch saved by
:func:`save_scenes` (NumPy ``.npz``); every host reads it (put it on a shared file system,
or copy it to each host).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import jax
import numpy as np

from jaxabc.movers import Movers
from jaxabc.planner import Config, Result, solve_batch
from jaxabc.scene import Scene

_SHARD = "shard-{:05d}-of-{:05d}.npz"


_OPTIONAL = ("current_series", "current_times")  # Scene fields that may be None


def save_scenes(path, scenes: Scene) -> None:
    """Writes a stacked batch of scenes (leading axis ``B``) to a NumPy ``.npz`` file.

    Examples:
      >>> import tempfile, os, jaxabc
      >>> from jaxabc import distributed
      >>> batch = jaxabc.stack_scenes([jaxabc.scenes.paper(1)] * 2)
      >>> f = os.path.join(tempfile.mkdtemp(), "s.npz")
      >>> distributed.save_scenes(f, batch)
      >>> distributed.load_scenes(f).grid.shape
      (2, 20, 20)
    """
    if not isinstance(scenes, Scene) or np.ndim(scenes.grid) != 3:
        raise ValueError("scenes: expected a stacked Scene batch with grid (B, H, W); use "
                         "jaxabc.stack_scenes")
    arrays = {f: np.asarray(getattr(scenes, f)) for f in Scene._fields
              if f != "movers" and getattr(scenes, f) is not None}
    arrays.update({f"movers.{f}": np.asarray(getattr(scenes.movers, f))
                   for f in Movers._fields})
    np.savez(path, **arrays)


def load_scenes(path, index=None) -> Scene:
    """Reads a batch written by :func:`save_scenes`; ``index`` selects scenes (a slice or
    an index array) and keeps the arrays on the host."""
    plain = [x for x in Scene._fields if x != "movers"]
    with np.load(path) as f:
        missing = [k for k in [*(x for x in plain if x not in _OPTIONAL),
                               *(f"movers.{x}" for x in Movers._fields)] if k not in f]
        if missing:
            raise ValueError(f"path: {path} is not a scene file from save_scenes (missing "
                             f"{missing})")
        sel = slice(None) if index is None else index
        mv = Movers(*(f[f"movers.{x}"][sel] for x in Movers._fields))
        return Scene(**{x: f[x][sel] if x in f else None for x in plain}, movers=mv)


def shard_range(total: int, process_index: int, process_count: int) -> range:
    """The contiguous block of ``range(total)`` that process ``process_index`` solves.

    Examples:
      >>> [list(shard_range(5, i, 2)) for i in range(2)]
      [[0, 1, 2], [3, 4]]
    """
    if process_count < 1 or not 0 <= process_index < process_count:
        raise ValueError(f"process_index: expected 0 <= index < {process_count}, got "
                         f"{process_index}")
    per = -(-total // process_count)
    return range(min(total, process_index * per), min(total, (process_index + 1) * per))


def solve_shard(scene_file, out_dir, *, config: Config | None = None, seed: int = 0,
                chunk: int | None = None, progress: bool = False,
                process_index: int | None = None, process_count: int | None = None) -> Path:
    """Solves this process's block of a scene file and writes it as one shard file.

    Args:
      scene_file: a file from :func:`save_scenes`.
      out_dir: folder for ``shard-<i>-of-<n>.npz`` (created if needed).
      config: a :class:`jaxabc.Config`.
      seed: scene ``b`` is solved with key ``b`` of ``split(key(seed), B)``.
      chunk, progress: as in :func:`jaxabc.solve_batch`.
      process_index, process_count: default ``jax.process_index()`` / ``process_count()``
        (call ``jax.distributed.initialize`` first when there are several processes).

    Returns:
      The path of the shard file written.
    """
    i = jax.process_index() if process_index is None else process_index
    n = jax.process_count() if process_count is None else process_count
    with np.load(scene_file) as f:
        total = f["grid"].shape[0]
    block = shard_range(total, i, n)
    out = {"index": np.arange(block.start, block.stop), "total": np.asarray(total),
           "devices": np.asarray(len(jax.local_devices()))}
    if len(block):
        scenes = load_scenes(scene_file, slice(block.start, block.stop))
        keys = jax.random.split(jax.random.key(seed), total)[block.start:block.stop]
        res = solve_batch(scenes, keys, config, chunk=chunk, progress=progress)
        out.update({name: np.asarray(getattr(res, name)) for name in Result._fields})
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / _SHARD.format(i, n)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **out)
    os.replace(tmp, path)  # a reader never sees half a shard
    return path


def gather(out_dir) -> Result:
    """Reassembles the shard files of one run into a batched :class:`jaxabc.Result`, in
    the order of the scene file.

    Raises:
      ValueError: when shards are missing or from runs with different process counts.
    """
    files = sorted(Path(out_dir).glob("shard-*-of-*.npz"))
    if not files:
        raise ValueError(f"out_dir: no shard files in {out_dir}")
    counts = {int(p.stem.split("-of-")[1]) for p in files}
    if len(counts) != 1:
        raise ValueError(f"out_dir: shards of runs with different process counts {counts}")
    n = counts.pop()
    have = {int(p.stem.split("-")[1]) for p in files}
    if have != set(range(n)):
        raise ValueError(f"out_dir: missing shards {sorted(set(range(n)) - have)} of {n}")
    index, parts, total = [], [], None
    for p in files:
        with np.load(p) as f:
            total = int(f["total"])
            if f["index"].size:
                index.append(f["index"])
                parts.append({name: f[name] for name in Result._fields})
    index = np.concatenate(index)
    if not np.array_equal(np.sort(index), np.arange(total)):
        raise ValueError(f"out_dir: shards cover {index.size} of {total} scenes")
    order = np.argsort(index)
    return Result(**{name: np.concatenate([q[name] for q in parts])[order]
                     for name in Result._fields})


def save_result(path, result: Result) -> None:
    """Writes a (batched) :class:`jaxabc.Result` to ``.npz``; :func:`load_result` reads it."""
    np.savez(path, **{name: np.asarray(getattr(result, name)) for name in Result._fields})


def load_result(path) -> Result:
    """Reads a file written by :func:`save_result`."""
    with np.load(path) as f:
        return Result(**{name: f[name] for name in Result._fields})


def main(argv=None) -> int:
    """``python -m jaxabc.distributed``: solve this host's shard (see the module docs)."""
    ap = argparse.ArgumentParser(prog="python -m jaxabc.distributed",
                                 description="Solve this process's shard of a scene file.")
    ap.add_argument("--scenes", required=True, help="scene file from save_scenes (.npz)")
    ap.add_argument("--out", required=True, help="folder for the shard files")
    ap.add_argument("--coordinator", default=None,
                    help="HOST:PORT of process 0 (omit for one process)")
    ap.add_argument("--num-processes", type=int, default=1)
    ap.add_argument("--process-id", type=int, default=0)
    ap.add_argument("--config", default="{}", help="Config fields as JSON")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=None)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--gather", default=None,
                    help="process 0 waits for all shards and writes them to this .npz")
    args = ap.parse_args(argv)
    try:
        config = Config(**json.loads(args.config))
    except (TypeError, ValueError) as e:
        print(f"error: --config: {e}", file=sys.stderr)
        return 2
    several = args.num_processes > 1
    if several:
        if args.coordinator is None:
            print("error: --coordinator is required with --num-processes > 1", file=sys.stderr)
            return 2
        jax.distributed.initialize(coordinator_address=args.coordinator,
                                   num_processes=args.num_processes,
                                   process_id=args.process_id)
    try:
        solve_shard(args.scenes, args.out, config=config, seed=args.seed, chunk=args.chunk,
                    progress=args.progress)
        if args.gather:
            if several:
                from jax.experimental import multihost_utils

                multihost_utils.sync_global_devices("jaxabc.distributed: shards written")
            if jax.process_index() == 0:
                save_result(args.gather, gather(args.out))
    finally:
        if several:
            jax.distributed.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
