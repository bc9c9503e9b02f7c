"""The tendon-drive backend interface: what the ``tendon_drive`` node talks to.

A backend is the boundary between the ROS node (and its safety supervisor,
:class:`~catheter_control.drive.supervisor.DriveSupervisor`) and the
actuators: one position-controlled spool per tendon, each with an encoder and
a torque sensor (Camarillo et al. 2009, §IV-A). :class:`SimDriveBackend
<catheter_control.drive.sim.SimDriveBackend>` simulates it; a hardware driver
(e.g. EtherCAT motor drives in cyclic synchronous position mode plus torque
sensor channels) subclasses :class:`TendonDriveBackend` and implements every
abstract member below. Nothing here imports ROS.

Conventions (every backend, every array)
----------------------------------------
* One element per tendon, in the order of :attr:`TendonDriveBackend.tendon_names`,
  which is the catheter model's tendon order (proximal to distal).
* Displacement ``y`` [m] is the tendon displacement at the spool, ``spool
  radius x spool angle``: **positive = tendon pulled** (wound onto the spool).
  Zero is the homed position (every tendon just taut, the catheter straight);
  homing is the driver's job, before or in ``activate()`` (or ``__init__``).
* Velocity [m/s] is ``dy/dt`` (positive while pulling).
* Tension [N] is **positive when the tendon pulls** on the spool; a tendon
  cannot push, so a real sensor's small negative readings are noise/bias and
  are reported as measured (not clipped), so that the bias stays observable.
  Torque sensors measure ``tension x spool radius``; the backend divides.
* Motor torque [N m] is at the spool shaft (after any gearbox), positive in
  the pulling direction.
* Times [s] are the backend's own clock (hardware: the drive bus's distributed
  clock or ``time.monotonic()``; simulation: simulated time).

Threading: a backend is used from one thread (the node's executor), with
two exceptions that must be thread-safe: ``disable()`` and reading
``enabled`` are also called from the supervisor's loop watchdog
(:class:`~catheter_control.drive.watchdog.LoopWatchdog`), a thread of its
own that disables the motors when the node's loop stops, possibly while that
loop is inside another backend call (``advance``, ``read``...). ``disable()``
must therefore take effect without waiting for the other call to finish
(e.g. set a flag the servo loop or the bus cycle checks, or write the drives'
"disable operation" control word from the calling thread), and the other
calls must tolerate it happening at any moment. Everything else need not be
thread-safe.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

from ..model import BeamConfigurationModel
from ..model.schema import ParameterSet, Schema


@dataclass(frozen=True)
class DriveState:
    """One reading of every tendon drive (see the module docstring for conventions).

    Attributes
    ----------
    stamp : float
        Time of the reading [s], backend clock (simulated time in simulation).
    positions : ndarray, shape (n,)
        Encoder tendon displacements [m], positive = pulled (quantized to counts).
    velocities : ndarray, shape (n,)
        Tendon velocities [m/s] (the drive's encoder velocity estimate).
    tensions : ndarray, shape (n,)
        Tendon tensions [N] from the torque sensors, positive = pulling (with the
        sensors' noise and bias; may be slightly negative).
    motor_torques : ndarray, shape (n,)
        Motor torques at the spool shafts [N m]; zero while disabled.
    """

    stamp: float
    positions: np.ndarray
    velocities: np.ndarray
    tensions: np.ndarray
    motor_torques: np.ndarray


class TendonDriveBackend(abc.ABC):
    """Position-controlled tendon spools: the interface a drive implements.

    Life cycle, one call per transition of the ``tendon_drive`` lifecycle node
    (:mod:`catheter_control.nodes.tendon_drive`, :mod:`catheter_control.ros.lifecycle`)::

        construct / from_parameters   no I/O in the constructor (from_parameters may configure)
        configure()                   on_configure: open the hardware (bus, probe, set-up); motors
        off activate()                    on_activate: start the process data, home; motors still
        off
          enable() -> write_setpoints / advance / read at the node's rate -> disable()
        deactivate()                  on_deactivate: motors off (default: disable())
        cleanup()                     on_cleanup: release the hardware (default: close())

    ``close()`` (shutdown, error processing) releases from any state. The
    defaults of ``configure``/``activate`` do nothing, so a backend written
    before they existed (ready once constructed) works unchanged; a backend
    that has them must also work when its other calls come without them
    (configure and activate on first use). The backend's own servo loop (the drive
    firmware, or the simulated PD servo) tracks the last set-points between
    calls; the backend does **no** safety logic of its own beyond what the
    hardware enforces (limits, tension faults and the command watchdog are the
    supervisor's), but it must make ``disable()`` immediate and reliable,
    because the supervisor's emergency stop is ``disable()``.

    Subclass contract
    -----------------
    ``configure()``, ``activate()`` (optional)
        Open the hardware, then start its cyclic data (above); idempotent;
        raise ValueError naming the parameter (or the device) that fails,
        having released what they opened. Defaults: nothing.
    ``deactivate()``, ``cleanup()`` (optional)
        Motors off (default :meth:`disable`); release (default :meth:`close`).
    ``tendon_names``
        Tuple of tendon names, fixed for the life of the backend.
    ``enable()``
        Power the motor amplifiers and servo to the *current measured*
        positions (set-points := encoder positions, feed-forward := 0), so
        enabling never moves a tendon. Idempotent.
    ``disable()``
        Motors produce no torque from the next servo cycle on (amplifiers off
        or torque command zero; brakes on if fitted). Must succeed in any state,
        be idempotent and **thread-safe**: it may be called from the loop
        watchdog's thread while another call runs on the node's (see
        Threading above). Encoders and torque sensors keep being read.
    ``enabled``
        True between a successful ``enable()`` and ``disable()``/``close()``;
        a hardware driver also returns False when a drive has dropped out of
        operation on its own (drive fault, bus loss).
    ``write_setpoints(positions_m)``
        Position set-points [m], one per tendon, already clipped to the limits
        by the caller; hold until replaced. Must raise ValueError on a wrong
        length or non-finite value (never pass NaN to a drive). While disabled
        they are stored but produce no torque, and ``enable()`` overwrites them.
    ``write_feedforward(tensions_n)`` (optional)
        Tension feed-forward [N] for the set-points last written, one per
        tendon (the tension the catheter model predicts there; ``None`` = none,
        i.e. zero): a backend whose servo takes a torque offset (CiA 402
        "torque offset", or the simulated PD servo) adds ``spool radius x
        tension`` to its motor torque, bounded by its torque limit, so the
        servo need not lag its set-point to carry the load. Held until
        replaced; cleared by ``enable()``; no effect while disabled. Must raise
        ValueError on a wrong length, a NaN/inf or a negative value. A backend
        that supports it sets the class attribute ``supports_feedforward =
        True``; the default implementation ignores the feed-forward (after
        checking it), so a backend written before it existed keeps working.
    ``read() -> DriveState``
        The latest sample of every channel; non-blocking (hardware: the last
        process-data frame, not a new bus transaction), and must not change
        the set-points.
    ``advance(duration_s)``
        Let ``duration_s`` [s] of backend time pass. Simulation: integrate that
        much simulated time in fixed servo steps. Hardware: a no-op (real time
        passes by itself; the drives servo on their own), so that the node's
        tick (``advance``, supervisor ``update``, publish) is the same for both.
    ``close()``
        Disable the motors and release the hardware; idempotent. Afterwards
        every other call may raise RuntimeError.

    Construction from parameters (how ``tendon_drive`` builds a backend by name)
    ------------------------------------------------------------------------------
    ``parameter_sets(model)`` (classmethod)
        The backend's own ROS parameters: :class:`~catheter_control.model.schema.ParameterSet`
        s (prefix, schema, defaults). ``tendon_drive`` declares them on itself
        (``-p kp:=2.0``, ``rod.*``...), so a backend's parameters are
        documented, typed and range-checked like the node's own.
    ``from_parameters(model, values)`` (classmethod)
        A backend for ``model`` from ``{prefix: {name: value}}`` of those sets;
        ValueError naming the parameter if they do not make a drive.
    ``shared_schemas()`` (classmethod, optional)
        ``{prefix: schema}`` of parameter sets the backend shares with every
        node (the ``sim`` backend's ``rod.*``): a parameter file gives them
        under ``/**``, so every node accepts their names
        (:func:`~catheter_control.drive.registry.shared_schemas`). Default: none.
    ``set_parameters(values)``
        Apply a live change of the backend's non-read-only parameters
        (``{full name: value}``, e.g. ``kp`` or ``lab.gain``); validate everything
        first and raise ValueError with nothing changed if any value is refused.
    ``status_values()``
        Key-values for ``/diagnostics`` (e.g. bus state, simulated time).
    ``true_backbone()``
        Ground truth: ``(positions (N, 3) [m], rotations (N, 3, 3))`` of the
        catheter's backbone, ``N = m K + 1`` nodes, K per section (a simulation
        knows it; hardware returns None, the default).
    ``notice`` (optional)
        A permanent message the node appends to every status message, at
        least WARN (``backend: auto`` on the simulation: "simulated: no
        hardware attached"); None, the default, for none.
    ``fault`` (optional)
        Why ``enabled`` turned False on its own (which drive, its error code,
        a lost heartbeat...), for the supervisor's ``drive_disabled`` detail;
        None, the default, when nothing dropped out.

    Backends are context managers: ``with Backend(...) as drive:`` closes on exit.
    Backends are found by name through the entry-point group
    ``catheter_control.drive_backends`` (:mod:`catheter_control.drive.registry`).
    """

    #: Whether :meth:`write_feedforward` reaches the servos (False: the default, which ignores it).
    supports_feedforward: ClassVar[bool] = False

    @property
    @abc.abstractmethod
    def tendon_names(self) -> tuple[str, ...]:
        """Tendon names, in the order of every array."""

    @property
    @abc.abstractmethod
    def enabled(self) -> bool:
        """True while the motors are powered and servoing to the set-points."""

    @abc.abstractmethod
    def enable(self) -> None:
        """Power the motors and hold the current measured positions (set-points := positions)."""

    @abc.abstractmethod
    def disable(self) -> None:
        """Make the motors produce no torque, immediately; always succeeds; thread-safe (any
        thread, any time)."""

    @abc.abstractmethod
    def write_setpoints(self, positions_m: np.ndarray) -> None:
        """Set-point tendon displacements [m], one per tendon (positive = pulled).

        Raises
        ------
        ValueError
            On a wrong length or a NaN/inf value.
        """

    def write_feedforward(self, tensions_n: np.ndarray | None) -> None:
        """Tension feed-forward [N] per tendon for the set-points last written; None = none (zero).

        Default: checked, then ignored (:attr:`supports_feedforward` is False);
        a backend whose servo takes a torque offset overrides both.

        Raises
        ------
        ValueError
            On a wrong length, a NaN/inf or a negative value.
        """
        check_feedforward(tensions_n, self.n_tendons)

    @abc.abstractmethod
    def read(self) -> DriveState:
        """The latest reading of encoders, velocities, torque sensors and motor torques."""

    @abc.abstractmethod
    def advance(self, duration_s: float) -> None:
        """Let ``duration_s`` [s] of backend time pass (simulation: integrate; hardware: no-op).

        Raises
        ------
        ValueError
            If ``duration_s`` is negative or not finite.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Disable the motors and release the backend (idempotent)."""

    # ------------------------------------------------ lifecycle (defaults: the contract before it)
    def configure(self) -> None:
        """Open the hardware, motors off (``tendon_drive``'s configure transition); nothing by
        default."""

    def activate(self) -> None:
        """Start the cyclic data, motors off (``tendon_drive``'s activate transition); nothing by
        default."""

    def deactivate(self) -> None:
        """Motors off (``tendon_drive``'s deactivate transition): :meth:`disable` by default."""
        self.disable()

    def cleanup(self) -> None:
        """Release the hardware (``tendon_drive``'s cleanup transition): :meth:`close` by
        default."""
        self.close()

    # ------------------------------------------------ construction and extras
    @classmethod
    def parameter_sets(cls, model: BeamConfigurationModel) -> tuple[ParameterSet, ...]:
        """The backend's own parameters (none by default)."""
        return ()

    @classmethod
    def shared_schemas(cls) -> dict[str, Schema]:
        """``{prefix: schema}`` of the parameter sets shared with every node (none by default)."""
        return {}

    @classmethod
    def from_parameters(
        cls, model: BeamConfigurationModel, values: Mapping[str, Mapping[str, Any]]
    ) -> "TendonDriveBackend":
        """A backend for ``model`` from the values of :meth:`parameter_sets` (``{prefix: {name:
        value}}``).

        Raises
        ------
        ValueError
            Naming the parameter that does not make a drive.
        """
        raise NotImplementedError(
            f"{cls.__name__}: from_parameters is not implemented; a backend registered "
            "under catheter_control.drive_backends must build itself from its parameters"
        )

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Apply a live change of the backend's own parameters; ValueError with nothing changed if
        refused."""
        if values:
            raise ValueError(f"{', '.join(values)}: {type(self).__name__} has no live parameters")

    def status_values(self) -> dict[str, object]:
        """Key-values for ``/diagnostics`` (none by default)."""
        return {}

    def true_backbone(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Ground truth backbone ``(positions, rotations)`` where the backend knows it
        (simulation), else None."""
        return None

    @property
    def notice(self) -> str | None:
        """A permanent message about what this backend is (None by default).

        E.g. ``backend: auto`` running the simulation because no drive answered: "simulated: no
        hardware attached". The node appends it to every status message and raises the level to at
        least WARN.
        """
        return None

    @property
    def fault(self) -> str | None:
        """Why the backend dropped out of operation by itself (None by default and while nothing
        did).

        A hardware backend whose ``enabled`` turned False on its own (a drive fault with its error
        code, a lost heartbeat, a stopped process-data stream) says here which drive and why; the
        supervisor puts it in the ``drive_disabled`` fault's detail.
        """
        return None

    @property
    def n_tendons(self) -> int:
        """Number of tendons."""
        return len(self.tendon_names)

    def __enter__(self) -> "TendonDriveBackend":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_duration(duration_s: object) -> float:
    """The time :meth:`TendonDriveBackend.advance` is asked to let pass [s]: finite, >= 0.

    Raises
    ------
    ValueError
        Naming ``duration_s``: not a number (a bool included), NaN/inf, or negative.
    """
    if (
        isinstance(duration_s, bool)
        or not isinstance(duration_s, (int, float, np.number))
        or not math.isfinite(duration_s)
        or duration_s < 0
    ):
        raise ValueError(f"duration_s: expected a finite duration >= 0 [s], got {duration_s!r}")
    return float(duration_s)


def check_feedforward(tensions_n: object, n: int) -> np.ndarray:
    """Feed-forward tensions [N] as a float vector of ``n`` finite values >= 0 (None: zeros).

    Raises
    ------
    ValueError
        Naming ``tensions_n``: a wrong length, a NaN/inf or a negative value.
    """
    if tensions_n is None:
        return np.zeros(n)
    try:
        t = np.asarray(tensions_n, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"tensions_n: expected {n} feed-forward tensions [N], got {tensions_n!r}"
        ) from None
    if t.shape != (n,):
        raise ValueError(
            f"tensions_n: expected {n} feed-forward tensions [N], one per tendon, got "
            f"shape {t.shape}"
        )
    if not np.isfinite(t).all():
        raise ValueError(
            f"tensions_n: expected finite feed-forward tensions [N], got {t.tolist()}"
        )
    if (t < 0).any():
        raise ValueError(
            f"tensions_n: expected feed-forward tensions >= 0 [N] (a tendon only pulls), got "
            f"{t.tolist()}"
        )
    return t
