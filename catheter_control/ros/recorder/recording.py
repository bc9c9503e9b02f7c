"""The recorder: :class:`BagRecorder`, a library object given a node, and :func:`drain`.

It is given a node, as tf2's broadcasters are, so any node (or a test) can
record; the ``bag_recorder`` node (:mod:`catheter_control.nodes.bag_recorder`)
is a thin wrapper around it. It combines the graph following and receiving of
:mod:`.graph` and the writing of :mod:`.writer`; the bag is written by
:mod:`.store` (MCAP: :mod:`.mcap_storage`, sqlite3: :mod:`.sqlite3_storage`;
``metadata.yaml``: :mod:`.metadata`).
"""

from __future__ import annotations

import collections
import shutil
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Mapping, Sequence

from catheter_control.ros.interface import TOPICS
from catheter_control.ros.message_types import message_class

from .graph import GraphFollower, TopicStatus
from .mcap_storage import COMPRESSIONS
from .msgtypes import ensure_in_typestore, jazzy_typestore, parse_topic
from .qos import key, upfront_qos
from .store import STORAGES, BagStore
from .writer import WriterThread

if TYPE_CHECKING:
    from rclpy.callback_groups import CallbackGroup
    from rclpy.executors import Executor
    from rclpy.node import Node
    from rclpy.timer import Timer
    from rosbags.typesys.store import Typestore

__all__ = ["BagRecorder", "drain"]


