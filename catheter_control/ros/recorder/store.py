"""The bag on disk: a storage file, ``metadata.yaml``, the reserve that closes it on a full disk.

:class:`BagStore` is used from one thread (the recorder's writer thread, or the
callbacks when unthreaded): write, commit, close. It counts what each
connection holds. A commit writes whole records or nothing (a failed MCAP
write is truncated away, a failed sqlite3 commit rolled back), and the bag
directory holds a reserve file (``.reserve``, at least ``reserve`` bytes,
grown as the index grows) so that the bag can always be closed: at the first
failed commit the reserve is released and the commit retried into the space
it held; then the bag must be closed (index, statistics, ``metadata.yaml``
giving exactly what the file holds).
"""

from __future__ import annotations

import collections
import errno
from pathlib import Path

from .mcap_storage import McapStorage, fs
from .metadata import NO_START, Connection, bag_information, serialized, write_metadata
from .sqlite3_storage import Sqlite3Storage

__all__ = ["RESERVE_NAME", "STORAGES", "BagStore", "StorageFailure"]

#: Storage identifiers accepted (those of ``ros2 bag record -s``).
STORAGES = {"mcap": McapStorage, "sqlite3": Sqlite3Storage}

#: Name of the reserve file in the bag directory (released to close the bag when the disk is full).
RESERVE_NAME = ".reserve"


class StorageFailure(Exception):
    """A commit failed for good, even into the released reserve.

    Attributes
    ----------
    staged : bool
        True: the messages since the last commit are still staged (MCAP: the
        writer holds their chunk): closing writes them if the disk takes them
        now, else closes the bag without them (:attr:`BagStore.left_out`);
        False: they are not in the bag (sqlite3: rolled back).
    """

    def __init__(self, message: str, staged: bool) -> None:
        super().__init__(message)
        self.staged = staged


