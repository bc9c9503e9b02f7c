"""QoS of a recording: what the recorder subscribes with, and the offered profiles it stores.

A subscription is of one of four kinds (:data:`SubscriptionKey`: reliable or
best effort, transient local or volatile), keep-last ``depth``. Before any
publisher is seen a topic of the interface is subscribed with what its
publishers offer (:func:`upfront_qos`); a topic given by name with what
matches every publisher seen (:func:`subscription_qos`, rosbag2's adaptive
rule); a publisher no subscription matches (:func:`matches`) gets one of its
own kind. The profiles the publishers offered are stored per topic as rosbag2
Jazzy stores them (:func:`offered_qos`, :func:`dump_offered`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import yaml
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

if TYPE_CHECKING:
    from rclpy.topic_endpoint_info import TopicEndpointInfo

    from catheter_control.ros.interface import Topic

__all__ = [
    "SubscriptionKey",
    "dump_offered",
    "key",
    "matches",
    "offered_qos",
    "profile",
    "subscription_qos",
    "upfront_qos",
]

#: A subscription's kind: (reliable, transient local).
SubscriptionKey = tuple[bool, bool]

#: The policy names rosbag2 Jazzy writes (``rosbag2_storage/qos.cpp``); any other is ``unknown``.
_POLICY_NAMES = {
    "history": {"system_default", "keep_last", "keep_all", "unknown"},
    "reliability": {"system_default", "reliable", "best_effort", "unknown", "best_available"},
    "durability": {"system_default", "transient_local", "volatile", "unknown", "best_available"},
    "liveliness": {
        "system_default",
        "automatic",
        "manual_by_node",
        "manual_by_topic",
        "unknown",
        "best_available",
    },
}


def _policy(kind: str, policy) -> str:
    name = str(getattr(policy, "name", policy)).lower()
    return name if name in _POLICY_NAMES[kind] else "unknown"


def _time(duration: Duration) -> dict[str, int]:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def offered_qos(qos: QoSProfile) -> dict:
    """An rclpy QoS profile (as a publisher offers it) as rosbag2 Jazzy stores it (metadata v9)."""
    return {
        "history": _policy("history", qos.history),
        "depth": int(qos.depth),
        "reliability": _policy("reliability", qos.reliability),
        "durability": _policy("durability", qos.durability),
        "deadline": _time(qos.deadline),
        "lifespan": _time(qos.lifespan),
        "liveliness": _policy("liveliness", qos.liveliness),
        "liveliness_lease_duration": _time(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def dump_offered(profiles: Sequence[dict]) -> str:
    """The ``offered_qos_profiles`` text of an MCAP channel or a sqlite3 ``topics`` row (YAML)."""
    return yaml.safe_dump(list(profiles), default_flow_style=False).strip()


def profile(kind: SubscriptionKey, depth: int) -> QoSProfile:
    """Keep-last ``depth`` (a burst waits in the reader queue, not overwritten) of ``kind``."""
    reliable, latched = kind
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def key(qos: QoSProfile) -> SubscriptionKey:
    """The kind of a QoS profile."""
    return (
        qos.reliability == ReliabilityPolicy.RELIABLE,
        qos.durability == DurabilityPolicy.TRANSIENT_LOCAL,
    )


def matches(kind: SubscriptionKey, offered: QoSProfile) -> bool:
    """Whether a subscription of ``kind`` matches a publisher offering ``offered`` (DDS rules)."""
    reliable, latched = kind
    offered_reliable, offered_latched = key(offered)
    return (offered_reliable or not reliable) and (offered_latched or not latched)


def subscription_qos(publishers: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """The subscription QoS that matches every publisher (rosbag2's adaptive rule).

    Reliable only if every publisher is reliable (a reliable reader does not
    match a best-effort writer); transient-local only if every publisher is
    (so latched samples are recorded too); keep-last ``depth``.
    """
    reliable = all(key(p.qos_profile)[0] for p in publishers)
    latched = all(key(p.qos_profile)[1] for p in publishers)
    return profile((reliable, latched), depth)


def upfront_qos(topic: Topic | None, depth: int) -> QoSProfile:
    """The QoS of the subscription created before any publisher is seen.

    For a topic of the interface, what its publishers offer: its reliability,
    and transient local only if it is latched (then the current value is
    recorded too); a transient-local reader would miss every volatile writer.
    For any other topic reliable and volatile, which every reliable publisher
    matches. Keep-last ``depth``.
    """
    if topic is None:
        return profile((True, False), depth)
    return profile(key(topic.qos), depth)
