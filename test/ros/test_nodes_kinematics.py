"""configuration_command and slack_estimator in-process: one executor, spin_once, checked against
the library."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.model import InverseKinematics, SlackSolver
from catheter_control.ros.conversions import configuration_from_message, configuration_message
from catheter_control.ros.interface import COMMAND_QOS, SENSOR_QOS
from catheter_control.ros.parameters import ParameterError
from catheter_control.nodes.configuration_command import ConfigurationCommand
from catheter_control.nodes.slack_estimator import SlackEstimator

from ros_helpers import RosHarness


class Probe:
    """A node that publishes goals / states and collects what the node under test publishes."""

    def __init__(self, harness: RosHarness) -> None:
        self.node = harness.node("probe")
        self.received: dict[str, list] = {}
        self.goal = self.node.create_publisher(
            Float64MultiArray, "configuration_goal", COMMAND_QOS
        )
        self.states = self.node.create_publisher(JointState, "tendon_states", SENSOR_QOS)

    def collect(self, msg_type, topic: str, qos) -> list:
        box = self.received.setdefault(topic, [])
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box


def goal_message(values, layout=True) -> Float64MultiArray:
    if layout:
        return configuration_message(np.asarray(values, dtype=float))
    return Float64MultiArray(data=[float(v) for v in values])


def test_goal_in_command_out_matches_the_library(harness, default_model, fig8_goal):
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    commands = probe.collect(JointState, "tendon_command", COMMAND_QOS)
    predicted = probe.collect(Float64MultiArray, "predicted_configuration", COMMAND_QOS)
    assert harness.spin_until(lambda: probe.goal.get_subscription_count() > 0)
    probe.goal.publish(goal_message(fig8_goal))
    assert harness.spin_until(lambda: commands and predicted)
    expected = InverseKinematics(default_model).solve(fig8_goal)
    assert list(commands[0].name) == ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]
    assert np.array(commands[0].position) == pytest.approx(expected.displacements, rel=1e-12)
    assert np.array(commands[0].effort) == pytest.approx(
        expected.predicted.tensions, rel=1e-9, abs=1e-12
    )
    assert configuration_from_message(predicted[0], 3) == pytest.approx(
        expected.predicted.configuration, rel=1e-9
    )
    assert node.diagnostics.level == "WARN" and "pushing" in node.diagnostics.message
    # A bare data array of length 3m is accepted too.
    probe.goal.publish(goal_message(np.zeros(9), layout=False))
    assert harness.spin_until(lambda: len(predicted) >= 2)
    assert configuration_from_message(predicted[1], 3) == pytest.approx(np.zeros(9), abs=1e-12)


@pytest.mark.parametrize(
    "bad, reason",
    [
        (goal_message([0.0] * 8, layout=False), "expected 9 values"),
        (goal_message([0.0] * 8 + [float("nan")], layout=False), "expected finite values"),
        (goal_message([0.0] * 6 + [150.0, 0.0, 0.0]), "beyond curvature_limit"),
        (goal_message([0.0] * 8 + [0.5]), "beyond axial_strain_limit"),
        (
            Float64MultiArray(data=[0.0] * 9, layout=configuration_message(np.zeros(12)).layout),
            "expected dims",
        ),
    ],
)
def test_bad_goals_are_refused_and_the_last_command_kept(harness, fig8_goal, bad, reason):
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    commands = probe.collect(JointState, "tendon_command", COMMAND_QOS)
    assert harness.spin_until(lambda: probe.goal.get_subscription_count() > 0)
    probe.goal.publish(goal_message(fig8_goal))
    assert harness.spin_until(lambda: commands)
    good = list(commands[-1].position)
    probe.goal.publish(bad)
    assert harness.spin_until(lambda: node.rejected == 1)
    assert reason in node.diagnostics.message and node.diagnostics.level == "WARN"
    commands.clear()
    harness.spin_until(lambda: len(commands) >= 2, timeout=1.0)  # the re-published command
    assert commands and all(list(c.position) == good for c in commands)


def test_ramp_limits_tendon_speed(harness, fig8_goal):
    node = harness.add(
        ConfigurationCommand(
            context=harness.context,
            parameter_overrides=[Parameter("max_tendon_speed", value=0.02)],
        )
    )
    probe = Probe(harness)
    commands = probe.collect(JointState, "tendon_command", COMMAND_QOS)
    assert harness.spin_until(lambda: probe.goal.get_subscription_count() > 0)
    probe.goal.publish(goal_message(np.zeros(9)))
    assert harness.spin_until(lambda: commands)
    commands.clear()
    probe.goal.publish(goal_message(fig8_goal))
    target = InverseKinematics(node.model).solve(fig8_goal).displacements
    assert harness.spin_until(
        lambda: commands and np.allclose(commands[-1].position, target, rtol=0, atol=1e-12),
        timeout=5.0,
    )
    y = np.array([c.position for c in commands])
    t_ns = np.array(
        [c.header.stamp.sec * 1_000_000_000 + c.header.stamp.nanosec for c in commands],
        dtype=np.int64,
    )
    speed = np.abs(np.diff(y, axis=0)).max(axis=1) / np.maximum(np.diff(t_ns) * 1e-9, 1e-9)
    assert len(commands) > 10  # 7.8 mm at 20 mm/s = 0.39 s at 100 Hz
    assert speed.max() <= 0.02 * (1 + 1e-6)  # stamped with the time each ramp point is for


def test_parameters_are_validated_live(harness):
    node = harness.add(ConfigurationCommand(context=harness.context))
    result = node.set_parameters([Parameter("method", value="min_norm")])[0]
    assert not result.successful and "overactuated" in result.reason
    result = node.set_parameters([Parameter("weights", value=[1.0, 2.0])])[0]
    assert not result.successful and "weights" in result.reason
    result = node.set_parameters([Parameter("curvature_limit", value=-1.0)])[0]
    assert not result.successful
    assert node.set_parameters(
        [Parameter("weights", value=[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])]
    )[0].successful
    assert node.commander.inverse.weights.tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1]
    assert node.set_parameters([Parameter("command_rate", value=5.0)])[
        0
    ].successful  # rates are live
    assert node.timer.timer_period_ns == 200_000_000
    assert not node.set_parameters([Parameter("command_rate", value=0.0)])[0].successful


def test_a_partial_catheter_is_refused(harness):
    with pytest.raises(
        ParameterError, match="catheter.section_axial_stiffness: missing from the parameter file"
    ):
        ConfigurationCommand(
            context=harness.context,
            parameter_overrides=[Parameter("catheter.section_lengths", value=[0.7, 0.064, 0.061])],
        )


def test_a_catheter_file_without_the_identification_fields_gets_their_defaults(harness):
    """A file written before issue 11 (no zero offsets, free lengths, tip offset), of 3 tendons:
    the node starts,
    each left-out field its zero default sized for the file's tendons (not the embedded catheter's
    4)."""
    import math

    from catheter_control.model import CatheterParameters, Section, Tendon

    design = CatheterParameters(
        [Section(0.1, 530.0, 5.3e-4)],
        [
            Tendon(f"t{k}", 0, 2e-3 * np.array([math.cos(a), math.sin(a)]), 4450.0)
            for k, a in enumerate((0.0, 2.1, 4.2))
        ],
    )
    values = {
        k: v
        for k, v in design.to_ros_parameters().items()
        if k not in ("tendon_zero_offsets", "tendon_free_lengths", "tip_offset")
    }
    node = harness.add(
        ConfigurationCommand(
            context=harness.context,
            parameter_overrides=[Parameter(f"catheter.{k}", value=v) for k, v in values.items()],
        )
    )
    assert (
        node.model.tendon_zero_offsets.tolist() == [0.0, 0.0, 0.0] and node.model.tip_offset == 0.0
    )


def test_a_wrongly_typed_catheter_is_refused(harness, default_parameters):
    values = default_parameters.to_ros_parameters()
    overrides = [
        Parameter(f"catheter.{k}", value=v) for k, v in values.items() if k != "tendon_sections"
    ]
    overrides.append(Parameter("catheter.tendon_sections", value=[1.0, 1.0, 2.0, 2.0]))
    with pytest.raises(ParameterError, match="catheter.tendon_sections"):
        SlackEstimator(context=harness.context, parameter_overrides=overrides)


def joint_state(names, positions) -> JointState:
    return JointState(name=list(names), position=[float(p) for p in positions])


def test_slack_estimator_matches_the_library(harness, default_model):
    node = harness.add(SlackEstimator(context=harness.context))
    probe = Probe(harness)
    slack = probe.collect(JointState, "slack", SENSOR_QOS)
    estimates = probe.collect(Float64MultiArray, "configuration_estimate", SENSOR_QOS)
    assert harness.spin_until(lambda: probe.states.get_subscription_count() > 0)
    y = [0.0, 0.0, 0.0, 0.003126]
    # Names in another order than the model's: matched by name.
    probe.states.publish(joint_state(["tendon_3", "tendon_2", "tendon_1", "tendon_0"], y[::-1]))
    assert harness.spin_until(lambda: slack and estimates)
    expected = SlackSolver(default_model).solve(y)
    assert np.array(slack[0].position) == pytest.approx(expected.slack, rel=1e-9, abs=1e-15)
    assert np.array(slack[0].effort) == pytest.approx(expected.tensions, rel=1e-9, abs=1e-12)
    assert configuration_from_message(estimates[0], 3) == pytest.approx(
        expected.configuration, rel=1e-9
    )
    assert node.diagnostics.level == "WARN" and "tendon_0, tendon_2" in node.diagnostics.message


@pytest.mark.parametrize(
    "bad, reason",
    [
        (joint_state(["tendon_0", "tendon_1", "tendon_2"], [0, 0, 0]), "missing tendons tendon_3"),
        (
            joint_state(["tendon_0", "tendon_1", "tendon_2", "tendon_3"], [0, 0, float("nan"), 0]),
            "non-finite",
        ),
        (
            JointState(name=["tendon_0", "tendon_1", "tendon_2", "tendon_3"], position=[0.0]),
            "4 names but 1 positions",
        ),
    ],
)
def test_slack_estimator_refuses_bad_readings(harness, bad, reason):
    node = harness.add(SlackEstimator(context=harness.context))
    probe = Probe(harness)
    slack = probe.collect(JointState, "slack", SENSOR_QOS)
    assert harness.spin_until(lambda: probe.states.get_subscription_count() > 0)
    probe.states.publish(bad)
    assert harness.spin_until(lambda: node.rejected == 1)
    assert reason in node.diagnostics.message
    probe.states.publish(joint_state(["tendon_0", "tendon_1", "tendon_2", "tendon_3"], [1e-3] * 4))
    assert harness.spin_until(lambda: slack)  # still running


def test_slack_estimator_decimates_to_estimate_rate(harness):
    """estimate_rate: only the newest reading is solved, at that rate, however fast readings
    come."""
    node = harness.add(
        SlackEstimator(
            context=harness.context, parameter_overrides=[Parameter("estimate_rate", value=20.0)]
        )
    )
    probe = Probe(harness)
    slack = probe.collect(JointState, "slack", SENSOR_QOS)
    assert harness.spin_until(lambda: probe.states.get_subscription_count() > 0)
    names = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]
    start = __import__("time").monotonic()
    for k in range(100):  # ~500 Hz of readings for 0.2 s
        reading = joint_state(names, [1e-3 + 1e-6 * k] * 4)
        reading.header.stamp.sec, reading.header.stamp.nanosec = 1, k
        last_stamp = reading.header.stamp
        probe.states.publish(reading)
        harness.executor.spin_once(timeout_sec=0.002)
    # the newest reading is solved (the slack message carries its header): waited for, however
    # loaded the machine
    assert harness.spin_until(lambda: slack and slack[-1].header.stamp == last_stamp, timeout=30.0)
    elapsed = __import__("time").monotonic() - start
    assert (
        1 <= node.solved <= 20.0 * elapsed + 2
    )  # at most one per timer period: only the newest of each


def test_the_first_goal_ramps_from_the_measured_position(harness, fig8_goal):
    """max_tendon_speed also bounds the first goal: the ramp starts where tendon_states says the
    spools are."""
    node = harness.add(
        ConfigurationCommand(
            context=harness.context,
            parameter_overrides=[Parameter("max_tendon_speed", value=0.02)],
        )
    )
    probe = Probe(harness)
    commands = probe.collect(JointState, "tendon_command", COMMAND_QOS)
    assert harness.spin_until(
        lambda: probe.goal.get_subscription_count() > 0
        and probe.states.get_subscription_count() > 0
    )
    home = [0.001, 0.0, 0.002, 0.0]
    probe.states.publish(joint_state(["tendon_0", "tendon_1", "tendon_2", "tendon_3"], home))
    assert harness.spin_until(lambda: node.measured is not None)
    probe.goal.publish(goal_message(fig8_goal))
    assert harness.spin_until(lambda: commands)
    target = InverseKinematics(node.model).solve(fig8_goal).displacements
    first = np.array(commands[0].position)
    assert (
        np.abs(first - home).max() < 0.02 * 0.05
    )  # within one 50 ms of ramp of the measured position
    assert harness.spin_until(
        lambda: np.allclose(commands[-1].position, target, rtol=0, atol=1e-12), timeout=5.0
    )
    # all tendons arrive together: the ramp is a straight line in displacement space
    y = np.array([c.position for c in commands])
    direction = (target - home) / np.linalg.norm(target - home)
    offsets = (y - home) - np.outer((y - home) @ direction, direction)
    assert np.abs(offsets).max() < 1e-12


# ------------------------------------------------------- issue 9: implausible readings and goals,
# named fields
TENDONS = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]


@pytest.mark.parametrize(
    "value", [1e308, 1e300, -1e300, 0.5], ids=["1e308", "1e300", "-1e300", "0.5 m"]
)
def test_slack_estimator_refuses_implausible_readings(harness, value):
    """1e308 gave NaN/inf estimates, 1e300 curvatures ~1e299, with diagnostics OK: refused, nothing
    published."""
    node = harness.add(SlackEstimator(context=harness.context))
    probe = Probe(harness)
    slack = probe.collect(JointState, "slack", SENSOR_QOS)
    estimates = probe.collect(Float64MultiArray, "configuration_estimate", SENSOR_QOS)
    assert harness.spin_until(lambda: probe.states.get_subscription_count() > 0)
    probe.states.publish(joint_state(TENDONS, [1e-3] * 4))
    assert harness.spin_until(lambda: slack and estimates)
    probe.states.publish(joint_state(TENDONS, [1e-3, 1e-3, value, 1e-3]))
    assert harness.spin_until(lambda: node.rejected == 1)
    assert node.diagnostics.level == "WARN"
    assert (
        "position of tendon_2" in node.diagnostics.message
        and "(max_displacement)" in node.diagnostics.message
    )
    harness.spin_for(0.1)
    assert len(slack) == 1 and len(estimates) == 1  # nothing published for it
    probe.states.publish(joint_state(TENDONS, [2e-3] * 4))
    assert harness.spin_until(lambda: len(slack) == 2)


def test_slack_estimator_refuses_duplicated_tendon_names(harness):
    node = harness.add(SlackEstimator(context=harness.context))
    probe = Probe(harness)
    assert harness.spin_until(lambda: probe.states.get_subscription_count() > 0)
    probe.states.publish(joint_state(TENDONS + ["tendon_1"], [1e-3] * 5))
    assert harness.spin_until(lambda: node.rejected == 1)
    assert "tendon_states: name: duplicated tendon_1" in node.diagnostics.message


@pytest.mark.parametrize(
    "values, field",
    [
        ([0.0] * 3 + [1e308, 0.0, 0.0] + [0.0] * 3, "section 1 kappa_x"),
        ([0.0] * 3 + [1.7e308, 1.7e308, 0.0] + [0.0] * 3, "section 1 kappa_x"),
        ([0.0] * 7 + [-1e308, 0.0], "section 2 kappa_z"),
        ([0.0] * 8 + [1e308], "section 2 axial_strain"),
        ([0.0] * 3 + [80.0, 80.0, 0.0] + [0.0] * 3, "section 1 kappa_x, kappa_z"),
    ],
)
def test_an_extreme_goal_is_refused_naming_the_field_without_a_warning(harness, values, field):
    """A 1e308 goal leaked a RuntimeWarning (overflow in hypot); every refusal names the section
    and field."""
    import warnings

    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    assert harness.spin_until(lambda: probe.goal.get_subscription_count() > 0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        probe.goal.publish(goal_message(values))
        assert harness.spin_until(lambda: node.rejected == 1)
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert f"goal refused: goal {field}" in node.diagnostics.message
    assert (
        "beyond curvature_limit" in node.diagnostics.message
        or "beyond axial_strain_limit" in node.diagnostics.message
    )


def _layout(change):
    msg = configuration_message(np.zeros(9))
    change(msg)
    return msg


@pytest.mark.parametrize(
    "bad, reason",
    [
        (
            _layout(lambda m: setattr(m.layout.dim[1], "label", "x,y,z")),
            "layout.dim[1].label: expected",
        ),
        (
            _layout(lambda m: setattr(m.layout.dim[0], "stride", 4)),
            "layout.dim[0].stride: expected 9",
        ),
        (
            _layout(lambda m: setattr(m.layout, "data_offset", 3)),
            "layout.data_offset: expected 0, got 3",
        ),
        (
            goal_message([0.0] * 4 + [float("inf")] + [0.0] * 4),
            "data[4] (section 1 kappa_z) = inf",
        ),
        (Float64MultiArray(), "configuration_goal: data: expected 9 values"),
    ],
)
def test_goal_layout_faults_are_refused_naming_the_field(harness, bad, reason):
    node = harness.add(ConfigurationCommand(context=harness.context))
    probe = Probe(harness)
    assert harness.spin_until(lambda: probe.goal.get_subscription_count() > 0)
    probe.goal.publish(bad)
    assert harness.spin_until(lambda: node.rejected == 1)
    assert reason in node.diagnostics.message and node.diagnostics.level == "WARN"
