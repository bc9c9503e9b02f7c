"""``bag_recorder``: record the suite's topics into a rosbag2 bag (MCAP by default).

A thin node around :class:`catheter_control.ros.recorder.BagRecorder`.

Parameters (read-only)
----------------------
profile : string
    What to record (:data:`catheter_control.ros.recorder.PROFILES`): ``full``
    (every topic of docs/architecture.md §4, the 30 Hz point cloud included),
    ``control`` (all but ``vision/points`` and ``shape/markers``) or ``compact``
    (default: the ``control`` topics and ``vision/points`` decimated to 1 Hz).
topics : string array
    ``topic`` or ``topic:pkg/msg/Type``; relative names resolve in the node's
    namespace. A type, given or advertised on the graph, is recorded only if it
    is a message of an installed ROS interface package
    (:mod:`catheter_control.ros.message_types`): nothing of that name is ever
    imported from the working directory. Default: the profile's topics, with their types. Given, it
    replaces the profile's list; the profile's decimation still applies to the
    topics it lists (``compact``'s 1 Hz ``vision/points``).
storage : string
    ``mcap`` (default) or ``sqlite3``.
output : string
    Bag directory to create; must not exist. Default (empty): ``catheter_<UTC
    time>`` in the working directory (with ``_1``, ``_2``... if that is taken).
compression : string
    MCAP chunk compression: ``zstd`` (default), ``lz4`` or ``none``.
flush_period : double
    Commit period [s] (0.5): a killed recorder loses at most this much.
depth : integer
    Reader queue depth [samples] (1000: 1 s of a 1 kHz stream).
queue_bytes : integer
    Bound of the write queue [bytes] (256 MiB); what does not fit is dropped and counted.
reserve : integer
    Minimum reserve [bytes] kept in the bag directory to close the bag on a full disk (1 MiB).
threaded : bool
    Write in a writer thread (true, default) or in the executor's callbacks (false, the
    first recorder's way; for benchmarks).

Run::

    bag_recorder --ros-args -r __ns:=/catheter -p output:=run1                    # compact
    bag_recorder --ros-args -r __ns:=/catheter -p output:=run1 -p profile:=full   # every message
    bag_recorder --reindex run1     # after a kill -9: rebuild the MCAP's index and metadata.yaml

Diagnostics: OK while every topic has a publisher and nothing is lost (a
decimated message is not lost: its count is a key-value); WARN
while a topic has had no publisher, or is not recorded (its publishers
advertise another type than the one given, or one that is not a message of
an installed interface package), or once messages were dropped (write queue
full) or never delivered (gaps in the publishers' sequence numbers), naming
the topics and why; ERROR from the first failed write (disk full): the recording
stops there and the bag is closed whole at once, with ``metadata.yaml``
giving exactly what it holds. Key-values per topic: ``written``, and
``received/dropped/failed/missed`` where any are lost.

Exit codes. SIGINT and SIGTERM stop it cleanly: messages the middleware has
already received are written, the bag is closed whole and the summary is
printed on stdout. Exit 0 if the bag holds every message that reached the
recorder; 3 (:data:`EXIT_INCOMPLETE`) if the bag is whole but some did not
make it (disk full, write queue full: the summary says how many, per topic);
2 for a bad parameter or a directory ``--reindex`` cannot rebuild (one
message on stderr).
"""

from __future__ import annotations

import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

from rclpy.node import Node

from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.interface import FOXGLOVE_VIEW, SUITE_NODES, TOPICS
from catheter_control.ros.parameters import ParameterError, declare_parameters
from catheter_control.ros.recorder import (
    COMPRESSIONS,
    DEFAULT_PROFILE,
    PROFILES,
    STORAGES,
    BagRecorder,
    ReindexError,
    drain,
    reindex,
)
from catheter_control.ros.runner import run

NAME = "bag_recorder"

#: Exit code of a clean stop whose bag lacks messages that reached the recorder (disk full, queue
#: full).
EXIT_INCOMPLETE = 3

#: Every topic of the interface (docs/architecture.md §4), with its type, so each is subscribed at
#: once (profile ``full``).
DEFAULT_TOPICS = [f"{t.name}:{t.type_name}" for t in TOPICS]

#: Read first: the profile gives ``topics`` its default.
PROFILE_SCHEMA: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "profile",
        "string",
        "what to record: full (every topic), control (all but the point cloud and "
        "the fit's markers), compact (control and the point cloud at 1 Hz)",
        choices=tuple(PROFILES),
    ),
)

