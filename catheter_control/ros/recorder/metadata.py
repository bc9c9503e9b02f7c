"""``metadata.yaml``: the bag's description in rosbag2 format version 9 (Jazzy's).

One function builds it (:func:`bag_information`) for the recorder and for
``--reindex``; :func:`serialized` gives the text rosbag2 keeps a copy of inside
the storage file (the MCAP ``rosbag2`` metadata record's
``serialized_metadata``, sqlite3's ``metadata`` table) and
:func:`write_metadata` writes ``metadata.yaml`` atomically (a temporary file
renamed over it), keys sorted as rosbags wrote them. ``ros2 bag info``, rosbags'
``AnyReader`` and Foxglove open a bag through it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import yaml

__all__ = [
    "BAG_VERSION",
    "ROS_DISTRO",
    "Connection",
    "bag_information",
    "serialized",
    "write_metadata",
]

#: rosbag2 metadata version written (Jazzy's).
BAG_VERSION = 9

#: The distro written into the bag: that of the type store the definitions and hashes come from.
ROS_DISTRO = "jazzy"

#: rosbags' start time of a bag without messages (its writer's initial minimum), kept as it was.
NO_START = 2**63 - 1


@dataclass
class Connection:
    """One topic of the bag: an MCAP channel (and schema), a sqlite3 ``topics`` row.

    Attributes
    ----------
    topic : str
        Fully qualified topic name.
    msgtype : str
        ``pkg/msg/Type``.
    msgdef : str
        Its ``ros2msg`` definition (dependencies included).
    digest : str
        Its RIHS01 type hash.
    offered_qos_profiles : list of dict
        The profiles its publishers offered (:func:`~catheter_control.ros.recorder.offered_qos`).
    serialization_format : str
        ``cdr``.
    id : int
        Channel / topic id in the storage file (1, 2, ...); 0 until entered.
    """

    topic: str
    msgtype: str
    msgdef: str
    digest: str
    offered_qos_profiles: list[dict] = field(default_factory=list)
    serialization_format: str = "cdr"
    id: int = 0


def bag_information(
    storage: str,
    file_name: str,
    topics: Sequence[tuple[Connection, int]],
    start: int,
    end: int,
    custom_data: Mapping[str, str] | None = None,
) -> dict:
    """``rosbag2_bagfile_information`` of a bag of one storage file.

    Parameters
    ----------
    storage : {'mcap', 'sqlite3'}
        ``storage_identifier``.
    file_name : str
        The storage file's name (relative to the bag directory).
    topics : sequence of (Connection, int)
        Each topic with its message count.
    start, end : int
        Receive time [ns] of the first and last message (``start`` > ``end``: no messages).
    custom_data : mapping, optional
        ``custom_data`` (None is written as ``null``).
    """
    duration = max(0, end - start)
    total = sum(n for _, n in topics)
    return {
        "version": BAG_VERSION,
        "storage_identifier": storage,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": c.topic,
                    "type": c.msgtype,
                    "serialization_format": c.serialization_format,
                    "offered_qos_profiles": list(c.offered_qos_profiles),
                    "type_description_hash": c.digest,
                },
                "message_count": n,
            }
            for c, n in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": file_name,
                "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration},
                "message_count": total,
            }
        ],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def serialized(info: dict) -> str:
    """The copy of the information kept inside the storage file (YAML of the inner mapping)."""
    return yaml.safe_dump(info, default_flow_style=False).strip()


def write_metadata(directory: Path, info: dict) -> Path:
    """Write ``directory/metadata.yaml`` atomically; returns its path."""
    path = Path(directory) / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(
        yaml.safe_dump({"rosbag2_bagfile_information": info}, default_flow_style=False),
        encoding="utf8",
    )
    tmp.replace(path)
    return path
