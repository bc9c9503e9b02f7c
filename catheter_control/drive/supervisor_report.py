"""The drive supervisor's status report: level, one-line message and key-values for
``/diagnostics``.

From the supervisor's mode, fault, watchdog, clipping, refusals and feed-forward and one backend
reading: the level (ERROR in a fault, WARN for a disabled drive, a stale or clipped command, a
position beyond a limit or a recent refusal), the message naming each problem, and the
key-values of ``diagnostic_msgs/KeyValue``. A mixin of
:class:`~catheter_control.drive.supervisor.DriveSupervisor`, whose state it reads.
"""

from __future__ import annotations

import numpy as np

from .backend import DriveState
from .supervision import REFUSAL_REPORT_PERIOD, DriveMode, Level, SupervisorStatus


class SupervisorReport:
    """The status of :class:`~catheter_control.drive.supervisor.DriveSupervisor` (module
    docstring)."""

    def _recent_refusal(self, now: float) -> bool:
        return (
            self._refused_warn
            and self._refused_time is not None
            and now - self._refused_time <= REFUSAL_REPORT_PERIOD
        )

    def _status(self, state: DriveState, over: tuple[str, ...], now: float) -> SupervisorStatus:
        names = self.tendon_names
        slack = tuple(names[j] for j in np.flatnonzero(state.tensions < self.slack_tension))
        beyond = tuple(
            names[j]
            for j in np.flatnonzero(
                (state.positions < self.lower_limits) | (state.positions > self.upper_limits)
            )
        )
        level, problems = self._problems(beyond, now)
        message = "; ".join(problems) if problems else "ok"
        values = self._status_values(state, over, slack, beyond, now)
        return SupervisorStatus(
            level=level,
            message=message,
            mode=self._mode,
            fault_reason=self._fault_reason,
            fault_detail=self._fault_detail,
            stale_command=self._stale,
            clipped_tendons=self._clipped,
            over_tension_tendons=over,
            slack_tendons=slack,
            beyond_limits=beyond,
            setpoints=self._setpoints.copy(),
            drive=state,
            values=values,
            feedforward=self._feedforward.copy(),
        )

    def _problems(self, beyond: tuple[str, ...], now: float) -> tuple[Level, list[str]]:
        """The status level and the problems its message names (fault, disabled, stale, clipped,
        beyond the limits, refused)."""
        problems = []
        if self._mode is DriveMode.FAULT:
            level = Level.ERROR
            problems.append(f"fault: {self._fault_reason} ({self._fault_detail})")
        else:
            level = Level.OK
            if self._mode is DriveMode.DISABLED:
                problems.append("motors disabled")
            if self._stale:
                age_text = (
                    ""
                    if self._last_command_time is None
                    else f"last {now - self._last_command_time:.3f} s ago, "
                )
                problems.append(
                    f"stale {self.command_name}: {age_text}timeout {self.command_timeout:g} s; "
                    "holding the set-points"
                )
            if self._clipped:
                problems.append(f"command clipped to limits: {', '.join(self._clipped)}")
            if beyond:
                problems.append(f"position beyond limits: {', '.join(beyond)}")
            if self._recent_refusal(now):
                problems.append(f"{self.command_name} refused: {self._refused_reason}")
            if problems:
                level = Level.WARN
        if self._mode is DriveMode.FAULT and self._recent_refusal(now):
            problems.append(f"{self.command_name} refused: {self._refused_reason}")
        return level, problems

    def _status_values(
        self,
        state: DriveState,
        over: tuple[str, ...],
        slack: tuple[str, ...],
        beyond: tuple[str, ...],
        now: float,
    ) -> tuple[tuple[str, str], ...]:
        """The status key-values (``diagnostic_msgs/KeyValue``)."""
        names = self.tendon_names
        if self._last_command_time is None:
            age = "none since enable" if self._mode is DriveMode.ENABLED else "n/a"
        else:
            age = f"{now - self._last_command_time:.3f}"
        values = (
            ("mode", self._mode.value),
            ("enabled", str(self.backend.enabled).lower()),
            ("fault", self._fault_reason or "none"),
            ("fault_detail", self._fault_detail),
            ("watchdog", "stale" if self._stale else "ok"),
            ("command_age_s", age),
            ("command_timeout_s", f"{self.command_timeout:g}"),
            ("clipped_tendons", ",".join(self._clipped)),
            ("limits_hit", ",".join(sorted(set(self._clipped) | set(beyond), key=names.index))),
            ("over_tension_tendons", ",".join(over)),
            ("tension_limit_N", f"{self.tension_limit:g}"),
            ("max_tension_N", f"{float(np.max(state.tensions)):.4g}"),
            ("slack_free", str(not slack).lower()),
            ("slack_tendons", ",".join(slack)),
            ("backend_stamp_s", f"{state.stamp:.6f}"),
            ("refused_commands", str(self._refused_count)),
            ("last_refused_command", self._refused_reason or "none"),
            (
                "last_refused_command_age_s",
                "n/a" if self._refused_time is None else f"{now - self._refused_time:.3f}",
            ),
            ("feedforward_supported", str(bool(self.backend.supports_feedforward)).lower()),
            ("feedforward_max_N", f"{float(np.max(self._feedforward)):.4g}"),
            ("feedforward_note", self._ff_note),
        )
        return values
