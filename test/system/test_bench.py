"""The benchmark runs and prints its figures (a smoke test: no timing is asserted, the machine is shared)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_benchmark_runs():
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "model.py"), "--calls", "20", "--repeats", "1",
         "--slsqp-calls", "2"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for line in ("forward kinematics q = A y", "raw OSQP update+solve, same QP", "scipy SLSQP, same QP",
                 "10-section catheter: 10 sections, 40 tendons", "targets on the default catheter"):
        assert line in proc.stdout
    assert "needed the NNLS fallback" in proc.stdout
