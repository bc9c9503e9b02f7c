"""``catheter_demo --scenario excite``: random taut tendon-space commands, the identification's
input (issue 11).

The sampler (:func:`catheter_control.identify.excitation.excitation_commands`) is checked without
ROS; the demo runs as a user runs it (``python -m catheter_control.tools.demo`` of this
interpreter) with 5 commands on the linear plant, whose "true" catheter (``--plant-params``) is
stiffer than the nominal one and whose encoders have zero errors; its bag must hold every command's
settled, held window in ``tendon_states`` and ``tip_measured``. The same check runs on the kept
test bag ``test/data/identify_bag`` (``test/data/make_identify_bag.py``).
"""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from catheter_control.model import TensionConstrainedInverse, default_weights
from catheter_control.ros.client import SETTLED_VELOCITY
from catheter_control.drive.spool import SpoolParameters
from catheter_control.identify.excitation import (
    EXCITE_DISPLACEMENTS,
    EXCITE_MAX_TENSION,
    EXCITE_MIN_TENSION,
    excitation_commands,
)

from ros_helpers import read_bag

DATA = Path(__file__).resolve().parents[1] / "data"
TOPICS = ("tendon_states", "tip_measured", "configuration_measured", "tendon_command")


# ------------------------------------------------------------------ the sampler (no ROS)
def test_excitation_commands_are_taut_within_bounds_and_reproducible(default_model):
    m = default_model
    commands = excitation_commands(m, 200, seed=3, curvature_limit=100.0, axial_strain_limit=0.2)
    assert len(commands) == 200
    y = np.array([c.displacements for c in commands])
    tau = np.array([c.tensions for c in commands])
    q = np.array([c.configuration for c in commands])
    np.testing.assert_allclose(
        tau, y @ m.tension_stiffness_matrix.T, rtol=0, atol=1e-9
    )  # C_m^-1 y (eq. 4)
    np.testing.assert_allclose(q, y @ m.forward_matrix.T, rtol=0, atol=1e-9)  # q = A y (eq. 5)
    assert tau.min() >= EXCITE_MIN_TENSION - 1e-9 and tau.max() <= EXCITE_MAX_TENSION + 1e-9
    assert (
        y.min() >= EXCITE_DISPLACEMENTS[0] - 1e-12 and y.max() <= EXCITE_DISPLACEMENTS[1] + 1e-12
    )
    assert np.abs(q[:, 0::3]).max() <= 100.0 + 1e-9 and np.abs(q[:, 2::3]).max() <= 0.2
    again = excitation_commands(m, 200, seed=3, curvature_limit=100.0, axial_strain_limit=0.2)
    np.testing.assert_array_equal(y, np.array([c.displacements for c in again]))
    other = excitation_commands(m, 200, seed=4, curvature_limit=100.0, axial_strain_limit=0.2)
    assert not np.allclose(y, np.array([c.displacements for c in other]))


def test_excitation_covers_each_sections_cone(default_model):
    """Each section's tendons share the extra tension over the whole cone: every tendon alone
    nearly pulls it
    (the share of one tendon spans ~0..1), and small and large bends both occur."""
    m = default_model
    tau = np.array([c.tensions for c in excitation_commands(m, 200, seed=0)]) - EXCITE_MIN_TENSION
    sections = np.array([t.section for t in m.parameters.tendons])
    for s in np.unique(sections):
        own = tau[:, sections == s]
        share = own[:, 0] / own.sum(axis=1)
        assert share.min() < 0.05 and share.max() > 0.95, s  # both edges of the cone
        total = own.sum(axis=1)
        assert total.min() < 0.15 * total.max(), s  # near-straight and strongly bent


def test_the_constrained_inverse_commands_the_excitation_back(default_model):
    """Sent as q = A y to ``method: constrained``, a taut command has itself as the exact answer
    (what the
    demo also checks on the running commander)."""
    inverse = TensionConstrainedInverse(default_model, default_weights(default_model))
    for c in excitation_commands(default_model, 30, seed=1):
        np.testing.assert_allclose(
            inverse.solve(c.configuration).displacements, c.displacements, rtol=0, atol=1e-7
        )


