"""MCAP storage, written through the ``mcap`` package's public :class:`mcap.writer.Writer`.

What the file holds is what rosbag2 Jazzy's MCAP storage writes: profile
``ros2``; per message type a schema (``ros2msg`` definition); per topic a
channel (``cdr``) whose metadata holds ``offered_qos_profiles`` and
``topic_type_hash`` (so a tool that rebuilds ``metadata.yaml`` from the MCAP
alone gets the hashes); messages with log and publish time the receive time
[ns]; chunks compressed (``compression``: zstd by default, at level 3, the
writer's; lz4 or none) with message indexes; at the end the ``rosbag2``
metadata record with ``ROS_DISTRO`` and ``serialized_metadata``
(``metadata.yaml``'s text); the summary (schemas, channels, statistics, chunk and metadata indexes,
summary offsets) and the footer. CRC-32s are written of every chunk's uncompressed
records, of the data section (``DataEnd``) and of the summary (``Footer``), so
a reader that validates them refuses a flipped bit instead of returning a
wrong value. (rosbag2 writes the summary CRC, and the chunk CRCs unless told
``noChunkCRC``, which its defaults and ``zstd_fast`` set; the data CRC only
with ``enableDataCRC``. The recorder writes all three: they cost a CRC-32 pass
per chunk, see ``benchmarks/recorder.py``.)

The writer writes into a :class:`StagedFile`: a chunk is closed only by
:meth:`McapStorage.commit` (every ``flush_period``, and before a message that
would take it past ``chunk_size``), and a commit writes whole records or
nothing, so the file always ends at a record boundary (a killed recorder
leaves a file readable up to its last commit; ``--reindex`` rebuilds its
summary). The writer cannot take back a chunk it has written: if the disk
refuses one for good, :meth:`McapStorage.close_committed` closes the bag
without it (a new writer is given the file's records again, regenerates the
same bytes, checked against the file, then writes the summary after them).
"""

from __future__ import annotations

import sys
from pathlib import Path

from mcap.writer import CompressionType, Writer

from .metadata import ROS_DISTRO, Connection
from .qos import dump_offered

__all__ = ["COMPRESSIONS", "McapStorage", "StagedFile"]

#: MCAP chunk compressions (the MCAP specification's names); ``none`` writes chunks as they are.
COMPRESSIONS = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}

#: The writer never closes a chunk on its own: the storage does, at a commit or at ``chunk_size``.
_NEVER = 2**62

#: Bytes of an MCAP record around its fields: opcode and length.
_RECORD = 1 + 8


def fs():
    """The ``os`` module the bag's files are written with: the recorder package's ``os``.

    Looked up at call time, so a test can stand in a file system that refuses writes
    (a full disk) by replacing ``catheter_control.ros.recorder.os``.
    """
    return sys.modules[__package__].os


class StagedFile:
    """The MCAP file as the writer sees it: writes are staged in memory and committed whole.

    :meth:`commit` writes everything staged since the last commit; if the
    operating system refuses part of it (ENOSPC, EIO) the file is truncated
    back to the last commit, so it always ends at a record boundary, and what
    was staged is kept for another try.
    """

    def __init__(self, path: Path) -> None:
        os = fs()
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)  # never overwrite
        self._base = 0
        self._staged: list[bytes] = []
        self._size = 0

    def write(self, data) -> int:
        self._staged.append(bytes(data))
        self._size += len(data)
        return len(data)

    def tell(self) -> int:
        return self._base + self._size

    def flush(self) -> None:
        """Nothing: the writer's flush stages; :meth:`commit` writes."""

    @property
    def staged(self) -> int:
        """Bytes staged, not yet committed."""
        return self._size

    @property
    def committed(self) -> int:
        """Bytes the file holds."""
        return self._base

    def commit(self) -> None:
        """Write what is staged; on failure truncate to the last commit, keep it staged, raise."""
        if not self._size:
            return
        os = fs()
        view = memoryview(b"".join(self._staged))
        self._staged = [bytes(view)]
        done = 0
        try:
            while done < len(view):
                done += os.write(self._fd, view[done:])  # may write part of it (ENOSPC raises)
        except OSError:
            os.ftruncate(self._fd, self._base)
            os.lseek(self._fd, self._base, os.SEEK_SET)
            raise
        self._base += done
        self._staged, self._size = [], 0

    def discard(self) -> None:
        """Forget what is staged (the file keeps what it holds)."""
        self._staged, self._size = [], 0

    def close(self) -> None:
        """Close the file (what is staged and not committed is not written)."""
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            fs().close(fd)


