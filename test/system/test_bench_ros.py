"""The node-suite benchmark runs and prints its sections (smoke test: no timing asserted, the
machine is shared)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_node_suite_benchmark_runs():
    env = dict(os.environ)
    # Every process the benchmark starts inherits these (docs/architecture.md §6).
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 90)
    proc = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "ros.py"), "--quick"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    for line in (
        f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST",
        "== goal -> tendon_command latency across processes",
        "bare rclpy echo (2 processes)",
        "configuration_command (command_rate 100 Hz)",
        "p99 ratio configuration_command / bare echo",
        "== tendon_states -> slack: sustained rate",
        "highest sustained rate",
        "== where the time goes",
        "== simulated drive: real-time factor at 1 kHz, 4 tendons",
        "tensions alone: SlackSolver.solve",
        "== targets ==",
        "slack_estimator sustains 1 kHz tendon_states",
    ):
        assert line in out, f"missing {line!r} in:\n{out}"
    # One row per rate of --quick for the node and for its baseline.
    rate_rows = re.findall(
        r"^  (slack_estimator|bare rclpy echo) +(\d+) +\d+ +[\d.]+ %", out, re.MULTILINE
    )
    assert set(rate_rows) == {
        (name, rate) for name in ("slack_estimator", "bare rclpy echo") for rate in ("250", "1000")
    }
    # Every target has a verdict.
    targets = out.split("== targets ==", 1)[1].splitlines()
    assert sum(("met" in t or "MISS" in t) for t in targets) == 3
