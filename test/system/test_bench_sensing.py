"""The shape-fit benchmark runs and prints its figures (a smoke test: no timing is asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_benchmark_runs():
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "sensing.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for text in (
        "== straight",
        "== fig8",
        "== fig9",
        "== random",
        "naive",
        "== time, 3000-point cloud",
        "failed fits: 0",
    ):
        assert text in proc.stdout