class McapStorage:
    """A bag's ``<name>.mcap``, written by :class:`mcap.writer.Writer` into a :class:`StagedFile`.

    Parameters
    ----------
    directory : pathlib.Path
        The bag directory (exists).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed bytes [B] at which the open chunk is closed before the next message.
    """

    identifier = "mcap"

    def __init__(self, directory: Path, compression: str, chunk_size: int) -> None:
        self.path = directory / f"{directory.name}.mcap"
        self.file = StagedFile(self.path)
        self.chunk_size = chunk_size
        self.writer = Writer(
            self.file,
            chunk_size=_NEVER,
            compression=COMPRESSIONS[compression],
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._library = f"catheter_control bag_recorder ({_mcap_version()})"
        self.writer.start(profile="ros2", library=self._library)
        self._schemas: dict[str, int] = {}
        self._open = 0  # uncompressed bytes [B] in the open chunk (counted here)
        self._messages = 0  # in the open chunk
        self._chunks = 0  # closed
        self._summary = 0  # bytes [B] the schemas and channels take in the summary
        self._channels = 0
        self._connections: list[Connection] = []
        self._compression = compression
        try:
            self.file.commit()
        except OSError:
            self.abort()
            raise

    def add_connection(self, connection: Connection) -> int:
        """Enter a schema (once per type) and the topic's channel; returns the channel id."""
        schema = self._schemas.get(connection.msgtype)
        if schema is None:
            data = connection.msgdef.encode("utf8")
            schema = self._schemas[connection.msgtype] = self.writer.register_schema(
                connection.msgtype, "ros2msg", data
            )
            size = _RECORD + 2 + 4 + len(connection.msgtype) + 4 + 7 + 4 + len(data)
            self._open += size
            self._summary += size
        metadata = {
            "offered_qos_profiles": dump_offered(connection.offered_qos_profiles),
            "topic_type_hash": connection.digest,
        }
        channel = self.writer.register_channel(
            connection.topic, connection.serialization_format, schema, metadata
        )
        size = (
            _RECORD
            + 2
            + 2
            + 4
            + len(connection.topic)
            + 4
            + 3
            + 4
            + sum(8 + len(k) + len(v) for k, v in metadata.items())
        )
        self._open += size
        self._summary += size
        self._channels += 1
        self._connections.append(connection)
        return channel

    def chunk_full(self, size: int) -> bool:
        """Whether a message of ``size`` bytes would take the open chunk past ``chunk_size``."""
        return self._messages > 0 and self._open + size > self.chunk_size

    def write(self, channel: int, stamp: int, data: bytes) -> None:
        """Add one message to the open chunk (in memory)."""
        self.writer.add_message(channel, stamp, data, stamp, 0)
        self._open += _RECORD + 2 + 4 + 8 + 8 + len(data)
        self._messages += 1

    def commit(self) -> None:
        """Close the open chunk (if it holds a message) and write what is staged (OSError)."""
        if self._messages:
            self.writer.flush()  # the chunk, its message indexes: staged
            self._chunks += 1
            self._open = self._messages = 0
        self.file.commit()

    def close_bound(self) -> int:
        """Bytes [B] closing may write beyond one chunk: the summary, the metadata frame."""
        indexes = self._chunks * (96 + 10 * self._channels)
        return self._summary + indexes + 64 * self._channels + 512

    def close(self, metadata: str) -> None:
        """Write the last chunk, the ``rosbag2`` metadata record, ``DataEnd``, summary and footer.

        The metadata record holds ``ROS_DISTRO`` (what rosbag2 Jazzy writes and
        ``ros2 bag info`` reads) and ``serialized_metadata`` (``metadata.yaml``'s
        text, as rosbags' writer kept it). On OSError the file ends at the last commit.
        """
        if self._messages:
            self.writer.flush()
            self._open = self._messages = 0
        self.writer.add_metadata(
            "rosbag2", {"ROS_DISTRO": ROS_DISTRO, "serialized_metadata": metadata}
        )
        self.writer.finish()
        self.file.commit()
        self.file.close()

    def close_committed(self, metadata: str) -> None:
        """Close the bag with what the file holds, leaving out what is staged (a refused chunk).

        The ``mcap`` writer cannot forget a chunk it has written, so a new one is
        given the file's records again, chunk by chunk (:class:`_Rewrite`): it
        regenerates the same bytes (checked against the file, ValueError if not)
        and so the same indexes and CRCs, and then writes the ``rosbag2`` record,
        ``DataEnd``, summary and footer after them.
        """
        self.file.discard()
        rewrite = _Rewrite(self.file, self.path)
        self.writer = Writer(
            rewrite,
            chunk_size=_NEVER,
            compression=COMPRESSIONS[self._compression],
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self.writer.start(profile="ros2", library=self._library)
        channels = rewrite.replay(self.writer)
        schemas = {c.msgtype for c in self._connections[:channels]}
        for connection in self._connections[channels:]:  # entered in the chunk left out
            if connection.msgtype not in schemas:
                self._schemas[connection.msgtype] = self.writer.register_schema(
                    connection.msgtype, "ros2msg", connection.msgdef.encode("utf8")
                )
                schemas.add(connection.msgtype)
            metadata = {
                "offered_qos_profiles": dump_offered(connection.offered_qos_profiles),
                "topic_type_hash": connection.digest,
            }
            self.writer.register_channel(
                connection.topic,
                connection.serialization_format,
                self._schemas[connection.msgtype],
                metadata,
            )
        self._messages = 0
        self.close(metadata)

    def abort(self) -> None:
        """Close the file as it is (up to the last commit): no summary, no footer."""
        self.file.discard()
        self.file.close()


class _Rewrite:
    """The stream of a writer that regenerates the file's committed bytes, then appends to it.

    Bytes up to the end of the last commit are compared with the file (ValueError on the
    first difference) and not written again; what comes after goes to the :class:`StagedFile`.
    """

    def __init__(self, file: StagedFile, path: Path) -> None:
        self._file = file
        self._path = path
        self._end = file.committed
        self._pos = 0
        self._source = path.open("rb")

    def write(self, data) -> int:
        data = bytes(data)
        held = max(0, min(len(data), self._end - self._pos))
        if held and self._source.read(held) != data[:held]:
            raise ValueError(
                f"{self._path.name}: the rewritten records differ from the file's "
                f"at {self._pos}"
            )
        self._pos += held
        if held < len(data):
            self._file.write(data[held:])
            self._pos += len(data) - held
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        """Nothing (see :meth:`StagedFile.flush`)."""

    def replay(self, writer: Writer) -> int:
        """Give ``writer`` the file's chunks' records, chunk by chunk; returns the channels."""
        import io

        from mcap.records import Channel, Chunk, Message, Schema
        from mcap.stream_reader import StreamReader

        channels = 0
        with self._path.open("rb") as f:
            for record in _until_the_end(StreamReader(f, emit_chunks=True)):
                if not isinstance(record, Chunk):
                    continue  # the header (written by start), message indexes (written by flush)
                chunk = StreamReader(io.BytesIO(_decompressed(record)), skip_magic=True)
                for inner in _until_the_end(chunk):
                    if isinstance(inner, Schema):
                        writer.register_schema(inner.name, inner.encoding, inner.data)
                    elif isinstance(inner, Channel):
                        writer.register_channel(
                            inner.topic,
                            inner.message_encoding,
                            inner.schema_id,
                            dict(inner.metadata),
                        )
                        channels += 1
                    elif isinstance(inner, Message):
                        writer.add_message(
                            inner.channel_id,
                            inner.log_time,
                            inner.data,
                            inner.publish_time,
                            inner.sequence,
                        )
                writer.flush()
        self._source.close()
        if self._pos != self._end:
            raise ValueError(
                f"{self._path.name}: the rewritten records end at {self._pos}, "
                f"the file at {self._end}"
            )
        return channels


def _until_the_end(reader):
    """The records of a stream reader to the end of its input (a file without footer, a chunk)."""
    from mcap.exceptions import EndOfFile

    records = reader.records
    while True:
        try:
            yield next(records)
        except (StopIteration, EndOfFile):
            return


def _decompressed(chunk) -> bytes:
    """A chunk's records."""
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    return bytes(chunk.data)


def _mcap_version() -> str:
    from importlib.metadata import version

    return f"mcap-python {version('mcap')}"
