"""XLA compiler options for the planner's programs on the CPU.

The planner's programs are loops of many small array operations. On the CPU, XLA's newer
fusion emitters compile them more slowly and run them slower than its older code path (measured
by ``benchmarks/xla_flags.py``; see ``docs/benchmarks.md``: on 2 cores, a batch of 256 random
20x20 scenes takes less CPU time and a batch of 256x256 city-map scenes much less). So
:func:`jaxabc.solve`, :func:`jaxabc.solve_batch` and :func:`jaxabc.size_config` compile with the
options of :func:`compiler_options` (``jax.jit(..., compiler_options=...)``): per program, so
nothing else in the process changes. The rollouts (:func:`jaxabc.simulate_batch`) ran slower
with them and keep XLA's defaults. Results are the same up to floating-point rounding.

No option is set when:

* the environment variable ``JAXABC_XLA_DEFAULTS`` is ``0``, or
* ``XLA_FLAGS`` names the option (your setting wins), or
* the default backend is not the CPU, or
* the installed XLA does not know the option (it is tried once on a tiny program).

Under your own ``jax.jit`` of ``solve`` (for example ``jax.jit(jax.vmap(jaxabc.solve))``) your
jit's options apply; pass ``compiler_options=jaxabc.xlaflags.compiler_options()`` to it for
the same effect.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp

__all__ = ["CPU_DEFAULTS", "compiler_options"]

# option -> value, for the CPU backend.
CPU_DEFAULTS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def compiler_options() -> dict:
    """The options the planner's programs compile with (``{}`` where the rules above say so).

    Decided once per process, at the first call.

    Examples:
      >>> import jaxabc
      >>> jaxabc.xlaflags.compiler_options() in ({}, {"xla_cpu_use_fusion_emitters": False})
      True
    """
    if os.environ.get("JAXABC_XLA_DEFAULTS", "1").strip() == "0":
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    opts = {k: v for k, v in CPU_DEFAULTS.items() if k not in flags}
    if not opts or jax.default_backend() != "cpu":
        return {}
    try:
        jax.block_until_ready(jax.jit(lambda x: x + 1, compiler_options=opts)(jnp.zeros(())))
    except Exception:  # an XLA that does not know an option: keep its defaults
        return {}
    return dict(opts)
