"""Record ROS 2 topics into a rosbag2 bag (MCAP or sqlite3) with the ``rosbags`` library.

There is no ``rosbag2`` in the PyPI-wheel environment (architecture.md §5), so
the suite records its own bags. What :class:`BagRecorder` writes is what
``ros2 bag record`` writes, and what ``ros2 bag info``/``play`` and Foxglove
read:

* a bag directory with ``metadata.yaml`` in rosbag2 format version 9 and one
  storage file, ``<name>.mcap`` (default) or ``<name>.db3``;
* every message as the CDR bytes it arrived in (raw subscriptions: nothing is
  deserialized and re-serialized, so nothing can change on the way);
* per topic the message definition (``ros2msg``, from the rosbags type store
  for Jazzy), its RIHS01 type hash (:func:`type_hash`: the hash the publishers
  announce, else the one rosidl generated into the installed type
  description), and the QoS profiles its publishers offered;
* as timestamp the receive time [ns] on the node's clock (as rosbag2 does);
* ``ros_distro: jazzy`` (the distro of the type store; rosbags alone writes ``rosbags``);
* MCAP chunks compressed (``compression``: zstd by default, lz4 or none), as
  ``ros2 bag record --storage-preset-profile zstd_fast`` does.

The MCAP file carries what rosbag2 Jazzy's MCAP storage writes and rosbags'
writer leaves out (:class:`_McapStorage` adds it): per channel the metadata
``topic_type_hash`` (beside ``offered_qos_profiles``), so a tool that rebuilds
``metadata.yaml`` from the MCAP alone gets the hashes; the ``rosbag2``
metadata record with ``ROS_DISTRO`` (beside rosbags' ``serialized_metadata``);
and CRC-32s of every chunk's uncompressed records, of the data section
(``DataEnd``) and of the summary (``Footer``), so a reader that validates
them refuses a flipped bit instead of returning a wrong value. (rosbag2 writes
the summary CRC, and the chunk CRCs unless told ``noChunkCRC``, which its
defaults and ``zstd_fast`` set; the data CRC only with ``enableDataCRC``. The
recorder writes all three: they cost a CRC-32 pass per chunk, see
``benchmarks/recorder.py``.)

Profiles (:data:`PROFILES`, ``bag_recorder``'s ``profile``). ``full``: every
topic of the interface (the 30 Hz point cloud is most of the bag); ``control``:
every topic but the cloud and the marker array drawn from the fit (both are
views of what the other topics hold); ``compact`` (the node's default): the
``control`` topics and the cloud decimated to :data:`COMPACT_CLOUD_RATE`
(1 Hz: the first cloud received in each whole second of receive time). A
decimated message is counted (:attr:`TopicStatus.decimated`), never lost.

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
are subscribed once the graph shows a publisher (and so their type). The
reader queues are deep (``depth``, 1000 samples: 1 s of a 1 kHz stream), so a
stalled recorder loses nothing a reliable writer has delivered.

The graph is still polled: a publisher that the existing subscriptions cannot
match (a user's best-effort goal publisher, a volatile publisher of a latched
topic) gets a second subscription with its own reliability and durability. A
sample that reaches the recorder twice (a reliable writer matches a
best-effort reader as well) is written once: samples are told apart by their
source timestamp, publication sequence number and size.

Nothing is lost silently. Per topic the recorder counts (:class:`TopicStatus`)
what reached it (``received``), what is in the bag (``count``), what it could
not keep (``dropped``: the write queue was full; ``failed``: the storage
refused it, or it came after the recording had stopped) and what the
middleware never delivered to it (``missed``: gaps in the publisher's
publication sequence numbers, counted while the topic has one publisher,
since rclpy's message info does not name the publisher). :meth:`BagRecorder.summary`
lists them; the ``bag_recorder`` node reports them on ``/diagnostics``.

Writing. The executor's callbacks only stamp, count and queue the serialized
message (a bounded queue, ``queue_bytes``); one writer thread owns the
storage: it writes, closes and compresses MCAP chunks (the compressors and
the file writes release the GIL) and commits every ``flush_period``, so a
process killed outright loses at most the last ``flush_period`` of messages
and its MCAP is readable up to the last commit (:func:`reindex` rebuilds the
summary and ``metadata.yaml`` of such a bag). ``threaded=False`` writes in the
callback instead (the way of the first recorder; kept as the benchmark's
baseline).

A full disk. A commit writes whole records or nothing (a failed write is
truncated away), and the bag directory holds a reserve file (``.reserve``,
``reserve`` bytes, grown as the index grows) so that the bag can always be
closed: at the first failed write the reserve is released, the failed chunk
written into it, the bag closed whole (index, statistics, ``metadata.yaml``
giving exactly what the file holds), and the recorder stops: it reports the
failure (:attr:`BagRecorder.failure`, ``on_change``) and counts what it
receives afterwards as ``failed``.

The recorder is a library object that is given a node, as tf2's broadcasters
are, so any node (or a test) can record. The ``bag_recorder`` node
(:mod:`catheter_control.nodes.bag_recorder`) is a thin wrapper around it.
"""

from __future__ import annotations

import collections
import errno
import json
import io
import os
import re
import threading
import time
import zlib
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Sequence

import lz4.frame
import yaml
from rclpy.duration import Duration
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import (McapWriter, PendingChunk, write_channel, write_record, write_schema,
                                          write_string, write_uint16, write_uint32, write_uint64)
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

try:  # what rosbags itself compresses with
    from compression import zstd
except ImportError:  # Python < 3.14
    from backports import zstd

from catheter_control.ros.interface import SHAPE_MARKERS, TOPICS, VISION_POINTS, Topic
from catheter_control.ros.message_types import installed_message, message_class

if TYPE_CHECKING:
    from rclpy.callback_groups import CallbackGroup
    from rclpy.executors import Executor
    from rclpy.node import Node
    from rclpy.timer import Timer
    from rclpy.topic_endpoint_info import TopicEndpointInfo
    from rosbags.typesys.store import Typestore

__all__ = ["COMPACT_CLOUD_RATE", "COMPRESSIONS", "DEFAULT_PROFILE", "PROFILES", "ROS_DISTRO", "STORAGES",
           "BagRecorder", "RecordProfile", "ReindexError", "TopicStatus", "drain", "offered_qos", "parse_topic",
           "reindex", "subscription_qos", "type_hash", "upfront_qos"]

#: Storage identifiers accepted (those of ``ros2 bag record -s``).
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}

#: rosbag2 metadata version written (Jazzy's).
BAG_VERSION = 9

#: The distro written into the bag: that of the type store the definitions and hashes come from.
ROS_DISTRO = "jazzy"

#: A subscription's kind: (reliable, transient local).
SubscriptionKey = tuple[bool, bool]


#: MCAP chunk compressions (the MCAP specification's names); ``none`` writes chunks as they are.
COMPRESSIONS = {"zstd": lambda data: zstd.compress(data, 1), "lz4": lz4.frame.compress, "none": None}

