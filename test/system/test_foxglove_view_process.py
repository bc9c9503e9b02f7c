"""``foxglove_view`` as a process beside the launched suite, seen through a Foxglove WebSocket
client (issue 12 §3).

Processes run as ``python -m <module>`` of this interpreter, on loopback
discovery and the run's ROS_DOMAIN_ID (conftest). The view listens on a free
port (``port:=0``); the test learns its URL from ``/diagnostics``, as a user
of a remote machine's suite would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import rclpy
from std_msgs.msg import Float64MultiArray

from catheter_control.model import InverseKinematics, backbone
from catheter_control.ros.conversions import configuration_message
from catheter_control.ros.foxglove import (
    CHANNELS,
    LOG_CHANNEL,
    POINTS_CHANNEL,
    SCENE_CHANNEL,
    TENDON_COMMAND_CHANNEL,
    TENDON_MEASURED_CHANNEL,
)
from catheter_control.ros.interface import (
    COMMAND_QOS,
    CONFIGURATION_GOAL,
    DEFAULT_NAMESPACE,
    DIAGNOSTICS,
    FOXGLOVE_VIEW,
)

from foxglove_client import FoxgloveClient, entity, line_points, metadata


def env_for_run() -> dict[str, str]:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")


def test_the_view_beside_the_suite_streams_every_channel_and_the_estimates_tip(
    default_model, fig8_goal
):
    env = env_for_run()
    sim = subprocess.Popen(
        [sys.executable, "-m", "catheter_control.tools.launcher"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    view = subprocess.Popen(
        [
            sys.executable,
            "-m",
            f"catheter_control.nodes.{FOXGLOVE_VIEW}",
            "--ros-args",
            "-r",
            f"__ns:={DEFAULT_NAMESPACE}",
            "-p",
            "port:=0",
            "-p",
            "rate:=20.0",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    context = rclpy.Context()
    client = None
    try:
        rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node("foxglove_probe", namespace=DEFAULT_NAMESPACE, context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        goal_pub = node.create_publisher(Float64MultiArray, CONFIGURATION_GOAL.name, COMMAND_QOS)
        urls: list[str] = []
        status_name = f"{DEFAULT_NAMESPACE.strip('/')}/{FOXGLOVE_VIEW}"

        def on_diagnostics(msg) -> None:
            urls.extend(
                kv.value
                for s in msg.status
                if s.name == status_name
                for kv in s.values
                if kv.key == "url"
            )

        node.create_subscription(
            DIAGNOSTICS.type, DIAGNOSTICS.name, on_diagnostics, DIAGNOSTICS.qos
        )

        def spin_until(condition, timeout):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not condition() and view.poll() is None:
                executor.spin_once(timeout_sec=0.05)
            return condition()

        assert spin_until(lambda: urls, 60.0), "the view reported no url on /diagnostics"
        assert urls[-1].startswith("ws://127.0.0.1:") and not urls[-1].endswith(":0")
        client = FoxgloveClient(urls[-1])
        target = InverseKinematics(default_model).solve(fig8_goal)
        last_sent = [0.0]
        # every node's status reaches Foxglove as a Log (each publishes once a second)
        nodes = {
            f"{DEFAULT_NAMESPACE.strip('/')}/{n}"
            for n in (
                "tendon_drive",
                "sim_camera",
                "shape",
                "slack_estimator",
                "configuration_command",
                FOXGLOVE_VIEW,
            )
        }

        def streaming() -> bool:
            if time.monotonic() - last_sent[0] > 1.0:  # idempotent: again until the suite is there
                goal_pub.publish(configuration_message(fig8_goal))
                last_sent[0] = time.monotonic()
            scene = client.latest(SCENE_CHANNEL)
            est = entity(scene, "backbone/estimated")
            if est is None or any(
                entity(scene, f"backbone/{n}") is None for n in ("commanded", "measured", "true")
            ):
                return False
            q = np.array(json.loads(metadata(est)["configuration"]))
            # the suite has tracked the Fig. 8 goal: the estimate is the command's slack-aware
            # prediction
            return (
                abs(q[6] - target.predicted.configuration[6])
                < 0.02 * abs(target.predicted.configuration[6])
                and all(client.latest(c) is not None for c in CHANNELS)
                and nodes <= {log["name"] for log in client.all(LOG_CHANNEL)}
            )

        assert spin_until(streaming, 60.0), {c: len(client.all(c)) for c in CHANNELS}
        assert not client.errors
        assert set(client.channels) == set(CHANNELS)
        est = entity(client.latest(SCENE_CHANNEL), "backbone/estimated")
        q = np.array(json.loads(metadata(est)["configuration"]))
        np.testing.assert_allclose(
            line_points(est)[-1], backbone(default_model, q).tip_position, rtol=0, atol=1e-9
        )
        assert entity(client.latest(SCENE_CHANNEL), "bands")["spheres"], "no marker band in view"
        cloud = client.latest(POINTS_CHANNEL)
        assert cloud["point_stride"] == 16 and len(cloud["data"]) > 16 * 100
        for channel in (TENDON_COMMAND_CHANNEL, TENDON_MEASURED_CHANNEL):
            message = client.latest(channel)
            assert set(default_model.tendon_names) <= set(message), message
            assert all(np.isfinite(message[t]["position"]) for t in default_model.tendon_names)
        assert {log["level"] for log in client.all(LOG_CHANNEL)} <= {
            2,
            3,
            4,
        }  # INFO, WARNING, ERROR
        node.destroy_node()
    finally:
        if client is not None:
            client.close()
        rclpy.try_shutdown(context=context)
        for process in (view, sim):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        view_out, _ = view.communicate(timeout=60)
        sim_out, _ = sim.communicate(timeout=60)
    assert view.returncode == 0, view_out
    assert "Foxglove view at ws://127.0.0.1:" in view_out
    assert "Traceback" not in view_out, view_out
    assert sim.returncode == 0, sim_out
