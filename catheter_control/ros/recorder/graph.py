"""Following the graph: per topic its status, its subscriptions, and what reaches the recorder.

A topic whose type is known (given as ``topic:pkg/msg/Type``) is subscribed at
once, before any publisher is seen, so that a short-lived publisher (``ros2
topic pub --once``, which waits for one match, publishes and exits within
0.1 s) is recorded even if it comes and goes between two graph polls; with the
QoS the interface gives the topic (:func:`~.qos.upfront_qos`). Topics given by
name only are subscribed once the graph shows a publisher (and so their type),
with a QoS that matches all of them (:func:`~.qos.subscription_qos`). The
graph is polled every ``poll_period``: a publisher that the existing
subscriptions cannot match (a user's best-effort goal publisher, a volatile
publisher of a latched topic) gets a second subscription with its own
reliability and durability. A sample that reaches the recorder twice (a
reliable writer matches a best-effort reader as well) is written once: samples
are told apart by their source timestamp, publication sequence number and
size. The reader queues are deep (``depth``, 1000 samples: 1 s of a 1 kHz
stream), so a stalled recorder loses nothing a reliable writer has delivered.

A topic's connection (type, definition, hash, the QoS profiles its publishers
offered) enters the bag when the poll first sees a publisher of it, or with
its first message if that comes first.

Nothing is lost silently: per topic :class:`TopicStatus` counts what reached
the recorder, what is in the bag, what it could not keep, what was left out
on purpose (a profile's decimation) and what the middleware never delivered
(gaps in the publisher's publication sequence numbers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any, Sequence

from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.qos import QoSProfile

from catheter_control.ros.interface import Topic
from catheter_control.ros.message_types import message_class

from .metadata import Connection
from .msgtypes import announced_hashes, ensure_in_typestore, message_definition, type_hash
from .qos import SubscriptionKey, key, matches, offered_qos, profile, subscription_qos

if TYPE_CHECKING:
    from rclpy.topic_endpoint_info import TopicEndpointInfo

__all__ = ["GraphFollower", "TopicStatus"]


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
        Reliability of the recorder's subscriptions (``reliable``, ``best_effort`` or both,
        comma-separated).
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


class GraphFollower:
    """:class:`~catheter_control.ros.recorder.BagRecorder`'s graph following and receiving (a
    mixin).

    It uses the recorder's node, lock, topics, type store and depth, and hands
    what is to be written to its ``_submit`` (the writer, :mod:`.writer`).
    """

    def _problem(self, status: TopicStatus, text: str) -> None:
        """Record and log (once per distinct reason) why a topic is not recorded."""
        if text and text != status.problem:
            self._logger.warning(f"{status.name}: {text}")
        status.problem = text

    def _poll(self) -> None:
        """Follow the graph: learn types, enter connections, add a subscription for each unmatched
        publisher."""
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
                self._problem(
                    status,
                    f"publishers offer several types ({', '.join(offered_types)}); "
                    "give the type as topic:pkg/msg/Type to record one",
                )
                return
            # Any participant can advertise any type string: checked as a given type is, once per
            # string.
            refused = self._refused.get(offered_types[0])
            if refused is None:
                try:
                    status._msg_class = message_class(offered_types[0])
                    ensure_in_typestore(self._typestore, offered_types[0])
                except ValueError as exc:
                    refused = self._refused[offered_types[0]] = str(exc)
            if refused is not None:
                self._problem(
                    status, f"cannot record the type its publishers advertise: {refused}"
                )
                return
            status.msgtype = offered_types[0]
        elif status.msgtype not in offered_types:
            if not status.subscribed:
                self._problem(
                    status,
                    f"publishers offer type {', '.join(offered_types)}, not the given "
                    f"{status.msgtype}; not recording until one offers {status.msgtype}",
                )
            return
        publishers = [p for p in publishers if p.topic_type == status.msgtype]
        status._publishers = len(publishers)
        try:
            if (
                not status._subscriptions
            ):  # a topic given by name: one subscription that matches them all
                self._add_subscription(status, key(subscription_qos(publishers, self._depth)))
            for p in publishers:
                if not any(matches(kind, p.qos_profile) for kind in status._subscriptions):
                    # e.g. a best-effort publisher of a reliable topic: a reliable reader never
                    # matches it
                    self._add_subscription(status, key(p.qos_profile), p)
            if not status._connecting:
                self._connect(status, publishers)
        except Exception as exc:  # keep recording the other topics; the reason is logged
            self._problem(status, f"cannot subscribe: {exc}")

    def _add_subscription(
        self,
        status: TopicStatus,
        kind: SubscriptionKey,
        publisher: TopicEndpointInfo | None = None,
    ) -> None:
        """Subscribe ``status`` (raw, with message info for de-duplication) with the QoS of
        ``kind``."""
        qos = profile(kind, self._depth)
        # rclpy's default handler warns "no messages will be received" for an incompatible
        # publisher; here the next poll gives that publisher a subscription of its own, so it is
        # only a debug note.
        events = SubscriptionEventCallbacks(
            incompatible_qos=partial(self._incompatible, status.name)
        )
        status._subscriptions[kind] = self._node.create_subscription(
            status._msg_class,
            status.name,
            partial(self._on_message, status, kind),
            qos,
            callback_group=self._callback_group,
            event_callbacks=events,
            raw=True,
        )
        status.reliability = ", ".join(
            sorted({"reliable" if r else "best_effort" for r, _ in status._subscriptions})
        )
        why = (
            ""
            if publisher is None
            else f" for publisher {publisher.node_namespace.rstrip('/')}/{publisher.node_name}"
        )
        self._logger.info(
            f"subscribed {status.name} [{status.msgtype}] "
            f"{'reliable' if kind[0] else 'best_effort'}"
            f"{', transient_local' if kind[1] else ''}{why}"
        )

    def _incompatible(self, name: str, info: QoSRequestedIncompatibleQoSInfo) -> None:
        self._logger.debug(
            f"{name}: a publisher offers a QoS this subscription cannot match "
            f"({getattr(info.last_policy_kind, 'name', info.last_policy_kind)}); the graph poll "
            "adds one that can"
        )

    def _connect(
        self,
        status: TopicStatus,
        publishers: Sequence[TopicEndpointInfo],
        stand_in: QoSProfile | None = None,
    ) -> None:
        """Queue the topic's connection for the bag, with its publishers' offered QoS (lock
        held)."""
        offered = [offered_qos(p.qos_profile) for p in publishers] or (
            [offered_qos(stand_in)] if stand_in is not None else []
        )
        # The hash the publishers announce (as rosbag2 stores it), else the installed type
        # description's.
        rihs01 = type_hash(status.msgtype, self._typestore, publishers)
        # Publishers of older distros announce no hash (version 0); compare only real ones.
        wire = announced_hashes(publishers)
        defined = self._typestore.hash_rihs01(status.msgtype)
        if len(wire) > 1:
            self._logger.warning(
                f"{status.name}: publishers announce several type hashes "
                f"({', '.join(sorted(wire))}); "
                f"recording {rihs01}"
            )
        if rihs01 != defined:
            # The messages are still stored raw; the bag's definition may just not describe them.
            self._logger.warning(
                f"{status.name}: type hash {rihs01} differs from the rosbags Jazzy definition's "
                f"{defined}; the bag's definition may not describe the messages"
            )
        connection = Connection(
            status.name,
            status.msgtype,
            message_definition(self._typestore, status.msgtype),
            rihs01,
            offered,
        )
        status._connecting = True
        status.subscribed = True
        status.problem = ""
        self._submit(("connect", status, connection), 0, force=True)

    # ------------------------------------------------------------- receiving
    def _on_message(
        self, status: TopicStatus, kind: SubscriptionKey, data: bytes, info: dict
    ) -> None:
        """Count and queue one serialized message at its receive time, unless another subscription
        delivered it."""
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
            if (
                len(status._recent) > 4 * self._depth
            ):  # copies arrive within a reader queue of each other
                del status._recent[next(iter(status._recent))]
            status.received += 1
            self._count_gaps(status, seq)
            if self._stopped:
                status.failed += 1
                return
            if status.max_rate is not None:
                # The first message of each 1/max_rate slot of receive time: max_rate on average,
                # whatever the publisher's jitter (a "period since the last kept" rule would drift
                # below it).
                slot = int(stamp * status.max_rate // 1_000_000_000)
                if slot == status._slot:
                    status.decimated += 1
                    return
                status._slot = slot
            if not status._connecting:
                # The message came before the poll saw its publisher (maybe gone already): enter it
                # now.
                try:
                    publishers = [
                        p
                        for p in self._node.get_publishers_info_by_topic(status.name)
                        if p.topic_type == status.msgtype
                    ]
                    self._connect(status, publishers, stand_in=profile(kind, self._depth))
                except Exception as exc:
                    status.failed += 1
                    self._problem(status, f"cannot enter the topic into the bag: {exc}")
                    return
            if not self._submit(("message", status, stamp, data), len(data)):
                status.dropped += 1
                if status.dropped == 1 or status.dropped % 1000 == 0:
                    self._logger.error(
                        f"{status.name}: write queue full ({self._queued_bytes} bytes queued, "
                        f"queue_bytes {self._queue_bytes}): {status.dropped} message(s) dropped"
                    )

    def _count_gaps(self, status: TopicStatus, seq: int | None) -> None:
        """Count gaps in the publication sequence numbers of a topic with one publisher (lock
        held).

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
