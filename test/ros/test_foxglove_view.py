"""``foxglove_view`` in-process, seen through a real Foxglove WebSocket client (``websockets``),
issue 12 §3.

The client speaks the Foxglove WebSocket protocol as the app does: it reads
the server's ``serverInfo`` and ``advertise``, subscribes to every channel,
and decodes every binary message-data frame (opcode 0x01, uint32
subscription id, uint64 log time, payload) by the channel's encoding: JSON,
or protobuf decoded with the FileDescriptorSet the server advertised (a small
reader of the protobuf wire format below; the ``protobuf`` package is not a
dependency of the suite): test/foxglove_client.py, shared with
test/system/test_foxglove_view_process.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.parameter import Parameter

from catheter_control.model import backbone
from catheter_control.ros.conversions import (
    configuration_message,
    joint_state_message,
    path_message,
    point_cloud_message,
    pose_message,
    tangent_frame,
)
from catheter_control.ros.foxglove import (
    CHANNELS,
    LOG_CHANNEL,
    POINTS_CHANNEL,
    SCENE_CHANNEL,
    SUBPROTOCOL,
    TENDON_COMMAND_CHANNEL,
    TENDON_MEASURED_CHANNEL,
)
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_ESTIMATE,
    DIAGNOSTICS,
    PREDICTED_CONFIGURATION,
    SHAPE_PATH,
    SIM_TRUE_SHAPE,
    TENDON_COMMAND,
    TENDON_STATES,
    TIP_GOAL,
    VISION_POINTS,
)
from catheter_control.ros.parameters import ParameterError
from foxglove_client import FoxgloveClient, entity, line_points, metadata, position, rotation

REPO = Path(__file__).resolve().parents[2]
LAYOUT = REPO / "config" / "foxglove_layout.json"


# ------------------------------------------------------------------ fixtures
@pytest.fixture
def view(harness):
    from catheter_control.nodes.foxglove_view import FoxgloveViewNode

    node = harness.add(
        FoxgloveViewNode(context=harness.context, parameter_overrides=[Parameter("port", value=0)])
    )
    client = FoxgloveClient(node.view.url)
    yield node, client
    client.close()


def cloud(model, q):
    """A cloud along ``backbone(model, q)``: body points 0, the point at each section's end its
    band (i + 1)."""
    shape = backbone(model, q, points_per_section=20)
    marker = np.zeros(len(shape.points))
    ends = np.flatnonzero(np.diff(shape.section_index, append=shape.section_index[-1] + 1))
    marker[ends] = shape.section_index[ends] + 1
    return shape.points, marker


def publishers(harness):
    node = harness.node("feeder")
    return node, {
        t.name: node.create_publisher(t.type, t.name, t.qos)
        for t in (
            CONFIGURATION_ESTIMATE,
            PREDICTED_CONFIGURATION,
            SHAPE_PATH,
            SIM_TRUE_SHAPE,
            VISION_POINTS,
            TIP_GOAL,
            TENDON_COMMAND,
            TENDON_STATES,
            DIAGNOSTICS,
        )
    }


def diagnostic(name: str, level: bytes, message: str) -> DiagnosticArray:
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id="test")
    status.values = [KeyValue(key="k", value="v")]
    return DiagnosticArray(status=[status])


# ------------------------------------------------------------------ tests
def test_every_channel_decodes_and_the_scene_tip_is_the_models(
    harness, view, default_model, fig8_goal, fig8_command
):
    node, client = view
    feeder, pub = publishers(harness)
    assert client.subprotocol == SUBPROTOCOL
    assert harness.spin_until(lambda: set(client.channels) == set(CHANNELS)), client.channels
    assert client.channels[SCENE_CHANNEL]["schemaName"] == "foxglove.SceneUpdate"
    assert client.channels[POINTS_CHANNEL]["schemaName"] == "foxglove.PointCloud"
    assert client.channels[LOG_CHANNEL]["schemaName"] == "foxglove.Log"
    assert client.channels[TENDON_MEASURED_CHANNEL]["encoding"] == "json"
    assert harness.spin_until(
        lambda: all(pub[t].get_subscription_count() for t in pub)
    ), "view not subscribed"

    estimate = fig8_goal
    commanded = fig8_command.predicted.configuration
    true_shape = backbone(default_model, 0.9 * fig8_goal)
    xyz, marker = cloud(default_model, fig8_goal)
    goal_position = backbone(default_model, fig8_goal).tip_position
    goal_tangent = np.array([0.0, 0.6, 0.8])
    names = list(default_model.tendon_names)
    stamp = feeder.get_clock().now().to_msg()
    command_positions = fig8_command.displacements
    command_tensions = fig8_command.predicted.tensions
    measured = command_positions + 1e-5
    velocity = np.arange(len(names)) * 1e-3
    tension = command_tensions + 0.25

    def send():
        pub[CONFIGURATION_ESTIMATE.name].publish(configuration_message(estimate))
        pub[PREDICTED_CONFIGURATION.name].publish(configuration_message(commanded))
        measured_shape = backbone(default_model, 1.1 * fig8_goal)
        pub[SHAPE_PATH.name].publish(
            path_message(
                measured_shape.points,
                np.repeat(np.eye(3)[None], len(measured_shape.points), 0),
                BASE_FRAME,
                stamp,
            )
        )
        pub[SIM_TRUE_SHAPE.name].publish(
            path_message(
                true_shape.points,
                np.repeat(np.eye(3)[None], len(true_shape.points), 0),
                BASE_FRAME,
                stamp,
            )
        )
        pub[VISION_POINTS.name].publish(point_cloud_message(xyz, marker, BASE_FRAME, stamp))
        pub[TIP_GOAL.name].publish(
            pose_message(goal_position, tangent_frame(goal_tangent), BASE_FRAME, stamp)
        )
        pub[TENDON_COMMAND.name].publish(
            joint_state_message(names, stamp, command_positions, effort=command_tensions)
        )
        pub[TENDON_STATES.name].publish(
            joint_state_message(names, stamp, measured, velocity, tension)
        )
        pub[DIAGNOSTICS.name].publish(diagnostic("someone", DiagnosticStatus.WARN, "a warning"))
        pub[DIAGNOSTICS.name].publish(diagnostic("someone", DiagnosticStatus.ERROR, "an error"))
        pub[DIAGNOSTICS.name].publish(diagnostic("someone", DiagnosticStatus.STALE, "stale"))

    def complete():
        scene = client.latest(SCENE_CHANNEL)
        ids = {e["id"] for e in scene["entities"]} if scene else set()
        logs = {(log["name"], log["message"]) for log in client.all(LOG_CHANNEL)}
        return (
            ids
            >= {
                "backbone/commanded",
                "backbone/estimated",
                "backbone/measured",
                "backbone/true",
                "bands",
                "tip_goal",
            }
            and client.latest(POINTS_CHANNEL)
            and client.latest(TENDON_COMMAND_CHANNEL)
            and client.latest(TENDON_MEASURED_CHANNEL)
            and len({n for n, _ in logs} & {"someone"})
            and any(m.startswith("an error") for _, m in logs)
            and "foxglove_view" in {n for n, _ in logs}
        )  # the view's own status, published once a second

    send()
    assert harness.spin_until(complete, 10.0), {t: len(client.all(t)) for t in CHANNELS}
    assert not client.errors

    scene = client.latest(SCENE_CHANNEL)
    est = entity(scene, "backbone/estimated")
    assert est["frame_id"] == BASE_FRAME
    tip = backbone(default_model, estimate).tip_position
    np.testing.assert_allclose(line_points(est)[-1], tip, rtol=0, atol=1e-9)
    assert json.loads(metadata(est)["configuration"]) == estimate.tolist()
    assert metadata(est)["source"] == CONFIGURATION_ESTIMATE.name
    com = entity(scene, "backbone/commanded")
    np.testing.assert_allclose(
        line_points(com)[-1], backbone(default_model, commanded).tip_position, rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(
        line_points(entity(scene, "backbone/true")), true_shape.points, rtol=0, atol=1e-12
    )
    colours = {
        tuple(entity(scene, f"backbone/{n}")["lines"][0]["color"].values())
        for n in ("commanded", "estimated", "measured", "true")
    }
    assert len(colours) == 4, "the four backbones share a colour"
    # the bands: the mean of each band's points as the camera sent them (float32)
    f32 = xyz.astype(np.float32).astype(float)
    bands = np.array([position(s["pose"]) for s in entity(scene, "bands")["spheres"]])
    expected = np.array(
        [f32[marker == i + 1].mean(axis=0) for i in range(default_model.n_sections)]
    )
    np.testing.assert_allclose(bands, expected, rtol=0, atol=1e-9)
    goal = entity(scene, "tip_goal")
    np.testing.assert_allclose(
        position(goal["spheres"][0]["pose"]), goal_position, rtol=0, atol=1e-9
    )
    arrow_axis = rotation(goal["arrows"][0]["pose"]).apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(
        arrow_axis, goal_tangent / np.linalg.norm(goal_tangent), rtol=0, atol=1e-9
    )

    points = client.latest(POINTS_CHANNEL)
    assert [f["name"] for f in points["fields"]] == ["x", "y", "z", "marker"]
    data = np.frombuffer(points["data"], dtype=np.float32).reshape(-1, points["point_stride"] // 4)
    np.testing.assert_array_equal(data[:, :3], xyz.astype(np.float32))
    np.testing.assert_array_equal(data[:, 3], marker.astype(np.float32))

    command = client.latest(TENDON_COMMAND_CHANNEL)
    states = client.latest(TENDON_MEASURED_CHANNEL)
    for i, name in enumerate(names):
        assert command[name]["position"] == pytest.approx(command_positions[i], abs=1e-15)
        assert command[name]["tension"] == pytest.approx(command_tensions[i], abs=1e-12)
        assert states[name] == pytest.approx(
            {"position": measured[i], "velocity": velocity[i], "tension": tension[i]}, abs=1e-15
        )
    assert states["timestamp"] == {"sec": stamp.sec, "nsec": stamp.nanosec}

    # diagnostics as Log: levels mapped (Foxglove LogLevel: INFO 2, WARNING 3, ERROR 4), our own
    # status among them
    logs = client.all(LOG_CHANNEL)
    levels = {
        log["message"].split(" [")[0]: log["level"] for log in logs if log["name"] == "someone"
    }
    assert levels == {"a warning": 3, "an error": 4, "stale": 3}
    assert any(
        log["name"] == "foxglove_view" and log["level"] == 2 and node.view.url in log["message"]
        for log in logs
    )
    assert node.diagnostics.values["url"] == node.view.url


def test_malformed_input_is_refused_counted_and_the_last_good_scene_kept(
    harness, view, default_model, fig8_goal
):
    node, client = view
    feeder, pub = publishers(harness)
    assert harness.spin_until(lambda: set(client.channels) == set(CHANNELS))
    assert harness.spin_until(lambda: all(pub[t].get_subscription_count() for t in pub))
    names = list(default_model.tendon_names)
    tip = backbone(default_model, fig8_goal).tip_position

    def scene_tip():
        e = entity(client.latest(SCENE_CHANNEL), "backbone/estimated")
        return None if e is None else line_points(e)[-1]

    pub[CONFIGURATION_ESTIMATE.name].publish(configuration_message(fig8_goal))
    assert harness.spin_until(
        lambda: scene_tip() is not None and np.allclose(scene_tip(), tip, rtol=0, atol=1e-9)
    )

    stretched = fig8_goal.copy()
    stretched[5] = (
        1.0  # axial strain 1: a section of zero length (configuration_from_message accepts it)
    )
    nan = fig8_goal.copy()
    nan[3] = np.nan
    bad = {
        CONFIGURATION_ESTIMATE.name: [
            configuration_message(fig8_goal[:-1]),
            configuration_message(stretched),
            configuration_message(nan),
        ],
        SIM_TRUE_SHAPE.name: [
            path_message(
                np.zeros((1, 3)), np.eye(3)[None], BASE_FRAME, feeder.get_clock().now().to_msg()
            )
        ],
        TENDON_STATES.name: [
            joint_state_message(names[:-1], feeder.get_clock().now().to_msg(), np.zeros(3))
        ],
    }
    broken_cloud = point_cloud_message(
        np.zeros((4, 3)), np.zeros(4), BASE_FRAME, feeder.get_clock().now().to_msg()
    )
    broken_cloud.data = broken_cloud.data[:-1]
    bad[VISION_POINTS.name] = [broken_cloud]
    elsewhere = pose_message(tip, np.eye(3), "world", feeder.get_clock().now().to_msg())
    bad[TIP_GOAL.name] = [elsewhere]
    for topic, messages in bad.items():
        for msg in messages:
            pub[topic].publish(msg)
            harness.spin_for(0.1)  # one scene tick between two: each refusal is its own
    expected = {topic: len(messages) for topic, messages in bad.items()}
    assert harness.spin_until(
        lambda: all(node.refused[t] == n for t, n in expected.items()), 5.0
    ), node.refused
    assert node.diagnostics.level == "WARN"
    assert node.diagnostics.values[f"refused.{CONFIGURATION_ESTIMATE.name}"] == "3"
    assert sorted(node.bad) == sorted(expected)
    # the scene goes on, with the last good estimate
    before = len(client.all(SCENE_CHANNEL))
    assert harness.spin_until(lambda: len(client.all(SCENE_CHANNEL)) > before + 2)
    np.testing.assert_allclose(scene_tip(), tip, rtol=0, atol=1e-9)
    assert entity(client.latest(SCENE_CHANNEL), "tip_goal") is None
    assert not client.errors
    # good messages again: OK
    stamp = feeder.get_clock().now().to_msg()
    true_shape = backbone(default_model, fig8_goal)
    good = {
        CONFIGURATION_ESTIMATE.name: configuration_message(0.5 * fig8_goal),
        SIM_TRUE_SHAPE.name: path_message(
            true_shape.points,
            np.repeat(np.eye(3)[None], len(true_shape.points), 0),
            BASE_FRAME,
            stamp,
        ),
        TENDON_STATES.name: joint_state_message(names, stamp, np.zeros(4)),
        VISION_POINTS.name: point_cloud_message(np.zeros((4, 3)), np.zeros(4), BASE_FRAME, stamp),
        TIP_GOAL.name: pose_message(tip, np.eye(3), BASE_FRAME, stamp),
    }
    for topic, msg in good.items():
        pub[topic].publish(msg)
    assert harness.spin_until(
        lambda: node.diagnostics.level == "OK", 5.0
    ), node.diagnostics.message
    half = backbone(default_model, 0.5 * fig8_goal).tip_position
    assert harness.spin_until(lambda: np.allclose(scene_tip(), half, rtol=0, atol=1e-9))


def test_under_a_namespace_the_view_reads_its_catheter_only(harness, default_model, fig8_goal):
    from catheter_control.nodes.foxglove_view import FoxgloveViewNode

    node = harness.add(
        FoxgloveViewNode(
            context=harness.context,
            namespace="/left",
            parameter_overrides=[Parameter("port", value=0)],
        )
    )
    client = FoxgloveClient(node.view.url)
    try:
        left = harness.add(
            rclpy.create_node("left_feeder", namespace="/left", context=harness.context)
        )
        right = harness.add(
            rclpy.create_node("right_feeder", namespace="/right", context=harness.context)
        )
        pubs = {
            ns: n.create_publisher(
                CONFIGURATION_ESTIMATE.type,
                CONFIGURATION_ESTIMATE.name,
                CONFIGURATION_ESTIMATE.qos,
            )
            for ns, n in (("left", left), ("right", right))
        }
        diagnostics = left.create_publisher(DIAGNOSTICS.type, DIAGNOSTICS.name, DIAGNOSTICS.qos)
        assert harness.spin_until(lambda: set(client.channels) == set(CHANNELS))
        assert harness.spin_until(lambda: pubs["left"].get_subscription_count() == 1)
        assert pubs["right"].get_subscription_count() == 0
        pubs["right"].publish(configuration_message(0.5 * fig8_goal))
        pubs["left"].publish(configuration_message(fig8_goal))
        diagnostics.publish(
            diagnostic("right/shape", DiagnosticStatus.ERROR, "the other catheter")
        )
        diagnostics.publish(diagnostic("left/shape", DiagnosticStatus.WARN, "this catheter"))
        tip = backbone(default_model, fig8_goal).tip_position

        def shown():
            e = entity(client.latest(SCENE_CHANNEL), "backbone/estimated")
            names = {log["name"] for log in client.all(LOG_CHANNEL)}
            return (
                e is not None
                and np.allclose(line_points(e)[-1], tip, rtol=0, atol=1e-9)
                and {"left/shape", "left/foxglove_view"} <= names
            )

        assert harness.spin_until(shown, 10.0)
        names = {log["name"] for log in client.all(LOG_CHANNEL)}
        assert "right/shape" not in names
        assert node.received[CONFIGURATION_ESTIMATE.name] == 1
    finally:
        client.close()


def test_a_port_in_use_stops_the_node_with_one_clear_error(harness):
    from catheter_control.nodes.foxglove_view import FoxgloveViewNode

    first = harness.add(
        FoxgloveViewNode(context=harness.context, parameter_overrides=[Parameter("port", value=0)])
    )
    with pytest.raises(ParameterError, match=rf"port.*ws://127\.0\.0\.1:{first.view.port}"):
        FoxgloveViewNode(
            context=harness.context, parameter_overrides=[Parameter("port", value=first.view.port)]
        )


def test_the_layout_shows_the_views_channels():
    """config/foxglove_layout.json: a 3D panel on the scene in catheter_base, plots of the tendons,
    a log panel."""
    from catheter_control.model import default_parameters

    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    kinds = {key.split("!")[0] for key in panels}
    assert {"3D", "Plot", "RosOut"} <= kinds
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == BASE_FRAME
    assert {SCENE_CHANNEL, POINTS_CHANNEL} <= {
        t for t, s in three_d["topics"].items() if s.get("visible", True)
    }
    log = next(v for k, v in panels.items() if k.startswith("RosOut!"))
    assert log["topicToRender"] == LOG_CHANNEL
    tendons = set(default_parameters().tendon_names)
    paths = [p["value"] for k, v in panels.items() if k.startswith("Plot!") for p in v["paths"]]
    assert paths
    for path in paths:
        topic, tendon, field = path.split(".")
        assert (
            topic in (TENDON_COMMAND_CHANNEL, TENDON_MEASURED_CHANNEL) and tendon in tendons
        ), path
        assert field in ("position", "tension", "velocity"), path
    plotted = {p.split(".")[1] for p in paths}
    assert plotted == tendons

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)


def test_the_view_runs_at_its_rate_live(harness, view):
    node, client = view
    assert harness.spin_until(lambda: set(client.channels) == set(CHANNELS))
    result = node.set_parameters([Parameter("rate", value=5.0)])[0]
    assert result.successful, result.reason
    assert node.timer.timer_period_ns == 200_000_000
    refused = node.set_parameters([Parameter("port", value=1234)])[0]
    assert not refused.successful  # read-only: the server is bound


def test_a_rate_change_that_fails_is_refused_and_the_view_keeps_its_rate(harness, monkeypatch):
    """A parameter check that raises (here the new scene timer cannot be made) answers a refusal,
    not None (which rclpy cannot answer): the node lives, reports it, and keeps its rate."""
    from catheter_control.nodes import foxglove_view

    def broken_timer(self, rate):
        raise RuntimeError("no timer")

    node = harness.add(
        foxglove_view.FoxgloveViewNode(
            context=harness.context, parameter_overrides=[Parameter("port", value=0)]
        )
    )
    period = node.timer.timer_period_ns
    monkeypatch.setattr(foxglove_view.FoxgloveViewNode, "_scene_timer", broken_timer)
    result = node.set_parameters([Parameter("rate", value=5.0)])[0]
    assert not result.successful and "RuntimeError: no timer" in result.reason
    assert node.get_parameter("rate").value != 5.0 and node.settings["rate"] != 5.0
    assert node.timer is not None and node.timer.timer_period_ns == period
    assert "parameters: callback failed" in node.diagnostics.message
