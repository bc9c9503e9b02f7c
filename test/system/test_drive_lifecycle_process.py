"""The managed ``tendon_drive`` across processes (issue 12 §2): ``catheter_sim
--manual-activation`` leaves it
unconfigured; ``lifecycle_msgs`` services from another process take it through its states."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import rclpy
from sensor_msgs.msg import JointState

from catheter_control.ros.interface import SENSOR_QOS
from catheter_control.ros.lifecycle import LifecycleClient, LifecycleError
from catheter_control.tools.launcher import Suite

pytestmark = pytest.mark.system


def test_manual_activation_then_transitions_through_the_services(tmp_path):
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 11) % 90),
        PYTHONUNBUFFERED="1",
    )
    suite = Suite(namespace="/managed", manual_activation=True, log_dir=tmp_path, env=env).start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    try:
        node = rclpy.create_node("lifecycle_probe", context=context)
        states: list = []
        node.create_subscription(JointState, "/managed/tendon_states", states.append, SENSOR_QOS)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def spin(seconds):
            end = node.get_clock().now().nanoseconds + seconds * 1e9
            while node.get_clock().now().nanoseconds < end:
                executor.spin_once(timeout_sec=0.05)

        with LifecycleClient("/managed/tendon_drive", timeout=60.0) as drive:
            assert drive.state() == "unconfigured"
            spin(1.0)
            assert not states  # an unconfigured drive publishes nothing
            with pytest.raises(LifecycleError, match="activate failed; the node is unconfigured"):
                drive.transition("activate")  # not a transition of this state
            assert drive.transition("configure") == "inactive"
            spin(0.5)
            assert not states
            assert drive.transition("activate") == "active"
            spin(1.5)
            assert len(states) > 50  # 250 Hz
            assert drive.transition("deactivate") == "inactive"
            spin(0.3)
            count = len(states)
            spin(0.5)
            assert len(states) == count
            assert drive.transition("cleanup") == "unconfigured"
            assert (
                drive.bring_up() == "active"
            )  # what catheter_sim does without --manual-activation
            assert drive.bring_up() == "active"  # and again: an active drive is left as it is
            assert drive.transition("shutdown") == "finalized"  # one label, from whichever state
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        codes = suite.stop()
    assert not any(codes.values()), codes


def test_catheter_sim_refuses_a_drive_that_cannot_come_up(tmp_path):
    """A drive whose configure fails: catheter_sim says why and stops the suite, exit 1."""
    bad = tmp_path / "bad_backend.yaml"
    bad.write_text(
        "/**:\n  ros__parameters:\n    backend: canopen\n    canopen:\n      interface: virtual\n"
        "      channel: nobody_here\n      simulate_slaves: false\n"
    )
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 19) % 90),
        PYTHONUNBUFFERED="1",
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "catheter_control.tools.launcher",
            "--namespace",
            "/nodrive",
            "--plant-params",
            str(bad),
        ],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "/nodrive/tendon_drive: configure failed; the node is unconfigured" in proc.stderr
