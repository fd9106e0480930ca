"""XLA compiler options for the planner's programs on the CPU.

The planner's programs are loops of many small array operations. On the CPU, XLA's newer
fusion emitters compile them more slowly and, on large maps, run them slower than its older code
path. Measured by ``benchmarks/xla_flags.py`` (table in ``docs/benchmarks.md``; 2 cores, jax
0.10.2): compile 14-17 % faster; a batch of 16 Berlin_1_256 scenes 16 % faster; a batch of 256
random 20x20 scenes the same. So :func:`jaxabc.solve`, :func:`jaxabc.solve_batch` and
:func:`jaxabc.size_config` compile with the options of :func:`compiler_options`
(``jax.jit(..., compiler_options=...)``): per program, so nothing else in the process changes.
The rollouts (:func:`jaxabc.simulate_batch`) gained nothing measurable with them (3 % more CPU
time) and keep XLA's defaults. Results are the same up to floating-point rounding (the
benchmark's mean lengths agree to the last printed digit).

No option is set when:

* the environment variable ``JAXABC_XLA_DEFAULTS`` is ``0``, or
* ``XLA_FLAGS`` names the option (your setting wins), or
* the default backend is not the CPU, or
* the installed XLA does not know the option (it is tried once on a tiny program).

Under your own ``jax.jit`` of ``solve`` (for example ``jax.jit(jax.vmap(jaxabc.solve))``) your
jit's options apply (a jit inside another cannot have options of its own, so :func:`jit` then
falls back to a plain one); pass ``compiler_options=jaxabc.xlaflags.compiler_options()`` to it
for the same effect.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp

__all__ = ["CPU_DEFAULTS", "compiler_options", "jit"]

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
    try:  # compiled ahead of time from a shape, so that this also works while tracing
        jax.jit(lambda x: x + 1, compiler_options=opts).lower(
            jax.ShapeDtypeStruct((), jnp.float32)).compile()
    except Exception:  # an XLA that does not know an option: keep its defaults
        return {}
    return dict(opts)


def jit(fun, **kwargs):
    """``jax.jit(fun, compiler_options=compiler_options(), **kwargs)``, which falls back to
    ``jax.jit(fun, **kwargs)`` where it is called inside another ``jax.jit`` (JAX takes
    compiler options at the top level only; the outer jit's options then apply).

    Examples:
      >>> import jax, jax.numpy as jnp
      >>> f = jit(lambda x: x + 1)
      >>> float(f(1.0)), float(jax.jit(lambda x: f(x) * 2)(1.0))
      (2.0, 4.0)
    """
    opts = compiler_options()
    plain = jax.jit(fun, **kwargs)
    if not opts:
        return plain
    with_opts = jax.jit(fun, compiler_options=opts, **kwargs)

    @functools.wraps(fun)
    def call(*args, **kw):
        try:
            return with_opts(*args, **kw)
        except ValueError as e:
            if "top-level" not in str(e) or "compiler_options" not in str(e):
                raise
            return plain(*args, **kw)

    return call
