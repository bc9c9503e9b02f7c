"""``configuration_command``: configuration goals -> tendon displacement commands (inverse kinematics, eq. 9).

Subscribes ``configuration_goal`` (std_msgs/Float64MultiArray, 3 values per
section), publishes ``tendon_command`` (sensor_msgs/JointState: position =
commanded displacement [m], effort = tension [N] the slack-aware model predicts
for it) and ``predicted_configuration`` (the configuration that command reaches
under the slack-aware model, eq. 8). A goal of the wrong size, with NaN/inf, or
beyond the curvature/strain limits is refused with a logged reason and the
last good command stays. With ``max_tendon_speed`` > 0 a goal becomes a
displacement ramp, all tendons arriving together; the current command is
re-published at ``command_rate`` so the drive's watchdog sees a live commander.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from catheter_control.drive.ramp import DisplacementRamp
from catheter_control.model import METHODS, InverseKinematics, SlackSolver, check_goal_limits, default_weights
from catheter_control.nodes.common import (
    ACCEPT,
    COMMAND_QOS,
    SENSOR_QOS,
    Diagnostics,
    ParameterError,
    configuration_from_message,
    configuration_message,
    declare,
    declare_catheter,
    descriptor,
    displacements_from_joint_state,
    reject,
    run,
)


class ConfigurationCommand(Node):
    """Inverse kinematics node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("configuration_command", **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        weights = declare(self, "weights", default_weights(self.model).tolist(), descriptor(
            "diagonal of W for weighted_pinv (eq. 9), 3 per section; default: curvatures of articulating sections"))
        method = declare(self, "method", "weighted_pinv", descriptor(
            f"inverse kinematics: {' | '.join(METHODS)} (geometric: y = D^T L0 q, the paper's uncompensated baseline)"))
        self.curvature_limit = declare(self, "curvature_limit", 100.0, descriptor(
            "largest |kappa| of a goal section [1/m]", floating=(0.0, 1e4)))
        self.strain_limit = declare(self, "axial_strain_limit", 0.2, descriptor(
            "largest |axial strain| of a goal section [-]", floating=(0.0, 0.99)))
        self.max_speed = declare(self, "max_tendon_speed", 0.0, descriptor(
            "largest tendon speed of a goal ramp [m/s]; 0 = step to each goal", floating=(0.0, 10.0)))
        self.command_rate = declare(self, "command_rate", 100.0, descriptor(
            "rate of ramp steps and of re-publishing the current command [Hz]", floating=(1.0, 1e4)))
        try:
            self.ik = InverseKinematics(self.model, method, weights if method == "weighted_pinv" else None, self.solver)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None

        self.names = list(self.model.tendon_names)
        self.command = None  # current commanded displacements [m]
        self.ramp: DisplacementRamp | None = None
        self._tensions_for = self._tensions = None  # the command the cached tensions belong to
        self.rejected = 0
        self.command_pub = self.create_publisher(JointState, "tendon_command", COMMAND_QOS)
        self.predicted_pub = self.create_publisher(Float64MultiArray, "predicted_configuration", COMMAND_QOS)
        self.create_subscription(Float64MultiArray, "configuration_goal", self.on_goal, COMMAND_QOS)
        # where the spools are: a first ramp starts there, not at an assumed home
        self.measured = None
        self.create_subscription(JointState, "tendon_states", self.on_states, SENSOR_QOS)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for a goal")
        self.add_on_set_parameters_callback(self.on_parameters)
        self.timer = self.create_timer(1.0 / self.command_rate, self.on_timer)

    # ------------------------------------------------------------- callbacks
    def on_goal(self, msg: Float64MultiArray) -> None:
        try:
            goal = configuration_from_message(msg, self.model.n_sections)
            check_goal_limits(goal, self.curvature_limit, self.strain_limit)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"goal refused, last command kept: {exc}")
            self.diagnostics.set("WARN", f"goal refused: {exc}", {"rejected_goals": self.rejected})
            return
        solution = self.ik.solve(goal)
        predicted = solution.predicted
        start = self.command if self.command is not None else self.measured
        if self.max_speed > 0.0 and start is not None:
            self.ramp = DisplacementRamp(start, solution.displacements, self.get_clock().now().nanoseconds,
                                         self.max_speed)
            self.command = start.copy()
            self.on_timer()
        else:
            self.ramp = None
            self.command = solution.displacements
            self._publish_command(predicted.tensions)
        # after the command: whoever waits for the prediction finds the goal's command already out
        self.predicted_pub.publish(configuration_message(predicted.configuration))
        values = {"pushing_tendons": solution.pushing_tendons, "predicted_slack_tendons": predicted.slack_tendons,
                  "rejected_goals": self.rejected}
        if solution.pushing_tendons:
            self.diagnostics.set("WARN", "goal needs pushing tendons; slack predicted", values)
        else:
            self.diagnostics.set("OK", "goal commanded", values)

    def on_states(self, msg: JointState) -> None:
        try:
            self.measured = displacements_from_joint_state(msg, self.names)
        except ValueError:
            pass  # the drive's own readings; the slack estimator reports malformed ones

    def on_timer(self) -> None:
        if self.command is None:
            return
        stamp = self.get_clock().now()
        if self.ramp is not None:
            self.command, arrived = self.ramp.at(stamp.nanoseconds)
            if arrived:
                self.ramp = None
        self._publish_command(None, stamp)

    def on_parameters(self, parameters):
        values = {p.name: p.value for p in parameters}
        method = values.get("method", self.ik.method)
        weights = values.get("weights", None if self.ik.weights is None else self.ik.weights.tolist())
        for name in ("curvature_limit", "axial_strain_limit", "max_tendon_speed", "command_rate"):
            if name in values and not (isinstance(values[name], float) and values[name] >= 0):
                return reject(f"{name}: expected a float >= 0, got {values[name]!r}")
        if values.get("command_rate", 1.0) <= 0:
            return reject("command_rate: expected a rate > 0 [Hz]")
        if "method" in values or "weights" in values:
            try:
                ik = InverseKinematics(self.model, method, (weights or None) if method == "weighted_pinv" else None,
                                       self.solver)
            except ValueError as exc:
                return reject(str(exc))
            self.ik = ik
        self.curvature_limit = values.get("curvature_limit", self.curvature_limit)
        self.strain_limit = values.get("axial_strain_limit", self.strain_limit)
        self.max_speed = values.get("max_tendon_speed", self.max_speed)
        if "command_rate" in values:
            self.command_rate = values["command_rate"]
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(1.0 / self.command_rate, self.on_timer)
        return ACCEPT

    # --------------------------------------------------------------- helpers
    def _publish_command(self, tensions: np.ndarray | None, stamp=None) -> None:
        """Publish the current command, stamped with the time it is the command for."""
        if tensions is None:
            # a re-published, unchanged command keeps its tensions; a ramp point needs its own
            if self._tensions_for is not None and np.array_equal(self._tensions_for, self.command):
                tensions = self._tensions
            else:
                tensions = self.solver.solve(self.command).tensions
        self._tensions_for, self._tensions = self.command.copy(), tensions
        msg = JointState()
        msg.header.stamp = (stamp or self.get_clock().now()).to_msg()
        msg.name = self.names
        msg.position = self.command.tolist()
        # JointState leaves effort empty when it is unknown (slack model did not converge)
        msg.effort = tensions.tolist() if np.isfinite(tensions).all() else []
        self.command_pub.publish(msg)


def main(args=None) -> int:
    return run(ConfigurationCommand, "configuration_command", args)


if __name__ == "__main__":
    raise SystemExit(main())
