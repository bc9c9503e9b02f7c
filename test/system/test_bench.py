"""The benchmark runs and prints its figures (a smoke test: no timing is asserted, the machine is
shared)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_benchmark_runs():
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "model.py"),
            "--calls",
            "20",
            "--repeats",
            "1",
            "--slsqp-calls",
            "2",
            "--tip-calls",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for line in (
        "forward kinematics q = A y",
        "raw OSQP update+solve, same QP",
        "scipy SLSQP, same QP",
        "10-section catheter: 10 sections, 40 tendons",
        "targets on the default catheter",
        "constrained inverse, warm (stream of nearby goals)",
        "... OSQP every call (reuse_active_set=False)",
        "... cold: a fresh object per call (set-up + solve)",
        "constrained inverse <= 60 µs (warm)",
        "task-space inverse per tip goal, warm (nearby goals)",
        "... cold (reset: from pre-tension, far goal)",
    ):
        assert line in proc.stdout
    assert "needed the NNLS fallback" in proc.stdout
    # every independent goal converged and every tip goal of the stream (tips of taut commands) was
    # reached
    assert "64/64 independent goals converged" in proc.stdout
    reached = proc.stdout.split("reached ")[1].split(" goals")[0].split("/")
    assert reached[0] == reached[1], proc.stdout


def test_control_benchmark_runs():
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "control.py"),
            "--calls",
            "10",
            "--repeats",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for line in (
        "inverse kinematics (eq. 9), Fig. 9 goal",
        "tip feedback: controller update (incl. realize)",
        "configuration feedback: controller update",
        "commander.measurement, tip",
    ):
        assert line in proc.stdout


def test_servo_benchmark_runs():
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "servo.py"), "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert (
        "feed-forward off, y_true (baseline)" in proc.stdout
        and "feed-forward on,  y_true" in proc.stdout
    )


def test_identify_benchmark_runs():
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "benchmarks" / "identify.py"),
            "--samples",
            "100",
            "--repeats",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for line in (
        "batch FK + tip, readings leaving a tendon slack",
        "batch FK + tip, taut readings",
        "whole fit:",
    ):
        assert line in proc.stdout
