"""What a recording keeps: the record profiles (``bag_recorder``'s ``profile``).

``full``: every topic of the interface (the 30 Hz point cloud is most of the
bag); ``control``: every topic but the cloud and the marker array drawn from
the fit (both are views of what the other topics hold); ``compact`` (the
node's default): the ``control`` topics and the cloud decimated to
:data:`COMPACT_CLOUD_RATE` (1 Hz: the first cloud received in each whole
second of receive time). A decimated message is counted
(:attr:`~catheter_control.ros.recorder.TopicStatus.decimated`), never lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from catheter_control.ros.interface import SHAPE_MARKERS, TOPICS, VISION_POINTS, Topic

__all__ = ["COMPACT_CLOUD_RATE", "DEFAULT_PROFILE", "PROFILES", "RecordProfile"]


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
    "full": RecordProfile(
        "full", TOPICS, {}, "every topic of the interface, the 30 Hz point cloud included"
    ),
    "control": RecordProfile(
        "control",
        _CONTROL_TOPICS,
        {},
        "every topic but vision/points and shape/markers (commands, tendon "
        "states, configurations, tip, backbones, diagnostics)",
    ),
    "compact": RecordProfile(
        "compact",
        _CONTROL_TOPICS + (VISION_POINTS,),
        {VISION_POINTS.name: COMPACT_CLOUD_RATE},
        f"the control topics and vision/points decimated to " f"{COMPACT_CLOUD_RATE:g} Hz",
    ),
}

#: The node's default profile: the control topics whole and a 1 Hz cloud (the full cloud is most
#: of a bag).
DEFAULT_PROFILE = "compact"
