"""``slack_estimator``: measured tendon displacements -> slack, tensions and configuration (eq. 8,
OSQP).

Subscribes ``tendon_states`` (sensor_msgs/JointState, sensor-data QoS), solves
the slack-aware forward kinematics for the encoder displacements and
publishes ``slack`` (JointState: position = slack delta [m] (eq. 7), effort =
estimated tension [N]) and ``configuration_estimate`` (same layout as the
goal), stamped with the reading's stamp. With ``estimate_rate`` > 0 it keeps
only the newest reading and solves at that rate; otherwise every reading.
A WARN diagnostic names the slack tendons.

A reading beyond ``max_displacement`` (default a tenth of the catheter's
length, far beyond any tendon travel; the drive's own limits are within
+-1 m) or an estimate that is not finite is refused and nothing is published
for it. ``tendon_states`` older than ``input_timeout`` is reported stale
(WARN): no estimate is published without a fresh reading. Every callback is
guarded (:func:`catheter_control.ros.guard.guarded`).
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node

from catheter_control.model import SlackSolver
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.conversions import (
    configuration_message,
    displacements_from_joint_state,
    joint_state_message,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.guard import InputWatch, guarded
from catheter_control.ros.interface import (
    CONFIGURATION_ESTIMATE,
    SENSOR_STREAM_QOS,
    SLACK,
    TENDON_STATES,
)
from catheter_control.ros.parameters import (
    ACCEPT,
    changed_values,
    declare_catheter,
    declare_parameters,
    guard_parameter_changes,
)
from catheter_control.ros.runner import run

#: The node's own parameters (live). ``max_displacement`` defaults to a tenth of the catheter's
#: length (:func:`default_max_displacement`).
SCHEMA = (
    ParameterSpec(
        "estimate_rate",
        "double",
        "solve at this rate on the newest reading; 0 = solve every " "reading",
        "Hz",
        0.0,
        1e4,
        read_only=False,
    ),
    ParameterSpec(
        "max_displacement",
        "double",
        "largest |tendon displacement| of a plausible reading; beyond it "
        "the reading is refused",
        "m",
        1e-6,
        10.0,
        read_only=False,
    ),
    ParameterSpec(
        "input_timeout",
        "double",
        "tendon_states older than this is reported stale (WARN); longer "
        "than the drive's publish period",
        "s",
        1e-3,
        3600.0,
        read_only=False,
    ),
)


def default_max_displacement(model) -> float:
    """A tenth of the catheter's length [m]: tendon travel is millimetres; 1e300 is no reading."""
    return 0.1 * sum(s.length for s in model.parameters.sections)


