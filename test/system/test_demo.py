"""``catheter_demo --feedback``: the closed-loop columns and the circle, run as a user runs the
demo.

It runs as ``python -m catheter_control.tools.demo`` of this interpreter (the console scripts of an
installed environment may be older than the tree under test), on the linear plant with ``--quick``
(short holds): a check that every closed-loop figure is measured and printed, not of the issue's
performance targets, which are set for the Cosserat plant and are printed by the demo itself, met
or not.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys

import pytest

#: A row of a closed-loop table: case, loop, vision and true tip error [mm], settle times, tensions
#: [N].
CLOSED_ROW = re.compile(
    r"^  (fig8|fig9|roll [+-]\d+)\s+(open|closed)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)(.*)$"
)
#: A row of the circle table: mode, RMS and max vision, RMS and max true [mm], max and min tension
#: [N].
CIRCLE_ROW = re.compile(
    r"^  (none|configuration|tip)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(.*)$"
)


@pytest.fixture(scope="module")
def quick_tip_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 7) % 90),
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "catheter_control.tools.demo",
            "--feedback",
            "tip",
            "--quick",
            "--output",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=400,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (run,) = list(out.iterdir())
    return proc.stdout, run


def test_figures_gain_open_and_closed_loop_rows_with_finite_errors(quick_tip_run):
    out, _ = quick_tip_run
    assert out.count("closed loop: feedback 'tip' switched on live") == 3  # Figs. 8, 9, 10
    rows = {}
    for line in out.splitlines():
        match = CLOSED_ROW.match(line)
        if match:
            rows[(match[1], match[2])] = match
    assert {
        ("fig8", "open"),
        ("fig8", "closed"),
        ("fig9", "open"),
        ("fig9", "closed"),
        ("roll +0", "open"),
        ("roll +0", "closed"),
    } <= set(rows)
    for (case, loop), match in rows.items():
        vision, true = float(match[3]), float(match[4])  # "n/a" (no sample) fails here
        assert math.isfinite(vision) and math.isfinite(true) and vision >= 0 and true >= 0, (
            case,
            loop,
        )
        if loop == "open":
            configuration, max_tension, min_tension = (float(v) for v in match[7].split()[:3])
            assert (
                0.0 < max_tension <= 20.0 and min_tension <= max_tension
            ), case  # within the commander's bounds
            assert (
                math.isfinite(configuration) and configuration >= 0
            ), case  # the vision-measured config error
        # a settle time, or "never" within the quick hold: never "n/a" (no sample after the switch)
        else:
            assert match[5] != "n/a" and match[6] != "n/a", case
            assert math.isfinite(
                float(match[7].split()[0])
            ), case  # the closed loop's configuration error
    # Fig. 9's open-loop error is ~2 mm on the linear plant (the model's axial strain); a loop that
    # does not reduce it at all within 1.5 s on the model's own plant is broken (wrong sign, never
    # applied)
    assert float(rows[("fig9", "closed")][3]) < float(rows[("fig9", "open")][3])


def test_circle_runs_three_modes_and_plots_the_tip_error(quick_tip_run):
    out, run = quick_tip_run
    assert "== circle: 10 mm around the Fig. 8 goal's tip" in out
    assert "every point reachable" in out  # the circle is inside the taut workspace of the model
    section = out.split("== circle:")[1].split("== targets")[0]
    modes = {}
    for line in section.splitlines():
        match = CIRCLE_ROW.match(line)
        if match:
            modes[match[1]] = [float(v) for v in match.groups()[1:7]]
    assert set(modes) == {"none", "configuration", "tip"}
    for mode, (rms_v, max_v, rms_t, max_t, max_n, min_n) in modes.items():
        assert all(math.isfinite(v) for v in (rms_v, max_v, rms_t, max_t, max_n, min_n)), mode
        assert (
            0.0 <= rms_v <= max_v and 0.0 <= rms_t <= max_t
        ), mode  # an RMS never exceeds its maximum
    for name in ("circle.png", "fig8.png", "fig9.png", "fig10.png", "report.txt"):
        assert (run / name).exists(), name


def test_targets_are_printed_beside_the_measurements_marked_met_or_not(quick_tip_run):
    out, run = quick_tip_run
    targets = out.split("== targets")[1].split("== recorded ==")[0]
    assert "LINEAR plant, not the targets' plant" in targets
    lines = [
        line
        for line in targets.splitlines()[1:]
        if line.startswith("  ") and not line.startswith("    (")
    ]
    assert len(lines) >= 8  # Figs. 8, 9 (error, settle), circle (2 modes), tension, slack
    assert all(line.rstrip().endswith(("met", "NOT met")) for line in lines), lines
    for topic in (
        "/catheter/tip_measured",
        "/catheter/tracking_error",
        "/catheter/tip_goal",
        "/catheter/configuration_reference",
    ):
        assert topic in out  # in the bag summary: recorded
    assert (run / "report.txt").read_text().count("== targets") == 1
