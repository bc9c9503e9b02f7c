"""Safety supervisor of the tendon drive: limits, tension fault, watchdog, enable/estop.

Pure Python: the ``tendon_drive`` node owns one :class:`DriveSupervisor` and
calls it from its callbacks; every decision is made here, so it is tested
without ROS.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..model.checks import as_vector, instance, positive_number
from ..model.schema import ParameterSpec, Schema
from .backend import DriveState, TendonDriveBackend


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
    """

    applied: bool
    requested: np.ndarray
    setpoints: np.ndarray
    clipped: tuple[str, ...]
    reason: str = ""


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
        ``"tension_limit"``, ``"estop"``, ``"drive_disabled"`` or ``""``; :attr:`fault_detail` says more.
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

    @property
    def slack_free(self) -> bool:
        """True when no tendon reads as slack."""
        return not self.slack_tendons


@dataclass(frozen=True)
class SafetyLimits:
    """The drive's safety limits as the ``tendon_drive`` node's parameters give them (SI).

    Attributes
    ----------
    displacement_lower_limit, displacement_upper_limit : float
        Commanded tendon displacements are clipped to ``[lower, upper]`` [m], every tendon.
    tension_limit : float
        Hard tension limit [N]: a measured tension beyond it faults the drive.
    command_timeout : float
        Watchdog timeout [s]; 0 = no watchdog.
    max_setpoint_speed : float
        Largest set-point speed [m/s]; 0 = commands apply at once.
    """

    displacement_lower_limit: float = -0.005
    displacement_upper_limit: float = 0.02
    tension_limit: float = 20.0
    command_timeout: float = 0.5
    max_setpoint_speed: float = 0.05

    SCHEMA: ClassVar[Schema] = (
        ParameterSpec("displacement_lower_limit", "double", "lowest commanded tendon displacement (negative = paid "
                      "out)", "m", -1.0, 1.0, read_only=False),
        ParameterSpec("displacement_upper_limit", "double", "highest commanded tendon displacement", "m", -1.0, 1.0,
                      read_only=False),
        ParameterSpec("tension_limit", "double", "hard tension limit: a measured tension beyond it faults the drive",
                      "N", 1e-6, 1e4, read_only=False),
        ParameterSpec("command_timeout", "double", "no tendon_command for this long -> hold position and report; "
                      "0 = no watchdog", "s", 0.0, 3600.0, read_only=False),
        ParameterSpec("max_setpoint_speed", "double", "largest set-point speed, also after enable/reset; 0 = "
                      "commands apply at once", "m/s", 0.0, 10.0, read_only=False),
    )

    def __post_init__(self) -> None:
        for spec in self.SCHEMA:
            spec.check(getattr(self, spec.name))
        if self.displacement_lower_limit >= self.displacement_upper_limit:
            raise ValueError(f"displacement_lower_limit, displacement_upper_limit: expected lower < upper [m], got "
                             f"{self.displacement_lower_limit} >= {self.displacement_upper_limit}")

    def supervisor(self, backend: TendonDriveBackend) -> "DriveSupervisor":
        """A :class:`DriveSupervisor` of ``backend`` with these limits."""
        n = backend.n_tendons
        return DriveSupervisor(backend, np.full(n, self.displacement_lower_limit),
                               np.full(n, self.displacement_upper_limit), self.tension_limit, self._timeout,
                               max_speed=self._speed)

    def apply(self, supervisor: "DriveSupervisor") -> None:
        """Set these limits on ``supervisor`` (valid by construction: nothing here can fail half-way)."""
        n = len(supervisor.tendon_names)
        supervisor.set_limits(np.full(n, self.displacement_lower_limit), np.full(n, self.displacement_upper_limit),
                              self.tension_limit, self._timeout)
        supervisor.set_max_speed(self._speed)

    @property
    def _timeout(self) -> float:
        return math.inf if self.command_timeout == 0 else self.command_timeout

    @property
    def _speed(self) -> float:
        return math.inf if self.max_setpoint_speed == 0 else self.max_setpoint_speed


