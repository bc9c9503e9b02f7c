"""``configuration_command``: configuration and tip goals -> tendon displacement commands, open or
closed loop.

Subscribes ``configuration_goal`` (std_msgs/Float64MultiArray, 3 values per
section) and ``tip_goal`` (geometry_msgs/PoseStamped in ``catheter_base``: the
tip position; the pose's y axis is the tip tangent, used with
``tip_tangent_weight``), publishes ``tendon_command`` (sensor_msgs/JointState:
position = commanded displacement [m], effort = tension [N] the model predicts
for it), ``predicted_configuration`` (transient local: what that command
reaches under the slack-aware model, eq. 8) and ``configuration_reference``
(transient local: the configuration sent to the inverse, i.e. the goal after
the task-space solve and the closed-loop correction).

``method`` picks the inverse of configuration goals (``weighted_pinv`` = eq. 9,
``constrained`` = eq. 9's least squares with every tendon taut within
``min_tension``/``tension_limit`` and the displacement limits). Tip goals
always go through the task-space inverse with those bounds inside its loop;
an unreachable tip is answered with the closest reachable one and a WARN
naming what limits it.

``feedback`` closes the loop: ``configuration`` on ``configuration_measured`` (the shape node's arc
fits; the message has no stamp, so it is taken as captured the vision pipeline's latency before its
arrival, that latency being the median age of the same fits' ``tip_measured``), ``tip`` on
``tip_measured`` (stamped with the camera's exposure). The encoder readings of the capture instant
carry a measurement to the current command (a Smith predictor,
:meth:`ConfigurationCommander.measurement`), so neither latency nor the plant's lag is integrated
as error. Measurements older than ``feedback_timeout`` are not used: the correction is held and the
node WARNs; so it does when the loop's stream never arrives (``stale_inputs`` names it, "never
received": the loop would run open). ``tracking_error`` (measured tip minus goal tip) is published
for every fresh ``tip_measured``, open loop too. ``slack`` from the slack estimator freezes the
integrator while a tendon is slack.

A goal of the wrong size, with NaN/inf, or beyond the curvature/strain limits
is refused with a logged reason and the last good command stays. With
``max_tendon_speed`` > 0 a goal becomes a displacement ramp; the current
command is re-published at ``command_rate`` so the drive's watchdog sees a
live commander. ``tendon_states`` older than ``input_timeout`` is reported
stale and a first ramp from that old position is refused. The policy itself
is :class:`catheter_control.control.ConfigurationCommander`; every callback
is guarded (:func:`catheter_control.ros.guard.guarded`).

The commander's bounds stay below the drive's (:mod:`catheter_control.control.limits`):
once ``<ns>/tendon_drive`` is on the graph its ``tension_limit`` and
displacement limits are read (an asynchronous parameter get, never waited
for) and followed on ``/parameter_events``. If ``tension_limit`` is above
80 % of the drive's, or the displacement range reaches beyond the drive's,
the node logs an ERROR naming both values and the margin, reports it on
``/diagnostics`` (ERROR, ``drive_limits: margin violated``, for as long as it
lasts) and bounds every command by the safe values (the drive's less the
margin; the parameters keep the user's values); with no safe value (the
drive's limit less the margin not above ``min_tension``) goals are refused.
A live parameter change that would violate the margin is refused.
"""

from __future__ import annotations

import collections

import numpy as np
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events
from rclpy.time import Time

from catheter_control.control import COMMANDER_DEFAULTS, COMMANDER_SCHEMA, ConfigurationCommander
from catheter_control.control.limits import TENSION_MARGIN, DriveMargin, drive_margin
from catheter_control.model import SlackSolver, default_weights
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import (
    configuration_from_message,
    configuration_message,
    displacements_from_joint_state,
    joint_state_message,
    tip_from_pose,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.guard import InputWatch, guarded
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_COMMAND,
    CONFIGURATION_GOAL,
    CONFIGURATION_MEASURED,
    CONFIGURATION_REFERENCE,
    PREDICTED_CONFIGURATION,
    SLACK,
    TENDON_COMMAND,
    TENDON_DRIVE,
    TENDON_STATES,
    TIP_GOAL,
    TIP_MEASURED,
    TRACKING_ERROR,
)
from catheter_control.ros.parameters import (
    ACCEPT,
    changed_values,
    declare_catheter,
    declare_parameters,
    guard_parameter_changes,
    ParameterError,
    reject,
)
from catheter_control.ros.runner import run