#: Name of the reserve file in the bag directory (released to close the bag when the disk is full).
RESERVE_NAME = ".reserve"


@dataclass(frozen=True)
class RecordProfile:
    """What a recording keeps: which interface topics, and at most how often some of them.

    Attributes
    ----------
    name : str
        ``full``, ``control`` or ``compact``.
    topics : tuple of Topic
        The interface topics recorded.
    max_rates : mapping
        Relative topic name -> largest rate kept [Hz] (the first message of each ``1/rate``
        slot of receive time); topics not listed keep every message.
    description : str
        One line for ``--help`` and the README.
    """

    name: str
    topics: tuple[Topic, ...]
    max_rates: Mapping[str, float]
    description: str

    @property
    def entries(self) -> list[str]:
        """The topics as ``bag_recorder`` ``topics`` entries (``name:pkg/msg/Type``)."""
        return [f"{t.name}:{t.type_name}" for t in self.topics]


#: Rate [Hz] at which ``compact`` keeps the point cloud: enough to see the catheter in Foxglove
#: and to re-fit a snapshot, 1/30 of the camera's frames.
COMPACT_CLOUD_RATE = 1.0

_CONTROL_TOPICS = tuple(t for t in TOPICS if t not in (VISION_POINTS, SHAPE_MARKERS))

#: The record profiles (``bag_recorder`` ``profile``; ``catheter_sim --profile``).
PROFILES: dict[str, RecordProfile] = {
    "full": RecordProfile("full", TOPICS, {}, "every topic of the interface, the 30 Hz point cloud included"),
    "control": RecordProfile("control", _CONTROL_TOPICS, {},
                             "every topic but vision/points and shape/markers (commands, tendon states, "
                             "configurations, tip, backbones, diagnostics)"),
    "compact": RecordProfile("compact", _CONTROL_TOPICS + (VISION_POINTS,), {VISION_POINTS.name: COMPACT_CLOUD_RATE},
                             f"the control topics and vision/points decimated to {COMPACT_CLOUD_RATE:g} Hz"),
}

#: The node's default profile: the control topics whole and a 1 Hz cloud (the full cloud is most of a bag).
DEFAULT_PROFILE = "compact"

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
        Messages written: in the storage, or (until the next commit) in its buffer. After
        :meth:`BagRecorder.close`, exactly what the bag holds.
    received : int
        Messages that reached the recorder (each sample once, whichever subscription brought it).
    dropped : int
        Received but not written because the write queue was full (the storage did not keep up).
    failed : int
        Received but not written because the storage refused them (e.g. disk full: the messages
        of the failed commit) or because they came after the recording had stopped.
    missed : int
        Never received: gaps in the publisher's publication sequence numbers (middleware queues
        overflowed). Counted only while the topic has exactly one publisher.
    decimated : int
        Received and left out on purpose: beyond ``max_rate`` (not lost: ``received == count +
        dropped + failed + decimated``).
    max_rate : float or None
        Largest rate kept [Hz]: the first message of each ``1/max_rate`` slot of receive time;
        None keeps every message.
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
    received: int = 0
    dropped: int = 0
    failed: int = 0
    missed: int = 0
    decimated: int = 0
    max_rate: float | None = None
    subscribed: bool = False
    reliability: str = ""
    problem: str = ""
    first_ns: int | None = None
    last_ns: int | None = None
    interface: Topic | None = field(default=None, repr=False)
    _subscriptions: dict[SubscriptionKey, Any] = field(default_factory=dict, repr=False)
    _connection: Any = field(default=None, repr=False)
    _connecting: bool = field(default=False, repr=False)
    _msg_class: Any = field(default=None, repr=False)
    _recent: dict[tuple, None] = field(default_factory=dict, repr=False)
    _publishers: int = field(default=0, repr=False)
    _max_seq: int | None = field(default=None, repr=False)
    _gaps: dict[int, None] = field(default_factory=dict, repr=False)
    _pending: int = field(default=0, repr=False)
    _pending_first: int | None = field(default=None, repr=False)
    _slot: int | None = field(default=None, repr=False)

    @property
    def lost(self) -> int:
        """Messages that reached the recorder but are not in the bag (``dropped + failed``)."""
        return self.dropped + self.failed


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
        path = installed_message(name).share_file("msg")  # only a checked name becomes a path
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


_RIHS01 = re.compile(r"^RIHS01_[0-9a-f]{64}$")


def _described_hash(msgtype: str) -> str | None:
    """The RIHS01 hash rosidl generated for ``msgtype`` (``share/<pkg>/msg/<Type>.json``), None if not installed.

    It is the hash compiled into the type support (rosidl_generator_type_description
    writes both from one description); rclpy's Python API does not expose it otherwise.
    """
    try:
        description = json.loads(installed_message(msgtype).share_file("json").read_text(encoding="utf8"))
    except (OSError, ValueError):  # not installed (MessageTypeError), unreadable, not JSON
        return None
    for entry in description.get("type_hashes", ()):
        if entry.get("type_name") == msgtype and _RIHS01.match(str(entry.get("hash_string", ""))):
            return entry["hash_string"]
    return None


def type_hash(msgtype: str, typestore: Typestore, publishers: Sequence[TopicEndpointInfo] = ()) -> str:
    """The RIHS01 type hash of ``msgtype`` as rosbag2 Jazzy stores it (``topic_type_hash``, ``type_description_hash``).

    rosbag2 takes the hash the publishers announce in the graph. Here: that hash if
    the publishers announce one (and agree), else the one of the installed type
    description (:func:`_described_hash`), else the one rosbags computes from its
    definition.

    Returns
    -------
    str
        ``RIHS01_`` and 64 hex digits.
    """
    wire = {h for h in (str(p.topic_type_hash) for p in publishers) if _RIHS01.match(h)}
    if len(wire) == 1:
        return wire.pop()
    return _described_hash(msgtype) or typestore.hash_rihs01(msgtype)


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


