"""``slack_estimator``: measured tendon displacements -> slack, tensions and configuration (eq. 8, OSQP).

Subscribes ``tendon_states`` (sensor_msgs/JointState, sensor-data QoS), solves
the slack-aware forward kinematics for the encoder displacements and
publishes ``slack`` (JointState: position = slack delta [m] (eq. 7), effort =
estimated tension [N]) and ``configuration_estimate`` (same layout as the
goal), stamped with the reading's stamp. With ``estimate_rate`` > 0 it keeps
only the newest reading and solves at that rate; otherwise every reading.
A WARN diagnostic names the slack tendons.
"""

from __future__ import annotations

from rclpy.node import Node

from catheter_control.model import SlackSolver
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import (
    configuration_message,
    displacements_from_joint_state,
    joint_state_message,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.interface import CONFIGURATION_ESTIMATE, SENSOR_STREAM_QOS, SLACK, TENDON_STATES
from catheter_control.ros.parameters import ACCEPT, changed_values, declare_catheter, declare_parameters
from catheter_control.ros.runner import run

#: The node's own parameter (live).
SCHEMA = (ParameterSpec("estimate_rate", "double", "solve at this rate on the newest reading; 0 = solve every "
                        "reading", "Hz", 0.0, 1e4, read_only=False),)


class SlackEstimator(Node):
    """Slack-aware forward kinematics node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("slack_estimator", **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        self.names = list(self.model.tendon_names)
        rate = declare_parameters(self, SCHEMA, {"estimate_rate": 0.0})[0]["estimate_rate"]
        self.latest = None
        self.solved = 0
        self.rejected = 0
        self.slack_pub = self.create_publisher(SLACK.type, SLACK.name, SLACK.qos)
        self.estimate_pub = self.create_publisher(CONFIGURATION_ESTIMATE.type, CONFIGURATION_ESTIMATE.name,
                                                  CONFIGURATION_ESTIMATE.qos)
        # deeper than the topic's own depth: a 1 kHz stream survives a few ms of descheduling
        self.create_subscription(TENDON_STATES.type, TENDON_STATES.name, self.on_reading, SENSOR_STREAM_QOS)
        self.timer = None
        self._set_rate(rate)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", f"waiting for {TENDON_STATES.name}")
        self.add_on_set_parameters_callback(self.on_parameters)

    def on_reading(self, msg) -> None:
        if self.timer is None:
            self.on_states(msg)
        else:
            self.latest = msg  # decimated: only the newest reading is solved, at estimate_rate

    def on_parameters(self, parameters):
        # type and range are the descriptor's (ROS refuses those before this runs)
        values = changed_values(parameters)
        if "estimate_rate" in values:
            self._set_rate(values["estimate_rate"])
        return ACCEPT

    def _set_rate(self, rate: float) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / rate, self.on_timer) if rate > 0 else None

    def on_timer(self) -> None:
        if self.latest is not None:
            msg, self.latest = self.latest, None
            self.on_states(msg)

    def on_states(self, msg) -> None:
        try:
            y_hat = displacements_from_joint_state(msg, self.names, TENDON_STATES.name)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"reading refused: {exc}", throttle_duration_sec=1.0)
            self.diagnostics.set("WARN", f"reading refused: {exc}", {"rejected_readings": self.rejected})
            return
        estimate = self.solver.solve(y_hat)
        if not estimate.converged:
            self.get_logger().error(f"slack estimate failed: {estimate.status}", throttle_duration_sec=1.0)
            self.diagnostics.set("ERROR", f"slack estimate failed: {estimate.status}")
            return
        self.solved += 1
        slack = joint_state_message(self.names, msg.header.stamp, estimate.slack, effort=estimate.tensions)
        slack.header = msg.header  # the reading's whole header: a consumer matches estimate to reading
        self.slack_pub.publish(slack)
        configuration = configuration_message(estimate.configuration)
        self.estimate_pub.publish(configuration)
        values = {"slack_tendons": estimate.slack_tendons, "estimates": self.solved, "rejected_readings": self.rejected}
        if estimate.slack_tendons:
            self.diagnostics.set("WARN", f"slack tendons: {', '.join(estimate.slack_tendons)}", values)
        else:
            self.diagnostics.set("OK", "all tendons taut", values)


def main(args=None) -> int:
    return run(SlackEstimator, "slack_estimator", args)


if __name__ == "__main__":
    raise SystemExit(main())
