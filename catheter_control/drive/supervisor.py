"""Safety supervisor of the tendon drive: limits, tension fault, watchdogs, enable/estop.

Pure Python: the ``tendon_drive`` node owns one :class:`DriveSupervisor` and
calls it from its callbacks; every decision is made here, so it is tested
without ROS. :class:`~catheter_control.drive.watchdog.LoopWatchdog` is the one piece that runs on a
thread of its own: it disables the motors when the loop that calls
:meth:`DriveSupervisor.update` stops.

Times
-----
Every ``now`` given to the supervisor is a **steady** clock's [s]
(``time.monotonic()``, rclpy's ``STEADY_TIME``): the watchdog and the
set-point slew must not depend on a clock that can stop or jump (ROS time
under ``use_sim_time`` with no ``/clock``).

Command period and ``command_timeout``
--------------------------------------
A commander that re-publishes its command every ``T`` [s] feeds the
command watchdog only if ``T < command_timeout``; with some margin for a
late or lost message, ``T <= command_timeout / 3`` (the defaults: 50 Hz
commander, 0.5 s timeout). A slower commander makes the watchdog fire
between its messages: the drive then reports ``stale`` until the next one.
Because every hold is bumpless (below), that flip costs no motion: a
stale-then-fresh command of the same displacements does not move a tendon.

Bumpless hold
-------------
Whenever the drive holds (command watchdog, tension fault, reset of a tension
fault with the motors on) it keeps the **set-points** the servo tracks at that
moment and only stops the slew towards the target. It does not re-servo to the
*measured* positions: a loaded PD servo sits ``r^2 T / kp`` behind its
set-point (14 um per newton with the default spool), so set-points := measured
positions would let every loaded tendon creep that far towards slack.
With ``max_speed = inf`` a command is written in full at once, so the hold
keeps the last command; with a finite ``max_speed`` (the node's default) the
hold stops where the slew is.

Tension feed-forward
--------------------
A command may carry the tensions [N] the catheter model predicts for it
(``tendon_command.effort``); the supervisor passes them to the backend's
:meth:`~catheter_control.drive.backend.TendonDriveBackend.write_feedforward`
so that the spool servos need not lag their set-points to carry the load
(the ``r^2 T / kp`` above). A feed-forward belongs to its command's
set-points and never outlives them:

* bounded by ``tension_limit`` (a larger model tension would fault the drive
  anyway); the backend bounds its torque by the motor's limit;
* a command without tensions has none (zero); a command clipped to the
  displacement limits has none (its tensions are the model's for displacements
  the drive will not go to), nor has a target pulled in by a tightened limit;
* while the set-points slew towards a new target, each tendon's feed-forward
  is the smaller of the one in force and the new command's (never more pull
  than either end of the slew asks for); the new one applies in full when the
  set-points reach the target;
* the watchdog's hold keeps it with the set-points it holds (bumpless);
* every fault zeroes it: a tension fault relaxes the held tendons by
  ``r^2 T_ff / kp`` (towards less tension, the side the fault wants); with the
  motors off (disable, e-stop, loop stall, drive drop-out) it is zero and
  ``enable()`` starts with none, until the next command brings one;
* a refused command (malformed message, motors off, fault) changes neither
  the set-points nor the feed-forward.

The supervisor's vocabulary (levels, modes, faults, reports) is :mod:`.supervision`'s, its status
report a mixin of :mod:`.supervisor_report`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..model.checks import as_vector, instance, numeric_array, positive_number
from ..model.schema import ParameterSpec, Schema
from .backend import DriveState, TendonDriveBackend
from .gate import CommanderGate  # noqa: F401 - re-exported: the node imports it from here

# The supervisor's vocabulary (supervision) is also this module's public names (re-exported).
from .supervision import (  # noqa: F401
    FAULT_DRIVE,
    FAULT_ESTOP,
    FAULT_LOOP,
    FAULT_TENSION,
    FAULTS,
    FEEDFORWARD_NEGATIVE_TOLERANCE,
    REFUSAL_REPORT_PERIOD,
    CommandReport,
    DriveMode,
    Level,
    SupervisorStatus,
)
from .supervisor_report import SupervisorReport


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
        ParameterSpec(
            "displacement_lower_limit",
            "double",
            "lowest commanded tendon displacement (negative = paid " "out)",
            "m",
            -1.0,
            1.0,
            read_only=False,
        ),
        ParameterSpec(
            "displacement_upper_limit",
            "double",
            "highest commanded tendon displacement",
            "m",
            -1.0,
            1.0,
            read_only=False,
        ),
        ParameterSpec(
            "tension_limit",
            "double",
            "hard tension limit: a measured tension beyond it faults the drive",
            "N",
            1e-6,
            1e4,
            read_only=False,
        ),
        ParameterSpec(
            "command_timeout",
            "double",
            "no tendon_command for this long -> hold position and report; " "0 = no watchdog",
            "s",
            0.0,
            3600.0,
            read_only=False,
        ),
        ParameterSpec(
            "max_setpoint_speed",
            "double",
            "largest set-point speed, also after enable/reset; 0 = " "commands apply at once",
            "m/s",
            0.0,
            10.0,
            read_only=False,
        ),
    )

    def __post_init__(self) -> None:
        for spec in self.SCHEMA:
            spec.check(getattr(self, spec.name))
        if self.displacement_lower_limit >= self.displacement_upper_limit:
            raise ValueError(
                f"displacement_lower_limit, displacement_upper_limit: expected lower < "
                f"upper [m], got "
                f"{self.displacement_lower_limit} >= {self.displacement_upper_limit}"
            )

    def supervisor(
        self, backend: TendonDriveBackend, command_name: str = "command"
    ) -> "DriveSupervisor":
        """A :class:`DriveSupervisor` of ``backend`` with these limits (``command_name``: the
        command input's name)."""
        n = backend.n_tendons
        return DriveSupervisor(
            backend,
            np.full(n, self.displacement_lower_limit),
            np.full(n, self.displacement_upper_limit),
            self.tension_limit,
            self._timeout,
            max_speed=self._speed,
            command_name=command_name,
        )

    def apply(self, supervisor: "DriveSupervisor") -> None:
        """Set these limits on ``supervisor`` (valid by construction: nothing here can fail
        half-way)."""
        n = len(supervisor.tendon_names)
        supervisor.set_limits(
            np.full(n, self.displacement_lower_limit),
            np.full(n, self.displacement_upper_limit),
            self.tension_limit,
            self._timeout,
        )
        supervisor.set_max_speed(self._speed)

    @property
    def _timeout(self) -> float:
        return math.inf if self.command_timeout == 0 else self.command_timeout

    @property
    def _speed(self) -> float:
        return math.inf if self.max_setpoint_speed == 0 else self.max_setpoint_speed


class DriveSupervisor(SupervisorReport):
    """Safety logic between the ``tendon_drive`` node and a :class:`TendonDriveBackend`.

    States and transitions::

        DISABLED --enable()--> ENABLED --disable()--> DISABLED
        ENABLED  --measured tension > tension_limit (update)--> FAULT(tension_limit), motors on,
        holding ENABLED  --backend.enabled became False by itself (update)-->
        FAULT(drive_disabled), motors off
        any      --estop()--> FAULT(estop), motors off
        FAULT    --disable()--> FAULT, motors off
        FAULT    --reset_fault(), every tension <= limit--> ENABLED (holding) if tension_limit with
        motors on,
                                                           else DISABLED
        ENABLED: not stale --no command for command_timeout (update)--> stale (holding)
        --command()--> not stale any --loop_stalled() (the LoopWatchdog disabled the motors)-->
        FAULT(loop_timeout), motors off any --restore_fault(reason) (latched before this supervisor
        existed)--> FAULT(reason), motors off

    * **DISABLED** (initial; construction disables the backend): motors off. Commands are checked
      and clipped but
      not applied. ``enable()`` powers the motors holding the *measured*
      positions (so enabling never moves a tendon) and -> ENABLED.
    * **ENABLED**: each :meth:`command` is clipped to the displacement limits
      and written to the backend. Watchdog: once a command has been received,
      if none arrives for ``command_timeout`` [s] (checked in :meth:`update`),
      the slew stops and the drive holds its current set-points (bumpless: see
      the module docstring) and ``stale_command`` is reported, naming the
      command input and its age, until the next command. Before the first
      command after enabling the drive holds the enable position; that is not
      stale.
    * **FAULT** (latched): ``tension_limit`` when any measured tension exceeds
      ``tension_limit`` [N] in :meth:`update`: the slew stops, the motors stay
      on and hold the current set-points (bumpless; dropping torque under load
      would let the catheter spring back); ``estop`` after
      :meth:`estop`: the motors are disabled at once. Commands are refused.
      ``disable()`` is allowed (motors off, fault stays latched).
      ``drive_disabled`` when the backend reports itself disabled while the
      supervisor had it enabled (a hardware drive fault or bus loss).
      ``loop_timeout`` after :meth:`loop_stalled` (the :class:`LoopWatchdog`
      found the loop stopped and disabled the motors).
      ``reset_fault()`` clears it only when every measured tension is at or
      below the limit (if holding keeps a tendon over the limit, disable first
      to let the tendons relax, then reset): a tension fault with the motors
      still on returns to ENABLED holding the set-points held since the fault
      (waiting for a fresh command), anything else to DISABLED.

    Refused commands (bad messages the node reports with :meth:`refused`, and
    commands while DISABLED or in FAULT) are kept: the last one's reason and
    time are in the status key-values (``last_refused_command``,
    ``last_refused_command_age_s``, ``refused_commands``) until the next
    refusal, and after a refused message the status is at least WARN, naming
    the reason, for :data:`REFUSAL_REPORT_PERIOD`.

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
    command_name : str
        Name of the command input in messages (the node: ``tendon_command``).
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
        command_name: str = "command",
    ) -> None:
        self.backend = instance("backend", backend, TendonDriveBackend)
        self.tendon_names = tuple(backend.tendon_names)
        self._target: np.ndarray | None = None
        n = len(self.tendon_names)
        self._feedforward = np.zeros(n)  # [N] in force (written to the backend)
        self._ff_target = np.zeros(
            n
        )  # [N] the target's, in force once the set-points reach the target
        self._ff_note = ""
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
        self.command_name = str(command_name)
        self._refused_reason = ""
        self._refused_time: float | None = None
        self._refused_count = 0
        self._refused_warn = False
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
        """``"tension_limit"``, ``"estop"``, ``"drive_disabled"``, ``"loop_timeout"`` or ``""``."""
        return self._fault_reason

    @property
    def fault_detail(self) -> str:
        """What the latched fault says more (e.g. which tendon, by how much); ``""`` without a
        fault."""
        return self._fault_detail

    @property
    def setpoints(self) -> np.ndarray:
        """Set-points last written to the backend [m]."""
        return self._setpoints.copy()

    @property
    def target(self) -> np.ndarray:
        """Set-points the drive is moving to [m]: the last command, clipped (the set-points follow
        at
        ``max_speed``)."""
        return self._target.copy()

    @property
    def feedforward(self) -> np.ndarray:
        """Feed-forward tensions in force [N] (written to the backend)."""
        return self._feedforward.copy()

    @property
    def feedforward_target(self) -> np.ndarray:
        """Feed-forward tensions [N] of the target: in force once the set-points reach it."""
        return self._ff_target.copy()

    @property
    def last_refused(self) -> tuple[str, float | None]:
        """``(reason, time [s])`` of the last refused command (``("", None)`` if none yet)."""
        return self._refused_reason, self._refused_time

    @property
    def refused_count(self) -> int:
        """Commands refused so far (bad messages and commands while disabled or faulted)."""
        return self._refused_count

    @property
    def message(self) -> str:
        """Human-readable outcome of the last transition request (for service responses)."""
        return self._message

    # -------------------------------------------------------- transitions
    def enable(self) -> bool:
        """Power the motors holding the measured positions; False (and no change) while in FAULT,
        and False with
        fault ``drive_disabled`` latched (the backend's ``fault`` as its detail) if the backend
        stayed disabled."""
        if self._mode is DriveMode.FAULT:
            self._message = (
                f"enable refused: fault {self._fault_reason} latched ({self._fault_detail}); "
                "reset it first"
            )
            return False
        if self._mode is DriveMode.DISABLED:
            self.backend.enable()
            if not self.backend.enabled:
                # the drives refused (a CiA 402 node that never reached operation enabled): say so,
                # never "enabled"
                detail = self.backend.fault or "the backend did not enable its motors"
                self._latch(FAULT_DRIVE, detail)
                self._message = f"enable failed: {detail}; reset the fault, then enable"
                return False
            # motors were off (no load error held): servo to where the tendons are, so enabling
            # moves nothing
            self._write(self.backend.read().positions)
            self._drop_feedforward(
                True, ""
            )  # the enable hold carries no model tension (enable() clears it too)
            self._target = self._setpoints.copy()
            self._last_command_time = None
            self._stale = False
            self._mode = DriveMode.ENABLED
        self._message = "enabled"
        return True

    def disable(self) -> None:
        """Motors off (allowed in every state; a latched fault stays latched)."""
        self.backend.disable()
        self._drop_feedforward(
            False, "motors disabled: none"
        )  # no effect with the motors off; enable() starts without
        if self._mode is DriveMode.ENABLED:
            self._mode = DriveMode.DISABLED
        self._stale = False
        self._message = (
            "disabled"
            if self._mode is DriveMode.DISABLED
            else f"disabled; fault {self._fault_reason} latched"
        )

    def estop(self) -> None:
        """Emergency stop: disable the motors now and latch the ``estop`` fault until
        :meth:`reset_fault`."""
        self.backend.disable()
        self._latch(FAULT_ESTOP, "emergency stop")
        self._message = "emergency stop: motors disabled, fault latched"

    def loop_stalled(self, detail: str) -> None:
        """The loop stopped (the :class:`LoopWatchdog` tripped): motors off, latch
        ``loop_timeout``.

        The watchdog has already disabled the backend from its own thread;
        this records it, whatever the mode, so that the drive does not resume
        as if nothing had happened (reset the fault, then enable).
        """
        self.backend.disable()
        self._latch(FAULT_LOOP, detail)
        self._message = f"loop stalled: motors disabled, fault latched ({detail})"

    def restore_fault(self, reason: str, detail: str) -> None:
        """Latch a fault latched before this supervisor existed: motors off, latched until
        :meth:`reset_fault`.

        The ``tendon_drive`` node keeps a latched fault across its lifecycle transitions (cleanup
        and configure build a fresh supervisor); only ``~/reset_fault`` clears it.
        """
        if reason not in FAULTS:
            raise ValueError(f"reason: expected one of {', '.join(FAULTS)}, got {reason!r}")
        self.backend.disable()
        self._latch(reason, str(detail))
        self._message = f"fault {reason} latched ({detail}): motors disabled"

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
            self._message = (
                f"reset refused: tension above the {self.tension_limit} N limit on "
                f"{', '.join(over)}; "
                "disable the motors to let the tendons relax, then reset"
            )
            return False
        if self._fault_reason == FAULT_TENSION and self.backend.enabled:
            self._hold()  # bumpless: the set-points held since the fault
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
    def set_limits(
        self,
        lower_limits: object,
        upper_limits: object,
        tension_limit: float,
        command_timeout: float,
    ) -> None:
        """Set the displacement limits [m], the hard tension limit [N] and the watchdog timeout
        [s].

        All are validated before any is changed (ValueError naming the field);
        they apply from the next :meth:`command` / :meth:`update`.
        """
        n = len(self.tendon_names)
        lower = as_vector("lower_limits", lower_limits, n, unit="m")
        upper = as_vector("upper_limits", upper_limits, n, unit="m")
        if (lower >= upper).any():
            bad = [self.tendon_names[j] for j in np.flatnonzero(lower >= upper)]
            raise ValueError(
                f"lower_limits, upper_limits: expected lower < upper for every tendon, not so for "
                f"{', '.join(bad)}"
            )
        tension = positive_number("tension_limit", tension_limit, "N")
        if (
            isinstance(command_timeout, bool)
            or not isinstance(command_timeout, (int, float, np.number))
            or math.isnan(command_timeout)
            or command_timeout <= 0
        ):
            raise ValueError(
                "command_timeout: expected a duration > 0 [s] (inf: no watchdog), got "
                f"{command_timeout!r}"
            )
        self.lower_limits, self.upper_limits = lower, upper
        self.tension_limit = tension
        self.command_timeout = float(command_timeout)
        if self._target is not None:  # a tightened limit applies to where the drive is going, now
            target = np.clip(self._target, lower, upper)
            if not np.array_equal(target, self._target):
                # the model's tensions were for the target, not for the limit it is pulled in to
                self._ff_target = np.zeros(n)
                self._ff_note = "target pulled in by a tightened limit: no feed-forward"
            self._target = target
            self._ff_target = np.minimum(self._ff_target, tension)
            if self._mode is DriveMode.ENABLED:
                self._sync_feedforward()

    def set_max_speed(self, max_speed: float) -> None:
        """Largest set-point speed [m/s] (``inf``: a command applies at once).

        Bounds every set-point change, including the step from the held
        position to a commander's current command after enable or reset.
        """
        self.max_speed = (
            positive_number("max_speed", max_speed, "m/s") if max_speed != math.inf else math.inf
        )

    def command(self, positions: object, now: float, tensions: object = None) -> CommandReport:
        """Commanded tendon displacements [m] at time ``now`` [s] (the node's clock), with their
        model tensions.

        Clipped to ``[lower_limits, upper_limits]`` and written to the backend
        when ENABLED (this also clears the watchdog); otherwise reported as not
        applied. ``tensions`` [N] (None: none) become the feed-forward of these
        set-points, bounded and dropped as the module docstring says.

        Raises
        ------
        ValueError
            On a wrong length, NaN or inf in either, or a negative tension
            (below ``-FEEDFORWARD_NEGATIVE_TOLERANCE``); nothing changes (the
            last good set-points and feed-forward stay in force).
        """
        requested = as_vector("positions", positions, len(self.tendon_names), unit="m")
        feedforward = self._check_tensions(tensions)
        now = _time("now", now)
        setpoints = np.clip(requested, self.lower_limits, self.upper_limits)
        clipped = tuple(self.tendon_names[j] for j in np.flatnonzero(setpoints != requested))
        self._clipped = clipped
        if self._mode is not DriveMode.ENABLED:
            reason = (
                f"fault {self._fault_reason} latched"
                if self._mode is DriveMode.FAULT
                else "motors disabled"
            )
            self.refused(reason, now, warn=False)  # the mode is WARN/ERROR already and says why
            return CommandReport(False, requested, setpoints, clipped, reason)
        note = ""
        if clipped and feedforward.any():
            feedforward, note = (
                np.zeros(len(feedforward)),
                (
                    "no feed-forward: command clipped to the displacement limits "
                    f"({', '.join(clipped)}), its model "
                    "tensions are not those of the clipped set-points"
                ),
            )
        elif (feedforward > self.tension_limit).any():
            over = [self.tendon_names[j] for j in np.flatnonzero(feedforward > self.tension_limit)]
            feedforward = np.minimum(feedforward, self.tension_limit)
            note = (
                f"feed-forward bounded by the {self.tension_limit:g} N tension limit: "
                f"{', '.join(over)}"
            )
        self._target = setpoints
        self._ff_target, self._ff_note = feedforward, note
        if self.max_speed == math.inf:
            self._write(setpoints)
        self._sync_feedforward()
        self._last_command_time = now
        self._stale = False
        return CommandReport(
            True,
            requested,
            setpoints,
            clipped,
            feedforward=feedforward.copy(),
            feedforward_note=note,
        )

    def refused(self, reason: str, now: float, warn: bool = True) -> None:
        """Record a command refused before it reached :meth:`command` (e.g. a malformed message) at
        ``now`` [s].

        Kept in the status key-values until the next refusal; with ``warn`` the status is also
        WARN, naming the reason, for :data:`REFUSAL_REPORT_PERIOD` (see the class docstring).
        """
        self._refused_reason = str(reason)
        self._refused_time = _time("now", now)
        self._refused_warn = bool(warn)
        self._refused_count += 1

    def update(self, now: float) -> SupervisorStatus:
        """Read the backend, apply the tension limit and the watchdog, and report.

        Call once per node tick, after ``backend.advance(period)``.
        """
        now = _time("now", now)
        state = self.backend.read()
        self._last = state
        over = self._over_tension(state)
        if self._mode is DriveMode.ENABLED and not self.backend.enabled:
            self._latch(
                FAULT_DRIVE,
                self.backend.fault or "the backend disabled itself (drive fault or bus loss)",
            )
        if over and self._mode is not DriveMode.FAULT:
            self._latch(
                FAULT_TENSION,
                ", ".join(
                    f"{name} {state.tensions[self.tendon_names.index(name)]:.3g} N"
                    for name in over
                )
                + f" > {self.tension_limit:g} N",
            )
            if self.backend.enabled:
                self._hold()  # bumpless: keep the set-points, motors stay on
                # ...but without feed-forward: the held tendons relax by r^2 T_ff / kp, towards
                # less tension
                self._drop_feedforward(True, self._ff_note)
        if (
            self._mode is DriveMode.ENABLED
            and not self._stale
            and self._last_command_time is not None
            and now - self._last_command_time > self.command_timeout
        ):
            self._stale = True
            # bumpless: a stale-then-fresh command of the same displacements moves nothing
            self._hold()
        if self._mode is DriveMode.ENABLED and not np.array_equal(self._target, self._setpoints):
            if self.max_speed == math.inf:
                self._write(
                    self._target
                )  # e.g. a tightened limit: never keep a set-point beyond it
            elif self._last_update is not None:
                step = self.max_speed * max(now - self._last_update, 0.0)
                self._write(self._setpoints + np.clip(self._target - self._setpoints, -step, step))
        if self._mode is DriveMode.ENABLED:
            self._sync_feedforward()
        self._last_update = now
        return self._status(state, over, now)

    # ------------------------------------------------------------ helpers
    def _latch(self, reason: str, detail: str) -> None:
        self._drop_feedforward(
            False, f"fault {reason}: none"
        )  # a tension fault with the motors on writes it (update)
        self._mode = DriveMode.FAULT
        self._fault_reason = reason
        self._fault_detail = detail
        self._stale = False

    def _hold(self) -> None:
        """Bumpless hold: stop the slew at the current set-points (within the limits); nothing is
        re-servoed.

        Set-points are within the limits except right after a limit was tightened; the target is
        then the nearest limit, which the set-points reach at ``max_speed`` while ENABLED.
        """
        target = np.clip(self._setpoints, self.lower_limits, self.upper_limits)
        if not np.array_equal(target, self._target):
            # stopped short of the target: the feed-forward stays the one in force (the slew's
            # smaller one)
            self._ff_target = np.minimum(self._feedforward, self._ff_target)
        self._target = target

    def _write(self, positions: np.ndarray) -> None:
        self._setpoints = np.array(positions, dtype=float)
        self.backend.write_setpoints(self._setpoints)

    def _check_tensions(self, tensions: object) -> np.ndarray:
        """A command's model tensions [N] as the feed-forward vector (None: zeros); ValueError
        naming the tendons."""
        n = len(self.tendon_names)
        if tensions is None:
            return np.zeros(n)
        t = numeric_array("tensions", tensions, f"{n} feed-forward tensions [N]")
        if t.shape != (n,):
            raise ValueError(
                f"{self.command_name}: feed-forward tensions (effort): expected {n} values "
                "[N], one per "
                f"tendon ({', '.join(self.tendon_names)}), or none, got {t.size}"
            )
        bad = [
            self.tendon_names[j]
            for j in np.flatnonzero(~np.isfinite(t) | (t < -FEEDFORWARD_NEGATIVE_TOLERANCE))
        ]
        if bad:
            raise ValueError(
                f"{self.command_name}: feed-forward tensions (effort) of "
                f"{', '.join(bad)}: expected "
                f"finite values >= 0 [N] (a tendon only pulls), got {t.tolist()}"
            )
        return np.maximum(t, 0.0)

    def _sync_feedforward(self) -> None:
        """The feed-forward that goes with the set-points now: the target's once reached, else the
        smaller one."""
        if np.array_equal(self._setpoints, self._target):
            wanted = self._ff_target
        else:
            wanted = np.minimum(self._feedforward, self._ff_target)
        if not np.array_equal(wanted, self._feedforward):
            self.backend.write_feedforward(wanted)
            self._feedforward = wanted.copy()

    def _drop_feedforward(self, write: bool, note: str) -> None:
        """No feed-forward from now on (until a command brings one); ``write``: tell the backend
        (motors on)."""
        n = len(self.tendon_names)
        self._ff_target = np.zeros(n)
        self._ff_note = note
        if write:
            self.backend.write_feedforward(None)
        self._feedforward = np.zeros(n)

    def _over_tension(self, state: DriveState) -> tuple[str, ...]:
        return tuple(
            self.tendon_names[j] for j in np.flatnonzero(state.tensions > self.tension_limit)
        )


def _time(name: str, value: object) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.number))
        or not math.isfinite(value)
    ):
        raise ValueError(f"{name}: expected a finite time [s], got {value!r}")
    return float(value)