class _StagedFile:
    """The MCAP file as rosbags' MCAP writer sees it: writes are staged in memory and committed whole.

    :meth:`commit` writes everything staged since the last commit; if the
    operating system refuses part of it (ENOSPC, EIO) the file is truncated
    back to the last commit, so it always ends at a record boundary, and what
    was staged is kept for another try. It keeps the CRC-32 of what the file
    holds (the MCAP data section's CRC, written into ``DataEnd``).
    """

    def __init__(self, raw: io.RawIOBase, crc: int = 0) -> None:
        self._raw = raw
        self._fd = raw.fileno()
        self._base = os.lseek(self._fd, 0, os.SEEK_END)
        self._crc = crc  # of the bytes the file holds already
        self._buf = io.BytesIO()

    def crc(self) -> int:
        """CRC-32 of every byte written so far: committed, then staged."""
        view = self._buf.getbuffer()
        try:
            return zlib.crc32(view, self._crc)
        finally:
            view.release()

    def write(self, data) -> int:
        return self._buf.write(data)

    def tell(self) -> int:
        return self._base + self._buf.tell()

    @property
    def staged(self) -> int:
        """Bytes staged, not yet committed."""
        return self._buf.tell()

    def commit(self) -> None:
        """Write what is staged; on failure truncate to the last commit, keep it staged, re-raise."""
        if not self._buf.tell():
            return
        view = memoryview(self._buf.getbuffer())
        done = 0
        try:
            while done < len(view):
                done += os.write(self._fd, view[done:])  # may write part of it: loop (ENOSPC raises)
        except OSError:
            os.ftruncate(self._fd, self._base)
            os.lseek(self._fd, self._base, os.SEEK_SET)
            raise
        else:
            self._crc = zlib.crc32(view, self._crc)  # the file holds all of it now
        finally:
            view.release()
        self._base += done
        self._buf = io.BytesIO()

    def discard(self) -> None:
        """Forget what is staged (after a commit that cannot succeed)."""
        self._buf = io.BytesIO()

    def flush(self) -> None:
        self.commit()

    def close(self) -> None:
        try:
            self.commit()
        finally:
            self._raw.close()


def _string_map(pairs: Mapping[str, str]) -> bytes:
    """An MCAP ``Map<string, string>``'s entries (without its byte-length prefix), keys in order."""
    out = io.BytesIO()
    for key in sorted(pairs):
        write_string(out, key)
        write_string(out, pairs[key])
    return out.getvalue()


class _McapStorage(McapWriter):
    """rosbags' MCAP storage writing through a :class:`_StagedFile`, chunks compressed with ``compression``.

    Three of rosbags' methods are replaced to write what rosbag2 Jazzy's MCAP
    storage writes and rosbags leaves out: ``topic_type_hash`` in each channel's
    metadata (:meth:`add_connection`), the chunk CRC (:meth:`close_chunk`), and in
    :meth:`close` the ``rosbag2`` metadata record with ``ROS_DISTRO``, the data
    section CRC (``DataEnd``) and the summary CRC (``Footer``). The record layout is
    the MCAP specification's (version 0); the helpers that serialise fields are rosbags'.
    """

    def __init__(self, path: Path, mode, *, compression: str = "zstd") -> None:
        super().__init__(path, mode)
        self.bio.flush()
        # rosbags wrote the magic and the header record: the data section's CRC starts with them.
        self.bio = _StagedFile(self.bio.detach(), zlib.crc32(self.path.read_bytes()))  # type: ignore[assignment]
        compressor = COMPRESSIONS[compression]
        self.compression = "" if compressor is None else compression
        self.compressor = (lambda data: data) if compressor is None else compressor

    def abort(self) -> None:
        self.bio.discard()
        self.bio.close()

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        """Enter a channel whose metadata holds the offered QoS profiles and the topic's RIHS01 hash."""
        from rosbags.rosbag2.storage_mcap import Channel as McapChannel

        metadata = _string_map({"offered_qos_profiles": offered_qos_profiles, "topic_type_hash": connection.digest})
        self.channels.append(McapChannel(connection.id, connection.msgtype, connection.topic,
                                         connection.ext.serialization_format, metadata))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close_chunk(self) -> None:
        """Write the pending chunk (with the CRC-32 of its uncompressed records), its message indexes, its index."""
        chunk = self.chunk
        records = chunk.bio.getbuffer()
        size = len(records)
        crc = zlib.crc32(records)
        compressed = self.compressor(bytes(records))
        records.release()
        rec = io.BytesIO()
        write_uint64(rec, chunk.message_start_time)
        write_uint64(rec, chunk.message_end_time)
        write_uint64(rec, size)
        write_uint32(rec, crc)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        rec.write(compressed)
        chunk_start = self.bio.tell()
        write_record(self.bio, 0x06, rec)
        chunk_end = self.bio.tell()
        offsets: list[tuple[int, int]] = []
        for cid, msgs in chunk.msgs.items():  # one message index per channel (log time, offset in the chunk)
            offsets.append((cid, self.bio.tell()))
            rec = io.BytesIO()
            write_uint16(rec, cid)
            write_uint32(rec, len(msgs) * 16)
            for stamp, offset in msgs:
                write_uint64(rec, stamp)
                write_uint64(rec, offset)
            write_record(self.bio, 0x07, rec)
        index = io.BytesIO()  # the chunk index (record body), written into the summary by close()
        write_uint64(index, chunk.message_start_time)
        write_uint64(index, chunk.message_end_time)
        write_uint64(index, chunk_start)
        write_uint64(index, chunk_end - chunk_start)
        write_uint32(index, len(offsets) * 10)
        for cid, offset in offsets:
            write_uint16(index, cid)
            write_uint64(index, offset)
        write_uint64(index, self.bio.tell() - chunk_end)
        write_string(index, self.compression)
        write_uint64(index, len(compressed))
        write_uint64(index, size)
        self.chunks.append(index)
        self.chunk = PendingChunk(2**63 - 1, 0, io.BytesIO(), collections.defaultdict(list))

    def close(self, version: int, metadata: str) -> None:
        """Write the last chunk, the ``rosbag2`` metadata record, ``DataEnd`` with the data CRC, summary and footer.

        The metadata record holds ``ROS_DISTRO`` (what rosbag2 Jazzy writes and
        ``ros2 bag info`` reads) and ``serialized_metadata`` (``metadata.yaml``'s
        text, what rosbags writes). The summary repeats schemas and channels and
        holds the chunk indexes, the metadata index, the statistics and the summary
        offsets; the footer's CRC covers all of it and the footer's own fields.
        """
        del version
        if self.chunk.bio.tell():
            self.close_chunk()
        metadata_start = self.bio.tell()
        rec = io.BytesIO()
        write_string(rec, "rosbag2")
        entries = _string_map({"ROS_DISTRO": ROS_DISTRO, "serialized_metadata": metadata})
        write_uint32(rec, len(entries))
        rec.write(entries)
        write_record(self.bio, 0x0C, rec)
        metadata_length = self.bio.tell() - metadata_start
        rec = io.BytesIO()
        write_uint32(rec, self.bio.crc())  # the data section: magic to the end of the metadata record
        write_record(self.bio, 0x0F, rec)

        summary_start = self.bio.tell()
        summary = io.BytesIO()
        groups: list[tuple[int, int, int]] = []  # (opcode, start in the file, length)

        def group(opcode: int, write) -> None:
            start = summary.tell()
            write()
            if summary.tell() > start:
                groups.append((opcode, summary_start + start, summary.tell() - start))

        group(0x03, lambda: [write_schema(summary, schema) for schema in self.schemas])
        group(0x04, lambda: [write_channel(summary, channel, self.schemas) for channel in self.channels])
        group(0x08, lambda: [write_record(summary, 0x08, chunk) for chunk in self.chunks])

        def metadata_index() -> None:
            rec = io.BytesIO()
            write_uint64(rec, metadata_start)
            write_uint64(rec, metadata_length)
            write_string(rec, "rosbag2")
            write_record(summary, 0x0D, rec)

        def statistics() -> None:
            rec = io.BytesIO()
            write_uint64(rec, sum(self.channel_stats.values()))
            write_uint16(rec, len(self.schemas))
            write_uint32(rec, len(self.channels))
            write_uint32(rec, 0)  # attachments
            write_uint32(rec, 1)  # metadata records
            write_uint32(rec, len(self.chunks))
            counted = sum(self.channel_stats.values()) > 0
            write_uint64(rec, self.message_start_time if counted else 0)
            write_uint64(rec, self.message_end_time if counted else 0)
            write_uint32(rec, len(self.channel_stats) * 10)
            for cid, count in sorted(self.channel_stats.items()):
                write_uint16(rec, cid)
                write_uint64(rec, count)
            write_record(summary, 0x0B, rec)

        group(0x0D, metadata_index)
        group(0x0B, statistics)
        offsets_start = summary_start + summary.tell()
        for opcode, start, length in groups:
            rec = io.BytesIO()
            rec.write(bytes([opcode]))
            write_uint64(rec, start)
            write_uint64(rec, length)
            write_record(summary, 0x0E, rec)
        footer = io.BytesIO()
        footer.write(b"\x02")
        write_uint64(footer, 8 + 8 + 4)
        write_uint64(footer, summary_start)
        write_uint64(footer, offsets_start)
        summary_crc = zlib.crc32(footer.getbuffer(), zlib.crc32(summary.getbuffer()))
        self.bio.write(summary.getbuffer())
        self.bio.write(footer.getbuffer())
        write_uint32(self.bio, summary_crc)
        self.bio.write(b"\x89MCAP\x30\r\n")
        self.bio.close()


