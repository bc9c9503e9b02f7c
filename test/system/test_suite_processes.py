"""Multi-process tests: the launcher, a bad or misspelt parameter file, clean shutdown.

Processes run as ``python -m <module>`` of this interpreter (the console
scripts of an installed environment may be older than the tree under test).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.model import InverseKinematics
from catheter_control.drive.spool import SpoolParameters
from catheter_control.ros.conversions import configuration_from_message, configuration_message
from catheter_control.ros.interface import COMMAND_QOS, SENSOR_QOS

from conftest import DEFAULT_YAML

#: Every node of the suite, the recorder included.
ALL_NODES = (
    "tendon_drive",
    "sim_camera",
    "slack_estimator",
    "shape",
    "configuration_command",
    "bag_recorder",
)


def node_command(node: str, *args: str) -> list[str]:
    """``python -m catheter_control.nodes.<node> ARGS`` with this interpreter."""
    return [sys.executable, "-m", f"catheter_control.nodes.{node}", *args]


def env_for_run() -> dict[str, str]:
    """Loopback-only discovery, the test run's domain (conftest: ROS_DOMAIN_ID as given, else one
    per run)."""
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")


def wait_for_node(
    name: str, env: dict[str, str], process: subprocess.Popen, timeout: float = 60.0
) -> bool:
    """Whether ``name`` appears in the ROS graph (while ``process`` lives) within ``timeout``
    [s]."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        probe = rclpy.create_node("startup_probe", context=context)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and process.poll() is None:
            if name in probe.get_node_names():
                return True
            time.sleep(0.1)
        return False
    finally:
        rclpy.shutdown(context=context)