def test_bad_excitation_bounds_are_refused(default_model):
    with pytest.raises(ValueError, match="samples"):
        excitation_commands(default_model, 0)
    with pytest.raises(ValueError, match="min_tension, max_tension"):
        excitation_commands(default_model, 5, min_tension=2.0, max_tension=1.0)
    with pytest.raises(ValueError, match="min_displacement, max_displacement"):
        excitation_commands(default_model, 5, min_displacement=0.01, max_displacement=0.0)
    with pytest.raises(
        ValueError, match="min_tension: the pre-tension"
    ):  # 0.3 N alone exceeds a 1 um range
        excitation_commands(default_model, 5, min_displacement=-1e-6, max_displacement=1e-6)


# ------------------------------------------------------------------ bags
def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def check_settled_windows(
    bag: Path, commands: list[dict], names: list[str], max_tension: float
) -> None:
    """Every settled command's hold window holds tendon_states at the command (within the servo's
    droop) and at
    rest, and tip_measured frames captured in it."""
    messages = read_bag(bag)
    assert {f"/catheter/{t}" for t in TOPICS} == set(messages)
    states = messages["/catheter/tendon_states"]
    t_states = np.array([_stamp(s) for s in states])
    t_tips = np.array([_stamp(p) for p in messages["/catheter/tip_measured"]])
    spool = SpoolParameters()
    # the drive's settle tolerance as the demo computes it (margin 1.5 on the model tension + 1 N)
    # + 5 counts
    droop = spool.steady_state_error(1.5 * max_tension + 1.0) + 5 * spool.count_displacement
    settled = [c for c in commands if c["settled"] == 1]
    assert settled
    for c in settled:
        inside = np.flatnonzero((t_states >= c["hold_start"]) & (t_states <= c["hold_end"]))
        # >= 0.3 s at the drive's 250 Hz, even on a loaded machine
        assert inside.size >= 10, (c["index"], _around(t_states, c["hold_start"], c["hold_end"]))
        command = np.array([c[f"y_{n}"] for n in names])
        for k in inside:
            order = [list(states[k].name).index(n) for n in names]
            position = np.asarray(states[k].position)[order]
            assert np.abs(position - command).max() <= droop, c["index"]
        velocity = np.array([np.abs(states[k].velocity).max() for k in inside])
        # at rest: the encoder dithers by a count per servo period (~2 mm/s), the client's settle
        # test
        assert velocity.max() < SETTLED_VELOCITY, (
            c["index"],
            velocity.tolist(),
            _around(t_states, c["hold_start"], c["hold_end"]),
        )
        tips = (t_tips >= c["hold_start"]) & (t_tips <= c["hold_end"])
        assert tips.sum() >= 3, c["index"]  # the camera (30 Hz) saw the held catheter


def _around(stamps: np.ndarray, start: float, end: float) -> str:
    """Where the bag's tendon_states stand around a hold window (for a failure's message)."""
    before, after = stamps[stamps < start], stamps[stamps > end]
    inside = stamps[(stamps >= start) & (stamps <= end)]
    gaps = np.diff(stamps)
    return (
        f"window {start:.3f}..{end:.3f} ({end - start:.3f} s): {inside.size} states inside, "
        "last before "
        f"{start - before.max() if before.size else float('nan'):.3f} s earlier, first after "
        f"{after.min() - end if after.size else float('nan'):.3f} s later; {stamps.size} states "
        "in the bag from "
        f"{stamps.min():.3f} to {stamps.max():.3f}, longest gap "
        f"{gaps.max() if gaps.size else 0.0:.3f} s"
    )


