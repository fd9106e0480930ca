"""Shared fixtures for the jaxabc test suite."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxabc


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
