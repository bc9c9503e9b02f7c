"""``bag_recorder``: record the suite's topics into a rosbag2 bag (MCAP by default).

A thin node around :class:`catheter_control.tools.recorder.BagRecorder`.

Parameters (read-only)
----------------------
topics : string array
    ``topic`` or ``topic:pkg/msg/Type``; relative names resolve in the node's
    namespace. Default: every topic of architecture.md §4, with its type.
storage : string
    ``mcap`` (default) or ``sqlite3``.
output : string
    Bag directory to create; must not exist. Default (empty): ``catheter_<UTC
    time>`` in the working directory (with ``_1``, ``_2``... if that is taken).

Run::

    bag_recorder --ros-args -r __ns:=/catheter -p output:=run1

SIGINT and SIGTERM stop it cleanly: messages the middleware has already
received are written, the bag is closed whole and the summary is printed on
stdout; exit code 0. A bad parameter prints one message on stderr and exits 2.
"""

from __future__ import annotations

import signal
import sys
import threading
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from catheter_control.nodes.common import Diagnostics

from catheter_control.tools.recorder import STORAGES, BagRecorder, drain

NAME = "bag_recorder"

#: architecture.md §4, with types so recording needs no discovery.
DEFAULT_TOPICS = [
    "configuration_goal:std_msgs/msg/Float64MultiArray",
    "tendon_command:sensor_msgs/msg/JointState",
    "predicted_configuration:std_msgs/msg/Float64MultiArray",
    "tendon_states:sensor_msgs/msg/JointState",
    "slack:sensor_msgs/msg/JointState",
    "configuration_estimate:std_msgs/msg/Float64MultiArray",
    "vision/points:sensor_msgs/msg/PointCloud2",
    "shape/path:nav_msgs/msg/Path",
    "shape/markers:visualization_msgs/msg/MarkerArray",
    "configuration_measured:std_msgs/msg/Float64MultiArray",
    "/diagnostics:diagnostic_msgs/msg/DiagnosticArray",
]


def default_output(directory: Path | None = None) -> Path:
    """``catheter_<UTC YYYYmmddTHHMMSSZ>`` in ``directory`` (cwd), suffixed ``_1``, ``_2``... if taken."""
    base = (directory or Path.cwd()) / f"catheter_{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}"
    path, n = base, 0
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}_{n}")
    return path


class BagRecorderNode(Node):
    """The ``bag_recorder`` node: declares the parameters and holds a :class:`BagRecorder`.

    Raises
    ------
    ValueError
        A parameter of the wrong type or value (message names the parameter).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, **kwargs)
        topics = self._declare(
            "topics", DEFAULT_TOPICS,
            "topics to record: 'topic' (type from the graph) or 'topic:pkg/msg/Type'; relative names "
            "resolve in the node namespace")
        storage = self._declare("storage", "mcap", f"storage plugin: {' or '.join(STORAGES)}")
        output = self._declare(
            "output", "", "bag directory to create (must not exist); empty: catheter_<UTC time> in the cwd")
        try:
            # An empty array on the command line arrives as an unset value (None).
            self.recorder = BagRecorder(self, Path(output) if output else default_output(), list(topics or []),
                                        storage=storage)
        except ValueError as exc:
            # Name the parameter the value came from.
            text = str(exc)
            prefix = next((p for p in ("storage", "output") if text.startswith(p)), "topics")
            raise ValueError(text if text.startswith(prefix) else f"{prefix}: {text}") from None
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self.report)

    def report(self) -> None:
        """Diagnostics: messages per topic; WARN while a topic has no publisher to record from."""
        waiting = sorted(set(self.recorder.topics) - self.recorder.subscribed)
        values = {topic: count for topic, count in self.recorder.counts.items()}
        values["path"] = self.recorder.path
        if waiting:
            self.diagnostics.set("WARN", f"no publisher yet on {len(waiting)} topics: {', '.join(waiting)}", values)
        else:
            self.diagnostics.set("OK", f"recording: {self.recorder.total} messages", values)

    def _declare(self, name: str, default, description: str):
        try:
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=description, read_only=True)).value
        except (InvalidParameterTypeException, ParameterUninitializedException) as exc:
            expected = "a string array, e.g. \"['chatter:std_msgs/msg/String']\"" if isinstance(default, list) \
                else "a string"
            given = getattr(self, "_parameter_overrides", {}).get(name)
            got = f"{given.type_.name.lower()} {given.value!r}" if given is not None else str(exc)
            raise ValueError(f"{name}: expected {expected}, got {got}") from None


def main(args: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM; close the bag whole and print the summary.

    rclpy's own handlers would shut the context down on the signal, after which
    the queued messages could no longer be taken; so they are disabled and both
    signals only request the stop, which happens between two ``spin_once``.

    Returns
    -------
    int
        0 after a clean stop, 2 if a parameter is bad.
    """
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)  # returns None: no ``with``
    except Exception as exc:  # malformed --ros-args (rcl's parser)
        print(f"{NAME}: error: {exc}", file=sys.stderr)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        return 2
    node = None
    try:
        try:
            node = BagRecorderNode()
        except ValueError as exc:
            print(f"{NAME}: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        drain(executor, node.recorder)
        print(node.recorder.close(), flush=True)
        executor.remove_node(node)
        executor.shutdown()
        return 0
    finally:
        if node is not None:
            if hasattr(node, "recorder"):
                node.recorder.close()  # idempotent; writes the bag whole even after an exception
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
