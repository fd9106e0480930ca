"""The README's example script runs and does what it says."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quickstart_runs_and_saves_png(tmp_path):
    out = tmp_path / "q.png"
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "quickstart.py"), "--out",
                           str(out)], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "feasible     : True" in proc.stdout
    length = float(proc.stdout.split("length       :")[1].split()[0])
    # Environment 1 is 20x20 from corner to corner: at least the straight line (26.87 cells).
    assert 19 * 2 ** 0.5 <= length < 19 * 2 ** 0.5 * 1.1
    assert out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