#: The node's parameters (all read-only: a recording is configured once).
SCHEMA: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "topics",
        "string_array",
        "topics to record: 'topic' (type from the graph) or 'topic:pkg/msg/Type' "
        "(subscribed at once); "
        "relative names resolve in the node namespace",
    ),
    ParameterSpec("storage", "string", "rosbag2 storage plugin", choices=tuple(STORAGES)),
    ParameterSpec(
        "output",
        "string",
        "bag directory to create (must not exist); empty: catheter_<UTC time> in the cwd",
    ),
    ParameterSpec("compression", "string", "MCAP chunk compression", choices=tuple(COMPRESSIONS)),
    ParameterSpec(
        "flush_period",
        "double",
        "commit period: a killed recorder loses at most this much",
        "s",
        0.0,
        60.0,
    ),
    ParameterSpec(
        "depth", "integer", "reader queue depth (keep last) of every subscription", "", 1, 100000
    ),
    ParameterSpec(
        "queue_bytes",
        "integer",
        "bound of the write queue; what does not fit is dropped, counted",
        "B",
        1024,
        2**40,
    ),
    ParameterSpec(
        "reserve",
        "integer",
        "minimum disk reserve kept to close the bag when the disk is full",
        "B",
        0,
        2**40,
    ),
    ParameterSpec(
        "threaded", "bool", "write in a writer thread (false: in the executor's callbacks)"
    ),
)
DEFAULTS = {
    "profile": DEFAULT_PROFILE,
    "topics": DEFAULT_TOPICS,
    "storage": "mcap",
    "output": "",
    "compression": "zstd",
    "flush_period": 0.5,
    "depth": 1000,
    "queue_bytes": 256 * 2**20,
    "reserve": 2**20,
    "threaded": True,
}


def default_output(directory: Path | None = None) -> Path:
    """``catheter_<UTC YYYYmmddTHHMMSSZ>`` in ``directory`` (cwd), suffixed ``_1``, ``_2``... if
    taken."""
    base = (directory or Path.cwd()) / f"catheter_{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}"
    path, n = base, 0
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}_{n}")
    return path


