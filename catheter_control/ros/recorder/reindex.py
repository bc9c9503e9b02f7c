"""``--reindex``: rebuild a bag whose recorder was killed (the MCAP's summary and
``metadata.yaml``).

A recorder killed outright (``kill -9``, power loss) leaves an MCAP file
without summary and footer (the usual readers refuse it: ``mcap``'s indexed
reader, rosbags) and no ``metadata.yaml``. :func:`reindex` reads the file with
the ``mcap`` package's stream reader, chunk CRCs validated, and copies every
complete record up to a truncated end or a chunk whose CRC does not match
into a new file written with ``mcap``'s writer as the recorder writes one
(:mod:`.mcap_storage`: zstd chunks, chunk, data and summary CRCs, the
``rosbag2`` metadata record); ``metadata.yaml`` is written by
:func:`~.metadata.bag_information`, as the recorder's.
"""

from __future__ import annotations

import collections
import struct
from pathlib import Path
from typing import TYPE_CHECKING

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapFileWriter

from .metadata import ROS_DISTRO, Connection, bag_information, serialized, write_metadata
from .msgtypes import RIHS01, jazzy_typestore, schema_hash
from .store import RESERVE_NAME

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["ReindexError", "reindex"]

_MAGIC = b"\x89MCAP0\r\n"


class ReindexError(ValueError):
    """A directory that :func:`reindex` cannot make a bag of (the message says why)."""


def reindex(directory: str | Path, *, typestore: Typestore | None = None) -> dict[str, int]:
    """Rebuild a bag whose recorder was killed: the MCAP's summary and ``metadata.yaml``.

    The messages are copied, with their log times, schemas, channels and the
    channels' metadata (offered QoS profiles, ``topic_type_hash``, added where an
    older bag lacks it), into a new MCAP file (a chunk cut short by the kill is
    lost with its messages; the recorder commits whole chunks every
    ``flush_period``). It replaces the old one; then ``metadata.yaml`` is written
    from what the new file holds. A bag that is whole already is rewritten the
    same way (its metadata is rebuilt from its content). A leftover reserve file
    (``.reserve``) is removed.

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
    path = Path(directory).expanduser().absolute()
    source = _source(path)
    store = typestore if typestore is not None else jazzy_typestore()
    tmp = source.with_name(source.name + ".reindex")
    with source.open("rb") as f, tmp.open("wb") as out:
        copy = _Copy(out, store)
        complete, reason = copy.records_of(f)
        if not copy.channels:
            out.close()
            tmp.unlink()
            why = "" if complete else f" before it ends ({reason})"
            raise ReindexError(
                f"reindex {str(source)!r}: no complete channel record in the file{why}; "
                "nothing to rebuild"
            )
        info = copy.finish(source.name)
    tmp.replace(source)
    write_metadata(path, info)
    (path / RESERVE_NAME).unlink(missing_ok=True)
    return {channel.topic: copy.counts[cid] for cid, channel in copy.channels.items()}


def _source(path: Path) -> Path:
    """The one MCAP file of the bag directory ``path`` (ReindexError if there is none or not
    MCAP)."""
    if not path.is_dir():
        raise ReindexError(f"reindex {str(path)!r}: not a directory (expected a bag directory)")
    files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        found = (
            "no .mcap file"
            if not files
            else f"{len(files)} .mcap files ({', '.join(f.name for f in files)})"
        )
        raise ReindexError(
            f"reindex {str(path)!r}: {found}; expected one (only MCAP bags can be reindexed)"
        )
    with files[0].open("rb") as f:
        magic = f.read(8)
    if magic != _MAGIC:
        raise ReindexError(
            f"reindex {str(files[0])!r}: not an MCAP file (it starts with {magic!r})"
        )
    return files[0]


class _Copy:
    """The records of an MCAP file copied into ``out`` through ``mcap``'s writer, counted."""

    def __init__(self, out, store: Typestore) -> None:
        self.store = store
        self.writer = McapFileWriter(
            out, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True
        )
        self.writer.start(
            profile="ros2", library=f"catheter_control reindex (mcap-python {_version('mcap')})"
        )
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: collections.Counter[int] = collections.Counter()
        self.start, self.end = 2**63 - 1, 0
        self._schema_ids: dict[int, int] = {}
        self._channel_ids: dict[int, int] = {}

    def records_of(self, f) -> tuple[bool, str]:
        """Copy every record up to the end or the first broken one; (whole file, why not)."""
        try:
            for record in StreamReader(f, skip_magic=False, validate_crcs=True).records:
                if isinstance(record, Schema) and record.id not in self.schemas:
                    self.schemas[record.id] = record
                    self._schema_ids[record.id] = self.writer.register_schema(
                        record.name, record.encoding, record.data
                    )
                elif (
                    isinstance(record, Channel)
                    and record.id not in self.channels
                    and record.schema_id in self._schema_ids
                ):
                    self._channel(record)
                elif isinstance(record, Message) and record.channel_id in self._channel_ids:
                    self.writer.add_message(
                        self._channel_ids[record.channel_id],
                        record.log_time,
                        record.data,
                        record.publish_time,
                        record.sequence,
                    )
                    self.counts[record.channel_id] += 1
                    self.start, self.end = (
                        min(self.start, record.log_time),
                        max(self.end, record.log_time),
                    )
        except (
            McapError,
            EOFError,
            ValueError,
            struct.error,
        ) as exc:  # CRCValidationError: a ValueError
            return (
                False,
                f"{type(exc).__name__}: {exc}",
            )  # the end a killed writer left: all before it kept
        return True, ""

    def _channel(self, record: Channel) -> None:
        self.channels[record.id] = record
        metadata = dict(record.metadata)
        if not RIHS01.match(metadata.get("topic_type_hash", "")):  # a bag of an older recorder
            metadata["topic_type_hash"] = self._hash(self.schemas[record.schema_id])
        self._channel_ids[record.id] = self.writer.register_channel(
            record.topic, record.message_encoding, self._schema_ids[record.schema_id], metadata
        )

    def _hash(self, schema: Schema) -> str:
        return schema_hash(self.store, schema.name, schema.encoding, schema.data)

    def finish(self, file_name: str) -> dict:
        """The ``rosbag2`` metadata record, summary and footer; returns ``metadata.yaml``'s
        information."""
        topics = []
        for cid, channel in self.channels.items():
            schema = self.schemas[channel.schema_id]
            try:
                offered = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
            except yaml.YAMLError:
                offered = []
            digest = channel.metadata.get("topic_type_hash", "")
            topics.append(
                (
                    Connection(
                        channel.topic,
                        schema.name,
                        "",
                        digest if RIHS01.match(digest) else self._hash(schema),
                        offered,
                        channel.message_encoding,
                    ),
                    self.counts[cid],
                )
            )
        start, end = (self.start, self.end) if any(self.counts.values()) else (0, 0)
        info = bag_information("mcap", file_name, topics, start, end, {"reindexed": "true"})
        # rosbag2's own copy of the metadata, as the recorder writes it.
        self.writer.add_metadata(
            "rosbag2", {"ROS_DISTRO": ROS_DISTRO, "serialized_metadata": serialized(info)}
        )
        self.writer.finish()
        return info


def _version(package: str) -> str:
    from importlib.metadata import version

    return version(package)
