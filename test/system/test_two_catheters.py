"""Several catheters on one graph (issue 12 §4): two suites side by side on one ROS domain, by
namespace.

``/left`` runs the default catheter, ``/right`` one with other tendon names and
stiffer sections; both record their own bag. A Fig. 8 goal to ``/left`` moves
``/left``'s tendons and never ``/right``'s; every node, parameter and service
is under its namespace, and ``/diagnostics`` names each status by namespace.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray

from catheter_control.ros.client import CatheterClient
from catheter_control.tools.launcher import Suite

from conftest import DEFAULT_YAML

pytestmark = pytest.mark.system


def right_catheter(tmp_path):
    """The default file with tendons renamed r0..r3 and articulating sections 50 % stiffer."""
    data = yaml.safe_load(DEFAULT_YAML.read_text())
    block = data["/**"]["ros__parameters"]["catheter"]
    block["tendon_names"] = ["r0", "r1", "r2", "r3"]
    block["section_bending_stiffness"] = [
        v * (1.5 if i else 1.0) for i, v in enumerate(block["section_bending_stiffness"])
    ]
    path = tmp_path / "right.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_two_suites_side_by_side_goals_stay_in_their_namespace(fig8_goal, tmp_path):
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 23) % 90),
        PYTHONUNBUFFERED="1",
    )
    left = Suite(
        namespace="/left", record=tmp_path / "left_bag", log_dir=tmp_path / "left", env=env
    )
    right = Suite(
        right_catheter(tmp_path),
        namespace="right",
        record=tmp_path / "right_bag",
        log_dir=tmp_path / "right",
        env=env,
    )
    assert right.namespace == "/right"
    try:
        left.start()
        right.start()
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
        clients = {
            ns: CatheterClient(ns, context=context, node_name=f"probe_{ns.strip('/')}")
            for ns in ("/left", "/right")
        }
        try:
            for client in clients.values():
                client.wait_for_suite(timeout=90.0)
            graph = clients["/left"].node.get_node_names_and_namespaces()
            for ns, suite in (("/left", left), ("/right", right)):
                names = {n for n, s in graph if s == ns}
                assert {
                    "tendon_drive",
                    "sim_camera",
                    "slack_estimator",
                    "shape",
                    "configuration_command",
                    "bag_recorder",
                } <= names, graph
                services = dict(clients[ns].node.get_service_names_and_types())
                for service in (
                    "tendon_drive/enable",
                    "tendon_drive/change_state",
                    "tendon_drive/get_state",
                    "configuration_command/set_parameters",
                ):
                    assert f"{ns}/{service}" in services, sorted(services)
            right_names = clients["/right"].get_parameters(
                "tendon_drive", ["catheter.tendon_names"]
            )
            assert list(right_names["catheter.tendon_names"]) == ["r0", "r1", "r2", "r3"]
            before = clients["/right"].tendon_states()
            assert before is not None and np.abs(before.position).max() < 1e-4  # straight, at rest
            right_command = clients["/right"].latest_command()

            clients["/left"].send_goal(fig8_goal)
            command = clients["/left"].wait_for_command()
            assert np.abs(command.position).max() > 1e-3  # Fig. 8 pulls millimetres
            assert clients["/left"].wait_until_settled(
                timeout=30.0
            )  # the left catheter went there
            clients["/right"].spin_for(1.0)
            after = clients["/right"].tendon_states()
            assert after.names == ("r0", "r1", "r2", "r3")
            assert (
                np.abs(after.position - before.position).max() < 1e-5
            )  # the right one never moved
            later = clients["/right"].latest_command()
            if right_command is not None:
                assert np.array_equal(later.position, right_command.position)

            statuses: set = set()
            clients["/left"].node.create_subscription(
                DiagnosticArray,
                "/diagnostics",
                lambda m: statuses.update(s.name for s in m.status),
                10,
            )
            wanted = {
                f"{ns}/{node}"
                for ns in ("left", "right")
                for node in ("tendon_drive", "configuration_command", "shape")
            }
            clients["/left"].spin_until(
                lambda: wanted <= statuses, timeout=60.0
            )  # a bound for a loaded machine
            assert wanted <= statuses, statuses
        finally:
            for client in clients.values():
                client.close()
            rclpy.try_shutdown(context=context)
    finally:
        codes = {
            **{f"left/{k}": v for k, v in left.stop().items()},
            **{f"right/{k}": v for k, v in right.stop().items()},
        }
    assert not any(codes.values()), codes
    for bag in ("left_bag", "right_bag"):
        assert (tmp_path / bag / "metadata.yaml").is_file()
    left_topics = (tmp_path / "left_bag" / "metadata.yaml").read_text()
    assert "/left/tendon_states" in left_topics and "/right/" not in left_topics