class BagRecorderNode(Node):
    """The ``bag_recorder`` node: declares the parameters (:data:`SCHEMA`) and holds a
    :class:`BagRecorder`.

    Raises
    ------
    ParameterError
        A parameter of the wrong type or value (the message names the parameter).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NAME, **kwargs)
        chosen, _ = declare_parameters(self, PROFILE_SCHEMA, DEFAULTS)
        self.profile = PROFILES[chosen["profile"]]
        values, _ = declare_parameters(self, SCHEMA, {**DEFAULTS, "topics": self.profile.entries})
        output = values["output"]
        # The writer thread wakes the executor through this when the recording stops (disk full).
        self._changed = self.create_guard_condition(self.report)
        try:
            self.recorder = BagRecorder(
                self,
                Path(output) if output else default_output(),
                values["topics"],
                storage=values["storage"],
                compression=values["compression"],
                flush_period=values["flush_period"],
                depth=values["depth"],
                queue_bytes=values["queue_bytes"],
                reserve=values["reserve"],
                threaded=values["threaded"],
                on_change=self._changed.trigger,
                max_rates=self.profile.max_rates,
            )
        except ValueError as exc:
            # The recorder's messages start with the argument's name; say which parameter it came
            # from.
            text = str(exc)
            name = next(
                (p for p in ("storage", "output", "compression") if text.startswith(p)), "topics"
            )
            raise ParameterError(text if text.startswith(name) else f"{name}: {text}") from None
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self.report)

    def destroy_node(self) -> None:
        """Close the bag (idempotent) before the node goes: it is whole even after an exception."""
        if hasattr(self, "recorder"):
            self.recorder.close()
        super().destroy_node()

    def report(self) -> None:
        """Diagnostics: ERROR once a write failed; WARN while a topic waits for a publisher or lost
        messages."""
        recorder = self.recorder
        waiting = sorted(set(recorder.topics) - recorder.subscribed)
        values: dict[str, object] = {}
        for name, s in recorder.topics.items():
            text = str(s.count)
            if s.lost or s.missed:
                text += (
                    f" (received {s.received}, dropped {s.dropped}, failed {s.failed}, missed "
                    f"{s.missed})"
                )
            if s.max_rate is not None:
                text += f" (decimated {s.decimated} to {s.max_rate:g} Hz)"
            values[name] = text
        values.update(
            path=recorder.path,
            profile=self.profile.name,
            written=recorder.total,
            received=recorder.received,
            lost=recorder.lost,
            missed=recorder.missed,
            decimated=recorder.decimated,
        )
        lossy = [
            f"{name} ({s.lost} lost, {s.missed} missed)"
            for name, s in recorder.topics.items()
            if s.lost or s.missed
        ]
        # e.g. its publishers advertise a type that is not an installed interface package, or
        # another type
        refused = [
            f"{name}: {s.problem}"
            for name, s in recorder.topics.items()
            if s.problem and not s.subscribed
        ]
        if recorder.failure:
            self.diagnostics.set(
                "ERROR",
                f"{recorder.failure}; {recorder.lost} received message(s) not in the bag",
                values,
            )
        elif lossy:
            self.diagnostics.set(
                "WARN",
                f"recording {recorder.total} messages; NOT in the bag: {', '.join(lossy)}",
                values,
            )
        elif refused:
            self.diagnostics.set(
                "WARN", f"not recording {len(refused)} topics: {'; '.join(refused)}", values
            )
        elif waiting:
            self.diagnostics.set(
                "WARN", f"no publisher yet on {len(waiting)} topics: {', '.join(waiting)}", values
            )
        else:
            self.diagnostics.set(
                "OK", f"recording ({self.profile.name}): {recorder.total} messages", values
            )


def run_reindex(directory: str) -> int:
    """``--reindex DIR``: rebuild the bag's MCAP summary and ``metadata.yaml``; 0, or 2 with the
    reason."""
    try:
        counts = reindex(directory)
    except ReindexError as exc:
        print(f"{NAME}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # unreadable, or no room for the rewritten file
        print(f"{NAME}: error: reindex {directory!r}: {exc}", file=sys.stderr)
        return 2
    print(
        f"reindexed {Path(directory).absolute()}: {sum(counts.values())} messages on "
        f"{len(counts)} topic(s)"
    )
    for topic, n in counts.items():
        print(f"  {topic}  {n}")
    return 0


def main(args: Sequence[str] | None = None) -> int:
    """Run the node until SIGINT/SIGTERM; close the bag whole and print the summary.

    The node runner (:func:`catheter_control.ros.runner.run`) installs no rclpy
    signal handlers: both signals only request the stop, so the messages
    already queued can still be taken before the bag is closed (in
    :func:`finish`), and unknown parameters are refused at start like every
    node's. ``--reindex DIR`` (before any ``--ros-args``) rebuilds a killed
    recorder's bag instead.

    Returns
    -------
    int
        0 after a clean stop with every received message in the bag, :data:`EXIT_INCOMPLETE`
        after a clean stop with some not in it, 2 if a parameter is bad.
    """
    argv = list(sys.argv[1:] if args is None else args)
    own = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    if own and own[0] == "--reindex":
        if len(own) != 2:
            print(
                f"{NAME}: error: --reindex: expected one bag directory, got {len(own) - 1}",
                file=sys.stderr,
            )
            return 2
        return run_reindex(own[1])
    return run(BagRecorderNode, NAME, args, on_stop=finish)


#: Longest wait, after a stop request, for the suite's nodes in the recorder's namespace to leave
#: the graph [s].
STOP_LINGER = 10.0
#: The nodes waited for: the suite's and the live view.
LINGER_FOR = frozenset(SUITE_NODES + (FOXGLOVE_VIEW,))


def linger(executor, node, timeout: float = STOP_LINGER) -> float:
    """Keep recording until no other node of ``node``'s namespace is on the graph (at most
    ``timeout`` [s]); the time waited [s].

    Stopped last, as ``catheter_sim`` does, even when every process gets the stop at once (Ctrl-C
    on the terminal's process group; ``ros2 launch``, which signals all its children together): the
    suite's last messages, the drive's motors-off states among them, are in the bag.
    """
    namespace = node.get_namespace()
    start = time.monotonic()

    def others() -> bool:
        return any(
            ns == namespace and n in LINGER_FOR for n, ns in node.get_node_names_and_namespaces()
        )

    while others() and time.monotonic() - start < timeout:
        executor.spin_once(timeout_sec=0.05)
    return time.monotonic() - start


def finish(executor, node: BagRecorderNode) -> int:
    """Record until the rest of the suite has gone, take what the middleware still holds, close the
    bag whole,
    print the summary; the exit status."""
    linger(executor, node)
    drain(executor, node.recorder)
    print(node.recorder.close(), flush=True)
    return EXIT_INCOMPLETE if node.recorder.lost else 0


if __name__ == "__main__":
    sys.exit(main())
