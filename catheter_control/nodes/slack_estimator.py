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
    SENSOR_QOS,
    Diagnostics,
    configuration_message,
    declare,
    declare_catheter,
    descriptor,
    run,
)


def displacements_from_joint_state(msg: JointState, names: list[str]) -> np.ndarray:
    """Positions of ``names`` from ``msg`` in model order; ValueError on missing names, sizes or NaN."""
    if len(msg.position) != len(msg.name):
        raise ValueError(f"tendon_states: {len(msg.name)} names but {len(msg.position)} positions")
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ValueError(f"tendon_states: missing tendons {', '.join(missing)}; expected {', '.join(names)}")
    y = np.array([msg.position[index[n]] for n in names], dtype=float)
    if not np.isfinite(y).all():
        raise ValueError(f"tendon_states: non-finite positions {y.tolist()}")
    return y


class SlackEstimator(Node):
    """Slack-aware forward kinematics node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("slack_estimator", **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        self.names = list(self.model.tendon_names)
        rate = declare(self, "estimate_rate", 0.0, descriptor(
            "solve at this rate on the newest reading [Hz]; 0 = solve every reading", read_only=True,
            floating=(0.0, 1e4)))
        self.latest: JointState | None = None
        self.solved = 0
        self.rejected = 0
        self.slack_pub = self.create_publisher(JointState, "slack", SENSOR_QOS)
        self.estimate_pub = self.create_publisher(Float64MultiArray, "configuration_estimate", SENSOR_QOS)
        self.create_subscription(JointState, "tendon_states", self.on_states if rate == 0 else self.on_keep, SENSOR_QOS)
        if rate > 0:
            self.create_timer(1.0 / rate, self.on_timer)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for tendon_states")

    def on_keep(self, msg: JointState) -> None:
        self.latest = msg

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
