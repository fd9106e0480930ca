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


def test_jit_falls_back_to_a_plain_jit_inside_another(monkeypatch):
    # The suite's XLA_FLAGS name the option, so compiler_options() is {} here: force it.
    monkeypatch.setattr(xlaflags, "compiler_options", lambda: dict(xlaflags.CPU_DEFAULTS))
    f = xlaflags.jit(lambda x, n: jnp.cumsum(x) * n, static_argnums=1)
    x = jnp.arange(5.0)
    np.testing.assert_allclose(f(x, 2), np.cumsum(np.arange(5.0)) * 2)
    # Nested in the caller's jit, JAX refuses compiler options of the inner jit; f then
    # traces as a plain jit (without the fallback this raises ValueError).
    np.testing.assert_allclose(jax.jit(lambda a: f(a, 3) + 1)(x), np.cumsum(np.arange(5.0)) * 3 + 1)
    with_opts = jax.jit(lambda a: a * 2, compiler_options=dict(xlaflags.CPU_DEFAULTS))
    try:  # the JAX behaviour that makes the fallback necessary (if it ever changes, fine)
        jax.jit(lambda a: with_opts(a))(x)
    except ValueError as e:
        assert "compiler_options" in str(e)
