"""The clustering demo in the README runs and writes its figure."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_demo_runs_and_saves_the_figure(tmp_path):
    out = tmp_path / "balls.png"
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "demo.py"), "--out", str(out)],
                         capture_output=True, text=True, timeout=300, check=True)
    assert "moons" in run.stdout and "blobs" in run.stdout
    assert out.stat().st_size > 10_000
