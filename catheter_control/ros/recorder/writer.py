"""Writing: the executor's callbacks queue, one writer thread owns the storage.

The callbacks only stamp, count and queue the serialized message (a bounded
queue, ``queue_bytes``); one writer thread owns the :class:`~.store.BagStore`:
it writes, closes and compresses MCAP chunks (the compressors and the file
writes release the GIL) and commits every ``flush_period``, so a process
killed outright loses at most the last ``flush_period`` of messages and its
MCAP is readable up to the last commit (:func:`~.reindex.reindex` rebuilds
the summary and ``metadata.yaml`` of such a bag). ``threaded=False`` writes in
the callback instead (the way of the first recorder; a commit per message with
``flush_period`` 0).

A full disk: at the first failed commit the store releases its reserve and
writes the failed chunk into it; the bag is closed whole (index, statistics,
``metadata.yaml`` giving exactly what the file holds) and the recording stops:
the failure is reported (``failure``, ``on_change``) and what is received
afterwards counted as ``failed``.
"""

from __future__ import annotations

import threading
import time

from .store import BagStore, StorageFailure

__all__ = ["WriterThread"]

#: A queued write: ("connect", status, Connection) or ("message", status, stamp, data).
_Op = tuple


class WriterThread:
    """:class:`~catheter_control.ros.recorder.BagRecorder`'s writing (a mixin): queue, thread,
    commits."""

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
        """The writer thread: open the bag, then write what is queued and commit every
        flush_period."""
        try:
            self._store = BagStore(*store_args)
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
            # The storage is this thread's alone: written without the lock, so callbacks never wait
            # on disk.
            for op in batch:
                self._do(op)
            if closing:
                # here: a sqlite3 connection works only in the thread that opened it
                self._finish()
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
                status._connection = self._store.add_connection(op[2])
            else:
                _, _, stamp, data = op
                if status._connection is None:  # its connection could not be entered
                    with self._lock:
                        status.failed += 1
                    return
                if self._store.chunk_full(len(data)):
                    self._commit()  # whole chunks of at most chunk_size
                    if self._stopped:
                        with self._lock:
                            status.failed += 1
                        return
                if self._write_hook is not None:
                    self._write_hook()
                try:
                    self._store.write(status._connection, stamp, data)
                except Exception as exc:  # e.g. sqlite3: database or disk is full
                    self._storage_failed(self._store.abandon(exc), lost_now=op)
                    return
                with self._lock:
                    status.count += 1
                    status._pending += 1
                    if status.first_ns is None:
                        status.first_ns = stamp
                    status.last_ns = stamp
        except StorageFailure as exc:
            self._storage_failed(exc, lost_now=op if op[0] == "message" else None)
        except OSError as exc:  # committed into the reserve: close the bag now
            self._storage_failed(exc, committed=True, lost_now=op if op[0] == "message" else None)
        except Exception as exc:  # a connection the storage refuses: that topic only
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
        except StorageFailure as exc:
            self._storage_failed(exc)
            return
        except OSError as exc:
            self._storage_failed(exc, committed=True)
            return
        with self._lock:
            for status in self._topics.values():
                status._pending = 0

    def _storage_failed(
        self, exc: BaseException, committed: bool = False, lost_now: _Op | None = None
    ) -> None:
        """Stop at the first failed write: close the bag, count what is not in it, tell.

        ``committed``: the messages since the last commit are in the file (written into the
        released reserve). A :class:`~.store.StorageFailure` says whether they are still
        staged (then they are in the bag if closing it succeeds) or gone.
        """
        staged = isinstance(exc, StorageFailure) and exc.staged
        with self._lock:
            if lost_now is not None:
                lost_now[1].failed += 1
            self._stopped = True
        if not committed and not staged:
            self._settle_pending(
                lost=True
            )  # the messages of the failed commit are not in the file
        reason = (
            exc.__cause__ if isinstance(exc, StorageFailure) and exc.__cause__ is not None else exc
        )
        try:
            self._store.close()
            closed = "closed whole"
        except Exception as close_exc:
            closed = (
                f"NOT closed ({close_exc}); rebuild it with bag_recorder --reindex {self._path}"
            )
        # A staged chunk is in the bag if closing wrote it, else the file ends at the last commit.
        self._settle_pending(lost=staged and (closed != "closed whole" or self._store.left_out))
        self._failure = (
            f"recording stopped: writing {self.storage_file.name} failed ({reason}); the bag is "
            f"{closed} with {self.total} messages"
        )
        self._logger.error(self._failure)
        if self._on_change is not None:
            self._on_change()

    def _settle_pending(self, lost: bool) -> None:
        """The messages written since the last commit are in the bag, or (``lost``) counted
        failed."""
        with self._lock:
            for status in self._topics.values():
                if lost:
                    status.count -= status._pending
                    status.failed += status._pending
                status._pending = 0

    def flush(self) -> None:
        """Commit everything written so far (inline mode; the writer thread commits on its own)."""
        with self._lock:
            if self._closed or self._threaded:
                if self._threaded and not self._closed:
                    self._last_commit = 0.0  # ask the thread for a commit now
                    self._wake.notify()
                return
            self._commit()

    def _finish(self) -> None:
        """Commit and close the store (in the thread that owns it); keeps a failure for
        :meth:`close`."""
        if not self._stopped:
            self._commit()
        if not self._stopped and self._store is not None:
            try:
                self._store.close()
            except Exception as exc:
                self._logger.error(
                    f"closing {self._path} failed: {exc}; rebuild it with "
                    f"bag_recorder --reindex {self._path}"
                )
                self._close_error = exc
        self._stopped = True
