"""The example notebooks run from top to bottom (nbclient), so that they cannot rot.

The kernels share the run's persistent compilation cache (tests/conftest.py), so a solve that one
notebook or test compiled is not compiled again by the next (they use the same small config and
20x20 maps).
"""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ("quickstart", "batch_sweeps", "gradient_refinement")


@pytest.fixture(scope="module")
def kernel_env():
    return {"PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs(name, kernel_env, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    for k, v in kernel_env.items():
        monkeypatch.setenv(k, v)
    path = ROOT / "examples" / f"{name}.ipynb"
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "examples")}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    # Every code cell ran (an exception stops the notebook with CellExecutionError above).
    assert all(c.get("execution_count") for c in nb.cells if c.cell_type == "code")
