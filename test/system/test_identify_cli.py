"""``catheter_identify`` run as a user runs it (``python -m``; issue 11 §2–§3), on a generated
tracker log.

The log has the shape of the issue's real data: a 64 mm single-section,
four-cable robot, 1000 samples, positions in mm in the tracker's own frame
with z along the undeformed axis. The "real" robot differs from its nominal
parameter file by zero offsets (up to 1 mm) and a 3 mm sensor offset at the tip.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from catheter_control.identify import Registration
from catheter_control.identify.synthetic import four_cable_robot, synthetic_samples, tracker_csv
from catheter_control.model import load_parameters

pytestmark = pytest.mark.system

NOISE = 2e-4
#: the tracker's frame: catheter_base's y (the undeformed axis) is its z, the base 10 cm from its
#: origin
REGISTRATION = Registration(np.array([0.05, -0.02, 0.1]), np.array([np.pi / 2, 0.0, 0.0]))


@pytest.fixture(scope="module")
def tracker_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("identify")
    nominal = four_cable_robot()
    true = dataclasses.replace(
        nominal, tendon_zero_offsets=np.array([0.8e-3, -0.5e-3, 1e-3, -0.3e-3]), tip_offset=0.003
    )
    samples = synthetic_samples(
        true, REGISTRATION, 1000, 1, NOISE, np.random.default_rng(3), tension_range=(0.2, 2.0)
    )
    assert np.allclose(REGISTRATION.rotation @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    start = folder / "start.yaml"
    start.write_text(
        yaml.safe_dump({"/**": {"ros__parameters": {"catheter": nominal.to_ros_parameters()}}})
    )
    log = folder / "log.csv"
    log.write_text(tracker_csv(samples, nominal.tendon_names))
    return folder, start, log, true


def run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run(
        [sys.executable, "-m", "catheter_control.tools.identify_cli", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )


def test_csv_end_to_end_writes_a_loadable_file_and_reports_json(tracker_log):
    folder, start, log, true = tracker_log
    out = folder / "fitted.yaml"
    began = time.perf_counter()
    proc = run(
        "--csv",
        str(log),
        "--units",
        "mm",
        "--params",
        str(start),
        "--out",
        str(out),
        "--fit",
        "basic",
        "--json",
        "--plot",
        str(folder / "fit.png"),
    )
    wall = time.perf_counter() - began
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    print(
        f"catheter_identify on 1000 samples: {wall:.1f} s wall, fit {report['seconds']:.1f} s"
    )  # the issue: < 60 s
    fitted = load_parameters(out)  # what the nodes and catheter_model read
    assert fitted.tendon_names == true.tendon_names
    # Only the differences of opposite cables' zero offsets bend this symmetric robot: they are
    # determined. The common mode only strains it axially, which the tip offset and the
    # registration along the axis nearly mimic (on this log the fit puts the tip offset at 4.1 mm
    # against the true 3 mm, at a lower cost than the truth's): no claim on those here, only on
    # what the fitted model predicts. The bound is the fit's own: the standard error of each
    # difference from the reported standard errors and correlations (var(a - b) = se_a^2 + se_b^2 -
    # 2 rho se_a se_b, ~0.1 mm on this log), 4 of them (a normal estimate is beyond with
    # probability 6e-5) -- not a margin read off one machine's answer (issue 16 §0).
    d = fitted.tendon_zero_offsets - true.tendon_zero_offsets
    names = report["correlations"]["names"]
    se = np.array([report["standard_errors"][n] for n in names])
    covariance = np.asarray(report["correlations"]["matrix"]) * np.outer(se, se)
    for a, b in ((0, 2), (1, 3)):
        v = np.zeros(len(names))
        (
            v[names.index(f"tendon_zero_offsets[cable_{a}]")],
            v[names.index(f"tendon_zero_offsets[cable_{b}]")],
        ) = 1, -1
        se_difference = float(np.sqrt(v @ covariance @ v))
        assert 0 < se_difference < 5e-4 and abs(d[a] - d[b]) < 4 * se_difference, (
            a,
            b,
            d,
            se_difference,
        )
    registration = yaml.safe_load((folder / "fitted_registration.yaml").read_text())[
        "registration"
    ]
    assert registration["parent_frame"] == "tracker" and len(registration["quaternion_xyzw"]) == 4
    assert set(report) >= {"fitted", "standard_errors", "fixed", "errors", "registration"}
    assert set(report["fitted"]) == set(report["standard_errors"])
    test_error = report["errors"]["after"]["test"]
    assert set(test_error) >= {"mean", "median", "p95", "max"}
    # 3-D noise of 0.2 mm per axis: median error norm 1.54 sigma = 0.31 mm; the fitted model within
    # 1.5 x that
    assert test_error["median"] < 1.5 * 1.54 * NOISE
    assert report["errors"]["before"]["test"]["median"] > 5 * test_error["median"]
    assert (folder / "fit.png").stat().st_size > 10_000


def test_table_in_mm_and_percent_of_length(tracker_log):
    folder, start, log, _ = tracker_log
    proc = run(
        "--csv",
        str(log),
        "--units",
        "mm",
        "--params",
        str(start),
        "--out",
        str(folder / "t.yaml"),
        "--fit",
        "zero_offsets,tip_offset",
        "--registration",
        str(_registration_file(folder)),
    )
    assert proc.returncode == 0, proc.stderr
    assert "tip error [mm] (% of the articulated length 64.0 mm)" in proc.stdout
    assert "before test" in proc.stdout and "after train" in proc.stdout
    assert "registration.position" not in proc.stdout  # given, so not fitted


def _registration_file(folder):
    path = folder / "known_registration.yaml"
    path.write_text(yaml.safe_dump(REGISTRATION.to_dict()))
    return path


@pytest.mark.parametrize(
    "extra, message",
    [
        ((), "give either a bag directory"),
        (("--csv", "{log}", "{folder}"), "not both"),
        (("--csv", "{folder}/absent.csv"), "cannot read the CSV file"),
        (("--csv", "{log}", "--fit", "Kb,stiff"), "unknown parameter group 'stiff'"),
        (("{folder}",), "not a rosbag2 bag directory"),
    ],
)
def test_bad_input_exits_2_naming_what_is_wrong(tracker_log, extra, message):
    folder, start, log, _ = tracker_log
    args = [a.format(log=log, folder=folder) for a in extra]
    proc = run(*args, "--units", "mm", "--params", str(start), "--out", str(folder / "bad.yaml"))
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and proc.stderr.startswith("catheter_identify: error:")


def test_wrong_columns_exit_2(tracker_log):
    folder, start, log, _ = tracker_log
    bad = folder / "bad.csv"
    bad.write_text(log.read_text().replace("cable_3", "cable_x", 1))
    proc = run("--csv", str(bad), "--params", str(start), "--out", str(folder / "bad.yaml"))
    assert proc.returncode == 2 and "missing column 'cable_3'" in proc.stderr