class DriveSupervisor:
    """Safety logic between the ``tendon_drive`` node and a :class:`TendonDriveBackend`.

    States and transitions::

        DISABLED --enable()--> ENABLED --disable()--> DISABLED
        ENABLED  --measured tension > tension_limit (update)--> FAULT(tension_limit), motors on, holding
        ENABLED  --backend.enabled became False by itself (update)--> FAULT(drive_disabled), motors off
        any      --estop()--> FAULT(estop), motors off
        FAULT    --disable()--> FAULT, motors off
        FAULT    --reset_fault(), every tension <= limit--> ENABLED (holding) if tension_limit with motors on,
                                                           else DISABLED
        ENABLED: not stale --no command for command_timeout (update)--> stale (holding) --command()--> not stale

    * **DISABLED** (initial; construction disables the backend): motors off. Commands are checked and clipped but
      not applied. ``enable()`` powers the motors holding the *measured*
      positions (so enabling never moves a tendon) and -> ENABLED.
    * **ENABLED**: each :meth:`command` is clipped to the displacement limits
      and written to the backend. Watchdog: once a command has been received,
      if none arrives for ``command_timeout`` [s] (checked in :meth:`update`),
      the set-points become the positions measured then (the drive holds where
      it is, it does not finish a stale motion) and ``stale_command`` is
      reported until the next command. Before the first command after enabling
      the drive holds the enable position; that is not stale.
    * **FAULT** (latched): ``tension_limit`` when any measured tension exceeds
      ``tension_limit`` [N] in :meth:`update`: set-points := the positions
      measured at the fault and the motors stay on, holding them (dropping
      torque under load would let the catheter spring back); ``estop`` after
      :meth:`estop`: the motors are disabled at once. Commands are refused.
      ``disable()`` is allowed (motors off, fault stays latched).
      ``drive_disabled`` when the backend reports itself disabled while the
      supervisor had it enabled (a hardware drive fault or bus loss).
      ``reset_fault()`` clears it only when every measured tension is at or
      below the limit (if holding keeps a tendon over the limit, disable first
      to let the tendons relax, then reset): a tension fault with the motors
      still on returns to ENABLED holding the positions measured at the reset
      (waiting for a fresh command), anything else to DISABLED.

    The supervisor never advances the backend's time; the node's tick calls
    ``backend.advance(period)`` and then :meth:`update`.

    Parameters
    ----------
    backend : TendonDriveBackend
        The drive.
    lower_limits, upper_limits : array_like, shape (n,)
        Displacement limits [m] per tendon, ``lower < upper``.
    tension_limit : float
        Hard tension limit [N] (> 0); exceeding it on any tendon faults.
    max_speed : float
        Largest set-point speed [m/s]; ``inf`` (default) applies a command at once.
    command_timeout : float
        Watchdog timeout [s] (> 0; ``math.inf`` disables the watchdog).
    slack_tension : float
        Measured tension [N] below which a tendon is reported as (probably)
        slack; a few torque-sensor noise standard deviations.
    """

    def __init__(
        self,
        backend: TendonDriveBackend,
        lower_limits: object,
        upper_limits: object,
        tension_limit: float,
        command_timeout: float,
        *,
        slack_tension: float = 0.05,
        max_speed: float = math.inf,
    ) -> None:
        self.backend = instance("backend", backend, TendonDriveBackend)
        self.tendon_names = tuple(backend.tendon_names)
        self._target: np.ndarray | None = None
        self.set_limits(lower_limits, upper_limits, tension_limit, command_timeout)
        self.slack_tension = positive_number("slack_tension", slack_tension, "N")
        self.set_max_speed(max_speed)
        self._last_update: float | None = None

        self._mode = DriveMode.DISABLED
        self._fault_reason = ""
        self._fault_detail = ""
        self._stale = False
        self._last_command_time: float | None = None
        self._clipped: tuple[str, ...] = ()
        self._message = "disabled"
        backend.disable()
        self._last = backend.read()
        self._setpoints = self._last.positions.copy()
        self._target = self._setpoints.copy()

    # ------------------------------------------------------------ queries
    @property
    def mode(self) -> DriveMode:
        """Current state."""
        return self._mode

    @property
    def fault_reason(self) -> str:
        """``"tension_limit"``, ``"estop"``, ``"drive_disabled"`` or ``""``."""
        return self._fault_reason

    @property
    def setpoints(self) -> np.ndarray:
        """Set-points last written to the backend [m]."""
        return self._setpoints.copy()

    @property
    def target(self) -> np.ndarray:
        """Set-points the drive is moving to [m]: the last command, clipped (the set-points follow at
        ``max_speed``)."""
        return self._target.copy()

    @property
    def message(self) -> str:
        """Human-readable outcome of the last transition request (for service responses)."""
        return self._message

    # -------------------------------------------------------- transitions
    def enable(self) -> bool:
        """Power the motors holding the measured positions; False (and no change) while in FAULT."""
        if self._mode is DriveMode.FAULT:
            self._message = f"enable refused: fault {self._fault_reason} latched ({self._fault_detail}); reset it first"
            return False
        if self._mode is DriveMode.DISABLED:
            self.backend.enable()
            self._hold(self.backend.read().positions)
            self._last_command_time = None
            self._stale = False
            self._mode = DriveMode.ENABLED
        self._message = "enabled"
        return True

    def disable(self) -> None:
        """Motors off (allowed in every state; a latched fault stays latched)."""
        self.backend.disable()
        if self._mode is DriveMode.ENABLED:
            self._mode = DriveMode.DISABLED
        self._stale = False
        self._message = ("disabled" if self._mode is DriveMode.DISABLED
                         else f"disabled; fault {self._fault_reason} latched")

    def estop(self) -> None:
        """Emergency stop: disable the motors now and latch the ``estop`` fault until :meth:`reset_fault`."""
        self.backend.disable()
        self._latch(FAULT_ESTOP, "emergency stop")
        self._message = "emergency stop: motors disabled, fault latched"

    def reset_fault(self) -> bool:
        """Clear a latched fault; returns whether it was cleared.

        Refused (False) while any measured tension is above ``tension_limit``.
        True also when there was no fault to clear.
        """
        if self._mode is not DriveMode.FAULT:
            self._message = "no fault to reset"
            return True
        state = self.backend.read()
        over = self._over_tension(state)
        if over:
            self._message = (f"reset refused: tension above the {self.tension_limit} N limit on {', '.join(over)}; "
                             "disable the motors to let the tendons relax, then reset")
            return False
        if self._fault_reason == FAULT_TENSION and self.backend.enabled:
            self._hold(state.positions)
            self._last_command_time = None
            self._mode = DriveMode.ENABLED
        else:
            self.backend.disable()
            self._mode = DriveMode.DISABLED
        self._message = f"fault {self._fault_reason} reset; {self._mode.value}"
        self._fault_reason = self._fault_detail = ""
        self._stale = False
        return True

    # ------------------------------------------------------------- inputs
    def set_limits(self, lower_limits: object, upper_limits: object, tension_limit: float,
                   command_timeout: float) -> None:
        """Set the displacement limits [m], the hard tension limit [N] and the watchdog timeout [s].

        All are validated before any is changed (ValueError naming the field);
        they apply from the next :meth:`command` / :meth:`update`.
        """
        n = len(self.tendon_names)
        lower = as_vector("lower_limits", lower_limits, n, unit="m")
        upper = as_vector("upper_limits", upper_limits, n, unit="m")
        if (lower >= upper).any():
            bad = [self.tendon_names[j] for j in np.flatnonzero(lower >= upper)]
            raise ValueError(f"lower_limits, upper_limits: expected lower < upper for every tendon, not so for "
                             f"{', '.join(bad)}")
        tension = positive_number("tension_limit", tension_limit, "N")
        if (isinstance(command_timeout, bool) or not isinstance(command_timeout, (int, float, np.number))
                or math.isnan(command_timeout) or command_timeout <= 0):
            raise ValueError(
                f"command_timeout: expected a duration > 0 [s] (inf: no watchdog), got {command_timeout!r}"
            )
        self.lower_limits, self.upper_limits = lower, upper
        self.tension_limit = tension
        self.command_timeout = float(command_timeout)
        if self._target is not None:  # a tightened limit applies to where the drive is going, now
            self._target = np.clip(self._target, lower, upper)

    def set_max_speed(self, max_speed: float) -> None:
        """Largest set-point speed [m/s] (``inf``: a command applies at once).

        Bounds every set-point change, including the step from the held
        position to a commander's current command after enable or reset.
        """
        self.max_speed = positive_number("max_speed", max_speed, "m/s") if max_speed != math.inf else math.inf

    def command(self, positions: object, now: float) -> CommandReport:
        """Commanded tendon displacements [m] at time ``now`` [s] (the node's clock).

        Clipped to ``[lower_limits, upper_limits]`` and written to the backend
        when ENABLED (this also clears the watchdog); otherwise reported as not
        applied.

        Raises
        ------
        ValueError
            On a wrong length, NaN or inf; nothing changes (the last good
            set-points stay in force).
        """
        requested = as_vector("positions", positions, len(self.tendon_names), unit="m")
        now = _time("now", now)
        setpoints = np.clip(requested, self.lower_limits, self.upper_limits)
        clipped = tuple(self.tendon_names[j] for j in np.flatnonzero(setpoints != requested))
        self._clipped = clipped
        if self._mode is not DriveMode.ENABLED:
            reason = (f"fault {self._fault_reason} latched" if self._mode is DriveMode.FAULT else "motors disabled")
            return CommandReport(False, requested, setpoints, clipped, reason)
        self._target = setpoints
        if self.max_speed == math.inf:
            self._write(setpoints)
        self._last_command_time = now
        self._stale = False
        return CommandReport(True, requested, setpoints, clipped)

    def update(self, now: float) -> SupervisorStatus:
        """Read the backend, apply the tension limit and the watchdog, and report.

        Call once per node tick, after ``backend.advance(period)``.
        """
        now = _time("now", now)
        state = self.backend.read()
        self._last = state
        over = self._over_tension(state)
        if self._mode is DriveMode.ENABLED and not self.backend.enabled:
            self._latch(FAULT_DRIVE, "the backend disabled itself (drive fault or bus loss)")
        if over and self._mode is not DriveMode.FAULT:
            self._latch(FAULT_TENSION, ", ".join(
                f"{name} {state.tensions[self.tendon_names.index(name)]:.3g} N" for name in over
            ) + f" > {self.tension_limit:g} N")
            if self.backend.enabled:
                self._hold(state.positions)  # hold where the fault was seen, motors stay on
        if (self._mode is DriveMode.ENABLED and not self._stale and self._last_command_time is not None
                and now - self._last_command_time > self.command_timeout):
            self._stale = True
            self._hold(state.positions)
        if self._mode is DriveMode.ENABLED and self._last_update is not None and self.max_speed != math.inf:
            step = self.max_speed * max(now - self._last_update, 0.0)
            if not np.array_equal(self._target, self._setpoints):
                self._write(self._setpoints + np.clip(self._target - self._setpoints, -step, step))
        self._last_update = now
        return self._status(state, over, now)

    # ------------------------------------------------------------ helpers
    def _latch(self, reason: str, detail: str) -> None:
        self._mode = DriveMode.FAULT
        self._fault_reason = reason
        self._fault_detail = detail
        self._stale = False

    def _hold(self, positions: np.ndarray) -> None:
        """Stop where ``positions`` are: target and set-points both."""
        self._write(positions)
        self._target = self._setpoints.copy()

    def _write(self, positions: np.ndarray) -> None:
        self._setpoints = np.array(positions, dtype=float)
        self.backend.write_setpoints(self._setpoints)

    def _over_tension(self, state: DriveState) -> tuple[str, ...]:
        return tuple(self.tendon_names[j] for j in np.flatnonzero(state.tensions > self.tension_limit))

    def _status(self, state: DriveState, over: tuple[str, ...], now: float) -> SupervisorStatus:
        names = self.tendon_names
        slack = tuple(names[j] for j in np.flatnonzero(state.tensions < self.slack_tension))
        beyond = tuple(names[j] for j in np.flatnonzero(
            (state.positions < self.lower_limits) | (state.positions > self.upper_limits)))
        problems = []
        if self._mode is DriveMode.FAULT:
            level = Level.ERROR
            problems.append(f"fault: {self._fault_reason} ({self._fault_detail})")
        else:
            level = Level.OK
            if self._mode is DriveMode.DISABLED:
                problems.append("motors disabled")
            if self._stale:
                problems.append(f"stale command (none for > {self.command_timeout:g} s): holding position")
            if self._clipped:
                problems.append(f"command clipped to limits: {', '.join(self._clipped)}")
            if beyond:
                problems.append(f"position beyond limits: {', '.join(beyond)}")
            if problems:
                level = Level.WARN
        message = "; ".join(problems) if problems else "ok"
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
        )
        return SupervisorStatus(
            level=level, message=message, mode=self._mode, fault_reason=self._fault_reason,
            fault_detail=self._fault_detail, stale_command=self._stale, clipped_tendons=self._clipped,
            over_tension_tendons=over, slack_tendons=slack, beyond_limits=beyond,
            setpoints=self._setpoints.copy(), drive=state, values=values,
        )


def _time(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite time [s], got {value!r}")
    return float(value)
