"""Record ROS 2 topics into a rosbag2 bag (MCAP or sqlite3) with the ``rosbags`` library.

There is no ``rosbag2`` in the PyPI-wheel environment (architecture.md §5), so
the suite records its own bags. What :class:`BagRecorder` writes is what
``ros2 bag record`` writes, and what ``ros2 bag info``/``play`` and Foxglove
read:

* a bag directory with ``metadata.yaml`` in rosbag2 format version 9 and one
  storage file, ``<name>.mcap`` (default) or ``<name>.db3``;
* every message as the CDR bytes it arrived in (raw subscriptions: nothing is
  deserialized and re-serialized, so nothing can change on the way);
* per topic the message definition (``ros2msg``) and its RIHS01 type hash from
  the rosbags type store for Jazzy, and the QoS profiles its publishers offered;
* as timestamp the receive time [ns] on the node's clock (as rosbag2 does);
* ``ros_distro: jazzy`` (the distro of the type store; rosbags alone writes ``rosbags``).

Subscriptions. A topic whose type is known (given as ``topic:pkg/msg/Type``) is
subscribed at once, before any publisher is seen, so that a short-lived
publisher (``ros2 topic pub --once``, which waits for one match, publishes and
exits within 0.1 s) is recorded even if it comes and goes between two graph
polls. The up-front subscription asks for the QoS the interface
(:mod:`catheter_control.ros.interface`) gives the topic, i.e. what its
publishers offer: reliable or best effort as the topic is, transient local
only for a latched topic (so the current value is recorded however late the
recorder starts), volatile otherwise (a transient-local reader would not match
a volatile writer). A topic outside the interface is asked for reliable,
volatile, which every reliable publisher matches. Topics given by name only
are subscribed once the graph shows a publisher (and so their type).

The graph is still polled: a publisher that the existing subscriptions cannot
match (a user's best-effort goal publisher, a volatile publisher of a latched
topic) gets a second subscription with its own reliability and durability. A
sample that reaches the recorder twice (a reliable writer matches a
best-effort reader as well) is written once: samples are told apart by their
source timestamp, publication sequence number and size.

The recorder is a library object that is given a node, as tf2's broadcasters
are, so any node (or a test) can record. The ``bag_recorder`` node
(:mod:`catheter_control.nodes.bag_recorder`) is a thin wrapper around it.

Durability: every message is handed to the storage in its callback (nothing
queues in Python). The storage back ends batch writes (MCAP chunks, one
sqlite3 transaction), so the recorder flushes them on a timer
(``flush_period``; 0 = after every message): a process that is killed outright
loses at most the last ``flush_period`` of messages, and its MCAP file is
readable up to the last flush. :meth:`BagRecorder.close` (on SIGINT/SIGTERM
in the node) writes the bag whole: index, statistics and ``metadata.yaml``.
"""

from __future__ import annotations

import importlib
import threading
import time
from dataclasses import dataclass, field
import re
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

from rclpy.duration import Duration
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from catheter_control.ros.interface import TOPICS, Topic

if TYPE_CHECKING:
    from rclpy.callback_groups import CallbackGroup
    from rclpy.executors import Executor
    from rclpy.node import Node
    from rclpy.timer import Timer
    from rclpy.topic_endpoint_info import TopicEndpointInfo
    from rosbags.typesys.store import Typestore

__all__ = ["ROS_DISTRO", "STORAGES", "BagRecorder", "TopicStatus", "drain", "offered_qos", "parse_topic",
           "subscription_qos", "upfront_qos"]

#: Storage identifiers accepted (those of ``ros2 bag record -s``).
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

#: rosbag2 metadata version written (Jazzy's).
BAG_VERSION = 9

#: The distro written into the bag: that of the type store the definitions and hashes come from.
ROS_DISTRO = "jazzy"

#: A subscription's kind: (reliable, transient local).
SubscriptionKey = tuple[bool, bool]