def test_the_launched_suite_tracks_a_goal_and_stops_cleanly(default_model, fig8_goal, tmp_path):
    env = env_for_run()
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "catheter_control.tools.launcher",
            "--record",
            str(tmp_path / "bag"),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    context = rclpy.Context()
    os.environ["ROS_DOMAIN_ID"], old = env["ROS_DOMAIN_ID"], os.environ.get("ROS_DOMAIN_ID")
    try:
        rclpy.init(context=context)
        node = rclpy.create_node("suite_probe", namespace="/catheter", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        goal_pub = node.create_publisher(Float64MultiArray, "configuration_goal", COMMAND_QOS)
        states, estimates = [], []
        node.create_subscription(JointState, "tendon_states", states.append, SENSOR_QOS)
        node.create_subscription(
            Float64MultiArray, "configuration_estimate", estimates.append, SENSOR_QOS
        )

        def spin_until(condition, timeout):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not condition():
                executor.spin_once(timeout_sec=0.05)
            return condition()

        # two readers of the goal (configuration_command and the recorder), and the drive
        # publishing
        assert spin_until(
            lambda: goal_pub.get_subscription_count() >= 2 and states, 30.0
        ), "suite did not come up"
        target = InverseKinematics(default_model).solve(fig8_goal)
        spool = (
            SpoolParameters()
        )  # the drive's defaults: PD without integrator, y_d - y = r^2 T / kp
        # 20 % margin on the tension (the torque sensors and the servo see the plant, not the
        # model)
        tolerance = (
            float(spool.steady_state_error(1.2 * target.predicted.tensions.max()))
            + 5 * spool.count_displacement
        )
        last_sent = [0.0]

        def tracking() -> bool:
            # the goal is idempotent: send it again until the spools are there (matching may lag
            # discovery)
            if time.monotonic() - last_sent[0] > 1.0:
                goal_pub.publish(configuration_message(fig8_goal))
                last_sent[0] = time.monotonic()
            return np.abs(np.array(states[-1].position) - target.displacements).max() < tolerance

        assert spin_until(
            tracking, 20.0
        ), f"spools at {list(states[-1].position)}, command {target.displacements}"
        estimates.clear()
        assert spin_until(lambda: len(estimates) > 5, 5.0)
        q = configuration_from_message(estimates[-1], 3)
        # the measured displacements (within the servo's error) give the slack-aware prediction of
        # the command
        assert q[6] == pytest.approx(target.predicted.configuration[6], rel=0.02)
        node.destroy_node()
        rclpy.shutdown(context=context)
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
        os.killpg(sim.pid, signal.SIGINT)
        out, _ = sim.communicate(timeout=60)
    assert sim.returncode == 0, out
    assert (
        "catheter_sim: stopped (configuration_command: 0, shape: 0, slack_estimator: 0, "
        "sim_camera: 0, tendon_drive: 0, bag_recorder: 0)" in out
    )
    assert (tmp_path / "bag" / "metadata.yaml").is_file()


@pytest.mark.parametrize(
    "node", ["configuration_command", "slack_estimator", "tendon_drive", "sim_camera"]
)
def test_a_bad_parameter_file_stops_the_node_with_one_message(node, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        DEFAULT_YAML.read_text().replace(
            "tendon_sections: [1, 1, 2, 2]", "tendon_sections: [1, 1, 2, 7]"
        )
    )
    proc = subprocess.run(
        node_command(node, "--ros-args", "--params-file", str(bad)),
        env=env_for_run(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert f"{node}: error: catheter.tendon_sections[3]" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_node_stops_cleanly_on_a_signal(sig):
    env = env_for_run()
    proc = subprocess.Popen(
        node_command("slack_estimator", "--ros-args", "-r", "__ns:=/signal_test"),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # signal it once it is up (it publishes /diagnostics), not after a guessed sleep
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        probe = rclpy.create_node("signal_probe", context=context)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and "slack_estimator" not in probe.get_node_names():
            time.sleep(0.1)
        assert "slack_estimator" in probe.get_node_names()
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "text, name", [("/**: {ros__parameters: [", "malformed.yaml"), (None, "missing.yaml")]
)
def test_an_unreadable_parameter_file_is_one_message(tmp_path, text, name):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    proc = subprocess.run(
        node_command("tendon_drive", "--ros-args", "--params-file", str(path)),
        env=env_for_run(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    # rcl logs its own "[ERROR] ... Failed to parse global arguments" first; ours is the one line
    # after
    assert (
        proc.stderr.strip().splitlines()[-1].startswith("tendon_drive: error:")
        and "Traceback" not in proc.stderr
    )


@pytest.mark.parametrize(
    "node, text, message",
    [
        (
            "tendon_drive",
            "tendon_drive:\n  ros__parameters:\n    tension_limt: 5.0\n",
            "tendon_drive: error: tension_limt: not a parameter of tendon_drive (did you mean "
            "tension_limit?)",
        ),
        (
            "configuration_command",
            "/**/configuration_command:\n  ros__parameters:\n    catheter:\n"
            "      section_lenghts: [0.7, "
            "0.064, 0.061]\n",  # a second /**: key would be a duplicate key (issue 16)
            "configuration_command: error: catheter.section_lenghts: not a parameter of "
            "configuration_command "
            "(did you mean catheter.section_lengths?)",
        ),
    ],
    ids=["misspelt-limit", "unknown-catheter-field"],
)
def test_an_unknown_parameter_in_a_file_stops_the_node_with_one_line(
    node, text, message, tmp_path
):
    """Before issue 9 the drive ran at the default 20 N and the command node ignored the field
    (exit 0 on a stop)."""
    path = tmp_path / "typo.yaml"
    path.write_text(DEFAULT_YAML.read_text() + text)
    proc = subprocess.run(
        node_command(node, "--ros-args", "--params-file", str(path)),
        env=env_for_run(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (proc.returncode, proc.stderr.strip()) == (2, message)


@pytest.mark.parametrize("node", ALL_NODES)
def test_the_default_parameter_file_starts_every_node(node, tmp_path):
    """Every node accepts config/catheter.yaml's ``/**`` catheter.* and rod.* (only the drive uses
    rod.*)."""
    env = env_for_run()
    args = ["-p", f"output:={tmp_path / 'bag'}"] if node == "bag_recorder" else []
    proc = subprocess.Popen(
        node_command(
            node,
            "--ros-args",
            "-r",
            "__ns:=/startup_test",
            "--params-file",
            str(DEFAULT_YAML),
            *args,
        ),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        up = wait_for_node(node, env, proc)
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert up, err
    assert proc.returncode == 0 and "Traceback" not in err, err
