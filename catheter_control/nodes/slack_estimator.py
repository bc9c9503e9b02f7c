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

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.model import SlackSolver
from catheter_control.nodes.common import (
    ACCEPT,
    SENSOR_QOS,
    SENSOR_STREAM_QOS,
    Diagnostics,
    configuration_message,
    declare,
    declare_catheter,
    descriptor,
    displacements_from_joint_state,
    reject,
    run,
)


class SlackEstimator(Node):
    """Slack-aware forward kinematics node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("slack_estimator", **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        self.names = list(self.model.tendon_names)
        rate = declare(self, "estimate_rate", 0.0, descriptor(
            "solve at this rate on the newest reading [Hz]; 0 = solve every reading", floating=(0.0, 1e4)))
        self.latest: JointState | None = None
        self.solved = 0
        self.rejected = 0
        self.slack_pub = self.create_publisher(JointState, "slack", SENSOR_QOS)
        self.estimate_pub = self.create_publisher(Float64MultiArray, "configuration_estimate", SENSOR_QOS)
        self.create_subscription(JointState, "tendon_states", self.on_reading, SENSOR_STREAM_QOS)
        self.timer = None
        self._set_rate(rate)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for tendon_states")
        self.add_on_set_parameters_callback(self.on_parameters)

    def on_reading(self, msg: JointState) -> None:
        if self.timer is None:
            self.on_states(msg)
        else:
            self.latest = msg  # decimated: only the newest reading is solved, at estimate_rate

    def on_parameters(self, parameters):
        for p in parameters:
            if p.name == "estimate_rate":
                if not isinstance(p.value, float) or p.value < 0:
                    return reject(f"estimate_rate: expected a float >= 0 [Hz], got {p.value!r}")
                self._set_rate(p.value)
        return ACCEPT

    def _set_rate(self, rate: float) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / rate, self.on_timer) if rate > 0 else None

    def on_timer(self) -> None:
        if self.latest is not None:
            msg, self.latest = self.latest, None
            self.on_states(msg)

    def on_states(self, msg: JointState) -> None:
        try:
            y_hat = displacements_from_joint_state(msg, self.names)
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
        slack = JointState()
        slack.header = msg.header
        slack.name = self.names
        slack.position = estimate.slack.tolist()
        slack.effort = estimate.tensions.tolist()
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