@pytest.fixture(scope="module")
def excite_run(tmp_path_factory, default_model):
    tmp = tmp_path_factory.mktemp("excite")
    values = default_model.parameters.to_ros_parameters()
    values["section_bending_stiffness"] = [values["section_bending_stiffness"][0]] + [
        1.2 * k for k in values["section_bending_stiffness"][1:]
    ]
    plant = tmp / "true_catheter.yaml"
    values["tendon_zero_offsets"] = [0.5e-3, -0.5e-3, 0.3e-3, 0.0]
    plant.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"catheter": values}}}))
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 13) % 90),
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "catheter_control.tools.demo",
            "--scenario",
            "excite",
            "--samples",
            "5",
            "--seed",
            "2",
            "--hold",
            "0.4",
            "--plant-params",
            str(plant),
            "--record-topics",
            ",".join(TOPICS),
            "--output",
            str(tmp / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (run,) = list((tmp / "out").iterdir())
    return proc.stdout, run


def test_excite_prints_every_command_and_that_the_commander_sent_it_back(excite_run):
    out, run = excite_run
    rows = [line for line in out.splitlines() if re.match(r"^\s+\d+\s+-?\d+\.\d{3}\s", line)]
    assert len(rows) == 5, out[-3000:]
    match = re.search(
        r"(\d) of 5 commands settled; the commander commanded y back to (\S+) um \((ok|NOT)", out
    )
    assert match and match[3] == "ok" and float(match[2]) <= 1.0, out[-3000:]
    assert "tendon_drive only: its plant's true catheter" in out
    # the plant got the true catheter: 0.5 mm zero errors on ~2 mm moment arms bend a 64 mm section
    # by ~0.25 rad, ~10 mm at the tip (on the nominal plant this error is the vision noise, ~0.05
    # mm)
    error = re.search(
        r"nominal model \(q = A y of the encoder readings\) vs the vision tip: mean (\S+) mm", out
    )
    assert error and float(error[1]) > 2.0, out[-2000:]
    for name in ("excite.csv", "excite.png", "report.txt"):
        assert (run / name).exists(), name


def test_excite_bag_holds_settled_samples(excite_run, default_model):
    _, run = excite_run
    with open(run / "excite.csv", newline="") as f:
        commands = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    assert len(commands) == 5
    check_settled_windows(
        run / "bag", commands, list(default_model.tendon_names), EXCITE_MAX_TENSION
    )


def test_the_kept_identification_bag_holds_its_settled_samples(default_model):
    meta = json.loads((DATA / "identify_bag.json").read_text())
    size = sum(p.stat().st_size for p in (DATA / "identify_bag").rglob("*") if p.is_file())
    assert size < 2e6
    assert len(meta["commands"]) == 20 and all(c["settled"] == 1 for c in meta["commands"])
    assert meta["true_catheter"]["section_bending_stiffness"][1] == pytest.approx(1.2 * 5.3e-4)
    check_settled_windows(
        DATA / "identify_bag",
        meta["commands"],
        meta["true_catheter"]["tendon_names"],
        EXCITE_MAX_TENSION,
    )


def test_plant_parameters_reach_the_drive_only_after_the_common_file(tmp_path):
    """``--plant-params``: one more ``--params-file`` for tendon_drive, after the common one (rcl:
    the later file
    wins) and before any ``-p`` (which wins over both); no other node gets it."""
    from catheter_control.tools.launcher import NODES, Suite

    plant = tmp_path / "plant.yaml"
    plant.write_text("/**:\n  ros__parameters:\n    plant_rate: 100.0\n")
    suite = Suite(plant_params_file=plant, node_parameters={"tendon_drive": {"plant": "linear"}})
    command = suite.command("tendon_drive")
    files = [command[i + 1] for i, a in enumerate(command) if a == "--params-file"]
    assert files == [str(suite.params_file), str(plant)]
    assert command.index(str(plant)) < command.index("plant:=linear")
    for node in NODES:
        if node != "tendon_drive":
            assert str(plant) not in suite.command(node), node
    with pytest.raises(ValueError, match="plant_params_file"):
        Suite(plant_params_file=tmp_path / "missing.yaml")
