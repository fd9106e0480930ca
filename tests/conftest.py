"""Shared fixtures for the jaxabc test suite."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

# The suite compiles many small programs and runs each briefly, so XLA's CPU backend compiles
# at optimisation level 0 and without its fusion emitters here (together about a third of the
# defaults' compile time; the same HLO-level optimisations, so the same results up to rounding).
# Set JAXABC_TEST_XLA_O to another level, or JAXABC_TEST_XLA_FUSION=true, to override.
# Set before jax is imported, so that this process and every child process see it.
_flags = {"xla_backend_optimization_level": os.environ.get("JAXABC_TEST_XLA_O", "0"),
          "xla_cpu_use_fusion_emitters": os.environ.get("JAXABC_TEST_XLA_FUSION", "false")}
for _name, _value in _flags.items():
    if _name not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --{_name}={_value}").strip()

import jax
import numpy as np
import pytest

import jaxabc

# One persistent compilation cache for the whole run: the pytest process, its workers and every
# subprocess it starts (notebook kernels, examples, the CLI, the two distributed processes)
# share the directory, so a program compiled by one process is loaded, not compiled, by the
# next. Set JAX_COMPILATION_CACHE_DIR yourself to choose another place ("" switches it off).
_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(tempfile.gettempdir(),
                 "jaxabc-tests-" + hashlib.sha1(str(_ROOT).encode()).hexdigest()[:10]))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
# The workers already share the cores: one host thread per solve_batch / simulate_batch
# (the tests of threads pass threads= themselves).
os.environ.setdefault("JAXABC_THREADS", "1")
if os.environ["JAX_COMPILATION_CACHE_DIR"]:
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


# Test files run whole on one worker (``--dist loadgroup`` with one group per file), so that a
# file's module fixtures and shapes compile once. Files that compile the same programs share a
# group: the avoidance and hindsight doctests use the shapes of tests/test_avoidance.py and
# tests/test_hindsight.py, and on two workers at once both would compile them.
_SHARED_GROUPS = {f: "movers-simulation" for f in (
    "jaxabc/avoidance.py", "tests/test_avoidance.py", "jaxabc/hindsight.py",
    "tests/test_hindsight.py")}


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist reads the groups
def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(_SHARED_GROUPS.get(path, path)))


def tiny_grid() -> np.ndarray:
    """8x8 map: a wall across row 4 with one gap (col 5), plus a 2x2 block near the top-left."""
    g = np.zeros((8, 8), bool)
    g[4, :] = True
    g[4, 5] = False
    g[1:3, 2:4] = True
    return g


@pytest.fixture(scope="session")
def key():
    return jax.random.key(0)


@pytest.fixture(scope="session")
def tiny_scene():
    return jaxabc.Scene.from_grid(tiny_grid(), start=(0.5, 7.5), goal=(7.5, 0.5), margin=0.1)


@pytest.fixture(scope="session")
def small_cfg():
    # One small config for all planner tests, so the jitted solve compiles once per grid shape.
    return jaxabc.Config(num_sources=12, waypoints=6, iterations=40, polish=0)