class BagRecorder(GraphFollower, WriterThread):
    """Record topics of a node's graph into a rosbag2 bag.

    The bag is created (and the output path claimed) at construction. A topic
    with a given type is subscribed at once (:func:`upfront_qos`); a topic
    given by name once a publisher of it is seen in the graph, with a QoS that
    matches all publishers seen then (:func:`subscription_qos`). The graph is
    polled every ``poll_period``: a publisher that no subscription of its topic
    matches gets one that does, and a message that arrives on two
    subscriptions is written once.

    A topic's connection (type, definition, hash, the QoS profiles its
    publishers offered) enters the bag when the poll first sees a publisher of
    it, or with its first message if that comes first; if the publisher has
    left the graph by then, the profile of the subscription that received the
    message stands in for the offered one (the publisher offered at least that).

    Parameters
    ----------
    node : rclpy.node.Node
        Node that owns the subscriptions and timers; relative topic names are
        resolved in its namespace (with its remappings).
    output : str or pathlib.Path
        Bag directory to create. Must not exist (a bag is never overwritten: the
        recorder refuses rather than write somewhere the caller did not ask).
    topics : sequence of str
        ``topic`` (type discovered from the graph) or ``topic:pkg/msg/Type``.
    storage : {'mcap', 'sqlite3'}
        Storage plugin.
    typestore : rosbags Typestore, optional
        Source of message definitions and type hashes; default the Jazzy store.
    poll_period : float
        Graph polling period [s] for topics not subscribed yet (rosbag2's default 0.1 s).
    flush_period : float
        Period [s] at which written messages are committed to the storage file; 0 commits after
        every message.
    depth : int
        Keep-last depth of the subscriptions [samples].
    callback_group : CallbackGroup, optional
        Callback group of the subscriptions and timers.
    compression : {'zstd', 'lz4', 'none'}
        MCAP chunk compression (ignored for sqlite3).
    threaded : bool
        Write in a writer thread behind a bounded queue (default); False writes in the callback.
    queue_bytes : int
        Bound of the write queue [bytes of serialized messages]; a message that does not fit is
        dropped and counted (:attr:`TopicStatus.dropped`).
    chunk_size : int
        MCAP chunk size [bytes, uncompressed] at which a chunk is closed between two commits.
    reserve : int
        Minimum size [bytes] of the reserve kept in the bag directory to close the bag on a full
        disk (grown with the index).
    on_change : callable, optional
        Called (from the writer thread; keep it short, e.g. trigger a guard condition) when the
        recording stops on a storage failure.
    max_rates : mapping, optional
        Topic name (as in ``topics``, or resolved) -> largest rate kept [Hz]: of each
        ``1/rate`` slot of receive time only the first message is written, the others are
        counted :attr:`TopicStatus.decimated` (a profile's decimation, :data:`PROFILES`).
        A name that is not among ``topics`` is ignored (a profile's limit on a topic the
        caller's list leaves out).
    write_hook : callable, optional
        Called without arguments in the writing thread just before each message is handed to
        the storage; a test stands in a storage that stalls with it (the default: none).

    Raises
    ------
    ValueError
        Unknown storage or compression, empty or duplicate topic list, a topic
        entry or type that does not resolve, an existing output path, a bag that
        cannot be created, bad periods/sizes, a rate that is not > 0.
    """

    def __init__(
        self,
        node: Node,
        output: str | Path,
        topics: Sequence[str],
        *,
        storage: str = "mcap",
        typestore: Typestore | None = None,
        poll_period: float = 0.1,
        flush_period: float = 0.5,
        depth: int = 1000,
        callback_group: CallbackGroup | None = None,
        compression: str = "zstd",
        threaded: bool = True,
        queue_bytes: int = 256 * 2**20,
        chunk_size: int = 2**20 // 2,
        reserve: int = 2**20,
        on_change: Callable[[], None] | None = None,
        max_rates: Mapping[str, float] | None = None,
        write_hook: Callable[[], None] | None = None,
    ) -> None:
        topics = _checked_arguments(
            storage,
            compression,
            topics,
            poll_period,
            flush_period,
            depth=depth,
            queue_bytes=queue_bytes,
            chunk_size=chunk_size,
            reserve=reserve,
        )
        self._node = node
        self._logger = node.get_logger()
        self._storage = storage.strip().lower()
        self._typestore = typestore if typestore is not None else jazzy_typestore()
        self._depth = depth
        self._flush_period = float(flush_period)
        self._callback_group = callback_group
        self._lock = threading.RLock()
        self._closed = False
        self._stopped = False  # no more writes: closed, or stopped on a storage failure
        self._failure = ""
        self._close_error: Exception | None = None
        self._on_change = on_change
        self._write_hook = write_hook
        self._threaded = bool(threaded)
        self._queue_bytes = queue_bytes
        self._queue: collections.deque[tuple] = collections.deque()
        self._queued_bytes = 0
        self._wake = threading.Condition(self._lock)
        # Validate every entry before touching the file system: a bad list leaves nothing behind.
        self._topics: dict[str, TopicStatus] = self._statuses(topics)
        self._refused: dict[
            str, str
        ] = {}  # type strings advertised on the graph -> why not recorded
        self._apply_rates(max_rates or {})
        self._path = Path(output).expanduser().absolute()
        if self._path.exists():
            raise ValueError(
                f"output {str(self._path)!r} exists already; a bag is never overwritten, "
                "give a new path"
            )
        self._open_store(
            (self._path, self._storage, compression.strip().lower(), chunk_size, reserve)
        )
        self._start(poll_period, flush_period)

    def _statuses(self, topics: list[str]) -> dict[str, TopicStatus]:
        """A status per topic entry, resolved in the node's namespace; a given type is checked
        now."""
        statuses: dict[str, TopicStatus] = {}
        # The interface's topics as they resolve in this node's namespace (with its remappings).
        interface = {self._node.resolve_topic_name(t.name): t for t in TOPICS}
        for entry in topics:
            name, msgtype = parse_topic(entry)
            try:
                resolved = self._node.resolve_topic_name(name)
            except Exception as exc:  # rclpy raises its own exception types for invalid names
                raise ValueError(f"topic entry {entry!r}: invalid topic name ({exc})") from None
            if resolved in statuses:
                raise ValueError(f"topic entry {entry!r}: {resolved} is listed twice")
            status = TopicStatus(resolved, msgtype, given_type=msgtype is not None)
            if (
                msgtype is not None
                and interface.get(resolved) is not None
                and interface[resolved].type_name == msgtype
            ):
                status.interface = interface[resolved]
            if msgtype is not None:
                # only from an installed interface package: never a module of that name from the
                # cwd
                try:
                    status._msg_class = message_class(msgtype)
                    ensure_in_typestore(self._typestore, msgtype)
                except ValueError as exc:
                    raise ValueError(f"topic entry {entry!r}: {exc}") from None
            statuses[resolved] = status
        return statuses

    def _apply_rates(self, max_rates: Mapping[str, float]) -> None:
        """Set each listed topic's ``max_rate`` (a name not among the topics is ignored)."""
        for name, rate in max_rates.items():
            if (
                isinstance(rate, bool)
                or not isinstance(rate, (int, float))
                or not rate > 0
                or rate == float("inf")
            ):
                raise ValueError(f"max_rates {name!r}: {rate!r} is not a rate > 0 Hz")
            try:
                resolved = self._node.resolve_topic_name(name)
            except Exception as exc:
                raise ValueError(f"max_rates {name!r}: invalid topic name ({exc})") from None
            if resolved in self._topics:
                self._topics[resolved].max_rate = float(rate)

    def _open_store(self, store_args: tuple) -> None:
        """Create the bag: in the writer thread (sqlite3 connections are bound to theirs), or
        here."""
        self._store: BagStore | None = None
        self._thread: threading.Thread | None = None
        if self._threaded:
            opened: list = []
            ready = threading.Event()
            self._thread = threading.Thread(
                target=self._run,
                args=(store_args, opened, ready),
                name=f"bag_writer {self._path.name}",
                daemon=True,
            )
            self._thread.start()
            ready.wait()
            if isinstance(opened[0], BaseException):
                self._thread.join()
                self._creation_failed(opened[0])
        else:
            try:
                self._store = BagStore(*store_args)
            except Exception as exc:  # OSError, sqlite3.Error
                self._creation_failed(exc)

    def _start(self, poll_period: float, flush_period: float) -> None:
        """Timers, the up-front subscriptions, the first graph poll."""
        node = self._node
        self._last_commit = time.monotonic()
        self._started_ns = node.get_clock().now().nanoseconds
        self._started_wall = time.monotonic()
        self._stopped_wall: float | None = None
        self._poll_timer: Timer = node.create_timer(
            poll_period, self._poll, callback_group=self._callback_group
        )
        self._flush_timer: Timer | None = None
        if not self._threaded and flush_period > 0:  # the writer thread commits on its own
            self._flush_timer = node.create_timer(
                flush_period, self.flush, callback_group=self._callback_group
            )
        self._logger.info(
            f"recording {len(self._topics)} topic(s) to {self._path} ({self._storage})"
        )
        for status in self._topics.values():
            if status.given_type:  # before any publisher: a short-lived one is matched at once
                try:
                    self._add_subscription(status, key(upfront_qos(status.interface, self._depth)))
                except Exception as exc:  # keep recording the other topics; the reason is logged
                    self._problem(status, f"cannot subscribe: {exc}")
        self._poll()

    def _creation_failed(self, exc: BaseException) -> None:
        if self._path.is_dir():  # what was created before the failure: the bag was never made
            shutil.rmtree(self._path, ignore_errors=True)
        raise ValueError(f"output {str(self._path)!r}: cannot create the bag ({exc})") from None

    # ------------------------------------------------------------ properties
    @property
    def path(self) -> Path:
        """The bag directory."""
        return self._path

    @property
    def storage(self) -> str:
        """``'mcap'`` or ``'sqlite3'``."""
        return self._storage

    @property
    def storage_file(self) -> Path:
        """The storage file inside the bag directory (``<name>.mcap`` or ``<name>.db3``)."""
        return self._path / f"{self._path.name}.{'mcap' if self._storage == 'mcap' else 'db3'}"

    @property
    def topics(self) -> dict[str, TopicStatus]:
        """Status per fully qualified topic name, in the order given."""
        return dict(self._topics)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per fully qualified topic name."""
        return {name: t.count for name, t in self._topics.items()}

    @property
    def total(self) -> int:
        """Messages written, all topics."""
        return sum(t.count for t in self._topics.values())

    @property
    def received(self) -> int:
        """Messages that reached the recorder, all topics."""
        return sum(t.received for t in self._topics.values())

    @property
    def lost(self) -> int:
        """Messages that reached the recorder and are not in the bag (dropped or failed), all
        topics."""
        return sum(t.lost for t in self._topics.values())

    @property
    def missed(self) -> int:
        """Messages the middleware did not deliver (sequence gaps), all topics."""
        return sum(t.missed for t in self._topics.values())

    @property
    def decimated(self) -> int:
        """Messages left out on purpose (beyond a topic's ``max_rate``), all topics."""
        return sum(t.decimated for t in self._topics.values())

    @property
    def subscribed(self) -> set[str]:
        """Topics being recorded: a publisher of the type seen or a message received
        (:attr:`TopicStatus.subscribed`)."""
        return {name for name, t in self._topics.items() if t.subscribed}

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def failure(self) -> str:
        """Why the recording stopped before :meth:`close` (e.g. disk full), empty if it has not."""
        return self._failure

    @property
    def queued(self) -> int:
        """Messages waiting in the write queue."""
        return len(self._queue)

    def close(self) -> str:
        """Stop recording and write the bag whole (index, statistics, ``metadata.yaml``);
        idempotent.

        Subscriptions and timers are destroyed first so no callback can run on
        a closed bag; what is queued is written before the bag is closed.

        Returns
        -------
        str
            The summary (see :meth:`summary`).
        """
        with self._lock:
            if self._closed:
                return self.summary()
            self._closed = True
            self._stopped_wall = time.monotonic()
            self._wake.notify()
        for timer in (self._poll_timer, self._flush_timer):
            if timer is not None:
                self._node.destroy_timer(timer)
        for status in self._topics.values():
            for subscription in status._subscriptions.values():
                self._node.destroy_subscription(subscription)
            status._subscriptions.clear()
        if self._thread is not None:
            self._thread.join()  # it writes what is queued, then closes the bag (_finish)
        else:
            self._finish()
        if self._close_error is not None:
            raise self._close_error
        return self.summary()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # ------------------------------------------------------------- summary
    def summary(self) -> str:
        """Human-readable summary: bag path and storage, per topic type, counts, durations.

        Per topic: messages written, then (if any) ``received``, ``dropped`` (write queue full),
        ``failed`` (storage), ``missed`` (sequence gaps: never delivered), and for a decimated
        topic ``decimated N to R Hz`` (left out on purpose). ``messages span`` is
        the time between the first and the last message written (what ``ros2 bag info`` calls
        duration); ``recorded for`` is the wall time the recorder ran.
        """
        stamps = [
            t for s in self._topics.values() for t in (s.first_ns, s.last_ns) if t is not None
        ]
        span = (max(stamps) - min(stamps)) * 1e-9 if stamps else 0.0
        end = self._stopped_wall if self._stopped_wall is not None else time.monotonic()
        width_name = max(len(n) for n in self._topics)
        width_type = max(len(s.msgtype or "?") for s in self._topics.values())
        state = "" if self._closed else ", still recording"
        lines = [
            f"bag: {self._path} ({self._storage}{state})",
            f"messages: {self.total} on {sum(1 for s in self._topics.values() if s.count)} of "
            f"{len(self._topics)} topic(s); messages span {span:.3f} s; recorded for "
            f"{end - self._started_wall:.3f} s",
        ]
        if self._failure:
            lines.append(f"ERROR {self._failure}")
        if self.lost or self.missed:
            lines.append(
                f"INCOMPLETE: {self.lost} message(s) received but not in the bag "
                f"({sum(s.dropped for s in self._topics.values())} dropped, queue full; "
                f"{sum(s.failed for s in self._topics.values())} failed, storage), "
                f"{self.missed} never delivered (sequence gaps)"
            )
        for s in self._topics.values():
            notes = []
            if s.lost or s.missed or s.decimated:
                notes.append(f"received {s.received}")
            for label, value in (
                ("dropped", s.dropped),
                ("failed", s.failed),
                ("missed", s.missed),
            ):
                if value:
                    notes.append(f"{label} {value}")
            if s.max_rate is not None:
                notes.append(f"decimated {s.decimated} to {s.max_rate:g} Hz")
            if not s.subscribed:
                notes.append(f"not recorded: {s.problem or 'no publisher seen'}")
            note = f"  ({', '.join(notes)})" if notes else ""
            lines.append(
                f"  {s.name:<{width_name}}  {s.msgtype or '?':<{width_type}}  {s.count:>8d}{note}"
            )
        return "\n".join(lines)


def drain(
    executor: Executor, recorder: BagRecorder, *, quiet: float = 0.2, timeout: float = 2.0
) -> int:
    """Spin ``executor`` until ``recorder`` has received nothing for ``quiet`` [s] (at most
    ``timeout`` [s]).

    Used at shutdown so messages already received by the middleware (in the
    reader queues) are taken before :meth:`BagRecorder.close` (which writes
    what is queued).

    Returns
    -------
    int
        Messages received while draining.
    """
    start_total = last = recorder.received
    now = time.monotonic()
    deadline, last_change = now + timeout, now
    while now < deadline and now - last_change < quiet:
        executor.spin_once(timeout_sec=min(0.02, quiet))
        now = time.monotonic()
        if recorder.received != last:
            last, last_change = recorder.received, now
    return recorder.received - start_total


def _checked_arguments(
    storage: str,
    compression: str,
    topics: Sequence[str],
    poll_period: float,
    flush_period: float,
    **sizes: int,
) -> list[str]:
    """Check :class:`BagRecorder`'s arguments (ValueError naming the field); returns the topic
    list."""
    if not isinstance(storage, str) or storage.strip().lower() not in STORAGES:
        raise ValueError(f"storage {storage!r}: expected one of {', '.join(STORAGES)}")
    if not isinstance(compression, str) or compression.strip().lower() not in COMPRESSIONS:
        raise ValueError(f"compression {compression!r}: expected one of {', '.join(COMPRESSIONS)}")
    if isinstance(topics, str):
        raise ValueError(f"topics {topics!r}: expected a list of topic entries, got one string")
    topics = list(topics)
    if not topics:
        raise ValueError("topics: empty list, nothing to record")
    if not poll_period > 0:
        raise ValueError(f"poll_period {poll_period!r}: expected > 0 s")
    if not flush_period >= 0:
        raise ValueError(f"flush_period {flush_period!r}: expected >= 0 s")
    lows = {"depth": 1, "queue_bytes": 1, "chunk_size": 1024, "reserve": 0}
    for name, value in sizes.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < lows[name]:
            raise ValueError(f"{name} {value!r}: expected an integer >= {lows[name]}")
    return topics
