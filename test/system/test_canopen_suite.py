"""The whole simulated suite on the CANopen backend (issue 12 §1 evidence): ``catheter_sim`` whose
drive runs ``backend: canopen`` against simulated CiA 402 slaves on python-can's virtual bus (in
the drive's process).

Fig. 8 goal -> configuration_command -> tendon_command -> CANopen RPDOs (cyclic synchronous
position) -> simulated drives and plant -> TPDOs -> tendon_states -> slack estimate, and the camera
and shape fit on the plant's backbone: as with ``sim``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import rclpy

from catheter_control.model import InverseKinematics
from catheter_control.ros.client import CatheterClient
from catheter_control.tools.launcher import Suite

pytestmark = pytest.mark.system

CANOPEN_DRIVE = """/**:
  ros__parameters:
    backend: canopen
    canopen:
      interface: virtual
      channel: suite_test
      simulate_slaves: true
"""


def test_fig8_end_to_end_on_the_canopen_backend(default_model, fig8_goal, tmp_path):
    drive = tmp_path / "canopen_drive.yaml"
    drive.write_text(CANOPEN_DRIVE)
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 17) % 90),
        PYTHONUNBUFFERED="1",
    )
    suite = Suite(namespace="/can", plant_params_file=drive, log_dir=tmp_path, env=env).start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        with CatheterClient("/can", context=context) as client:
            client.wait_for_suite(timeout=90.0)
            assert client.get_parameters("tendon_drive", ["backend"])["backend"] == "canopen"
            client.send_goal(fig8_goal)
            command = client.wait_for_command()
            target = InverseKinematics(default_model).solve(fig8_goal)
            assert np.allclose(command.position, target.displacements, atol=1e-9)
            assert client.wait_until_settled(timeout=30.0), (client.tendon_states(), command)
            # the encoders (through 0x6064) give the slack-aware prediction of the command:
            # tendon_2 slack. Waited for: the estimator may still work through readings from before
            # the spools settled (a loaded machine)
            predicted = target.predicted.configuration[6]
            # (the estimate and the slack are two topics: under load one may arrive well after the
            # other)
            assert target.predicted.slack[2] > 0
            client.spin_until(
                lambda: (e := client.latest_estimate()) is not None
                and e[6] == pytest.approx(predicted, rel=0.02)
                and (s := client.slack()) is not None
                and s.position[2] > 0,
                timeout=30.0,
            )
            estimate = client.latest_estimate()
            assert estimate[6] == pytest.approx(predicted, rel=0.02)
            slack = client.slack()
            assert slack.position[2] > 0
            # the camera sees the plant the simulated drives move: the distal bend within 5 % of
            # the estimate
            client.spin_until(
                lambda: (m := client.measured_configuration()) is not None
                and m[6] == pytest.approx(estimate[6], rel=0.05),
                timeout=30.0,
            )
            measured = client.measured_configuration()
            assert measured is not None and measured[6] == pytest.approx(estimate[6], rel=0.05)
    finally:
        rclpy.try_shutdown(context=context)
        codes = suite.stop()
    assert not any(codes.values()), codes
    log = (tmp_path / "tendon_drive.log").read_text()
    assert "Traceback" not in log
