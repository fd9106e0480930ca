"""jaxabc: JAX-accelerated, vectorised Artificial Bee Colony path planning for USVs."""

from jaxabc import (
    avoidance,
    batching,
    clearance,
    colony,
    cost,
    currents,
    gridsearch,
    hindsight,
    io,
    movers,
    ocean,
    progress,
    scenes,
    smooth,
    xlaflags,
)
from jaxabc.avoidance import AvoidParams, Rollout, simulate, simulate_batch
from jaxabc.cost import CostParams, path_cost, path_length
from jaxabc.currents import travel_time
from jaxabc.movers import Movers
from jaxabc.planner import (
    Config,
    Params,
    Result,
    block_corridors,
    block_trapped,
    size_config,
    solve,
    solve_batch,
)
from jaxabc.scene import (
    Scene,
    pad_grid,
    pad_scene,
    serial_to_xy,
    stack_scenes,
    xy_to_serial,
)

__version__ = "0.1.0"


def __getattr__(name):
    # jaxabc.plot on first use: matplotlib stays out of `import jaxabc`.
    if name == "plot":
        import importlib

        return importlib.import_module("jaxabc.plot")
    raise AttributeError(f"module 'jaxabc' has no attribute {name!r}")


__all__ = [
    "AvoidParams",
    "Config",
    "CostParams",
    "Movers",
    "Params",
    "Result",
    "Rollout",
    "Scene",
    "clearance",
    "colony",
    "avoidance",
    "batching",
    "block_corridors",
    "block_trapped",
    "cost",
    "currents",
    "gridsearch",
    "hindsight",
    "io",
    "movers",
    "ocean",
    "pad_grid",
    "pad_scene",
    "path_cost",
    "plot",
    "path_length",
    "progress",
    "scenes",
    "serial_to_xy",
    "simulate",
    "simulate_batch",
    "size_config",
    "smooth",
    "solve",
    "solve_batch",
    "stack_scenes",
    "travel_time",
    "xlaflags",
    "xy_to_serial",
]
