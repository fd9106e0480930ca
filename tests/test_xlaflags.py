"""The planner's XLA compiler options on the CPU (jaxabc.xlaflags)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxabc import xlaflags


def _options(monkeypatch, **env):
    for name in ("JAXABC_XLA_DEFAULTS", "XLA_FLAGS"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    return xlaflags.compiler_options.__wrapped__()  # decided afresh, not the process's cache


def test_options_on_the_cpu_unless_switched_off_or_set_by_the_user(monkeypatch):
    assert jax.default_backend() == "cpu"
    opts = _options(monkeypatch)
    assert opts == xlaflags.CPU_DEFAULTS and opts is not xlaflags.CPU_DEFAULTS
    # XLA knows them: a program compiles with them and computes what it does without.
    x = jnp.linspace(0.0, 1.0, 17)
    with_opts = jax.jit(lambda a: jnp.cumsum(jnp.sin(a)) * 2, compiler_options=opts)(x)
    np.testing.assert_allclose(with_opts, np.cumsum(np.sin(np.asarray(x))) * 2, rtol=1e-6)
    assert _options(monkeypatch, JAXABC_XLA_DEFAULTS="0") == {}
    assert _options(monkeypatch, JAXABC_XLA_DEFAULTS=" 1 ") == xlaflags.CPU_DEFAULTS
    assert _options(monkeypatch, XLA_FLAGS="--xla_cpu_use_fusion_emitters=true") == {}
    assert _options(monkeypatch, XLA_FLAGS="--xla_backend_optimization_level=0") \
        == xlaflags.CPU_DEFAULTS


def test_decided_alike_while_tracing(monkeypatch):
    # First called inside the user's jit (jax.jit(jax.vmap(jaxabc.solve)), say): the probe
    # compiles ahead of time and is not staged into that trace.
    seen = []

    @jax.jit
    def f(x):
        seen.append(_options(monkeypatch))
        return x + 1

    f(jnp.ones(2))
    assert seen == [xlaflags.CPU_DEFAULTS]


def test_an_option_unknown_to_xla_is_left_out(monkeypatch):
    monkeypatch.setattr(xlaflags, "CPU_DEFAULTS", {"xla_cpu_no_such_option_here": False})
    assert _options(monkeypatch) == {}
