"""Shared helpers for the benchmark scripts (timing after compilation, Markdown tables)."""

from __future__ import annotations

import os
import platform
import statistics
import time

import jax


def timed(fn, *args, repeats: int = 5):
    """Returns ``(compile_plus_first_run_s, median_run_s, output)`` of a jitted ``fn``."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return first, statistics.median(runs), out


def jit(fn, **kwargs):
    """``jax.jit`` with the planner's compiler options (jaxabc.xlaflags), so that a stage
    timed on its own compiles as it does inside ``solve_batch``."""
    import jaxabc

    return jax.jit(fn, compiler_options=jaxabc.xlaflags.compiler_options(), **kwargs)


def overrides(args) -> dict:
    """``Config`` fields given on the command line (``--sources``, ``--waypoints``,
    ``--iterations``, ``--polish`` where the script has it; None = the default)."""
    names = {"sources": "num_sources", "waypoints": "waypoints", "iterations": "iterations",
             "polish": "polish"}
    return {f: getattr(args, a) for a, f in names.items()
            if getattr(args, a, None) is not None}


def machine() -> str:
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"jax {jax.__version__} on {jax.default_backend()}")


def load_note() -> str:
    """The 1-minute load average now, for a machine line (a figure, not a claim)."""
    return f"load average {os.getloadavg()[0]:.1f} at the end"


def table(header, rows) -> str:
    """A Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)