class BagStore:
    """The bag directory ``path`` (created here) with one storage file; see the module docstring.

    ``counts`` gives per connection id the messages written (committed, or
    pending until the next commit); ``pending`` those since the last commit.
    ``left_out`` says whether closing left out the pending messages of an MCAP
    commit that failed for good (they are then out of the counts).
    """

    def __init__(
        self, path: Path, storage: str, compression: str, chunk_size: int, reserve: int
    ) -> None:
        self.path = path
        self.chunk_size = chunk_size
        self.min_reserve = reserve
        path.mkdir(mode=0o755, parents=True)  # FileExistsError: never into an existing directory
        if storage == "mcap":
            self.storage = McapStorage(path, compression, chunk_size)
        else:
            self.storage = Sqlite3Storage(path)
        self.connections: list[Connection] = []
        self.counts: dict[int, int] = {}
        self.pending: collections.Counter[int] = collections.Counter()
        self._times = [NO_START, 0]  # receive times [ns] of the first and last message committed
        self._pending_times = [NO_START, 0]
        self.reserve_path = path / RESERVE_NAME
        self.reserve_size = 0
        self.closed = False
        self.left_out = False  # whether closing left out the messages since the last commit
        try:
            self.ensure_reserve()
        except OSError:
            self.storage.abort()
            raise

    # ------------------------------------------------------------ the reserve
    def _needed_reserve(self) -> int:
        """Bytes the bag needs to close: one chunk, the summary, metadata.yaml (and its copy)."""
        need = self.chunk_size  # the chunk whose commit failed, written again into the reserve
        need += self.storage.close_bound()
        need += 2048 + 1024 * len(self.connections)  # metadata.yaml, its copy in the storage file
        return max(need, self.min_reserve)

    def ensure_reserve(self) -> None:
        """Grow the reserve file to what closing needs (OSError: the disk cannot hold it)."""
        need = self._needed_reserve()
        if need <= self.reserve_size:
            return
        need = max(need, int(self.reserve_size * 1.5))  # grow geometrically: few allocations
        os = fs()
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
        """Delete the reserve file (its space is for closing the bag)."""
        self.reserve_path.unlink(missing_ok=True)
        self.reserve_size = 0

    # ------------------------------------------------------------ writing
    def add_connection(self, connection: Connection) -> Connection:
        """Enter a topic into the storage file; returns it with its id."""
        connection.id = self.storage.add_connection(connection)
        self.connections.append(connection)
        self.counts[connection.id] = 0
        return connection

    def chunk_full(self, size: int) -> bool:
        """Whether a message of ``size`` bytes would take the open MCAP chunk past its size."""
        return self.storage.chunk_full(size)

    def write(self, connection: Connection, stamp: int, data: bytes) -> None:
        """Write one message (kept in memory or the open transaction until :meth:`commit`)."""
        self.storage.write(connection.id, stamp, data)
        self.counts[connection.id] += 1
        self.pending[connection.id] += 1
        times = self._pending_times
        times[0], times[1] = min(times[0], stamp), max(times[1], stamp)

    def commit(self) -> None:
        """Make what is written durable (MCAP: close and write the chunk; sqlite3: commit).

        Raises
        ------
        StorageFailure
            The write failed even into the released reserve (see its ``staged``).
        OSError
            The first failure, after which the reserve has been released and the
            commit retried successfully (or the reserve could not grow): the bag
            must now be closed.
        """
        first_error: OSError | None = None
        if isinstance(self.storage, McapStorage):
            try:
                self.storage.commit()
            except OSError as exc:
                first_error = exc
                self.release_reserve()
                try:
                    self.storage.commit()
                except OSError:  # the chunk stays staged: closing writes it, or leaves it out
                    raise StorageFailure(str(exc), staged=True) from exc
        else:
            try:
                self.storage.commit()
            except Exception as exc:  # sqlite3.OperationalError: database or disk is full
                self.release_reserve()
                self.storage.rollback()
                self.forget_pending()
                raise StorageFailure(str(exc), staged=False) from exc
        self._settle()
        if first_error is not None:
            raise first_error
        try:
            self.ensure_reserve()
        except OSError:  # the disk cannot hold what closing needs: stop while it can be closed
            self.release_reserve()
            raise

    def _settle(self) -> None:
        """What was pending is committed."""
        start, end = self._pending_times
        self._times = [min(self._times[0], start), max(self._times[1], end)]
        self._pending_times = [NO_START, 0]
        self.pending.clear()

    def abandon(self, exc: BaseException) -> StorageFailure:
        """After a write the storage refused: give up what it cannot hold; returns the failure."""
        if isinstance(self.storage, Sqlite3Storage):
            self.release_reserve()
            self.storage.rollback()
            self.forget_pending()
            return StorageFailure(str(exc), staged=False)
        return StorageFailure(str(exc), staged=True)  # the MCAP writer keeps what it was given

    def forget_pending(self) -> None:
        """Take the messages since the last commit out of the counts (they are not in the bag)."""
        for cid, n in self.pending.items():
            self.counts[cid] -= n
        self.pending.clear()
        self._pending_times = [NO_START, 0]

    # ------------------------------------------------------------ closing
    def information(self) -> dict:
        """``metadata.yaml``'s information of what the storage file holds (committed, pending)."""
        start = min(self._times[0], self._pending_times[0])
        end = max(self._times[1], self._pending_times[1])
        return bag_information(
            self.storage.identifier,
            self.storage.path.name,
            [(c, self.counts[c.id]) for c in self.connections],
            start,
            end,
        )

    def _close_committed(self) -> None:
        """Close an MCAP whose last chunk the disk refused with what the file holds."""
        self.forget_pending()
        self.left_out = True
        info = self.information()
        self.storage.close_committed(serialized(info))
        write_metadata(self.path, info)

    def close(self) -> None:
        """Commit, then write index, statistics and ``metadata.yaml``; the reserve released first.

        On failure the storage file is left as a killed recorder leaves it (readable up to the
        last commit; ``--reindex`` rebuilds an MCAP's summary) and the exception re-raised.
        """
        if self.closed:
            return
        try:
            try:
                self.commit()
            except OSError:
                pass  # committed into the released reserve: the bag closes below
            except StorageFailure as exc:
                if not exc.staged:
                    raise
                self._close_committed()  # the refused chunk left out, as sqlite3 rolls back
                return
            self.release_reserve()
            info = self.information()
            self.storage.close(serialized(info))
            self._settle()
            write_metadata(self.path, info)
        except BaseException:
            self.storage.abort()
            raise
        finally:
            self.closed = True
            self.release_reserve()
