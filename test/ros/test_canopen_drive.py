"""tendon_drive on the CANopen backend with simulated CiA 402 slaves, in-process: the Fig. 8 goal
end to end."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from catheter_control.model import InverseKinematics, SlackSolver
from catheter_control.nodes.slack_estimator import SlackEstimator
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.interface import SENSOR_QOS

from ros_helpers import DriveProbe


def canopen_drive(harness, channel: str, *extra):
    return harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("backend", value="canopen"),
                Parameter("canopen.interface", value="virtual"),
                Parameter("canopen.channel", value=channel),
                Parameter("canopen.simulate_slaves", value=True),
                *extra,
            ],
        )
    )


def test_fig8_goal_reaches_the_tendons_and_the_slack_estimate_as_with_sim(
    harness, default_model, fig8_goal
):
    # the drive last: it is active from here on, and its loop watchdog counts the other nodes'
    # construction (a while on a loaded machine) as a stalled loop
    harness.add(SlackEstimator(context=harness.context))
    probe = DriveProbe(harness)
    # (its loop shares this executor with the slack estimator, never so in the suite: loop_timeout
    # is not tested here)
    node = canopen_drive(harness, "ros_test_canopen_fig8", Parameter("loop_timeout", value=5.0))
    slack = []
    probe.node.create_subscription(JointState, "slack", slack.append, SENSOR_QOS)
    target = InverseKinematics(default_model).solve(fig8_goal).displacements
    assert probe.connected()
    assert harness.spin_until(lambda: node.supervisor.mode.name == "ENABLED")
    plant = node.backend.simulated.plant
    # the PD servo's droop r^2 T / kp at the largest tension, plus 1.5 counts (sim/spool.py)
    tension = float(plant.catheter.state(target).tensions.max())
    tolerance = (
        float(plant.spool_parameters.steady_state_error(tension))
        + 1.5 * node.backend.scaling.metres_per_count
    )
    for _ in range(
        6
    ):  # keep the command watchdog fed while the set-points slew at max_setpoint_speed
        probe.send(target)
        harness.spin_for(0.2)
    assert probe.settle(target, tolerance), np.array(probe.states[-1].position) - target
    reached = np.array(probe.states[-1].position)
    count = len(slack)
    assert harness.spin_until(lambda: len(slack) > count + 2)
    expected = SlackSolver(default_model).solve(reached)
    assert np.array(slack[-1].position) == pytest.approx(expected.slack, abs=2 * tolerance)
    # as with sim (test_nodes_drive.py): tendon 2 carries no load at the Fig. 8 goal
    assert (
        SlackSolver(default_model).solve(target).slack[2] > 0
        and np.array(slack[-1].position)[2] > 0
    )
    values = dict(node.status.values)
    assert values["fault"] == "none"
    status = node.backend.status_values()
    assert all(status[f"node_{i}_state"] == "operation enabled" for i in (1, 2, 3, 4))


def test_drive_fault_latches_drive_disabled_with_the_code(harness):
    node = canopen_drive(harness, "ros_test_canopen_fault")
    probe = DriveProbe(harness)
    assert probe.connected()
    assert harness.spin_until(lambda: node.supervisor.mode.name == "ENABLED")
    node.backend.simulated.inject_fault(2, 0x2310)
    assert harness.spin_until(lambda: node.supervisor.mode.name == "FAULT")
    assert node.supervisor.fault_reason == "drive_disabled"
    assert "0x2310" in node.backend.fault and "node 2" in node.backend.fault
    assert node.diagnostics.level == "ERROR"
    # the drive's own error code is the supervisor's fault reason, on /diagnostics
    assert harness.spin_until(
        lambda: "0x2310" in node.diagnostics.message
    ), node.diagnostics.message


def test_auto_without_hardware_runs_the_simulation_and_says_so_in_every_status(harness):
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("backend", value="auto"),
                Parameter("canopen.interface", value="virtual"),
                Parameter("canopen.channel", value="ros_test_auto_nobody"),
            ],
        )
    )
    probe = DriveProbe(harness)
    assert probe.connected()
    assert harness.spin_until(lambda: len(probe.states) > 5)
    harness.spin_until(lambda: len(probe.diagnostics) > 2)
    mine = [st for msg in probe.diagnostics for st in msg.status if st.name == "tendon_drive"]
    assert mine and all(
        "simulated: no hardware attached" in st.message and st.level != b"\x00" for st in mine[1:]
    )
    assert node.diagnostics.level == "WARN" and node.diagnostics.message.endswith(
        "simulated: no hardware attached"
    )
    probe.send([1e-3, 0.0, 0.0, 0.0])  # and it is a working simulated drive
    assert harness.spin_until(lambda: probe.states[-1].position[0] > 0.8e-3, timeout=5.0)
    assert "simulated: no hardware attached" in node.diagnostics.message
