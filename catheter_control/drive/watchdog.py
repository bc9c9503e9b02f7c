"""The drive loop's watchdog and its tick statistics (pure Python: no rclpy).

:class:`LoopWatchdog` disables a backend's motors from its own thread when the
drive's loop (``tendon_drive``'s tick) stops; :class:`TickGaps` keeps the
longest gap between ticks, which ``tendon_drive`` reports on ``/diagnostics``
(``longest_tick_gap_s``) so a user sees how close a busy host runs to
``loop_timeout``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from ..model.checks import instance
from .backend import TendonDriveBackend


class LoopWatchdog:
    """Disables a backend's motors when the supervisor's loop stops: a daemon thread on a steady
    clock.

    The loop (the node's tick: ``advance``, :meth:`DriveSupervisor.update`,
    publish) calls :meth:`feed` every period. If no feed comes for
    ``timeout`` [s] while the backend is enabled, the watchdog's own thread
    calls ``backend.disable()`` (thread-safe by the backend contract) and
    records the trip; the loop, when it runs again, takes it with
    :meth:`take_trip` and latches it (:meth:`DriveSupervisor.loop_stalled`).
    The check depends on neither the executor that stopped nor ROS time.

    It is armed by the first :meth:`feed` (a loop that has not started yet
    is not a stalled one). A trip with the backend already disabled disables
    it again (idempotent) but is not recorded: nothing was running unsupervised.

    Limits: it runs on a Python thread, so a loop stuck in C code that holds
    the GIL delays it until the GIL is released; and the whole process being
    stopped stops it too. A hardware backend should arm its drives' own
    watchdog (e.g. the EtherCAT sync-manager watchdog) as the last line. To
    tell a stalled loop from a starved process, a check that itself wakes up
    late by more than half the timeout gives the loop one more timeout (once
    per stall). A process that was stopped (SIGSTOP) stops this thread with
    the loop, and that grace lets the loop resume first: :meth:`feed` returns
    how long the loop did not run, so that the loop itself latches a stall
    longer than the timeout (``tendon_drive`` does).

    Parameters
    ----------
    backend : TendonDriveBackend
        The drive whose motors are disabled on a trip.
    timeout : float
        Longest time without a feed [s] (> 0, finite).
    clock : callable
        Steady clock [s] (default ``time.monotonic``).
    """

    def __init__(
        self,
        backend: TendonDriveBackend,
        timeout: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.backend = instance("backend", backend, TendonDriveBackend)
        self._clock = clock
        self._lock = threading.Lock()
        self._timeout = self._check_timeout(timeout)
        self._last_feed: float | None = (
            None  # kept after a trip or disarm: feed() reports the whole gap
        )
        self._armed = False  # checked only between a feed and a trip or disarm
        self._grace_until: float | None = None  # the one extension of this stall's deadline [s]
        self._trip: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @staticmethod
    def _check_timeout(timeout: float) -> float:
        if (
            isinstance(timeout, bool)
            or not isinstance(timeout, (int, float, np.number))
            or not math.isfinite(timeout)
            or timeout <= 0
        ):
            raise ValueError(f"loop_timeout: expected a finite duration > 0 [s], got {timeout!r}")
        return float(timeout)

    @property
    def timeout(self) -> float:
        """Longest time without a feed [s]."""
        return self._timeout

    @timeout.setter
    def timeout(self, value: float) -> None:
        value = self._check_timeout(value)
        with self._lock:
            self._timeout = value

    @property
    def tripped(self) -> bool:
        """True when a trip is recorded and not yet taken."""
        with self._lock:
            return self._trip is not None

    def feed(self, now: float | None = None) -> float | None:
        """The loop ran at ``now`` [s] (default: the clock's now); arms the watchdog.

        Returns
        -------
        float or None
            How long the loop had not run [s]: the time since the previous feed (also across a trip
            or a :meth:`disarm`), None before the first feed.
        """
        now = self._clock() if now is None else now
        with self._lock:
            last, self._last_feed = self._last_feed, now
            self._armed, self._grace_until = True, None
        return None if last is None else now - last

    def check(self, now: float | None = None, late: bool = False) -> bool:
        """Disable the motors if the loop has not fed for ``timeout`` at ``now`` [s]; whether it
        did.

        ``late``: this check itself came late (the process was held up): the first such check of a
        stall extends its deadline by one timeout instead of tripping.
        """
        now = self._clock() if now is None else now
        with self._lock:
            last, timeout = self._last_feed, self._timeout
            if not self._armed or last is None or now - last <= timeout:
                return False
            if self._grace_until is not None and now <= self._grace_until:
                return False
            if late and self._grace_until is None:
                self._grace_until = now + timeout  # one more timeout, and only one per stall
                return False
        try:
            was_enabled = bool(self.backend.enabled)
        except Exception:  # noqa: BLE001 - cannot tell: assume the motors were on
            was_enabled = True
        # outside the lock: the backend's disable must never wait on the loop
        self.backend.disable()
        with self._lock:
            # a feed that came in meanwhile does not undo the disable: the trip is recorded all the
            # same
            self._armed = False  # until the loop runs again
            if was_enabled and self._trip is None:
                self._trip = f"loop not run for {now - last:.3f} s > loop_timeout {timeout:g} s"
        return was_enabled

    def disarm(self) -> None:
        """Not checked until the next :meth:`feed`: for a call on the loop's own thread that may
        outlast the
        timeout with the motors off (a backend's enable walking its drives through their state
        machines)."""
        with self._lock:
            self._armed = False

    def take_trip(self) -> str | None:
        """The recorded trip's detail (and clear it), or None."""
        with self._lock:
            trip, self._trip = self._trip, None
        return trip

    def start(self) -> None:
        """Start the checking thread (idempotent)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="drive loop watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the checking thread (idempotent)."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)

    def _run(self) -> None:
        previous = self._clock()
        while True:
            poll = self._timeout / 4.0
            if self._stop.wait(poll):
                return
            now = self._clock()
            late = now - previous > poll + 0.5 * self._timeout
            previous = now
            try:
                self.check(now, late)
            except Exception:  # noqa: BLE001
                # the thread must keep watching whatever one check met
                pass


class TickGaps:
    """The longest gap between ticks [s] over a sliding window of about ``period`` [s] (pure
    Python).

    Windows of ``period`` follow one another; :meth:`longest` is the larger of the current window's
    and the last complete one's longest gap, so a gap stays reported for between one and two
    periods.

    Parameters
    ----------
    period : float
        Window length [s] (> 0).
    """

    def __init__(self, period: float) -> None:
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise ValueError(f"period: expected a finite duration > 0 [s], got {period!r}")
        self.period = float(period)
        self._start: float | None = None
        self._current = 0.0
        self._previous = 0.0

    def _roll(self, now: float) -> None:
        if self._start is None:
            self._start = now
        elif (
            now - self._start >= 2.0 * self.period
        ):  # no gap for a whole window: both windows are empty
            self._start, self._current, self._previous = now, 0.0, 0.0
        elif now - self._start >= self.period:
            self._start, self._previous, self._current = now, self._current, 0.0

    def add(self, gap: float, now: float) -> None:
        """A tick at ``now`` [s] came ``gap`` [s] after the previous one."""
        self._roll(now)
        self._current = max(self._current, float(gap))

    def longest(self, now: float) -> float:
        """The longest gap [s] of the current and the last complete window at ``now`` [s] (0 before
        any)."""
        self._roll(now)
        return max(self._current, self._previous)
