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

``tendon_states`` (where the spools are: a first ramp starts there) older
than ``input_timeout`` is reported stale (WARN), and a goal that would ramp
from that old position is refused. Every callback is guarded
(:func:`catheter_control.ros.guard.guarded`).
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node

from catheter_control.control import COMMANDER_DEFAULTS, COMMANDER_SCHEMA, ConfigurationCommander
from catheter_control.model import InverseKinematics, SlackSolver, default_weights
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import (
    configuration_from_message,
    configuration_message,
    displacements_from_joint_state,
    joint_state_message,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.guard import InputWatch, guarded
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

#: The node's own parameter (live); the commander's are COMMANDER_SCHEMA.
SCHEMA = (ParameterSpec("input_timeout", "double", "tendon_states older than this is reported stale (WARN) and "
                        "not used as a ramp's start; longer than the drive's publish period", "s", 1e-3, 3600.0,
                        read_only=False),)


class ConfigurationCommand(Node):
    """Inverse kinematics node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__(CONFIGURATION_COMMAND, **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        defaults = {**COMMANDER_DEFAULTS, "weights": default_weights(self.model).tolist()}
        self.settings, _ = declare_parameters(self, COMMANDER_SCHEMA, defaults)
        self.settings.update(declare_parameters(self, SCHEMA, {"input_timeout": 0.5})[0])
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
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for a goal")
        self.watch = InputWatch(self, self.diagnostics, {TENDON_STATES.name: self.settings["input_timeout"]})
        self.create_subscription(CONFIGURATION_GOAL.type, CONFIGURATION_GOAL.name,
                                 guarded(self, self.diagnostics, CONFIGURATION_GOAL.name)(self.on_goal),
                                 CONFIGURATION_GOAL.qos)
        self.create_subscription(TENDON_STATES.type, TENDON_STATES.name,
                                 guarded(self, self.diagnostics, TENDON_STATES.name)(self.on_states),
                                 TENDON_STATES.qos)
        self.add_on_set_parameters_callback(guarded(self, self.diagnostics, "parameters", fallback=lambda exc: reject(
            f"parameters: refused, nothing applied ({type(exc).__name__}: {exc})"))(self.on_parameters))
        self.timer = self._command_timer(self.settings["command_rate"])

    # ------------------------------------------------------------- callbacks
    def on_goal(self, msg) -> None:
        now = self.get_clock().now()
        try:
            goal = configuration_from_message(msg, self.model.n_sections, CONFIGURATION_GOAL.name)
            if self.commander.command is None and self.commander.max_speed > 0.0 and \
                    self.watch.is_stale(TENDON_STATES.name):
                raise ValueError(f"{TENDON_STATES.name} stale (no reading for {self.watch.age(TENDON_STATES.name):.2f}"
                                 f" s): a first ramp must start where the spools are, not where they were")
            solution = self.commander.goal(goal, now.nanoseconds, self.measured)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"goal refused, last command kept: {exc}", throttle_duration_sec=1.0)
            self.watch.report("WARN", f"goal refused: {exc}", {"rejected_goals": self.rejected})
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
            self.watch.report("WARN", f"goal partly unreachable (rank of W A {solution.rank}): "
                              f"{', '.join(solution.unreachable)}", values)
        elif solution.pushing_tendons:
            self.watch.report("WARN", "goal needs pushing tendons; slack predicted", values)
        else:
            self.watch.report("OK", "goal commanded", values)

    def on_states(self, msg) -> None:
        try:
            measured = displacements_from_joint_state(msg, self.names, TENDON_STATES.name)
        except ValueError:
            return  # the drive's own readings; the slack estimator reports malformed ones (and a stale stream shows)
        self.watch.seen(TENDON_STATES.name)  # only a usable reading counts as a live stream
        self.measured = measured

    def on_timer(self) -> None:
        now = self.get_clock().now()
        if self.commander.step(now.nanoseconds) is not None:
            self._publish_command(now)

    def on_parameters(self, parameters):
        # ranges and types are the descriptors' (ROS refuses those before this runs)
        settings = {**self.settings, **{k: v for k, v in changed_values(parameters).items() if k in self.settings}}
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
            self.timer = self._command_timer(settings["command_rate"])
        if settings["input_timeout"] != self.settings["input_timeout"]:
            self.watch.set_timeout(settings["input_timeout"])
        self.settings = settings
        return ACCEPT

    # --------------------------------------------------------------- helpers
    def _command_timer(self, rate: float):
        return self.create_timer(1.0 / rate, guarded(self, self.diagnostics, "command timer")(self.on_timer))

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
