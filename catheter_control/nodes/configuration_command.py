"""``configuration_command``: configuration goals -> tendon displacement commands (inverse kinematics, eq. 9).

Subscribes ``configuration_goal`` (std_msgs/Float64MultiArray, 3 values per
section), publishes ``tendon_command`` (sensor_msgs/JointState: position =
commanded displacement [m], effort = tension [N] the slack-aware model predicts
for it) and ``predicted_configuration`` (transient local: the configuration
that command reaches under the slack-aware model, eq. 8). A goal of the wrong
size, with NaN/inf, or beyond the curvature/strain limits is refused with a
logged reason and the last good command stays. With ``max_tendon_speed`` > 0
a goal becomes a displacement ramp, all tendons arriving together; the current
command is re-published at ``command_rate`` so the drive's watchdog sees a
live commander. The policy itself is :class:`catheter_control.control.ConfigurationCommander`.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node

from catheter_control.control import COMMANDER_DEFAULTS, COMMANDER_SCHEMA, ConfigurationCommander
from catheter_control.model import InverseKinematics, SlackSolver, default_weights
from catheter_control.ros.conversions import (
    configuration_from_message,
    configuration_message,
    displacements_from_joint_state,
    joint_state_message,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.interface import (
    CONFIGURATION_COMMAND,
    CONFIGURATION_GOAL,
    PREDICTED_CONFIGURATION,
    TENDON_COMMAND,
    TENDON_STATES,
)
from catheter_control.ros.parameters import (
    ACCEPT,
    ParameterError,
    changed_values,
    declare_catheter,
    declare_parameters,
    reject,
)
from catheter_control.ros.runner import run


class ConfigurationCommand(Node):
    """Inverse kinematics node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__(CONFIGURATION_COMMAND, **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        defaults = {**COMMANDER_DEFAULTS, "weights": default_weights(self.model).tolist()}
        self.settings, _ = declare_parameters(self, COMMANDER_SCHEMA, defaults)
        try:
            self.commander = ConfigurationCommander(self._inverse(self.settings), self.settings["curvature_limit"],
                                                    self.settings["axial_strain_limit"],
                                                    self.settings["max_tendon_speed"])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.names = list(self.model.tendon_names)
        self.rejected = 0
        self.measured = None  # where the spools are: a first ramp starts there, not at an assumed home
        self.command_pub = self.create_publisher(TENDON_COMMAND.type, TENDON_COMMAND.name, TENDON_COMMAND.qos)
        self.predicted_pub = self.create_publisher(PREDICTED_CONFIGURATION.type, PREDICTED_CONFIGURATION.name,
                                                   PREDICTED_CONFIGURATION.qos)
        self.create_subscription(CONFIGURATION_GOAL.type, CONFIGURATION_GOAL.name, self.on_goal,
                                 CONFIGURATION_GOAL.qos)
        self.create_subscription(TENDON_STATES.type, TENDON_STATES.name, self.on_states, TENDON_STATES.qos)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for a goal")
        self.add_on_set_parameters_callback(self.on_parameters)
        self.timer = self.create_timer(1.0 / self.settings["command_rate"], self.on_timer)

    # ------------------------------------------------------------- callbacks
    def on_goal(self, msg) -> None:
        now = self.get_clock().now()
        try:
            goal = configuration_from_message(msg, self.model.n_sections)
            solution = self.commander.goal(goal, now.nanoseconds, self.measured)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"goal refused, last command kept: {exc}")
            self.diagnostics.set("WARN", f"goal refused: {exc}", {"rejected_goals": self.rejected})
            return
        self._publish_command(now)
        # after the command: whoever waits for the prediction finds the goal's command already out
        predicted = solution.predicted
        self.predicted_pub.publish(configuration_message(predicted.configuration))
        values = {"pushing_tendons": solution.pushing_tendons, "predicted_slack_tendons": predicted.slack_tendons,
                  "rejected_goals": self.rejected, "rank": solution.rank,
                  "rank_deficient": self.commander.ik.rank_deficient,
                  "unreachable_goal_components": solution.unreachable}
        if solution.unreachable:
            # eq. 9 is least squares: what it cannot reach (a rank-deficient W A, or more weighted entries than
            # tendons) is named, and the command is the minimum-norm one for the rest
            self.diagnostics.set("WARN", f"goal partly unreachable (rank of W A {solution.rank}): "
                                 f"{', '.join(solution.unreachable)}", values)
        elif solution.pushing_tendons:
            self.diagnostics.set("WARN", "goal needs pushing tendons; slack predicted", values)
        else:
            self.diagnostics.set("OK", "goal commanded", values)

    def on_states(self, msg) -> None:
        try:
            self.measured = displacements_from_joint_state(msg, self.names, TENDON_STATES.name)
        except ValueError:
            pass  # the drive's own readings; the slack estimator reports malformed ones

    def on_timer(self) -> None:
        now = self.get_clock().now()
        if self.commander.step(now.nanoseconds) is not None:
            self._publish_command(now)

    def on_parameters(self, parameters):
        # ranges and types are the descriptors' (ROS refuses those before this runs)
        settings = {**self.settings, **changed_values(parameters)}
        try:
            ik = self._inverse(settings) if settings["method"] != self.settings["method"] or \
                settings["weights"] != self.settings["weights"] else self.commander.ik
        except ValueError as exc:
            return reject(str(exc))
        # everything checked: apply all together
        self.commander.ik = ik
        self.commander.curvature_limit = settings["curvature_limit"]
        self.commander.axial_strain_limit = settings["axial_strain_limit"]
        self.commander.max_speed = settings["max_tendon_speed"]
        if settings["command_rate"] != self.settings["command_rate"]:
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(1.0 / settings["command_rate"], self.on_timer)
        self.settings = settings
        return ACCEPT

    # --------------------------------------------------------------- helpers
    def _inverse(self, settings: dict) -> InverseKinematics:
        method = settings["method"]
        weights = (settings["weights"] or None) if method == "weighted_pinv" else None
        return InverseKinematics(self.model, method, weights, self.solver)

    def _publish_command(self, stamp) -> None:
        """Publish the current command, stamped with ``stamp``, the time it is the command for."""
        tensions = self.commander.tensions()
        # JointState leaves effort empty when it is unknown (slack model did not converge)
        effort = tensions if np.isfinite(tensions).all() else None
        self.command_pub.publish(joint_state_message(self.names, stamp.to_msg(),
                                                     self.commander.command, effort=effort))


def main(args=None) -> int:
    return run(ConfigurationCommand, CONFIGURATION_COMMAND, args)


if __name__ == "__main__":
    raise SystemExit(main())
