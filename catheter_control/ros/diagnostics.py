"""``/diagnostics``: one status per node, in the manner of ``diagnostic_updater``."""

from __future__ import annotations

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from catheter_control.ros.interface import DIAGNOSTICS

LEVELS = {
    "OK": DiagnosticStatus.OK,
    "WARN": DiagnosticStatus.WARN,
    "ERROR": DiagnosticStatus.ERROR,
    "STALE": DiagnosticStatus.STALE,
}


class Diagnostics:
    """A small equivalent of ``diagnostic_updater``: one status per node on ``/diagnostics``.

    Publishes every ``period`` and at once whenever the level changes. The
    status is named ``<namespace>/<node>`` so that several suites on one
    graph stay apart.

    Parameters
    ----------
    node : Node
        The node that publishes (as a tf2 broadcaster takes its node).
    period : float
        Publishing period [s].
    clock : rclpy.clock.Clock, optional
        Clock of the publishing timer (default the node's); a safety loop
        passes its steady clock, so its status keeps coming when ROS time
        (``use_sim_time``) stops.
    """

    LEVELS = LEVELS

    def __init__(self, node: Node, period: float = 1.0, clock=None) -> None:
        self._node = node
        self._publisher = node.create_publisher(
            DIAGNOSTICS.type, DIAGNOSTICS.name, DIAGNOSTICS.qos
        )
        self.name = f"{node.get_namespace().rstrip('/')}/{node.get_name()}".lstrip("/")
        self.level = "OK"
        self.message = "starting"
        self.values: dict[str, str] = {}
        self._timer = node.create_timer(period, self.publish, clock=clock)

    def set(self, level: str, message: str, values: Mapping[str, object] | None = None) -> None:
        """Set the status (``level`` one of OK, WARN, ERROR, STALE); publishes at once if the level
        changed."""
        if level not in LEVELS:
            raise ValueError(f"level: expected one of {', '.join(LEVELS)}, got {level!r}")
        changed = level != self.level
        self.level, self.message = level, message
        if values is not None:
            self.values = {k: text(v) for k, v in values.items()}
        if changed:
            self.publish()

    def publish(self) -> None:
        """Publish the current status now."""
        status = DiagnosticStatus(
            level=LEVELS[self.level],
            name=self.name,
            message=self.message,
            hardware_id="catheter_control",
        )
        status.values = [KeyValue(key=k, value=v) for k, v in self.values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(msg)


def text(value: object) -> str:
    """A key-value's value as diagnostics show it: lists comma-separated ("none" if empty), floats
    to 6 digits."""
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value)) or "none"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
