"""The benchmark scripts cannot rot: every library name they use exists and is public (and no
library module uses a private name of another), and the throughput script (the one that takes
the colony apart) runs end to end at tiny sizes."""

from __future__ import annotations

import ast
import importlib
import sys
from pathlib import Path

import pytest

import jaxabc

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p for p in BENCH.glob("*.py") if not p.name.startswith("_"))


def _library_names(tree):
    """``{local name: jaxabc object}`` bound by the script's jaxabc imports."""
    names = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "jaxabc":
                    names[(a.asname or a.name).split(".")[0]] = jaxabc
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxabc"):
            mod = importlib.import_module(node.module)
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    raise AssertionError(f"imports the private name {node.module}.{a.name}")
                names[a.asname or a.name] = getattr(mod, a.name)
    return names


# The public methods of named tuples (Scene, Result, ...) start with an underscore.
_NAMEDTUPLE = {"_fields", "_replace", "_asdict", "_make", "_field_defaults"}


def _chain(node):
    """``a.b.c`` -> (``a``, [``b``, ``c``]) for a pure attribute chain, else None."""
    attrs = []
    while isinstance(node, ast.Attribute):
        attrs.append(node.attr)
        node = node.value
    return (node.id, attrs[::-1]) if isinstance(node, ast.Name) else None


def _problems(source):
    tree = ast.parse(source)
    names = _library_names(tree)
    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or isinstance(getattr(node, "parent", None),
                                                             ast.Attribute):
            continue
        ch = _chain(node)
        if ch is None or ch[0] not in names:
            continue
        obj = names[ch[0]]
        for attr in ch[1]:
            if attr.startswith("_") and not attr.startswith("__") and attr not in _NAMEDTUPLE:
                bad.append(f"line {node.lineno}: private {'.'.join([ch[0], *ch[1]])}")
                break
            if not hasattr(obj, attr):
                bad.append(f"line {node.lineno}: {'.'.join([ch[0], *ch[1]])} does not exist")
                break
            obj = getattr(obj, attr)
            if not isinstance(obj, type) and type(obj).__name__ != "module":
                break  # an instance or function: what follows is not the library's namespace
    return bad


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_uses_only_public_names_that_exist(script):
    assert not _problems(script.read_text())


LIBRARY = sorted((Path(jaxabc.__file__).parent).glob("*.py"))


@pytest.mark.parametrize("module", LIBRARY, ids=lambda p: p.name)
def test_library_modules_use_no_private_name_of_another_module(module):
    assert not _problems(module.read_text())


def test_name_check_finds_private_and_missing_names():
    src = ("import jaxabc\nfrom jaxabc import planner as pl\n"
           "x = pl._certify_points\ny = jaxabc.colony.no_such_name\nz = jaxabc.Config().a")
    got = _problems(src)
    assert len(got) == 2 and "private pl._certify_points" in got[0] and "does not exist" in got[1]


def _run(monkeypatch, capsys, name, argv):
    monkeypatch.syspath_prepend(str(BENCH))
    monkeypatch.setattr(sys, "argv", [name, *argv])
    mod = importlib.import_module(name.removesuffix(".py"))
    mod.main()
    return capsys.readouterr().out


# One iteration: the "fixed part" solve (iterations=1) is then the full solve, one compile.
TINY = ["--sources", "2", "--waypoints", "1", "--iterations", "1"]


def test_throughput_runs_at_tiny_sizes(monkeypatch, capsys):
    out = _run(monkeypatch, capsys, "throughput.py", ["--batch", "1", "--repeats", "1", *TINY,
                                                      "--polish", "0", "--large", "0",
                                                      "--no-previous"])
    assert "naive: full path re-evaluation per move" in out and "x incremental" in out