class SlackEstimator(Node):
    """Slack-aware forward kinematics node (docs/architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("slack_estimator", **kwargs)
        self.model = declare_catheter(self)
        self.solver = SlackSolver(self.model)
        self.names = list(self.model.tendon_names)
        self.settings, _ = declare_parameters(
            self,
            SCHEMA,
            {
                "estimate_rate": 0.0,
                "input_timeout": 0.5,
                "max_displacement": default_max_displacement(self.model),
            },
        )
        rate = self.settings["estimate_rate"]
        self.latest = None
        self.solved = 0
        self.rejected = 0
        self.slack_pub = self.create_publisher(SLACK.type, SLACK.name, SLACK.qos)
        self.estimate_pub = self.create_publisher(
            CONFIGURATION_ESTIMATE.type, CONFIGURATION_ESTIMATE.name, CONFIGURATION_ESTIMATE.qos
        )
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set("OK", f"waiting for {TENDON_STATES.name}")
        self.watch = InputWatch(
            self, self.diagnostics, {TENDON_STATES.name: self.settings["input_timeout"]}
        )
        # deeper than the topic's own depth: a 1 kHz stream survives a few ms of descheduling
        self.create_subscription(
            TENDON_STATES.type,
            TENDON_STATES.name,
            guarded(self, self.diagnostics, TENDON_STATES.name)(self.on_reading),
            SENSOR_STREAM_QOS,
        )
        self.timer = None
        self._set_rate(rate)
        guard_parameter_changes(self, self.diagnostics, self.on_parameters)

    def on_reading(self, msg) -> None:
        self.watch.seen(TENDON_STATES.name)
        if self.timer is None:
            self.on_states(msg)
        else:
            self.latest = msg  # decimated: only the newest reading is solved, at estimate_rate

    def on_parameters(self, parameters):
        # type and range are the descriptor's (ROS refuses those before this runs)
        values = {k: v for k, v in changed_values(parameters).items() if k in self.settings}
        if "estimate_rate" in values and values["estimate_rate"] != self.settings["estimate_rate"]:
            self._set_rate(values["estimate_rate"])
        if "input_timeout" in values and values["input_timeout"] != self.settings["input_timeout"]:
            self.watch.set_timeout(values["input_timeout"])
        self.settings = {**self.settings, **values}
        return ACCEPT

    def _set_rate(self, rate: float) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = (
            self.create_timer(1.0 / rate, guarded(self, None, "estimate timer")(self.on_timer))
            if rate > 0
            else None
        )

    def on_timer(self) -> None:
        if self.latest is not None and not self.watch.is_stale(TENDON_STATES.name):
            msg, self.latest = self.latest, None
            self.on_states(msg)

    def on_states(self, msg) -> None:
        try:
            y_hat = displacements_from_joint_state(msg, self.names, TENDON_STATES.name)
            limit = self.settings["max_displacement"]
            beyond = np.flatnonzero(np.abs(y_hat) > limit)
            if beyond.size:
                raise ValueError(
                    f"{TENDON_STATES.name}: position of "
                    f"{', '.join(self.names[i] for i in beyond)} = "
                    f"{y_hat[beyond].tolist()} m, expected |position| <= {limit:g} m "
                    f"(max_displacement): not a reading of this catheter"
                )
        except ValueError as exc:
            self._refuse(f"reading refused: {exc}")
            return
        estimate = self.solver.solve(y_hat)
        if not estimate.converged:
            self.get_logger().error(
                f"slack estimate failed: {estimate.status}", throttle_duration_sec=1.0
            )
            self.watch.report("ERROR", f"slack estimate failed: {estimate.status}")
            return
        outputs = {
            "slack": estimate.slack,
            "tensions": estimate.tensions,
            "configuration": estimate.configuration,
        }
        bad = [
            name
            for name, v in outputs.items()
            if not np.isfinite(np.asarray(v, dtype=float)).all()
        ]
        if bad:
            self._refuse(
                f"estimate refused: non-finite {', '.join(bad)} for positions {y_hat.tolist()} m"
            )
            return
        self.solved += 1
        slack = joint_state_message(
            self.names, msg.header.stamp, estimate.slack, effort=estimate.tensions
        )
        slack.header = (
            msg.header
        )  # the reading's whole header: a consumer matches estimate to reading
        self.slack_pub.publish(slack)
        configuration = configuration_message(estimate.configuration)
        self.estimate_pub.publish(configuration)
        values = {
            "slack_tendons": estimate.slack_tendons,
            "estimates": self.solved,
            "rejected_readings": self.rejected,
        }
        if estimate.slack_tendons:
            self.watch.report(
                "WARN", f"slack tendons: {', '.join(estimate.slack_tendons)}", values
            )
        else:
            self.watch.report("OK", "all tendons taut", values)

    def _refuse(self, reason: str) -> None:
        """Log and report a refused reading: nothing is published for it, the last estimate
        stands."""
        self.rejected += 1
        self.get_logger().warning(reason, throttle_duration_sec=1.0)
        self.watch.report(
            "WARN", reason, {"rejected_readings": self.rejected, "estimates": self.solved}
        )


def main(args=None) -> int:
    return run(SlackEstimator, "slack_estimator", args)


if __name__ == "__main__":
    raise SystemExit(main())
