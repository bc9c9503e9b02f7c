"""The drive supervisor's vocabulary: diagnostic levels, modes, fault reasons and its reports.

What :class:`~catheter_control.drive.supervisor.DriveSupervisor` says about itself: the
``diagnostic_msgs`` levels, its three modes, the latched fault reasons, the tolerances of its
refusal report and of the feed-forward, what :meth:`~catheter_control.drive.supervisor.
DriveSupervisor.command` did with a command (:class:`CommandReport`) and the state after
:meth:`~catheter_control.drive.supervisor.DriveSupervisor.update` (:class:`SupervisorStatus`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .backend import DriveState


class Level(enum.IntEnum):
    """Diagnostic level; the values are ``diagnostic_msgs/DiagnosticStatus``'s OK, WARN, ERROR."""

    OK = 0
    WARN = 1
    ERROR = 2


class DriveMode(str, enum.Enum):
    """Supervisor state (see :class:`DriveSupervisor`)."""

    DISABLED = "disabled"
    ENABLED = "enabled"
    FAULT = "fault"


#: Fault reasons.
FAULT_TENSION = "tension_limit"
FAULT_ESTOP = "estop"
FAULT_DRIVE = "drive_disabled"
FAULT_LOOP = "loop_timeout"
FAULTS = (FAULT_TENSION, FAULT_ESTOP, FAULT_DRIVE, FAULT_LOOP)
#: How long a refused command keeps the status WARN [s] (the reason and age stay in the key-values
#: for good).
REFUSAL_REPORT_PERIOD = 2.0
#: Feed-forward tensions down to this much below zero [N] are a model solver's round-off (eq. 8's
#: complementarity tolerance) and taken as 0; anything more negative is refused (a tendon only
#: pulls). Far below sensor noise.
FEEDFORWARD_NEGATIVE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class CommandReport:
    """What :meth:`DriveSupervisor.command` did with one set of commanded displacements.

    Attributes
    ----------
    applied : bool
        True when the set-points were written to the backend (mode ENABLED).
    requested : ndarray, shape (n,)
        The commanded displacements [m].
    setpoints : ndarray, shape (n,)
        The commanded displacements clipped to the limits [m] (what was, or
        would have been, written).
    clipped : tuple of str
        Tendons whose command was outside ``[lower_limits, upper_limits]``.
    reason : str
        Why the command was not applied ("" when applied).
    feedforward : ndarray, shape (n,) or None
        The feed-forward tensions [N] the command's set-points carry once
        reached (after the bounds; zeros when dropped); None when not applied.
    feedforward_note : str
        Why the command's tensions were bounded or dropped ("" when used as given).
    """

    applied: bool
    requested: np.ndarray
    setpoints: np.ndarray
    clipped: tuple[str, ...]
    reason: str = ""
    feedforward: np.ndarray | None = None
    feedforward_note: str = ""


@dataclass(frozen=True)
class SupervisorStatus:
    """The supervisor's state after :meth:`DriveSupervisor.update`, ready for ``/diagnostics``.

    Attributes
    ----------
    level : Level
        OK, WARN (disabled, stale command, clipped command, position beyond a
        limit) or ERROR (fault / emergency stop).
    message : str
        One-line summary (the diagnostic status message).
    mode : DriveMode
        DISABLED, ENABLED or FAULT.
    fault_reason : str
        ``"tension_limit"``, ``"estop"``, ``"drive_disabled"``, ``"loop_timeout"`` or ``""``;
        :attr:`fault_detail` says more.
    fault_detail : str
        E.g. which tendon exceeded the tension limit and by how much.
    stale_command : bool
        The watchdog fired: no command for ``command_timeout``; the drive holds.
    clipped_tendons : tuple of str
        Tendons clipped in the last command.
    over_tension_tendons : tuple of str
        Tendons whose measured tension exceeds the hard limit now.
    slack_tendons : tuple of str
        Tendons whose measured tension is below ``slack_tension`` (probably slack).
    beyond_limits : tuple of str
        Tendons whose measured position is outside the displacement limits.
    setpoints : ndarray, shape (n,)
        Set-points the backend is tracking [m].
    drive : DriveState
        The backend reading this status was computed from (publish it as
        ``tendon_states``; reading the backend again would draw new sensor noise).
    values : tuple of (str, str)
        Key-values for ``diagnostic_msgs/KeyValue``.
    feedforward : ndarray, shape (n,) or None
        Feed-forward tensions [N] in force (written to the backend; zero while the motors are off).
    """

    level: Level
    message: str
    mode: DriveMode
    fault_reason: str
    fault_detail: str
    stale_command: bool
    clipped_tendons: tuple[str, ...]
    over_tension_tendons: tuple[str, ...]
    slack_tendons: tuple[str, ...]
    beyond_limits: tuple[str, ...]
    setpoints: np.ndarray
    drive: DriveState
    values: tuple[tuple[str, str], ...]
    feedforward: np.ndarray | None = None

    @property
    def slack_free(self) -> bool:
        """True when no tendon reads as slack."""
        return not self.slack_tendons