@dataclass
class TopicStatus:
    """What the recorder knows about one topic.

    Attributes
    ----------
    name : str
        Fully qualified topic name (as stored in the bag).
    msgtype : str or None
        ``pkg/msg/Type``; None until discovered from the graph.
    given_type : bool
        Whether the type was given by the user (then never taken from the graph).
    count : int
        Messages written.
    failed : int
        Messages received but not written (storage error; logged).
    subscribed : bool
        Whether the topic is being recorded: a publisher of its type has been seen (or a message
        received), and its connection is in the bag. A topic with a known type has a subscription
        from the start, but counts as subscribed only from then.
    reliability : str
        Reliability of the recorder's subscriptions (``reliable``, ``best_effort`` or both, comma-separated).
    problem : str
        Why the topic is not (or not fully) recorded, empty if none; logged when it changes.
    first_ns, last_ns : int or None
        Receive time [ns] of the first and last message written.
    """

    name: str
    msgtype: str | None
    given_type: bool
    count: int = 0
    failed: int = 0
    subscribed: bool = False
    reliability: str = ""
    problem: str = ""
    first_ns: int | None = None
    last_ns: int | None = None
    interface: Topic | None = field(default=None, repr=False)
    _subscriptions: dict[SubscriptionKey, Any] = field(default_factory=dict, repr=False)
    _connection: Any = field(default=None, repr=False)
    _msg_class: Any = field(default=None, repr=False)
    _recent: dict[tuple, None] = field(default_factory=dict, repr=False)


def parse_topic(entry: str) -> tuple[str, str | None]:
    """Split ``topic`` or ``topic:pkg/msg/Type`` into the name and the normalised type (or None).

    ``pkg/Type`` is accepted for ``pkg/msg/Type``. A topic name cannot contain
    ``:``, so the first colon separates the type.

    Raises
    ------
    ValueError
        On an empty name or a type that is not of the form ``pkg/msg/Type``.
    """
    if not isinstance(entry, str):
        raise ValueError(f"topic entry {entry!r}: expected a string 'topic' or 'topic:pkg/msg/Type'")
    name, sep, msgtype = entry.strip().partition(":")
    name, msgtype = name.strip(), msgtype.strip()
    if not name:
        raise ValueError(f"topic entry {entry!r}: empty topic name")
    if not sep:
        return name, None
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not parts[0] or not parts[2]:
        raise ValueError(f"topic entry {entry!r}: type {msgtype!r} is not of the form pkg/msg/Type")
    return name, "/".join(parts)


def _import_message(msgtype: str):
    """The rclpy message class of ``pkg/msg/Type``; ValueError if it is not installed."""
    pkg, _, cls = msgtype.split("/")
    try:
        module = importlib.import_module(f"{pkg}.msg")
    except ImportError:
        raise ValueError(f"message type {msgtype!r}: Python package '{pkg}' is not installed") from None
    msg_class = getattr(module, cls, None)
    if msg_class is None or not hasattr(msg_class, "_TYPE_SUPPORT"):
        raise ValueError(f"message type {msgtype!r}: '{pkg}.msg' has no message '{cls}'")
    return msg_class


def _nested_types(fielddefs) -> Iterable[str]:
    """Type names referenced by a rosbags field definition (recursing into arrays/sequences)."""
    def walk(desc):
        kind, arg = desc
        if kind.name == "NAME":
            yield arg
        elif kind.name in ("ARRAY", "SEQUENCE"):
            yield from walk(arg[0])
    for _, desc in fielddefs[1]:
        yield from walk(desc)


def _ensure_in_typestore(typestore: Typestore, msgtype: str) -> None:
    """Make sure ``typestore`` can describe ``msgtype``, loading missing ``.msg`` files from the ament index.

    The Jazzy store knows every type of architecture.md §4; a custom type (and
    the custom types it nests) is read from ``share/<pkg>/msg/<Type>.msg``.

    Raises
    ------
    ValueError
        If a definition cannot be found or parsed.
    """
    pending, seen, new = [msgtype], set(), {}
    while pending:
        name = pending.pop()
        if name in seen or name in typestore.fielddefs:
            continue
        seen.add(name)
        pkg, _, cls = name.split("/")
        try:
            from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
            try:
                path = Path(get_package_share_directory(pkg)) / "msg" / f"{cls}.msg"
            except PackageNotFoundError:
                raise ValueError(f"message type {name!r}: not in the rosbags Jazzy type store and package "
                                 f"'{pkg}' is not in the ament index") from None
        except ImportError:
            raise ValueError(f"message type {name!r}: not in the rosbags Jazzy type store") from None
        if not path.is_file():
            raise ValueError(f"message type {name!r}: not in the rosbags Jazzy type store and {path} does not exist")
        try:
            types = get_types_from_msg(path.read_text(encoding="utf8"), name)
        except Exception as exc:  # rosbags raises its own parse errors
            raise ValueError(f"message type {name!r}: cannot parse {path}: {exc}") from None
        new.update(types)
        pending.extend(_nested_types(types[name]))
    if new:
        typestore.register(new)


