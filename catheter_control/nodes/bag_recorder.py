"""``bag_recorder``: record the suite's topics into a rosbag2 bag (MCAP by default).

A thin node around :class:`catheter_control.ros.recorder.BagRecorder`.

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
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.interface import TOPICS
from catheter_control.ros.parameters import ParameterError, declare_parameters
from catheter_control.ros.recorder import STORAGES, BagRecorder, drain

NAME = "bag_recorder"

#: Every topic of the interface (architecture.md §4), with its type, so each is subscribed at once.
DEFAULT_TOPICS = [f"{t.name}:{t.type_name}" for t in TOPICS]

#: The node's parameters (all read-only: a recording is configured once).
SCHEMA: tuple[ParameterSpec, ...] = (
    ParameterSpec("topics", "string_array",
                  "topics to record: 'topic' (type from the graph) or 'topic:pkg/msg/Type' (subscribed at once); "
                  "relative names resolve in the node namespace"),
    ParameterSpec("storage", "string", "rosbag2 storage plugin", choices=tuple(STORAGES)),
    ParameterSpec("output", "string", "bag directory to create (must not exist); empty: catheter_<UTC time> in the cwd"),
)
DEFAULTS = {"topics": DEFAULT_TOPICS, "storage": "mcap", "output": ""}


def default_output(directory: Path | None = None) -> Path:
    """``catheter_<UTC YYYYmmddTHHMMSSZ>`` in ``directory`` (cwd), suffixed ``_1``, ``_2``... if taken."""
    base = (directory or Path.cwd()) / f"catheter_{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}"
    path, n = base, 0
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}_{n}")
    return path


class BagRecorderNode(Node):
    """The ``bag_recorder`` node: declares the parameters (:data:`SCHEMA`) and holds a :class:`BagRecorder`.

    Raises
    ------
    ParameterError
        A parameter of the wrong type or value (the message names the parameter).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, **kwargs)
        values, _ = declare_parameters(self, SCHEMA, DEFAULTS)
        output = values["output"]
        try:
            self.recorder = BagRecorder(self, Path(output) if output else default_output(), values["topics"],
                                        storage=values["storage"])
        except ValueError as exc:
            # The recorder's messages start with the argument's name; say which parameter it came from.
            text = str(exc)
            name = next((p for p in ("storage", "output") if text.startswith(p)), "topics")
            raise ParameterError(text if text.startswith(name) else f"{name}: {text}") from None
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self.report)

    def report(self) -> None:
        """Diagnostics: messages per topic; WARN while a topic has had no publisher to record from."""
        waiting = sorted(set(self.recorder.topics) - self.recorder.subscribed)
        values: dict[str, object] = dict(self.recorder.counts)
        values["path"] = self.recorder.path
        if waiting:
            self.diagnostics.set("WARN", f"no publisher yet on {len(waiting)} topics: {', '.join(waiting)}", values)
        else:
            self.diagnostics.set("OK", f"recording: {self.recorder.total} messages", values)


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
        except ParameterError as exc:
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
