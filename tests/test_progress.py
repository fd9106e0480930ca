"""jaxabc.progress: a silent stand-in, or a tqdm bar that counts what the loop reports."""

import io

import pytest

from jaxabc import progress


def test_silent_bar_accepts_the_interface():
    with progress.bar(5, enabled=False, desc="x") as p:
        p.update(2)
        p.set_postfix_str("ok")


def test_enabled_bar_counts_updates(monkeypatch):
    tqdm = pytest.importorskip("tqdm")
    del tqdm
    with progress.bar(4, enabled=True, desc="scenes", unit="scene") as p:
        p.fp = io.StringIO()
        p.update(3)
        p.update(1)
        assert p.n == 4 and p.total == 4


def test_enabled_must_be_a_bool():
    with pytest.raises(TypeError, match="progress"):
        progress.bar(3, enabled="yes")
