"""Large batches: fixed-size chunks, streamed one after another, each split across devices.

:func:`map_batch` runs a vmapped, per-element-independent function (the planner's batched
solve) over a batch of any size:

* **Chunks of one compiled size.** A batch larger than ``chunk`` is cut into chunks of
  exactly ``chunk`` elements (the last one padded with copies of the batch's last element),
  so the function compiles once for all large batches and the working memory stays that of
  one chunk. Inputs are copied to the host
  once; each chunk's result is fetched to the host before the next-but-one chunk is started,
  so resident memory grows with the results, not with the intermediate arrays.
* **Few call sizes.** A batch (or a thread's share of it) smaller than ``chunk`` runs padded
  to the next call size of :func:`call_size` (1, 2, 3, 4, 6, 8, 12, 16, 24, ...: fewer than
  half as many again as asked for), so batches of nearby sizes share one compilation
  instead of compiling again for every size.
* **Devices.** Each chunk is placed on a ``Mesh`` of the local devices with
  ``NamedSharding(mesh, P("batch"))`` (chunks are padded to a multiple of the device count)
  and the function runs under ``shard_map``: every device solves its own slice of the chunk,
  with no communication between devices.
* **Host threads** (``threads``, one device only): up to ``threads`` chunks run at once, each
  from its own host thread, with chunks of at most ``ceil(B / threads)`` elements. XLA on the
  CPU runs one call of the planner's programs on about one core and runs calls from
  different threads side by side, so :func:`jaxabc.solve_batch` uses every core this way
  (on 2 cores: 1.3-1.8x the scenes per second on 256 random 20x20 scenes in four runs,
  ``benchmarks/throughput.py``; 1.5x on 16 scenes of a 256x256 city map). Those chunks are
  sliced on the device and their results stay there.
* **Progress** on request, with :func:`jaxabc.progress.bar`.

:func:`map_indexed` serves per-element programs that are loops of their own (the seed search of
:func:`jaxabc.size_config`): one element after another in each call, each host thread with
its share, the batch read in place rather than copied chunk by chunk.

Element ``b`` of the result does not depend on the chunking, the threads or the device count
beyond floating-point rounding (XLA may vectorise a different batch size differently).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxabc import progress as _progress
from jaxabc import xlaflags

# Scenes per device in one compiled call. On 2 CPU cores a batch of 256 20x20 scenes runs
# at full speed per scene while larger single calls get slower per scene; accelerators want
# larger chunks (pass ``chunk``).
CHUNK_PER_DEVICE = 256
AXIS = "batch"


def local_mesh(devices=None) -> Mesh:
    """A one-axis ``Mesh`` named ``"batch"`` over ``devices`` (default: this process's).

    Args:
      devices: ``None`` (all of ``jax.local_devices()``), a device count ``n`` (the first
        ``n`` local devices) or a sequence of devices.

    Returns:
      A :class:`jax.sharding.Mesh` with the single axis ``"batch"``.

    Examples:
      >>> from jaxabc import batching
      >>> batching.local_mesh(1).axis_names
      ('batch',)
    """
    local = jax.local_devices()
    if devices is None:
        devs = local
    elif isinstance(devices, int) and not isinstance(devices, bool):
        if not 1 <= devices <= len(local):
            raise ValueError(f"devices: expected 1..{len(local)} local devices, got {devices}")
        devs = local[:devices]
    elif isinstance(devices, (list, tuple)) and len(devices) > 0:
        devs = list(devices)
    else:
        raise TypeError(f"devices: expected None, a device count or a list of devices, got "
                        f"{devices!r}")
    return Mesh(np.asarray(devs, dtype=object), (AXIS,))


def chunk_layout(total: int, chunk: int, num_devices: int = 1) -> tuple[int, int]:
    """``(num_chunks, chunk_size)`` for ``total`` elements in chunks of ``chunk``.

    A batch that fits in one chunk is one call of its own size; a larger one runs in chunks
    of exactly ``chunk`` (the last one padded), so every large batch reuses one compilation.
    Sizes are rounded up to a multiple of ``num_devices``.

    Examples:
      >>> chunk_layout(10_000, 256)
      (40, 256)
      >>> chunk_layout(5, 256, num_devices=2)
      (1, 6)
    """
    if total < 1:
        raise ValueError(f"batch: expected at least one element, got {total}")
    if not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1:
        raise ValueError(f"chunk: expected an integer >= 1, got {chunk!r}")
    size = -(-min(total, chunk) // num_devices) * num_devices
    return -(-total // size), size


def call_size(n: int) -> int:
    """The call size that a batch (or a thread's share) of ``n < chunk`` elements is padded
    to: the smallest of 1, 2, 3, 4, 6, 8, 12, 16, 24, ... (``2^k`` and ``3 * 2^k``) that is at
    least ``n``.

    Examples:
      >>> [call_size(n) for n in (1, 2, 3, 5, 7, 9, 13, 17, 100, 129)]
      [1, 2, 3, 6, 8, 12, 16, 24, 128, 192]
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected an integer >= 1, got {n!r}")
    s = 1
    while s < n:
        if s >= 2 and 3 * s // 2 >= n:
            return 3 * s // 2
        s *= 2
    return s


def is_traced(tree) -> bool:
    """Whether any leaf of ``tree`` is a JAX tracer (the call runs under ``jit``/``vmap``)."""
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


def _split_keys(keys):
    """Raw key data as host numpy and a function that rebuilds keys from a slice of it."""
    if jax.dtypes.issubdtype(keys.dtype, jax.dtypes.prng_key):
        impl = jax.random.key_impl(keys)
        return (np.asarray(jax.random.key_data(keys)),
                lambda d: jax.random.wrap_key_data(d, impl=impl))
    return np.asarray(keys), jnp.asarray


@functools.lru_cache(maxsize=64)
def _compiled(fn: Callable, static: tuple, mesh: Mesh | None, num_shared: int = 0):
    def f(batch, keys, *shared):
        return fn(batch, keys, *shared, *static)

    if mesh is None:
        return xlaflags.jit(f)
    spec = P(AXIS)
    # Shared arguments (the planner's numbers) are replicated on every device.
    return xlaflags.jit(jax.shard_map(f, mesh=mesh, in_specs=(spec, spec) + (P(),) * num_shared,
                                      out_specs=spec, check_vma=False))


def host_threads() -> int:
    """The default ``threads`` of :func:`jaxabc.solve_batch` and
    :func:`jaxabc.simulate_batch` on the CPU: the environment variable ``JAXABC_THREADS``
    where it is set (an integer >= 1), else the CPU cores this process may run on
    (``os.sched_getaffinity`` where there is one). Set ``JAXABC_THREADS=1`` where the
    processes already share the cores (the test suite's workers do)."""
    env = os.environ.get("JAXABC_THREADS", "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"JAXABC_THREADS: expected an integer >= 1, got {env!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on every platform
        return max(1, os.cpu_count() or 1)


def default_threads(threads: int | None = None) -> int:
    """``threads`` as given (an integer >= 1), or for ``None`` the default of
    :func:`jaxabc.solve_batch` and :func:`jaxabc.simulate_batch`: :func:`host_threads` on the
    CPU backend, 1 on others.

    Examples:
      >>> from jaxabc import batching
      >>> batching.default_threads(3)
      3
    """
    if threads is None:
        return host_threads() if jax.default_backend() == "cpu" else 1
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: expected None or an integer >= 1, got {threads!r}")
    return threads


def map_batch(fn: Callable, batch, keys, *, shared: tuple = (), static: tuple = (),
              chunk: int | None = None, devices=None, progress: bool = False,
              desc: str = "solve_batch", threads: int = 1):
    """Runs ``fn(batch, keys, *shared, *static)`` over a batch of any size, chunked and sharded.

    Args:
      fn: ``fn(batch, keys, *shared, *static) -> tree``, vmapped over the leading axis and
        independent per element (element ``b`` of the output depends only on element ``b``
        of the inputs). A module-level function, so that compilations are reused between calls.
      batch: a pytree of arrays with leading axis ``B``.
      keys: ``(B,)`` PRNG keys (typed or raw ``uint32``).
      shared: pytrees of arrays passed whole to every chunk (traced, replicated across
        devices), such as the planner's :class:`jaxabc.Params`.
      static: hashable extra arguments of ``fn`` (a :class:`jaxabc.Config`, flags).
      chunk: elements per compiled call, across all devices; default
        ``CHUNK_PER_DEVICE`` per device. A smaller batch (or thread's share) runs as one call
        padded to :func:`call_size` (per device), so nearby batch sizes share a compilation.
      devices: see :func:`local_mesh`; with more than one, each chunk is split across them.
      progress: show a progress bar over the elements (needs tqdm).
      desc: the bar's label.
      threads: on one device, run up to this many chunks at once, each from its own host
        thread, with chunks of at most ``ceil(B / threads)`` elements (so that a batch of
        one chunk is split too). XLA on the CPU runs one call of the planner's programs on
        about one core, and calls from different threads side by side, so this uses the
        other cores (a share padded to :func:`call_size` may leave a thread idle). Ignored
        with more than one device or under ``jit``.

    Returns:
      ``fn``'s output tree for the whole batch, leading axis ``B``. Under an outer ``jit``
      (traced inputs) this is simply ``fn(batch, keys, *shared, *static)``, unchunked.

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> from jaxabc import batching
      >>> def f(x, k):
      ...     return x * 2 + jax.vmap(lambda kk: jax.random.uniform(kk))(k) * 0
      >>> y = batching.map_batch(f, jnp.arange(5.0), jax.random.split(jax.random.key(0), 5),
      ...                        chunk=2)
      >>> y.tolist()
      [0.0, 2.0, 4.0, 6.0, 8.0]
    """
    if not isinstance(progress, bool):
        raise TypeError(f"progress: expected True or False, got {progress!r}")
    shared = tuple(shared)
    if is_traced((batch, keys, shared)):
        return fn(batch, keys, *shared, *static)
    leaves = jax.tree_util.tree_leaves(batch)
    total = leaves[0].shape[0]
    if keys.shape[:1] != (total,):
        raise ValueError(f"keys: expected {total} keys (one per scene), got shape {keys.shape}")
    mesh = local_mesh(devices)
    nd = mesh.devices.size
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f"threads: expected an integer >= 1, got {threads!r}")
    chunk = CHUNK_PER_DEVICE * nd if chunk is None else chunk
    cap = chunk
    threads = 1 if nd > 1 else min(threads, total)
    if threads > 1:  # at least as many chunks as threads
        chunk = min(chunk, -(-total // threads)) if isinstance(chunk, int) else chunk
    n, size = chunk_layout(total, chunk, nd)
    if size < cap:  # less than a full chunk: padded to a call size shared by nearby sizes
        size = min(call_size(size // nd) * nd, -(-cap // nd) * nd)
        n = -(-total // size)
    run = _compiled(fn, tuple(static), mesh if nd > 1 else None, len(shared))
    sharding = NamedSharding(mesh, P(AXIS)) if nd > 1 else None

    def rows(i):
        """Chunk ``i``'s element indices (the last chunk padded with the last element) and
        how many of them are real."""
        idx = np.minimum(np.arange(i * size, (i + 1) * size), total - 1)
        return idx, min(size, total - i * size)

    if n == 1 and nd == 1:
        # The common case: one call on the inputs as they are, or padded to the call size on
        # the device; no host round trip.
        with _progress.bar(total, enabled=progress, desc=desc, unit="scene") as bar:
            if size == total:
                out = run(batch, keys, *shared)
            else:
                part, k = _take_rows((batch, keys), jnp.asarray(rows(0)[0]))
                out = _head(run(part, k, *shared), total)
            out = jax.block_until_ready(out)
            bar.update(total)
        return out

    if threads == 1:
        host = jax.tree_util.tree_map(np.asarray, batch)
        kdata, make_keys = _split_keys(keys)

    def launch(i):
        idx, real = rows(i)
        part = jax.tree_util.tree_map(lambda a: np.take(a, idx, axis=0), host)
        k = make_keys(np.take(kdata, idx, axis=0))
        if sharding is not None:
            part, k = jax.device_put((part, k), sharding)
        return run(part, k, *shared), real

    outs = []
    with _progress.bar(total, enabled=progress, desc=desc, unit="scene") as bar:
        if threads > 1:
            # Up to ``threads`` chunks at once, each launched and fetched by its own host
            # thread; results are taken in order.
            from concurrent.futures import ThreadPoolExecutor

            def fetch(i):
                # Sliced on the device and left there: with host (NumPy) slices the calls
                # from different threads did not overlap. One compiled gather for the whole
                # tree (one per batch shape; a gather per leaf compiled once per leaf).
                idx, real = rows(i)
                part, k = _take_rows((batch, keys), jnp.asarray(idx))
                out = jax.block_until_ready(run(part, k, *shared))
                return out, real

            with ThreadPoolExecutor(threads) as ex:
                futures = [ex.submit(fetch, i) for i in range(min(threads, n))]
                for i in range(n):
                    out, real = futures[i].result()
                    if i + threads < n:
                        futures.append(ex.submit(fetch, i + threads))
                    futures[i] = None
                    outs.append(out)
                    bar.update(real)
        else:
            pending = launch(0)
            for i in range(n):
                # Dispatch the next chunk before fetching this one, so the host-side slicing
                # and transfer overlap the computation.
                nxt = launch(i + 1) if i + 1 < n else None
                out, real = pending
                outs.append(jax.tree_util.tree_map(np.asarray, out))
                bar.update(real)
                del out
                pending = nxt
    # Trimmed and joined on the host (only the last chunk is padded): device slices and
    # concatenations would compile again for every batch size.
    return jax.tree_util.tree_map(lambda *a: _join(a, total), *outs)


def _join(parts, total: int):
    """The first ``total`` rows of ``parts`` concatenated, joined on the host (typed keys,
    which NumPy cannot hold, on the device)."""
    if jax.dtypes.issubdtype(parts[0].dtype, jax.dtypes.prng_key):
        return jnp.concatenate(parts, 0)[:total]
    return jnp.asarray(np.concatenate([np.asarray(p) for p in parts], 0)[:total])


@jax.jit
def _take_rows(tree, idx):
    """Rows ``idx`` of every leaf of ``tree`` (one compiled call for the whole tree)."""
    return jax.tree_util.tree_map(lambda a: jnp.take(a, idx, axis=0), tree)


@functools.partial(jax.jit, static_argnums=1)
def _head(tree, n: int):
    """The first ``n`` rows of every leaf of ``tree`` (one compiled call for the whole tree)."""
    return jax.tree_util.tree_map(lambda a: a[:n], tree)


@functools.lru_cache(maxsize=64)
def _compiled_indexed(fn: Callable, static: tuple, size: int):
    def f(batch, start, *shared):
        total = jax.tree_util.tree_leaves(batch)[0].shape[0]
        idx = jnp.minimum(start + jnp.arange(size), total - 1)  # the last call padded

        return jax.lax.map(lambda i: fn(batch, i, *shared, *static), idx)

    return xlaflags.jit(f)


def element(batch, i):
    """Element ``i`` of a batched pytree (``a[i]`` for every leaf; ``i`` may be traced)."""
    return jax.tree_util.tree_map(lambda a: a[i], batch)


def map_indexed(fn: Callable, batch, *, shared: tuple = (), static: tuple = (),
                threads: int = 1):
    """Runs ``fn(batch, i, *shared, *static)`` for every element ``i`` of ``batch``, one element
    after another within a compiled call (``lax.map``), from up to ``threads`` host threads at
    once.

    For per-element programs that are loops of their own (the planner's route searches run
    until their field settles, walk until the goal), on one CPU device. ``fn`` gets the whole
    batch and the index of its element, and takes what it needs (:func:`element`). Unlike
    :func:`map_batch`, no chunk of the batch is copied, and ``fn`` can read a large array in
    place: a slice of it that a loop reads is copied first. A call's share is
    ``ceil(B / threads)`` elements (the last call padded with the last element), and one
    element's working memory is live at a time in each. The planner's seed search reads the
    scenes' ``sdf`` (``(4H + 1)^2`` floats each, 4 MB at 256x256) in place this way: sizing 16
    Berlin_1_256 scenes on 2 cores took 3.9-4.5 ms per scene through :func:`map_batch`
    (chunks of 8 copied, then searched side by side) and 2.2-2.6 ms this way.

    Args:
      fn: ``fn(batch, i, *shared, *static) -> tree``, element ``i``'s result; a module-level
        function, so that compilations are reused between calls (one per batch shape).
      batch: a pytree of arrays with leading axis ``B``.
      shared: pytrees of arrays passed whole to every call (traced).
      static: hashable extra arguments of ``fn``.
      threads: host threads (calls at once), an integer >= 1.

    Returns:
      ``fn``'s results stacked along a leading axis ``B``. Under an outer ``jit`` (traced
      inputs) this is ``jax.lax.map`` over the indices.

    Examples:
      >>> import jax.numpy as jnp
      >>> from jaxabc import batching
      >>> def f(batch, i, scale):
      ...     return batching.element(batch, i).sum() * scale
      >>> batching.map_indexed(f, jnp.arange(10.0).reshape(5, 2), shared=(2.0,),
      ...                      threads=2).tolist()
      [2.0, 10.0, 18.0, 26.0, 34.0]
    """
    shared = tuple(shared)
    total = jax.tree_util.tree_leaves(batch)[0].shape[0]
    if is_traced((batch, shared)):
        return jax.lax.map(lambda i: fn(batch, i, *shared, *static), jnp.arange(total))
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise ValueError(f"threads: expected an integer >= 1, got {threads!r}")
    if total < 1:
        raise ValueError(f"batch: expected at least one element, got {total}")
    threads = min(threads, total)
    size = -(-total // threads)
    run = _compiled_indexed(fn, tuple(static), size)
    starts = range(0, total, size)
    if threads == 1:
        return run(batch, jnp.asarray(0), *shared)
    from concurrent.futures import ThreadPoolExecutor

    def call(start):
        return jax.block_until_ready(run(batch, jnp.asarray(start), *shared))

    with ThreadPoolExecutor(threads) as ex:
        outs = list(ex.map(call, starts))
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a, 0)[:total], *outs)