#: The node's own parameter (live); the commander's are COMMANDER_SCHEMA.
SCHEMA = (
    ParameterSpec(
        "input_timeout",
        "double",
        "tendon_states older than this is reported stale (WARN) and "
        "not used as a ramp's start; longer than the drive's publish period",
        "s",
        1e-3,
        3600.0,
        read_only=False,
    ),
)
#: A tendon whose estimated slack displacement exceeds this is slack (freezes the closed loop) [m].
SLACK_THRESHOLD = 1e-6
#: The measurement stream each feedback mode closes the loop on.
FEEDBACK_TOPICS = {"configuration": CONFIGURATION_MEASURED.name, "tip": TIP_MEASURED.name}
#: The drive's limits the commander's bounds are checked against (control/limits.py).
DRIVE_LIMITS = ("tension_limit", "displacement_lower_limit", "displacement_upper_limit")
#: The commander's bounds checked against them.
BOUND_NAMES = ("tension_limit", "min_tension", "min_displacement", "max_displacement")
#: How often the node looks for the drive on the graph [s] (a look is a non-blocking graph query).
DRIVE_POLL_PERIOD = 1.0


class ConfigurationCommand(Node):
    """Inverse kinematics and closed-loop tracking node (docs/architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__(CONFIGURATION_COMMAND, **kwargs)
        self.model = declare_catheter(self)
        defaults = {**COMMANDER_DEFAULTS, "weights": default_weights(self.model).tolist()}
        self.settings, _ = declare_parameters(self, COMMANDER_SCHEMA, defaults)
        self.settings.update(declare_parameters(self, SCHEMA, {"input_timeout": 0.5})[0])
        try:
            self.commander = ConfigurationCommander(
                self.model, self.settings, SlackSolver(self.model)
            )
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.names = list(self.model.tendon_names)
        self.rejected = 0
        self.feedback_counts = {"accepted": 0, "rejected": 0}
        self.measured = (
            None  # where the spools are: a first ramp starts there, not at an assumed home
        )
        self.vision_latencies: collections.deque = collections.deque(
            maxlen=15
        )  # tip_measured ages at arrival [ns]
        self._create_publishers()
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", "waiting for a goal")
        self.watch = InputWatch(
            self,
            self.diagnostics,
            {
                TENDON_STATES.name: self.settings["input_timeout"],
                **{t: self.settings["feedback_timeout"] for t in FEEDBACK_TOPICS.values()},
            },
        )
        self._require_feedback(self.settings["feedback"])
        self._subscribe_inputs()
        self.timer = self._command_timer(self.settings["command_rate"])
        self._follow_drive_limits()

    def _create_publishers(self) -> None:
        """The tendon command, the predicted configuration, the reference and the tracking
        error."""
        self.command_pub = self.create_publisher(
            TENDON_COMMAND.type, TENDON_COMMAND.name, TENDON_COMMAND.qos
        )
        self.predicted_pub = self.create_publisher(
            PREDICTED_CONFIGURATION.type, PREDICTED_CONFIGURATION.name, PREDICTED_CONFIGURATION.qos
        )
        self.reference_pub = self.create_publisher(
            CONFIGURATION_REFERENCE.type, CONFIGURATION_REFERENCE.name, CONFIGURATION_REFERENCE.qos
        )
        self.error_pub = self.create_publisher(
            TRACKING_ERROR.type, TRACKING_ERROR.name, TRACKING_ERROR.qos
        )

    def _subscribe_inputs(self) -> None:
        """The goals, the drive's states, the feedback and slack inputs and the parameters, each
        guarded (an exception is a diagnostic, not the node's end)."""
        for topic, callback in (
            (CONFIGURATION_GOAL, self.on_goal),
            (TIP_GOAL, self.on_tip_goal),
            (TENDON_STATES, self.on_states),
            (CONFIGURATION_MEASURED, self.on_configuration),
            (TIP_MEASURED, self.on_tip),
            (SLACK, self.on_slack),
        ):
            self.create_subscription(
                topic.type,
                topic.name,
                guarded(self, self.diagnostics, topic.name)(callback),
                topic.qos,
            )
        guard_parameter_changes(self, self.diagnostics, self.on_parameters)

    def _follow_drive_limits(self) -> None:
        """The drive's live limits: a client of its ``get_parameters``, ``/parameter_events`` and
        the poll timer."""
        # the drive's live limits: read once it is on the graph, followed on /parameter_events,
        # never waited for
        self.drive_limits: dict | None = None
        self.margin: DriveMargin | None = None
        self._status = (self.diagnostics.level, self.diagnostics.message, None)
        self._drive_name = f"{self.get_namespace().rstrip('/')}/{TENDON_DRIVE}"
        # one client of the drive's get_parameters (not a whole AsyncParameterClient: six clients
        # per commander)
        self._drive_client = self.create_client(GetParameters, f"{TENDON_DRIVE}/get_parameters")
        self._drive_request = None
        self.create_subscription(
            ParameterEvent,
            "/parameter_events",
            guarded(self, self.diagnostics, "parameter_events")(self.on_parameter_event),
            qos_profile_parameter_events,
        )
        self._drive_timer = self.create_timer(
            DRIVE_POLL_PERIOD, guarded(self, self.diagnostics, "drive limits")(self.poll_drive)
        )

    # ------------------------------------------------------------- callbacks
    def on_goal(self, msg) -> None:
        now = self.get_clock().now()
        try:
            goal = configuration_from_message(msg, self.model.n_sections, CONFIGURATION_GOAL.name)
            self._check_drive_margin()
            self._check_ramp_start()
            command = self.commander.goal(goal, now.nanoseconds, self.measured)
        except ValueError as exc:
            self._refused(CONFIGURATION_GOAL.name, exc)
            return
        self._commanded(now, command, command.status, command.message)

    def on_tip_goal(self, msg) -> None:
        now = self.get_clock().now()
        try:
            position, tangent = tip_from_pose(msg, TIP_GOAL.name, BASE_FRAME)
            self._check_drive_margin()
            self._check_ramp_start()
            weighted = self.commander.settings["tip_tangent_weight"] > 0.0
            solution, command = self.commander.tip_goal(
                position, tangent if weighted else None, now.nanoseconds, self.measured
            )
        except ValueError as exc:
            self._refused(TIP_GOAL.name, exc)
            return
        values = {
            "tip_goal_reachable": solution.reachable,
            "tip_position_error_m": solution.position_error,
            "tip_tangent_error_rad": solution.tangent_error,
            "task_space_iterations": solution.iterations,
        }
        if not solution.reachable:
            self.get_logger().warning(
                f"tip goal unreachable: commanding the closest reachable tip, "
                f"{solution.position_error * 1e3:.2f} mm from the goal ({solution.reason})",
                throttle_duration_sec=1.0,
            )
            self._commanded(
                now,
                command,
                "WARN",
                f"tip goal unreachable, closest reachable tip "
                f"{solution.position_error * 1e3:.2f} mm away: {solution.reason}",
                values,
            )
        else:
            self._commanded(now, command, command.status, f"tip goal: {command.message}", values)

    def on_states(self, msg) -> None:
        try:
            measured = displacements_from_joint_state(msg, self.names, TENDON_STATES.name)
        except ValueError:
            # the drive's own readings; the slack estimator reports malformed ones (and a stale
            # stream shows)
            return
        self.watch.seen(TENDON_STATES.name)  # only a usable reading counts as a live stream
        self.measured = measured
        self.commander.spools(Time.from_msg(msg.header.stamp).nanoseconds, measured)

    def on_configuration(self, msg) -> None:
        if self.commander.settings["feedback"] != "configuration":
            return
        now = self.get_clock().now()
        try:
            measured = configuration_from_message(
                msg, self.model.n_sections, CONFIGURATION_MEASURED.name, allow_nan=True
            )
        except ValueError as exc:
            self._feedback_refused(CONFIGURATION_MEASURED.name, exc)
            return
        self.watch.seen(CONFIGURATION_MEASURED.name)
        # no stamp in the message: captured the vision pipeline's latency (measured on
        # tip_measured) before arrival
        self._feedback(now, now.nanoseconds - self._vision_latency_ns(), configuration=measured)

    def on_tip(self, msg) -> None:
        now = self.get_clock().now()
        try:
            position, tangent = tip_from_pose(msg, TIP_MEASURED.name, BASE_FRAME)
        except ValueError as exc:
            self._feedback_refused(TIP_MEASURED.name, exc)
            return
        stamp = Time.from_msg(msg.header.stamp).nanoseconds
        fresh = (now.nanoseconds - stamp) * 1e-9 <= self.commander.settings["feedback_timeout"]
        if fresh and stamp <= now.nanoseconds:
            self.vision_latencies.append(now.nanoseconds - stamp)
        past = self.commander.goal_at(stamp)
        if past is not None and fresh:
            error = Vector3Stamped()
            error.header.frame_id, error.header.stamp = BASE_FRAME, msg.header.stamp
            error.vector.x, error.vector.y, error.vector.z = map(float, position - past[1])
            self.error_pub.publish(error)
        if self.commander.settings["feedback"] == "tip":
            self.watch.seen(TIP_MEASURED.name)
            self._feedback(now, stamp, tip=position, tangent=tangent)

    def on_slack(self, msg) -> None:
        try:
            slack = displacements_from_joint_state(msg, self.names, SLACK.name)
        except ValueError:
            return  # the slack estimator's own output; it reports its own faults
        self.commander.slack_tendons = tuple(
            n for n, d in zip(self.names, slack) if d > SLACK_THRESHOLD
        )

    def on_timer(self) -> None:
        now = self.get_clock().now()
        if self.commander.step(now.nanoseconds) is not None:
            self._publish_command(now)

    def on_parameters(self, parameters):
        # ranges and types are the descriptors' (ROS refuses those before this runs)
        settings = {
            **self.settings,
            **{k: v for k, v in changed_values(parameters).items() if k in self.settings},
        }
        margin = None
        if self.drive_limits is not None and any(
            settings[k] != self.settings[k] for k in BOUND_NAMES
        ):
            margin = drive_margin(settings, self.drive_limits)
            new = [
                p for p in margin.problems if self.margin is None or p not in self.margin.problems
            ]
            # a live change into the drive's limits is refused (found at start: the safe value is
            # used)
            if new:
                return reject("; ".join(new))
        try:
            self.commander.configure(self._commander_settings(settings, margin or self.margin))
        except ValueError as exc:
            return reject(str(exc))
        if margin is not None:
            self._set_margin(margin)
        # everything checked and applied to the commander: the node's own follow
        if settings["command_rate"] != self.settings["command_rate"]:
            self.destroy_timer(self.timer)
            self.timer = self._command_timer(settings["command_rate"])
        if settings["input_timeout"] != self.settings["input_timeout"]:
            self.watch.set_timeout(settings["input_timeout"], TENDON_STATES.name)
        if settings["feedback_timeout"] != self.settings["feedback_timeout"]:
            for topic in FEEDBACK_TOPICS.values():
                self.watch.set_timeout(settings["feedback_timeout"], topic)
        if settings["feedback"] != self.settings["feedback"]:
            self._require_feedback(settings["feedback"])
        self.settings = settings
        return ACCEPT

    def poll_drive(self) -> None:
        """Read the drive's limits once it is on the graph (again after it left); a non-blocking
        request."""
        if not self._drive_client.service_is_ready():
            self._drive_request = None  # gone (or not yet there): read it afresh when it is back
            return
        if self._drive_request is not None:
            return
        self._drive_request = self._drive_client.call_async(
            GetParameters.Request(names=list(DRIVE_LIMITS))
        )
        self._drive_request.add_done_callback(
            guarded(self, self.diagnostics, "drive limits")(self.on_drive_limits)
        )

    def on_drive_limits(self, future) -> None:
        response = future.result()
        values = (
            [parameter_value_to_python(v) for v in response.values] if response is not None else []
        )
        if len(values) != len(DRIVE_LIMITS):
            self.get_logger().error(
                f"{self._drive_name}: expected its {', '.join(DRIVE_LIMITS)}, got {values!r}"
            )
            return
        self.apply_drive_limits(dict(zip(DRIVE_LIMITS, values)))

    def on_parameter_event(self, msg) -> None:
        if msg.node != self._drive_name or self.drive_limits is None:
            return
        changed = {
            p.name: parameter_value_to_python(p.value)
            for p in (*msg.new_parameters, *msg.changed_parameters)
            if p.name in DRIVE_LIMITS
        }
        if changed:
            self.apply_drive_limits({**self.drive_limits, **changed})

    def apply_drive_limits(self, drive: dict) -> None:
        """Check the commander's bounds against the drive's ``drive`` (its parameter values); on a
        violated margin
        log an ERROR naming both, report it, and bound the commander by the safe values (goals
        refused if none)."""
        drive = {
            k: (v if isinstance(v, (int, float)) and not isinstance(v, bool) else None)
            for k, v in drive.items()
        }
        if drive.get("tension_limit") is None:
            self.get_logger().error(
                f"{self._drive_name}: no tension_limit to check the commander's bounds against"
            )
            return
        margin = drive_margin(self.settings, drive)
        self.drive_limits = drive
        self.commander.configure(self._commander_settings(self.settings, margin))
        self._set_margin(margin)

    # --------------------------------------------------------------- helpers
    def _commander_settings(self, settings: dict, margin: DriveMargin | None) -> dict:
        """The commander's values of the node's ``settings``, its bounds within the drive's
        (``margin``)."""
        values = {k: v for k, v in settings.items() if k in COMMANDER_DEFAULTS or k == "weights"}
        if margin is not None and not margin.ok and margin.usable:
            values.update(
                tension_limit=margin.tension_limit,
                min_displacement=margin.min_displacement,
                max_displacement=margin.max_displacement,
            )
        return values

    def _set_margin(self, margin: DriveMargin) -> None:
        old, self.margin = self.margin, margin
        if not margin.ok and (old is None or old.problems != margin.problems):
            used = (
                f"using tension_limit {margin.tension_limit:g} N, displacements "
                f"[{margin.min_displacement:g}, "
                f"{margin.max_displacement:g}] m"
                if margin.usable
                else "no safe bound: goals refused"
            )
            self.get_logger().error(
                f"limits: {margin.message}; {used} (required margin {TENSION_MARGIN:.0%} of the "
                f"drive's tension_limit)"
            )
        self._report(*self._status)

    def _check_drive_margin(self) -> None:
        if self.margin is not None and not self.margin.usable:
            raise ValueError(f"no command within the drive's limits: {self.margin.message}")

    def _report(self, level: str, message: str, values: dict | None) -> None:
        """The node's status (through the input watch), with a violated drive margin raised to
        ERROR."""
        self._status = (level, message, values)
        values = {
            **(self.diagnostics.values if values is None else values),
            "drive_limits": "unknown"
            if self.margin is None
            else ("ok" if self.margin.ok else "margin violated"),
        }
        if self.margin is not None and not self.margin.ok:
            used = (
                f"bounded by tension_limit {self.margin.tension_limit:g} N"
                if self.margin.usable
                else "goals refused"
            )
            level, message = "ERROR", f"limits: {self.margin.message}; {used}; {message}"
        self.watch.report(level, message, values)

    def _require_feedback(self, mode: str) -> None:
        """The loop of ``mode`` needs its stream: stale ("never received") if it does not come
        within
        ``feedback_timeout``, not silently open loop; a stream the loop does not use is neither."""
        for name, topic in FEEDBACK_TOPICS.items():
            if name == mode:
                self.watch.require(topic)
            else:
                self.watch.release(topic)

    def _vision_latency_ns(self) -> int:
        """The vision pipeline's latency [ns]: median of the recent ``tip_measured`` ages at
        arrival (0 before one)."""
        return int(np.median(self.vision_latencies)) if self.vision_latencies else 0

    def _check_ramp_start(self) -> None:
        if (
            self.commander.command is None
            and self.commander.max_speed > 0.0
            and self.watch.is_stale(TENDON_STATES.name)
        ):
            raise ValueError(
                f"{TENDON_STATES.name} stale (no reading for "
                f"{self.watch.age(TENDON_STATES.name):.2f}"
                f" s): a first ramp must start where the spools are, not where they were"
            )

    def _refused(self, topic: str, exc: Exception) -> None:
        self.rejected += 1
        self.get_logger().warning(
            f"{topic} refused, last command kept: {exc}", throttle_duration_sec=1.0
        )
        self._report(
            "WARN",
            f"goal refused: {exc}",
            {**self.diagnostics.values, "rejected_goals": self.rejected},
        )

    def _feedback_refused(self, topic: str, exc: Exception) -> None:
        self.feedback_counts["rejected"] += 1
        self.get_logger().warning(
            f"{topic} not used, correction held: {exc}", throttle_duration_sec=1.0
        )
        self._report(
            "WARN",
            f"{topic} not used: {exc}",
            {**self.diagnostics.values, "feedback_rejected": self.feedback_counts["rejected"]},
        )

    def _feedback(self, now, stamp_ns: int, **measurement) -> None:
        try:
            update, command = self.commander.measurement(now.nanoseconds, stamp_ns, **measurement)
        except ValueError as exc:
            self._feedback_refused("feedback", exc)
            return
        if update is None:
            return
        self.feedback_counts["accepted" if update.accepted else "rejected"] += 1
        values = {
            **self.diagnostics.values,
            "feedback": self.commander.settings["feedback"],
            "feedback_accepted": self.feedback_counts["accepted"],
            "feedback_rejected": self.feedback_counts["rejected"],
            "correction_norm": float(np.linalg.norm(self.commander.feedback.correction)),
            "feedback_saturated": update.saturated,
        }
        if command is not None:
            self._commanded(
                now, command, command.status, f"closed loop: {command.message}", values
            )
        elif not update.accepted or update.stale:
            self._report(
                "WARN", f"feedback measurement not used, correction held: {update.reason}", values
            )

    def _commanded(
        self, now, command, level: str, message: str, extra: dict | None = None
    ) -> None:
        self._publish_command(now)
        # after the command: whoever waits for the prediction finds the goal's command already out
        self.predicted_pub.publish(configuration_message(command.predicted))
        self.reference_pub.publish(configuration_message(command.reference))
        self._report(
            level, message, {**command.values, **(extra or {}), "rejected_goals": self.rejected}
        )

    def _command_timer(self, rate: float):
        return self.create_timer(
            1.0 / rate, guarded(self, self.diagnostics, "command timer")(self.on_timer)
        )

    def _publish_command(self, stamp) -> None:
        """Publish the current command, stamped with ``stamp``, the time it is the command for."""
        tensions = self.commander.tensions()
        # JointState leaves effort empty when it is unknown (slack model did not converge)
        effort = tensions if np.isfinite(tensions).all() else None
        self.command_pub.publish(
            joint_state_message(self.names, stamp.to_msg(), self.commander.command, effort=effort)
        )


def main(args=None) -> int:
    return run(ConfigurationCommand, CONFIGURATION_COMMAND, args)


if __name__ == "__main__":
    raise SystemExit(main())