class _Writer(Writer):
    """rosbags' writer with the storages above, stamping the bag with :data:`ROS_DISTRO`.

    ``ros2 bag info`` shows the distro and tools pick the distro's definitions
    by it (rosbags writes ``rosbags``). It is patched in the three places
    rosbag2 keeps it: the copy of the metadata inside the storage file,
    sqlite3's ``schema`` table, and ``metadata.yaml``.
    """

    _DISTRO_LINE = re.compile(r"^(\s*ros_distro:) rosbags$", re.MULTILINE)

    def __init__(self, path: Path, *, compression: str, **kwargs) -> None:
        super().__init__(path, **kwargs)
        self.STORAGE_PLUGINS = {StoragePlugin.MCAP: partial(_McapStorage, compression=compression),
                                StoragePlugin.SQLITE3: Sqlite3Writer}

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


class _StorageFailure(Exception):
    """A commit failed for good: the messages since the last commit are not in the bag."""


class _Store:
    """The bag on disk, used from one thread: write, commit, close; counts what is committed.

    ``committed`` counts per connection id what the storage file holds after
    the last successful commit; ``pending`` what was written since. Only
    committed messages enter ``metadata.yaml``: a failed commit takes its
    messages out of the counts (and the MCAP's chunk index and statistics).
    """

    def __init__(self, path: Path, storage: str, compression: str, chunk_size: int, reserve: int) -> None:
        self.path = path
        self.storage = storage
        self.chunk_size = chunk_size
        self.min_reserve = reserve
        self.writer = _Writer(path, version=BAG_VERSION, storage_plugin=STORAGES[storage], compression=compression)
        self.writer.open()
        self.reserve_path = path / RESERVE_NAME
        self.reserve_size = 0
        self.pending: dict[int, int] = collections.Counter()
        self.pending_times: list[int] = []
        self._committed_chunks = 0
        self.closed = False
        try:
            self.ensure_reserve()
        except OSError:
            self.writer.abort()
            raise

    # ------------------------------------------------------------ the reserve
    def _needed_reserve(self) -> int:
        """Bytes the bag needs to close: one chunk, the summary (schemas, channels, chunk index), metadata.yaml."""
        need = self.chunk_size  # the chunk whose commit failed, written again into the reserve
        storage = self.writer.storage
        if isinstance(storage, McapWriter):
            need += sum(len(s.data) + len(s.name) + 32 for s in storage.schemas)
            need += sum(len(c.metadata) + len(c.topic) + len(c.schema) + 64 for c in storage.channels)
            need += len(storage.chunks) * (96 + 10 * len(storage.channels))
        need += 2048 + 1024 * len(self.writer.connections)  # metadata.yaml (and its copy in the storage file)
        return max(need, self.min_reserve)

    def ensure_reserve(self) -> None:
        """Grow the reserve file to what closing the bag needs (OSError if the disk cannot hold it)."""
        need = self._needed_reserve()
        if need <= self.reserve_size:
            return
        need = max(need, int(self.reserve_size * 1.5))  # grow geometrically: few allocations
        fd = os.open(self.reserve_path, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            try:
                os.posix_fallocate(fd, 0, need)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                    raise
                os.lseek(fd, self.reserve_size, os.SEEK_SET)  # no fallocate: write the bytes
                os.write(fd, bytes(need - self.reserve_size))
        finally:
            os.close(fd)
        self.reserve_size = need

    def release_reserve(self) -> None:
        try:
            self.reserve_path.unlink()
        except FileNotFoundError:
            pass
        self.reserve_size = 0

    # ------------------------------------------------------------ writing
    def add_connection(self, **kwargs):
        return self.writer.add_connection(**kwargs)

    def chunk_full(self, size: int) -> bool:
        """Whether a message of ``size`` bytes would take the open MCAP chunk past ``chunk_size``."""
        storage = self.writer.storage
        return isinstance(storage, McapWriter) and storage.chunk.bio.tell() + size > self.chunk_size

    def write(self, connection, stamp: int, data: bytes) -> None:
        self.writer.write(connection, stamp, data)
        self.pending[connection.id] += 1
        self.pending_times.append(stamp)

    def commit(self) -> None:
        """Make everything written so far durable (MCAP: close and write the chunk; sqlite3: commit).

        Raises
        ------
        _StorageFailure
            The write failed even into the released reserve; the messages since
            the last commit are out of the counts (:attr:`pending` holds them).
        OSError
            The first failure, after which the reserve has been released and the
            commit retried successfully: the bag must now be closed.
        """
        storage = self.writer.storage
        first_error: OSError | None = None
        if isinstance(storage, McapWriter):
            if storage.chunk.bio.tell():
                storage.close_chunk()
            try:
                storage.bio.commit()
            except OSError as exc:
                first_error = exc
                self.release_reserve()
                try:
                    storage.bio.commit()
                except OSError:
                    storage.bio.discard()
                    del storage.chunks[self._committed_chunks:]
                    self._forget_pending()
                    raise _StorageFailure(str(exc)) from exc
            self._committed_chunks = len(storage.chunks)
        else:
            try:
                storage.conn.commit()
            except Exception as exc:  # sqlite3.OperationalError: database or disk is full
                self.release_reserve()
                try:
                    storage.conn.rollback()
                except Exception:
                    pass
                self._forget_pending()
                raise _StorageFailure(str(exc)) from exc
        self.pending.clear()
        self.pending_times.clear()
        if first_error is not None:
            raise first_error
        try:
            self.ensure_reserve()
        except OSError as exc:  # the disk cannot hold what closing needs: stop now, while it can be closed
            self.release_reserve()
            raise exc

    def abandon(self) -> None:
        """Give up what was written since the last commit (after a write that failed)."""
        storage = self.writer.storage
        if isinstance(storage, McapWriter):
            storage.bio.discard()
            storage.chunk = PendingChunk(2**63 - 1, 0, io.BytesIO(), collections.defaultdict(list))
            del storage.chunks[self._committed_chunks:]
        else:
            try:
                storage.conn.rollback()
            except Exception:
                pass
        self._forget_pending()

    def _forget_pending(self) -> None:
        """Take the messages of a failed commit out of the writer's counts and the MCAP statistics."""
        storage = self.writer.storage
        for cid, n in self.pending.items():
            self.writer.counts[cid] -= n
            if isinstance(storage, McapWriter):
                storage.channel_stats[cid] -= n
        committed = [t for t in self._committed_times()]
        if committed:
            self.writer.min_timestamp, self.writer.max_timestamp = committed
        else:
            self.writer.min_timestamp, self.writer.max_timestamp = 2**63 - 1, 0
        if isinstance(storage, McapWriter):
            storage.message_start_time, storage.message_end_time = self.writer.min_timestamp, self.writer.max_timestamp
        self.pending.clear()
        self.pending_times.clear()

    def _committed_times(self) -> tuple[int, int] | tuple[()]:
        storage = self.writer.storage
        if isinstance(storage, McapWriter):
            indexes = storage.chunks[: self._committed_chunks]
            if not indexes:
                return ()
            starts = [int.from_bytes(rec.getvalue()[0:8], "little") for rec in indexes]
            ends = [int.from_bytes(rec.getvalue()[8:16], "little") for rec in indexes]
            return min(starts), max(ends)
        cursor = storage.conn.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages")
        lo, hi = cursor.fetchone()
        return () if lo is None else (lo, hi)

    def close(self) -> None:
        """Commit, then write index, statistics and ``metadata.yaml``; the reserve is released first."""
        if self.closed:
            return
        try:
            try:
                self.commit()
            except OSError:
                pass  # committed into the released reserve: the bag closes below
            self.release_reserve()
            self.writer.close()
        except BaseException:
            self.writer.abort()
            raise
        finally:
            self.closed = True
            self.release_reserve()


#: A queued write: ("connect", status, kwargs) or ("message", status, stamp, data).
_Op = tuple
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
    ) -> None:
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
        for name, value, low in (("depth", depth, 1), ("queue_bytes", queue_bytes, 1),
                                 ("chunk_size", chunk_size, 1024), ("reserve", reserve, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} {value!r}: expected an integer >= {low}")
        self._node = node
        self._logger = node.get_logger()
        self._storage = storage.strip().lower()
        self._typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self._depth = depth
        self._flush_period = float(flush_period)
        self._callback_group = callback_group
        self._lock = threading.RLock()
        self._closed = False
        self._stopped = False  # no more writes: closed, or stopped on a storage failure
        self._failure = ""
        self._close_error: Exception | None = None
        self._on_change = on_change
        self._threaded = bool(threaded)
        self._queue_bytes = queue_bytes
        self._queue: collections.deque[_Op] = collections.deque()
        self._queued_bytes = 0
        self._wake = threading.Condition(self._lock)

        # Validate every entry before touching the file system: a bad list leaves nothing behind.
        self._topics: dict[str, TopicStatus] = {}
        self._refused: dict[str, str] = {}  # type strings advertised on the graph -> why they are not recorded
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
                try:  # only from an installed interface package: never a module of that name from the cwd
                    status._msg_class = message_class(msgtype)
                    _ensure_in_typestore(self._typestore, msgtype)
                except ValueError as exc:
                    raise ValueError(f"topic entry {entry!r}: {exc}") from None
            self._topics[resolved] = status
        for name, rate in (max_rates or {}).items():
            if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0 or rate == float("inf"):
                raise ValueError(f"max_rates {name!r}: {rate!r} is not a rate > 0 Hz")
            try:
                resolved = node.resolve_topic_name(name)
            except Exception as exc:
                raise ValueError(f"max_rates {name!r}: invalid topic name ({exc})") from None
            if resolved in self._topics:
                self._topics[resolved].max_rate = float(rate)

        self._path = Path(output).expanduser().absolute()
        if self._path.exists():
            raise ValueError(f"output {str(self._path)!r} exists already; a bag is never overwritten, "
                             "give a new path")
        store_args = (self._path, self._storage, compression.strip().lower(), chunk_size, reserve)
        self._store: _Store | None = None
        self._thread: threading.Thread | None = None
        if self._threaded:  # the store lives in its thread (sqlite3 connections are bound to theirs)
            opened: list = []
            ready = threading.Event()
            self._thread = threading.Thread(target=self._run, args=(store_args, opened, ready),
                                            name=f"bag_writer {self._path.name}", daemon=True)
            self._thread.start()
            ready.wait()
            if isinstance(opened[0], BaseException):
                self._thread.join()
                self._creation_failed(opened[0])
        else:
            try:
                self._store = _Store(*store_args)
            except (WriterError, OSError) as exc:
                self._creation_failed(exc)
        self._last_commit = time.monotonic()
        self._started_ns = node.get_clock().now().nanoseconds
        self._started_wall = time.monotonic()
        self._stopped_wall: float | None = None

        self._poll_timer: Timer = node.create_timer(poll_period, self._poll, callback_group=callback_group)
        self._flush_timer: Timer | None = None
        if not self._threaded and flush_period > 0:  # the writer thread commits on its own
            self._flush_timer = node.create_timer(flush_period, self.flush, callback_group=callback_group)
        self._logger.info(f"recording {len(self._topics)} topic(s) to {self._path} ({self._storage})")
        for status in self._topics.values():
            if status.given_type:  # before any publisher: a short-lived one is matched at once
                try:
                    self._add_subscription(status, _key(upfront_qos(status.interface, depth)))
                except Exception as exc:  # keep recording the other topics; the reason is logged
                    self._problem(status, f"cannot subscribe: {exc}")
        self._poll()

    def _creation_failed(self, exc: BaseException) -> None:
        import shutil

        if self._path.is_dir():  # what rosbags created before the failure: the bag was never made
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
        """Messages that reached the recorder and are not in the bag (dropped or failed), all topics."""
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
        """Topics being recorded: a publisher of the type seen or a message received (:attr:`TopicStatus.subscribed`)."""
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
            status._publishers = 0
            return
        offered_types = sorted({p.topic_type for p in publishers})
        if status.msgtype is None:
            if len(offered_types) > 1:
                self._problem(status, f"publishers offer several types ({', '.join(offered_types)}); "
                                      "give the type as topic:pkg/msg/Type to record one")
                return
            # Any participant can advertise any type string: checked as a given type is, once per string.
            refused = self._refused.get(offered_types[0])
            if refused is None:
                try:
                    status._msg_class = message_class(offered_types[0])
                    _ensure_in_typestore(self._typestore, offered_types[0])
                except ValueError as exc:
                    refused = self._refused[offered_types[0]] = str(exc)
            if refused is not None:
                self._problem(status, f"cannot record the type its publishers advertise: {refused}")
                return
            status.msgtype = offered_types[0]
        elif status.msgtype not in offered_types:
            if not status.subscribed:
                self._problem(status, f"publishers offer type {', '.join(offered_types)}, not the given "
                                      f"{status.msgtype}; not recording until one offers {status.msgtype}")
            return
        publishers = [p for p in publishers if p.topic_type == status.msgtype]
        status._publishers = len(publishers)
        try:
            if not status._subscriptions:  # a topic given by name: one subscription that matches them all
                self._add_subscription(status, _key(subscription_qos(publishers, self._depth)))
            for p in publishers:
                if not any(_matches(key, p.qos_profile) for key in status._subscriptions):
                    # e.g. a best-effort publisher of a reliable topic: a reliable reader never matches it
                    self._add_subscription(status, _key(p.qos_profile), p)
            if not status._connecting:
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
        """Queue the topic's connection for the bag, with its publishers' offered QoS (lock held)."""
        offered = [offered_qos(p.qos_profile) for p in publishers] or \
            ([offered_qos(stand_in)] if stand_in is not None else [])
        # The hash the publishers announce (as rosbag2 stores it), else the installed type description's.
        rihs01 = type_hash(status.msgtype, self._typestore, publishers)
        # Publishers of older distros announce no hash (version 0); compare only real ones.
        wire = {h for h in (str(p.topic_type_hash) for p in publishers) if _RIHS01.match(h)}
        defined = self._typestore.hash_rihs01(status.msgtype)
        if len(wire) > 1:
            self._logger.warning(f"{status.name}: publishers announce several type hashes ({', '.join(sorted(wire))}); "
                                 f"recording {rihs01}")
        if rihs01 != defined:
            # The messages are still stored raw; the bag's definition may just not describe them.
            self._logger.warning(f"{status.name}: type hash {rihs01} differs from the rosbags Jazzy definition's "
                                 f"{defined}; the bag's definition may not describe the messages")
        kwargs = dict(topic=status.name, msgtype=status.msgtype, rihs01=rihs01,
                      msgdef=self._typestore.generate_msgdef(status.msgtype, ros_version=2)[0],
                      serialization_format="cdr", offered_qos_profiles=offered)
        status._connecting = True
        status.subscribed = True
        status.problem = ""
        self._submit(("connect", status, kwargs), 0, force=True)

    # ------------------------------------------------------------- receiving
    def _on_message(self, status: TopicStatus, key: SubscriptionKey, data: bytes, info: dict) -> None:
        """Count and queue one serialized message at its receive time, unless another subscription delivered it."""
        stamp = self._node.get_clock().now().nanoseconds
        seq = info.get("publication_sequence_number")
        # One sample, whichever reader it came through: same writer time, sequence number and size.
        sample = (info.get("source_timestamp"), seq, len(data))
        with self._lock:
            if self._closed:
                return
            if sample in status._recent:
                return
            status._recent[sample] = None
            if len(status._recent) > 4 * self._depth:  # copies arrive within a reader queue of each other
                del status._recent[next(iter(status._recent))]
            status.received += 1
            self._count_gaps(status, seq)
            if self._stopped:
                status.failed += 1
                return
            if status.max_rate is not None:
                # The first message of each 1/max_rate slot of receive time: max_rate on average, whatever
                # the publisher's jitter (a "period since the last kept" rule would drift below it).
                slot = int(stamp * status.max_rate // 1_000_000_000)
                if slot == status._slot:
                    status.decimated += 1
                    return
                status._slot = slot
            if not status._connecting:
                # The message came before the poll saw its publisher (maybe gone already): enter it now.
                try:
                    publishers = [p for p in self._node.get_publishers_info_by_topic(status.name)
                                  if p.topic_type == status.msgtype]
                    self._connect(status, publishers, stand_in=_profile(key, self._depth))
                except Exception as exc:
                    status.failed += 1
                    self._problem(status, f"cannot enter the topic into the bag: {exc}")
                    return
            if not self._submit(("message", status, stamp, data), len(data)):
                status.dropped += 1
                if status.dropped == 1 or status.dropped % 1000 == 0:
                    self._logger.error(f"{status.name}: write queue full ({self._queued_bytes} bytes queued, "
                                       f"queue_bytes {self._queue_bytes}): {status.dropped} message(s) dropped")

    def _count_gaps(self, status: TopicStatus, seq: int | None) -> None:
        """Count gaps in the publication sequence numbers of a topic with one publisher (lock held).

        A sample that fills an earlier gap (it came through the other subscription, later) takes it
        back; a sequence number below every one seen with none missing there is a new publisher.
        """
        if seq is None or status._publishers > 1:
            status._max_seq = None  # several writers interleave their numbers: nothing to tell
            return
        last = status._max_seq
        if last is None or seq > last:
            if last is not None and seq > last + 1:
                status.missed += seq - last - 1
                for missing in range(max(last + 1, seq - 4 * self._depth), seq):
                    status._gaps[missing] = None
                while len(status._gaps) > 4 * self._depth:
                    del status._gaps[next(iter(status._gaps))]
            status._max_seq = seq
        elif seq in status._gaps:
            del status._gaps[seq]
            status.missed -= 1
        elif seq < last:
            status._max_seq = seq  # a restarted publisher counts from 1 again
            status._gaps.clear()

    def _submit(self, op: _Op, size: int, force: bool = False) -> bool:
        """Queue (threaded) or do (inline) one write; False if the queue is full (lock held)."""
        if not self._threaded:
            self._do(op)
            if self._flush_period == 0 or op[0] == "connect":
                self._commit()
            return True
        if not force and self._queued_bytes + size > self._queue_bytes:
            return False
        self._queue.append(op)
        self._queued_bytes += size
        if len(self._queue) == 1:
            self._wake.notify()
        return True

    # ------------------------------------------------------------- writing
    def _run(self, store_args: tuple, opened: list, ready: threading.Event) -> None:
        """The writer thread: open the bag, then write what is queued and commit every flush_period."""
        try:
            self._store = _Store(*store_args)
            opened.append(None)
        except BaseException as exc:
            opened.append(exc)
            return
        finally:
            ready.set()
        period = self._flush_period
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._wake.wait(timeout=period if period > 0 else None)
                    if time.monotonic() - self._last_commit >= period:
                        break
                batch = list(self._queue)
                self._queue.clear()
                self._queued_bytes = 0
                closing = self._closed
            # The storage is this thread's alone: written without the lock, so callbacks never wait on disk.
            for op in batch:
                self._do(op)
            if closing:
                self._finish()  # here: a sqlite3 connection works only in the thread that opened it
                return
            if period == 0 or time.monotonic() - self._last_commit >= period:
                self._commit()

    def _do(self, op: _Op) -> None:
        """Carry out one queued write on the store (writer thread, or the callback when inline)."""
        status = op[1]
        if self._stopped or self._store is None:
            if op[0] == "message":
                with self._lock:
                    status.failed += 1
            return
        try:
            if op[0] == "connect":
                status._connection = self._store.add_connection(**op[2])
            else:
                _, _, stamp, data = op
                if status._connection is None:  # its connection could not be entered
                    with self._lock:
                        status.failed += 1
                    return
                if self._store.chunk_full(len(data)):
                    self._commit()  # whole chunks of at most chunk_size (rosbags' own limit is 1 MiB)
                    if self._stopped:
                        with self._lock:
                            status.failed += 1
                        return
                try:
                    self._store.write(status._connection, stamp, data)
                except Exception as exc:  # e.g. sqlite3: database or disk is full
                    self._store.abandon()
                    self._storage_failed(exc, lost_now=op)
                    return
                with self._lock:
                    status.count += 1
                    status._pending += 1
                    if status.first_ns is None:
                        status.first_ns = stamp
                    status.last_ns = stamp
        except _StorageFailure as exc:
            self._storage_failed(exc, lost_now=op if op[0] == "message" else None)
        except OSError as exc:  # committed into the reserve: close the bag now
            self._storage_failed(exc, committed=True, lost_now=op if op[0] == "message" else None)
        except Exception as exc:  # a connection rosbags refuses: that topic only
            with self._lock:
                if op[0] == "message":
                    status.failed += 1
                self._problem(status, f"cannot write to the bag: {exc}")

    def _commit(self) -> None:
        """Commit the store; on failure stop the recording (see :meth:`_storage_failed`)."""
        self._last_commit = time.monotonic()
        if self._stopped or self._store is None:
            return
        try:
            self._store.commit()
        except _StorageFailure as exc:
            self._storage_failed(exc)
            return
        except OSError as exc:
            self._storage_failed(exc, committed=True)
            return
        with self._lock:
            for status in self._topics.values():
                status._pending = 0

    def _storage_failed(self, exc: BaseException, committed: bool = False, lost_now: _Op | None = None) -> None:
        """Stop at the first failed write: count what is not in the bag, close the bag whole, tell."""
        with self._lock:
            for status in self._topics.values():
                if not committed:  # the messages of the failed commit are not in the file
                    status.count -= status._pending
                    status.failed += status._pending
                status._pending = 0
            if lost_now is not None:
                lost_now[1].failed += 1
            self._stopped = True
            written = self.total
        reason = exc.__cause__ if isinstance(exc, _StorageFailure) and exc.__cause__ is not None else exc
        try:
            self._store.close()
            closed = "closed whole"
        except Exception as close_exc:
            closed = f"NOT closed ({close_exc}); rebuild it with bag_recorder --reindex {self._path}"
        self._failure = (f"recording stopped: writing {self.storage_file.name} failed ({reason}); the bag is "
                         f"{closed} with {written} messages")
        self._logger.error(self._failure)
        if self._on_change is not None:
            self._on_change()

    def flush(self) -> None:
        """Commit everything written so far (inline mode; the writer thread commits on its own)."""
        with self._lock:
            if self._closed or self._threaded:
                if self._threaded and not self._closed:
                    self._last_commit = 0.0  # ask the thread for a commit now
                    self._wake.notify()
                return
            self._commit()

    def close(self) -> str:
        """Stop recording and write the bag whole (index, statistics, ``metadata.yaml``); idempotent.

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

    def _finish(self) -> None:
        """Commit and close the store (in the thread that owns it); keeps a failure for :meth:`close`."""
        if not self._stopped:
            self._commit()
        if not self._stopped and self._store is not None:
            try:
                self._store.close()
            except Exception as exc:
                self._logger.error(f"closing {self._path} failed: {exc}; rebuild it with "
                                   f"bag_recorder --reindex {self._path}")
                self._close_error = exc
        self._stopped = True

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
        stamps = [t for s in self._topics.values() for t in (s.first_ns, s.last_ns) if t is not None]
        span = (max(stamps) - min(stamps)) * 1e-9 if stamps else 0.0
        end = self._stopped_wall if self._stopped_wall is not None else time.monotonic()
        width_name = max(len(n) for n in self._topics)
        width_type = max(len(s.msgtype or "?") for s in self._topics.values())
        state = "" if self._closed else ", still recording"
        lines = [
            f"bag: {self._path} ({self._storage}{state})",
            f"messages: {self.total} on {sum(1 for s in self._topics.values() if s.count)} of "
            f"{len(self._topics)} topic(s); messages span {span:.3f} s; recorded for {end - self._started_wall:.3f} s",
        ]
        if self._failure:
            lines.append(f"ERROR {self._failure}")
        if self.lost or self.missed:
            lines.append(f"INCOMPLETE: {self.lost} message(s) received but not in the bag "
                         f"({sum(s.dropped for s in self._topics.values())} dropped, queue full; "
                         f"{sum(s.failed for s in self._topics.values())} failed, storage), "
                         f"{self.missed} never delivered (sequence gaps)")
        for s in self._topics.values():
            notes = []
            if s.lost or s.missed or s.decimated:
                notes.append(f"received {s.received}")
            for label, value in (("dropped", s.dropped), ("failed", s.failed), ("missed", s.missed)):
                if value:
                    notes.append(f"{label} {value}")
            if s.max_rate is not None:
                notes.append(f"decimated {s.decimated} to {s.max_rate:g} Hz")
            if not s.subscribed:
                notes.append(f"not recorded: {s.problem or 'no publisher seen'}")
            note = f"  ({', '.join(notes)})" if notes else ""
            lines.append(f"  {s.name:<{width_name}}  {s.msgtype or '?':<{width_type}}  {s.count:>8d}{note}")
        return "\n".join(lines)


def drain(executor: Executor, recorder: BagRecorder, *, quiet: float = 0.2, timeout: float = 2.0) -> int:
    """Spin ``executor`` until ``recorder`` has received nothing for ``quiet`` [s] (at most ``timeout`` [s]).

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


class ReindexError(ValueError):
    """A directory that :func:`reindex` cannot make a bag of (the message says why)."""


def reindex(directory: str | Path, *, typestore: Typestore | None = None) -> dict[str, int]:
    """Rebuild a bag whose recorder was killed: the MCAP's summary and ``metadata.yaml``.

    A recorder killed outright (``kill -9``, power loss) leaves an MCAP file
    without summary and footer (the usual readers refuse it: ``mcap``'s indexed
    reader, rosbags) and no ``metadata.yaml``. The file is read with the
    ``mcap`` library's stream reader, chunk CRCs validated, which stops at a
    truncated end or a chunk whose CRC does not match: every complete record up
    to there is kept (a chunk cut short by the kill is lost with its messages;
    the recorder commits whole chunks every ``flush_period``). The messages are
    copied, with their log times, schemas, channels and the channels' metadata
    (offered QoS profiles, ``topic_type_hash``, added where an older bag lacks
    it), into a new MCAP file written with ``mcap``'s writer as the recorder
    writes one: zstd chunks, chunk, data and summary CRCs, message and chunk
    indexes, statistics, the ``rosbag2`` metadata record with ``ROS_DISTRO``,
    summary and footer. It replaces the old one; then ``metadata.yaml`` is
    written from what the new file holds. A bag that is
    whole already is rewritten the same way (its metadata is rebuilt from its
    content). A leftover reserve file (``.reserve``) is removed.

    Parameters
    ----------
    directory : str or pathlib.Path
        The bag directory (holding exactly one ``.mcap`` file).
    typestore : rosbags Typestore, optional
        Source of the RIHS01 type hashes; default the Jazzy store (definitions missing
        from it are parsed from the schemas in the file).

    Returns
    -------
    dict
        Messages per topic in the rebuilt bag.

    Raises
    ------
    ReindexError
        Not a directory, no (or several) ``.mcap`` files, a file that is not MCAP,
        or a file without a single complete channel.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapFileWriter

    path = Path(directory).expanduser().absolute()
    if not path.is_dir():
        raise ReindexError(f"reindex {str(path)!r}: not a directory (expected a bag directory)")
    files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        found = "no .mcap file" if not files else f"{len(files)} .mcap files ({', '.join(f.name for f in files)})"
        raise ReindexError(f"reindex {str(path)!r}: {found}; expected one (only MCAP bags can be reindexed)")
    source = files[0]
    store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: collections.Counter[int] = collections.Counter()
    start, end = 2**63 - 1, 0
    tmp = source.with_name(source.name + ".reindex")
    complete = True
    with source.open("rb") as f:
        magic = f.read(8)
        if magic != b"\x89MCAP0\r\n":
            raise ReindexError(f"reindex {str(source)!r}: not an MCAP file (it starts with {magic!r})")
        f.seek(0)
        with tmp.open("wb") as out:
            writer = McapFileWriter(out, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
            writer.start(profile="ros2", library=f"catheter_control reindex (rosbags {_rosbags_version()})")
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            try:
                for record in StreamReader(f, skip_magic=False, validate_crcs=True).records:
                    if isinstance(record, Schema) and record.id not in schemas:
                        schemas[record.id] = record
                        schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                    elif isinstance(record, Channel) and record.id not in channels and record.schema_id in schema_ids:
                        channels[record.id] = record
                        metadata = dict(record.metadata)
                        if not _RIHS01.match(metadata.get("topic_type_hash", "")):  # a bag of an older recorder
                            metadata["topic_type_hash"] = _rihs01(store, schemas[record.schema_id])
                        channel_ids[record.id] = writer.register_channel(
                            record.topic, record.message_encoding, schema_ids[record.schema_id], metadata)
                    elif isinstance(record, Message) and record.channel_id in channel_ids:
                        writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                                           record.publish_time, record.sequence)
                        counts[record.channel_id] += 1
                        start, end = min(start, record.log_time), max(end, record.log_time)
            except (McapError, EOFError, ValueError, _struct_error()) as exc:  # CRCValidationError is a ValueError
                complete = False  # the end a killed writer left: everything before it is kept
                reason = f"{type(exc).__name__}: {exc}"
            if not channels:
                out.close()
                tmp.unlink()
                why = "" if complete else f" before it ends ({reason})"
                raise ReindexError(f"reindex {str(source)!r}: no complete channel record in the file{why}; "
                                   "nothing to rebuild")
            # rosbag2's own copy of the metadata, as the recorder writes it (filled in below).
            info = _metadata(path, source.name, schemas, channels, counts, start, end, store)
            writer.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO,
                                            "serialized_metadata": yaml.safe_dump(info, sort_keys=False).strip()})
            writer.finish()
    tmp.replace(source)
    meta = path / "metadata.yaml"
    meta_tmp = meta.with_suffix(".yaml.tmp")
    meta_tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False), encoding="utf8")
    meta_tmp.replace(meta)
    (path / RESERVE_NAME).unlink(missing_ok=True)
    return {channels[cid].topic: counts[cid] for cid in channels}


def _struct_error() -> type[Exception]:
    import struct

    return struct.error


def _rosbags_version() -> str:
    from importlib.metadata import version

    return version("rosbags")


def _metadata(path: Path, file_name: str, schemas, channels, counts, start: int, end: int, store) -> dict:
    """``rosbag2_bagfile_information`` (version 9) for the channels and counts found in the MCAP."""
    if not any(counts.values()):
        start, end = 0, 0
    topics = []
    for cid, channel in channels.items():
        schema = schemas[channel.schema_id]
        try:
            offered = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
        except yaml.YAMLError:
            offered = []
        topics.append({
            "topic_metadata": {
                "name": channel.topic,
                "type": schema.name,
                "serialization_format": channel.message_encoding,
                "offered_qos_profiles": offered,
                "type_description_hash": channel.metadata.get("topic_type_hash", "")
                if _RIHS01.match(channel.metadata.get("topic_type_hash", "")) else _rihs01(store, schema),
            },
            "message_count": counts[cid],
        })
    total = sum(counts.values())
    return {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": max(0, end - start)},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": max(0, end - start)}, "message_count": total}],
        "custom_data": {"reindexed": "true"},
        "ros_distro": ROS_DISTRO,
    }


def _rihs01(store, schema) -> str:
    """The RIHS01 hash of a schema's type: the installed description's, else the type store's or the file's definition's."""
    described = _described_hash(schema.name) if schema.name.count("/") == 2 else None
    if described:
        return described
    if schema.name not in store.fielddefs and schema.encoding == "ros2msg":
        try:
            store.register(_types_from_msgdef(schema.data.decode("utf8"), schema.name))
        except Exception:
            return ""
    try:
        return store.hash_rihs01(schema.name)
    except Exception:
        return ""


def _types_from_msgdef(text: str, name: str) -> dict:
    """Parse a concatenated ``ros2msg`` definition (the type, then ``MSG: pkg/msg/Dep`` sections)."""
    parts = re.split(r"^=+\s*$\n?^MSG: (\S+)\s*$", text, flags=re.MULTILINE)
    types = dict(get_types_from_msg(parts[0], name))
    for dep, body in zip(parts[1::2], parts[2::2]):
        types.update(get_types_from_msg(body, dep if "/msg/" in dep else dep.replace("/", "/msg/", 1)))
    return types
