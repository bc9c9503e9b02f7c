"""CatheterClient in-process: the settle tolerance is the running drive's, services, goals without a commander."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter

from catheter_control.model import InverseKinematics
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.client import CatheterClient, ClientError
from catheter_control.ros.conversions import joint_state_message
from catheter_control.ros.interface import DEFAULT_NAMESPACE, TENDON_COMMAND
from catheter_control.sim.spool import SpoolParameters

from ros_helpers import RosHarness

#: A spool unlike the default: softer servo (kp 0.9 instead of 1.8 N m/rad) on a larger spool (8 mm, not 5 mm),
#: i.e. a steady-state error r^2 / kp about five times the default's per newton.
OTHER_SPOOL = [Parameter("kp", value=0.9), Parameter("spool_radius", value=8e-3)]


@pytest.fixture
def suite():
    """A tendon drive with OTHER_SPOOL in /catheter and a client spun by the same executor."""
    h = RosHarness()
    drive = h.add(TendonDrive(context=h.context, namespace=DEFAULT_NAMESPACE, parameter_overrides=[
        *OTHER_SPOOL, Parameter("torque_sensor_noise", value=0.0)]))
    client = CatheterClient(context=h.context, executor=h.executor)
    yield h, drive, client
    client.close()
    h.close()


def test_spool_parameters_and_tolerance_are_the_running_drives(suite):
    h, drive, client = suite
    spool = client.spool_parameters()
    assert spool == drive.backend.spool_parameters
    assert spool.kp == 0.9 and spool.spool_radius == 8e-3
    assert spool != SpoolParameters()
    # the tolerance of a 1 N load: the drive's servo error (r^2 T / kp) with 20 % margin, plus 5 counts
    expected = float(spool.steady_state_error(1.2)) + 5 * spool.count_displacement
    default = SpoolParameters()
    assert client.settle_tolerance([1.0, 0.5]) == pytest.approx(expected, rel=1e-12)
    assert client.settle_tolerance([1.0]) > 2.5 * (float(default.steady_state_error(1.2))
                                                   + 5 * default.count_displacement)


def test_settles_with_the_drives_tolerance_where_a_default_spool_would_not(suite, default_model, fig8_goal):
    h, drive, client = suite
    # stands in for configuration_command: the Fig. 8 command with its model tensions, re-published at 50 Hz
    commander = h.add(rclpy.create_node("commander_probe", namespace=DEFAULT_NAMESPACE, context=h.context))
    command_pub = commander.create_publisher(TENDON_COMMAND.type, TENDON_COMMAND.name, TENDON_COMMAND.qos)
    solution = InverseKinematics(default_model).solve(fig8_goal)
    target, tensions = solution.displacements, solution.predicted.tensions
    commander.create_timer(0.02, lambda: command_pub.publish(joint_state_message(
        drive.names, commander.get_clock().now().to_msg(), target, effort=tensions)))

    assert client.wait_until_settled(timeout=10.0)  # tolerance from the drive's parameters and the command's tensions
    state, command = client.tendon_states(), client.latest_command()
    assert state.names == command.names == tuple(drive.names)
    assert command.effort == pytest.approx(tensions)
    error = np.abs(state.position - command.position).max()
    assert error <= client.settle_tolerance()
    # the defect: a tolerance from a default SpoolParameters() is below the servo error of this drive,
    # so a client computing it that way waits for a settle that never comes
    default = SpoolParameters()
    default_tolerance = float(default.steady_state_error(1.2 * tensions.max())) + 5 * default.count_displacement
    assert error > default_tolerance
    assert not client.wait_until_settled(timeout=0.5, tolerance=default_tolerance)


def test_drive_services(suite):
    h, drive, client = suite
    assert client.estop().success
    h.spin_for(0.1)
    assert drive.supervisor.fault_reason == "estop"
    assert client.reset_fault().success
    assert client.enable().success
    h.spin_for(0.1)
    assert drive.supervisor.mode.name == "ENABLED"
    assert client.enable(False).success
    assert drive.supervisor.mode.name == "DISABLED"


def test_goal_without_a_commander_says_so(suite):
    h, drive, client = suite
    with pytest.raises(ClientError, match="no subscriber of /catheter/configuration_goal"):
        client.send_goal(np.zeros(9), timeout=0.3)
    with pytest.raises(ClientError, match="no goal sent"):
        client.wait_for_command(timeout=0.1)