def _qos_time(duration: Duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def _enum(kind, policy, unknown):
    """Map an rclpy policy enum onto the rosbags enum of the same name (UNKNOWN if it has none)."""
    return kind.__members__.get(getattr(policy, "name", str(policy)).upper(), unknown)


def offered_qos(profile: QoSProfile) -> Qos:
    """The rosbags :class:`~rosbags.interfaces.Qos` of an rclpy QoS profile (as offered by a publisher)."""
    return Qos(
        history=_enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=_enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=_enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=_enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def _profile(key: SubscriptionKey, depth: int) -> QoSProfile:
    """Keep-last ``depth`` (a burst waits in the reader queue instead of being overwritten) of kind ``key``."""
    reliable, latched = key
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _key(profile: QoSProfile) -> SubscriptionKey:
    return (profile.reliability == ReliabilityPolicy.RELIABLE, profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)


def _matches(key: SubscriptionKey, offered: QoSProfile) -> bool:
    """Whether a subscription of kind ``key`` matches a publisher offering ``offered`` (DDS request-vs-offer)."""
    reliable, latched = key
    offered_reliable, offered_latched = _key(offered)
    return (offered_reliable or not reliable) and (offered_latched or not latched)


def subscription_qos(publishers: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """The subscription QoS that matches every publisher (rosbag2's adaptive rule).

    Reliable only if every publisher is reliable (a reliable reader does not
    match a best-effort writer); transient-local only if every publisher is
    (so latched samples are recorded too); keep-last ``depth``.
    """
    reliable = all(_key(p.qos_profile)[0] for p in publishers)
    latched = all(_key(p.qos_profile)[1] for p in publishers)
    return _profile((reliable, latched), depth)


def upfront_qos(topic: Topic | None, depth: int) -> QoSProfile:
    """The QoS of the subscription created before any publisher is seen.

    For a topic of the interface, what its publishers offer: its reliability,
    and transient local only if it is latched (then the current value is
    recorded too); a transient-local reader would miss every volatile writer.
    For any other topic reliable and volatile, which every reliable publisher
    matches. Keep-last ``depth``.
    """
    if topic is None:
        return _profile((True, False), depth)
    return _profile(_key(topic.qos), depth)


class _Writer(Writer):
    """rosbags' writer, stamping the bag with :data:`ROS_DISTRO` where rosbags writes ``rosbags``.

    ``ros2 bag info`` shows the field and tools pick the distro's definitions
    by it. It is patched in the three places rosbag2 keeps it: the copy of the
    metadata inside the storage file, sqlite3's ``schema`` table, and
    ``metadata.yaml``.
    """

    _DISTRO_LINE = re.compile(r"^(\s*ros_distro:) rosbags$", re.MULTILINE)

    def close(self) -> None:
        storage = self.storage
        if storage is not None:
            close_storage = storage.close

            def close_with_distro(version: int, metadata: str) -> None:
                close_storage(version, self._DISTRO_LINE.sub(rf"\1 {ROS_DISTRO}", metadata))

            storage.close = close_with_distro  # the metadata text is built inside Writer.close
            cursor = getattr(storage, "cursor", None)
            if cursor is not None:  # sqlite3
                cursor.execute("UPDATE schema SET ros_distro = ?", (ROS_DISTRO,))
        super().close()
        text = self.metapath.read_text(encoding="utf8")
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(self._DISTRO_LINE.sub(rf"\1 {ROS_DISTRO}", text), encoding="utf8")
        tmp.replace(self.metapath)  # atomic, as rosbags writes it


class BagRecorder:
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
        Bag directory to create. Must not exist (rosbags never overwrites; a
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
        Period [s] at which written messages are pushed to the storage file; 0 flushes after every message.
    depth : int
        Keep-last depth of the subscriptions.
    callback_group : CallbackGroup, optional
        Callback group of the subscriptions and timers.

    Raises
    ------
    ValueError
        Unknown storage, empty or duplicate topic list, a topic entry or type
        that does not resolve, an existing output path, bad periods/depth.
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
        depth: int = 100,
        callback_group: CallbackGroup | None = None,
    ) -> None:
        if not isinstance(storage, str) or storage.strip().lower() not in STORAGES:
            raise ValueError(f"storage {storage!r}: expected one of {', '.join(STORAGES)}")
        if isinstance(topics, str):
            raise ValueError(f"topics {topics!r}: expected a list of topic entries, got one string")
        topics = list(topics)
        if not topics:
            raise ValueError("topics: empty list, nothing to record")
        if not poll_period > 0:
            raise ValueError(f"poll_period {poll_period!r}: expected > 0 s")
        if not flush_period >= 0:
            raise ValueError(f"flush_period {flush_period!r}: expected >= 0 s")
        if not isinstance(depth, int) or depth < 1:
            raise ValueError(f"depth {depth!r}: expected an integer >= 1")
        self._node = node
        self._logger = node.get_logger()
        self._storage = storage.strip().lower()
        self._typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._depth = depth
        self._flush_period = float(flush_period)
        self._callback_group = callback_group
        self._lock = threading.RLock()
        self._closed = False

        # Validate every entry before touching the file system: a bad list leaves nothing behind.
        self._topics: dict[str, TopicStatus] = {}
        # The interface's topics as they resolve in this node's namespace (with its remappings).
        interface = {node.resolve_topic_name(t.name): t for t in TOPICS}
        for entry in topics:
            name, msgtype = parse_topic(entry)
            try:
                resolved = node.resolve_topic_name(name)
            except Exception as exc:  # rclpy raises its own exception types for invalid names
                raise ValueError(f"topic entry {entry!r}: invalid topic name ({exc})") from None
            if resolved in self._topics:
                raise ValueError(f"topic entry {entry!r}: {resolved} is listed twice")
            status = TopicStatus(resolved, msgtype, given_type=msgtype is not None)
            if msgtype is not None and interface.get(resolved) is not None \
                    and interface[resolved].type_name == msgtype:
                status.interface = interface[resolved]
            if msgtype is not None:
                status._msg_class = _import_message(msgtype)
                _ensure_in_typestore(self._typestore, msgtype)
            self._topics[resolved] = status

        self._path = Path(output).expanduser().absolute()
        if self._path.exists():
            raise ValueError(f"output {str(self._path)!r} exists already; a bag is never overwritten, "
                             "give a new path")
        self._writer = _Writer(self._path, version=BAG_VERSION, storage_plugin=STORAGES[self._storage])
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise ValueError(f"output {str(self._path)!r}: cannot create the bag ({exc})") from None
        self._dirty = False
        self._started_ns = node.get_clock().now().nanoseconds
        self._started_wall = time.monotonic()
        self._stopped_wall: float | None = None

        self._poll_timer: Timer = node.create_timer(poll_period, self._poll, callback_group=callback_group)
        self._flush_timer: Timer | None = (
            node.create_timer(flush_period, self.flush, callback_group=callback_group) if flush_period > 0 else None
        )
        self._logger.info(f"recording {len(self._topics)} topic(s) to {self._path} ({self._storage})")
        for status in self._topics.values():
            if status.given_type:  # before any publisher: a short-lived one is matched at once
                try:
                    self._add_subscription(status, _key(upfront_qos(status.interface, depth)))
                except Exception as exc:  # keep recording the other topics; the reason is logged
                    self._problem(status, f"cannot subscribe: {exc}")
        self._poll()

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
    def subscribed(self) -> set[str]:
        """Topics being recorded: a publisher of the type seen or a message received (:attr:`TopicStatus.subscribed`)."""
        return {name for name, t in self._topics.items() if t.subscribed}

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    # ----------------------------------------------------------- discovery
    def _problem(self, status: TopicStatus, text: str) -> None:
        """Record and log (once per distinct reason) why a topic is not recorded."""
        if text and text != status.problem:
            self._logger.warning(f"{status.name}: {text}")
        status.problem = text

    def _poll(self) -> None:
        """Follow the graph: learn types, enter connections, add a subscription for each unmatched publisher."""
        with self._lock:  # close() may run on another thread of a multi-threaded executor
            if not self._closed:
                for status in self._topics.values():
                    self._follow(status)

    def _follow(self, status: TopicStatus) -> None:
        """One topic's part of :meth:`_poll` (lock held)."""
        publishers = self._node.get_publishers_info_by_topic(status.name)
        if not publishers:
            return
        offered_types = sorted({p.topic_type for p in publishers})
        if status.msgtype is None:
            if len(offered_types) > 1:
                self._problem(status, f"publishers offer several types ({', '.join(offered_types)}); "
                                      "give the type as topic:pkg/msg/Type to record one")
                return
            try:
                status._msg_class = _import_message(offered_types[0])
                _ensure_in_typestore(self._typestore, offered_types[0])
            except ValueError as exc:
                self._problem(status, f"cannot record: {exc}")
                return
            status.msgtype = offered_types[0]
        elif status.msgtype not in offered_types:
            if not status.subscribed:
                self._problem(status, f"publishers offer type {', '.join(offered_types)}, not the given "
                                      f"{status.msgtype}; not recording until one offers {status.msgtype}")
            return
        publishers = [p for p in publishers if p.topic_type == status.msgtype]
        try:
            if not status._subscriptions:  # a topic given by name: one subscription that matches them all
                self._add_subscription(status, _key(subscription_qos(publishers, self._depth)))
            for p in publishers:
                if not any(_matches(key, p.qos_profile) for key in status._subscriptions):
                    # e.g. a best-effort publisher of a reliable topic: a reliable reader never matches it
                    self._add_subscription(status, _key(p.qos_profile), p)
            if status._connection is None:
                self._connect(status, publishers)
        except Exception as exc:  # keep recording the other topics; the reason is logged
            self._problem(status, f"cannot subscribe: {exc}")

    def _add_subscription(self, status: TopicStatus, key: SubscriptionKey,
                          publisher: TopicEndpointInfo | None = None) -> None:
        """Subscribe ``status`` (raw, with message info for de-duplication) with the QoS of kind ``key``."""
        qos = _profile(key, self._depth)
        # rclpy's default handler warns "no messages will be received" for an incompatible publisher;
        # here the next poll gives that publisher a subscription of its own, so it is only a debug note.
        events = SubscriptionEventCallbacks(incompatible_qos=partial(self._incompatible, status.name))
        status._subscriptions[key] = self._node.create_subscription(
            status._msg_class, status.name, partial(self._on_message, status, key), qos,
            callback_group=self._callback_group, event_callbacks=events, raw=True,
        )
        status.reliability = ", ".join(sorted({"reliable" if r else "best_effort" for r, _ in status._subscriptions}))
        why = "" if publisher is None else \
            f" for publisher {publisher.node_namespace.rstrip('/')}/{publisher.node_name}"
        self._logger.info(f"subscribed {status.name} [{status.msgtype}] {'reliable' if key[0] else 'best_effort'}"
                          f"{', transient_local' if key[1] else ''}{why}")

    def _incompatible(self, name: str, info: QoSRequestedIncompatibleQoSInfo) -> None:
        self._logger.debug(f"{name}: a publisher offers a QoS this subscription cannot match "
                           f"({getattr(info.last_policy_kind, 'name', info.last_policy_kind)}); the graph poll adds one that can")

    def _connect(self, status: TopicStatus, publishers: Sequence[TopicEndpointInfo],
                 stand_in: QoSProfile | None = None) -> None:
        """Enter the topic's connection into the bag, with its publishers' offered QoS (lock held)."""
        offered = [offered_qos(p.qos_profile) for p in publishers] or \
            ([offered_qos(stand_in)] if stand_in is not None else [])
        rihs01 = self._typestore.hash_rihs01(status.msgtype)
        # Publishers of older distros announce no hash (version 0); compare only real ones.
        wire = {h for h in (str(p.topic_type_hash) for p in publishers) if h.startswith("RIHS01_")}
        if wire and wire != {rihs01}:
            # The messages are still stored raw; the bag's definition may just not describe them.
            self._logger.warning(f"{status.name}: publishers' type hash {', '.join(sorted(wire))} differs from "
                                 f"the rosbags Jazzy definition {rihs01}; recording with the latter")
        status._connection = self._writer.add_connection(
            status.name, status.msgtype, rihs01=rihs01,
            msgdef=self._typestore.generate_msgdef(status.msgtype, ros_version=2)[0],
            serialization_format="cdr", offered_qos_profiles=offered,
        )
        self._dirty = True
        status.subscribed = True
        status.problem = ""

    # ------------------------------------------------------------- writing
    def _on_message(self, status: TopicStatus, key: SubscriptionKey, data: bytes, info: dict) -> None:
        """Write one serialized message at its receive time, unless another subscription delivered it already."""
        stamp = self._node.get_clock().now().nanoseconds
        # One sample, whichever reader it came through: same writer time, sequence number and size.
        sample = (info.get("source_timestamp"), info.get("publication_sequence_number"), len(data))
        with self._lock:
            if self._closed:
                return
            if sample in status._recent:
                return
            status._recent[sample] = None
            if len(status._recent) > 4 * self._depth:  # copies arrive within a reader queue of each other
                del status._recent[next(iter(status._recent))]
            if status._connection is None:
                # The message came before the poll saw its publisher (maybe gone already): enter it now.
                try:
                    publishers = [p for p in self._node.get_publishers_info_by_topic(status.name)
                                  if p.topic_type == status.msgtype]
                    self._connect(status, publishers, stand_in=_profile(key, self._depth))
                except Exception as exc:
                    status.failed += 1
                    self._problem(status, f"cannot enter the topic into the bag: {exc}")
                    return
            try:
                self._writer.write(status._connection, stamp, data)
            except Exception as exc:  # e.g. disk full: keep running, say why
                status.failed += 1
                if status.failed == 1 or status.failed % 1000 == 0:
                    self._logger.error(f"{status.name}: message not written ({exc}); {status.failed} lost so far")
                return
            status.count += 1
            if status.first_ns is None:
                status.first_ns = stamp
            status.last_ns = stamp
            self._dirty = True
            if self._flush_period == 0:
                self._flush_locked()

    def flush(self) -> None:
        """Push everything written so far into the storage file (MCAP: close the chunk; sqlite3: commit)."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        if not self._dirty:
            return
        backend = self._writer.storage
        try:
            if self._storage == "mcap":
                if backend.chunk.bio.tell():
                    backend.close_chunk()
                backend.bio.flush()
            else:
                backend.conn.commit()
        except Exception as exc:
            self._logger.error(f"flushing {self.storage_file} failed: {exc}")
            return
        self._dirty = False

    def close(self) -> str:
        """Stop recording and write the bag whole (index, statistics, ``metadata.yaml``); idempotent.

        Subscriptions and timers are destroyed first so no callback can run on
        a closed bag.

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
        for timer in (self._poll_timer, self._flush_timer):
            if timer is not None:
                self._node.destroy_timer(timer)
        for status in self._topics.values():
            for subscription in status._subscriptions.values():
                self._node.destroy_subscription(subscription)
            status._subscriptions.clear()
        with self._lock:
            try:
                self._writer.close()
            except Exception as exc:
                self._logger.error(f"closing {self._path} failed: {exc}")
                self._writer.abort()
                raise
        return self.summary()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # ------------------------------------------------------------- summary
    def summary(self) -> str:
        """Human-readable summary: bag path and storage, per topic type and count, durations.

        ``messages span`` is the time between the first and the last message
        written (what ``ros2 bag info`` calls duration); ``recorded for`` is
        the wall time the recorder ran.
        """
        stamps = [t for s in self._topics.values() for t in (s.first_ns, s.last_ns) if t is not None]
        span = (max(stamps) - min(stamps)) * 1e-9 if stamps else 0.0
        end = self._stopped_wall if self._stopped_wall is not None else time.monotonic()
        width_name = max(len(n) for n in self._topics)
        width_type = max(len(s.msgtype or "?") for s in self._topics.values())
        lines = [
            f"bag: {self._path} ({self._storage}{'' if self._closed else ', still recording'})",
            f"messages: {self.total} on {sum(1 for s in self._topics.values() if s.count)} of "
            f"{len(self._topics)} topic(s); messages span {span:.3f} s; recorded for {end - self._started_wall:.3f} s",
        ]
        for s in self._topics.values():
            note = ""
            if s.failed:
                note = f"  ({s.failed} not written)"
            elif not s.subscribed:
                note = f"  (not recorded: {s.problem or 'no publisher seen'})"
            lines.append(f"  {s.name:<{width_name}}  {s.msgtype or '?':<{width_type}}  {s.count:>8d}{note}")
        return "\n".join(lines)


def drain(executor: Executor, recorder: BagRecorder, *, quiet: float = 0.2, timeout: float = 2.0) -> int:
    """Spin ``executor`` until ``recorder`` has written nothing for ``quiet`` [s] (at most ``timeout`` [s]).

    Used at shutdown so messages already received by the middleware (in the
    reader queues) are written before :meth:`BagRecorder.close`.

    Returns
    -------
    int
        Messages written while draining.
    """
    start_total = last = recorder.total
    now = time.monotonic()
    deadline, last_change = now + timeout, now
    while now < deadline and now - last_change < quiet:
        executor.spin_once(timeout_sec=min(0.02, quiet))
        now = time.monotonic()
        if recorder.total != last:
            last, last_change = recorder.total, now
    return recorder.total - start_total
