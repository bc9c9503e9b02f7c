"""The ``tendon_drive`` node's servo-loop report: each tick's diagnostics and the loop's stalls.

Each tick's status key-values (the supervisor's, the backend's, the loop's rate, watchdog,
commanders and stalls) and its level and message (the fault's clear hint, a recent stall, the
backend's notice, a simulation slower than real time); the stalls of the loop: a gap between
ticks longer than ``loop_timeout`` reported and, with the motors on, latched as ``loop_timeout``
(module docstring of :mod:`catheter_control.nodes.tendon_drive`). A mixin of
:class:`~catheter_control.nodes.tendon_drive.TendonDrive`, whose state (supervisor, backend, loop
watchdog, logger, diagnostics) it works on.
"""

from __future__ import annotations

from catheter_control.drive.supervisor import FAULT_ESTOP, FAULT_LOOP, DriveMode, SupervisorStatus
from catheter_control.drive.watchdog import TickGaps

from .tendon_drive_parameters import (
    CLEAR_HINT,
    LEVEL_NAMES,
    SLOW_SIM_WARN,
    STALL_LATCH_TIMEOUTS,
    STALL_REPORT_PERIOD,
)


class DriveLoopReport:
    """The tick's report and the loop's stalls of
    :class:`~catheter_control.nodes.tendon_drive.TendonDrive` (module docstring)."""

    def _init_loop_report(self) -> None:
        """Nothing reported yet: no stall, no tick gap, no simulated time dropped."""
        self._stall: tuple[float, float] | None = (
            None  # the longest recent stall of the loop: (duration, when) [s]
        )
        self._stalls = 0
        # the longest gap between ticks [s]: of the current and of the last complete
        # STALL_REPORT_PERIOD window
        self._tick_gaps = TickGaps(STALL_REPORT_PERIOD)
        self._sim_dropped: tuple[float, float | None] = (
            0.0,
            None,
        )  # simulated time dropped [s], when it last grew

    def _tick_values(self, status: SupervisorStatus, now: float) -> dict:
        """The tick's status key-values: the supervisor's, the backend's and the loop's (rate,
        watchdog, commanders, stalls)."""
        values = dict(status.values)
        values["rejected_commands"] = self.rejected
        values.update(self.backend.status_values())
        values["publish_rate_achieved_hz"] = self.achieved_rate
        values["loop_timeout_s"] = self.loop_watchdog.timeout
        values["lifecycle_state"] = "active"
        values["commander"] = self.commander.commander
        values["extra_commanders"] = ", ".join(self.commander.extra) or "none"
        values["commands_refused_from_others"] = self.commander.refused_count
        values["loop_stalls"] = self._stalls
        values["longest_tick_gap_s"] = self._tick_gaps.longest(now)
        # the longest stall of the last STALL_REPORT_PERIOD (else the last one), and how long ago
        values["stall_s"] = "n/a" if self._stall is None else f"{self._stall[0]:.3f}"
        values["stall_age_s"] = "n/a" if self._stall is None else f"{now - self._stall[1]:.3f}"
        return values

    def _tick_message(self, status: SupervisorStatus, values: dict, now: float) -> tuple[str, str]:
        """The tick's status level and message: the supervisor's, with the fault's clear hint, a
        recent stall, the backend's notice and a simulation slower than real time."""
        level, message = LEVEL_NAMES[int(status.level)], status.message
        if status.mode is DriveMode.FAULT:
            message = f"{message}; {CLEAR_HINT}"
        if self._stall is not None and now - self._stall[1] < STALL_REPORT_PERIOD:
            duration = self._stall[0]
            message = (
                f"{message}; loop stalled for {duration:.3g} s "
                f"({duration / self.loop_watchdog.timeout:.1f} x "
                f"loop_timeout) {now - self._stall[1]:.1f} s ago"
            )
            level = "WARN" if level == "OK" else level
        notice = self._notice()
        if notice:  # permanent: every status message says it (backend auto on the simulation)
            message = f"{message}; {notice}"
            level = "WARN" if level == "OK" else level
        dropped = values.get("sim_time_dropped_s")
        if dropped is not None and dropped > self._sim_dropped[0]:
            self._sim_dropped = (dropped, now)
        if self._sim_dropped[1] is not None and now - self._sim_dropped[1] < SLOW_SIM_WARN:
            # a simulated plant slower than real time: its time falls behind (never the loop); say
            # so
            message = (
                f"{message}; simulation slower than real time ({self._sim_dropped[0]:.3g} s "
                "of simulated "
                f"time dropped so far)"
            )
            level = "WARN" if level == "OK" else level
        return level, message

    def _take_loop_trip(self, now: float | None = None) -> None:
        """The loop runs at ``now`` [s]: latch the watchdog thread's trip, and report a stall (a
        gap since the loop last ran longer than ``loop_timeout``).

        A stall with the motors on that the thread did not trip (it was held up too: the process
        was stopped, SIGSTOP, or starved) is latched here as ``loop_timeout`` all the same once it
        is longer than ``STALL_LATCH_TIMEOUTS`` x ``loop_timeout`` (the allowance the thread gives
        a starved process): the motors ran unsupervised, so the drive never resumes commanding as
        if nothing had happened.
        """
        if self.loop_watchdog is None:
            return
        now = self._now() if now is None else now
        stalled = self.loop_watchdog.take_trip()
        gap = (
            self.loop_watchdog.feed()
        )  # on the watchdog's own clock (time.monotonic), as its other feeds
        # (before the first tick after activate the loop has not started: no stall, as the
        # watchdog's arming)
        self._loop_ran(gap, now, stalled, check=self._last_tick is not None)

    def _loop_ran(
        self, gap: float | None, now: float, stalled: str | None = None, check: bool = True
    ) -> None:
        """The loop ran after ``gap`` [s] without (``check``: a gap over ``loop_timeout`` is a
        stall, reported and,
        with the motors on, latched); ``stalled``: the watchdog thread's trip, latched."""
        timeout = self.loop_watchdog.timeout
        if check and gap is not None:
            self._tick_gaps.add(gap, now)
        if check and gap is not None and gap > timeout:
            self._stalls += 1
            if (
                self._stall is None
                or now - self._stall[1] >= STALL_REPORT_PERIOD
                or gap >= self._stall[0]
            ):
                self._stall = (
                    gap,
                    now,
                )  # the longest of those still reported (a resumed process may stall again)
            if stalled is None and self.backend.enabled and gap > STALL_LATCH_TIMEOUTS * timeout:
                stalled = (
                    f"loop not run for {gap:.3f} s > {STALL_LATCH_TIMEOUTS:g} x loop_timeout "
                    f"{timeout:g} s (the "
                    "watchdog thread was held up with it: process stopped or starved)"
                )
            text = (
                f"drive loop stalled for {gap:.3f} s ({gap / timeout:.1f} x loop_timeout "
                f"{timeout:g} s)"
            )
            if stalled is not None:  # (one severity per call site: rclpy's logger insists)
                self.get_logger().error(text)
            else:
                self.get_logger().warning(
                    f"{text}: reported, not latched (motors off, or within "
                    f"{STALL_LATCH_TIMEOUTS:g} x loop_timeout)"
                )
        if stalled is not None:
            self._latch_stall(stalled)
            self.get_logger().error(
                f"drive loop stalled, motors disabled: {stalled}; {CLEAR_HINT}"
            )

    def _latch_stall(self, stalled: str) -> None:
        """Motors off and ``loop_timeout`` latched, over any fault but an e-stop or a stall latched
        already (those
        stay, with their detail; a ``drive_disabled`` is what the watchdog's own disable looks
        like)."""
        if self.supervisor.fault_reason in (FAULT_ESTOP, FAULT_LOOP):
            self.supervisor.disable()
        else:
            self.supervisor.loop_stalled(stalled)
        self._remember_fault()
