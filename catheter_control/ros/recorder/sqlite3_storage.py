"""sqlite3 storage: ``<name>.db3`` in rosbag2 Jazzy's schema, written with Python's ``sqlite3``.

The tables are those of rosbag2's ``sqlite3`` storage plugin (schema version
4, as rosbags wrote them for this recorder before): ``schema`` (version and
``ros_distro``), ``metadata`` (a copy of ``metadata.yaml``'s information,
metadata version 9), ``topics`` (name, type, ``cdr``, the offered QoS profiles
as YAML, the RIHS01 hash), ``message_definitions`` (per type its ``ros2msg``
definition and hash) and ``messages`` (topic id, receive time [ns], the CDR
bytes), indexed by timestamp; so ``ros2 bag info``/``play`` and rosbags'
reader read it. Writes go into one open transaction; :meth:`Sqlite3Storage.commit`
commits it and a failed commit (a full disk) is rolled back whole.
"""

from __future__ import annotations

import sqlite3
import textwrap
from pathlib import Path

from .metadata import BAG_VERSION, ROS_DISTRO, Connection
from .qos import dump_offered

__all__ = ["Sqlite3Storage"]

#: rosbag2 Jazzy's sqlite3 schema (version 4), the distro filled in (indented as rosbags wrote it).
SCHEMA = textwrap.indent(
    f"""
CREATE TABLE schema(
  schema_version INTEGER PRIMARY KEY,
  ros_distro TEXT NOT NULL
);
CREATE TABLE metadata(
  id INTEGER PRIMARY KEY,
  metadata_version INTEGER NOT NULL,
  metadata TEXT NOT NULL
);
CREATE TABLE topics(
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  type TEXT NOT NULL,
  serialization_format TEXT NOT NULL,
  offered_qos_profiles TEXT NOT NULL,
  type_description_hash TEXT NOT NULL
);
CREATE TABLE message_definitions(
  id INTEGER PRIMARY KEY,
  topic_type TEXT NOT NULL,
  encoding TEXT NOT NULL,
  encoded_message_definition TEXT NOT NULL,
  type_description_hash TEXT NOT NULL
);
CREATE TABLE messages(
  id INTEGER PRIMARY KEY,
  topic_id INTEGER NOT NULL,
  timestamp INTEGER NOT NULL,
  data BLOB NOT NULL
);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema(schema_version, ros_distro) VALUES (4, '{ROS_DISTRO}');
""",
    "    ",
)


class Sqlite3Storage:
    """A bag's ``<name>.db3``, used from the thread that opened it (its sqlite3 connection's)."""

    identifier = "sqlite3"

    def __init__(self, directory: Path) -> None:
        self.path = directory / f"{directory.name}.db3"
        self.conn = sqlite3.connect(f"file:{self.path}", uri=True)
        try:
            self.conn.executescript(SCHEMA)
        except sqlite3.Error:
            self.conn.close()
            raise
        self._types: set[str] = set()
        self._topics = 0

    def add_connection(self, connection: Connection) -> int:
        """Enter the type's definition (once per type) and the topic; returns the topic id."""
        if connection.msgtype not in self._types:
            self.conn.execute(
                "INSERT INTO message_definitions (topic_type, encoding, "
                "encoded_message_definition, type_description_hash) VALUES(?, ?, ?, ?)",
                (connection.msgtype, "ros2msg", connection.msgdef, connection.digest),
            )
            self._types.add(connection.msgtype)
        self._topics += 1
        self.conn.execute(
            "INSERT INTO topics VALUES(?, ?, ?, ?, ?, ?)",
            (
                self._topics,
                connection.topic,
                connection.msgtype,
                connection.serialization_format,
                dump_offered(connection.offered_qos_profiles),
                connection.digest,
            ),
        )
        return self._topics

    def chunk_full(self, size: int) -> bool:  # noqa: ARG002 (the storages' common interface)
        """Never: sqlite3 has no chunks."""
        return False

    def write(self, topic: int, stamp: int, data: bytes) -> None:
        """Insert one message into the open transaction."""
        self.conn.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)",
            (topic, stamp, data),
        )

    def commit(self) -> None:
        """Commit the open transaction (sqlite3.Error, e.g. ``database or disk is full``)."""
        self.conn.commit()

    def rollback(self) -> None:
        """Give up the open transaction."""
        try:
            self.conn.rollback()
        except sqlite3.Error:
            pass

    def close_bound(self) -> int:
        """Bytes [B] closing may write: none beyond the metadata row (counted by the caller)."""
        return 0

    def close(self, metadata: str) -> None:
        """Insert the copy of the metadata, commit, optimize, close."""
        self.conn.execute(
            "INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)",
            (BAG_VERSION, metadata),
        )
        self.conn.commit()
        self.conn.execute("PRAGMA optimize")
        self.conn.close()

    def abort(self) -> None:
        """Close without committing what is pending."""
        try:
            self.rollback()
        finally:
            self.conn.close()
