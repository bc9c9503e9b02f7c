"""Record ROS 2 topics into a rosbag2 bag (MCAP or sqlite3).

There is no ``rosbag2`` in the PyPI-wheel environment (docs/architecture.md §5), so
the suite records its own bags. What :class:`BagRecorder` writes is what
``ros2 bag record`` writes, and what ``ros2 bag info``/``play`` and Foxglove
read:

* a bag directory with ``metadata.yaml`` in rosbag2 format version 9
  (:mod:`.metadata`) and one storage file, ``<name>.mcap`` (default,
  :mod:`.mcap_storage`, written through the ``mcap`` package's writer) or
  ``<name>.db3`` (:mod:`.sqlite3_storage`, rosbag2 Jazzy's schema, written
  with Python's ``sqlite3``);
* every message as the CDR bytes it arrived in (raw subscriptions: nothing is
  deserialized and re-serialized, so nothing can change on the way);
* per topic the message definition (``ros2msg``, from the rosbags type store
  for Jazzy: rosbags is used for the type store only, :mod:`.msgtypes`), its
  RIHS01 type hash (:func:`type_hash`: the hash the publishers announce, else
  the one rosidl generated into the installed type description), and the QoS
  profiles its publishers offered (:mod:`.qos`);
* as timestamp the receive time [ns] on the node's clock (as rosbag2 does);
* ``ros_distro: jazzy`` (:data:`ROS_DISTRO`, the distro of the type store), in
  ``metadata.yaml``, in the MCAP ``rosbag2`` metadata record and in sqlite3's
  ``schema`` table;
* MCAP chunks compressed (``compression``: zstd by default, at the ``mcap``
  writer's level 3, where ``ros2 bag record --storage-preset-profile
  zstd_fast`` uses 1; lz4 or none), with CRC-32s of every chunk, of the data
  section and of the summary.

The modules: :mod:`.profiles` (what a recording keeps: ``full``, ``control``,
``compact`` with the cloud decimated), :mod:`.graph` (following the graph,
subscriptions, receiving and counting), :mod:`.writer` (the writer thread),
:mod:`.store` (the bag on disk: commits, the reserve that closes it on a full
disk), :mod:`.mcap_storage`, :mod:`.sqlite3_storage`, :mod:`.metadata`,
:mod:`.reindex` (``--reindex``), :mod:`.recording` (:class:`BagRecorder`).

Nothing is lost silently. Per topic the recorder counts (:class:`TopicStatus`)
what reached it (``received``), what is in the bag (``count``), what it could
not keep (``dropped``: the write queue was full; ``failed``: the storage
refused it, or it came after the recording had stopped), what it left out on
purpose (``decimated``) and what the middleware never delivered to it
(``missed``: gaps in the publisher's publication sequence numbers, counted
while the topic has one publisher, since rclpy's message info does not name
the publisher). :meth:`BagRecorder.summary` lists them; the ``bag_recorder``
node reports them on ``/diagnostics``.

The package's ``os`` is the operating-system interface the bag's files are
written through (:func:`.mcap_storage.fs`): a test stands in a full disk by
replacing ``catheter_control.ros.recorder.os``.
"""

from __future__ import annotations

import os  # noqa: F401 (the storages' file system, see the module docstring)

from .graph import TopicStatus
from .mcap_storage import COMPRESSIONS
from .metadata import BAG_VERSION, ROS_DISTRO
from .msgtypes import parse_topic, type_hash
from .profiles import COMPACT_CLOUD_RATE, DEFAULT_PROFILE, PROFILES, RecordProfile
from .qos import offered_qos, subscription_qos, upfront_qos
from .recording import BagRecorder, drain
from .reindex import ReindexError, reindex
from .store import RESERVE_NAME, STORAGES

__all__ = [
    "BAG_VERSION",
    "COMPACT_CLOUD_RATE",
    "COMPRESSIONS",
    "DEFAULT_PROFILE",
    "PROFILES",
    "RESERVE_NAME",
    "ROS_DISTRO",
    "STORAGES",
    "BagRecorder",
    "RecordProfile",
    "ReindexError",
    "TopicStatus",
    "drain",
    "offered_qos",
    "parse_topic",
    "reindex",
    "subscription_qos",
    "type_hash",
    "upfront_qos",
]
