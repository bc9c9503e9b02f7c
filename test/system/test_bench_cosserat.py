"""The Cosserat benchmark runs and prints its figures (a smoke test: no timing is asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_benchmark_runs():
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "cosserat.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for text in (
        "== solve times",
        "linear FK q = A y",
        "== tip error of the linear inverse",
        "== targets",
    ):
        assert text in proc.stdout
    assert "no conv." not in proc.stdout and "did not converge" not in proc.stdout
