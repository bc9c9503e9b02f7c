"""The simulated tendon drive: PD-servoed spools pulling the tendons of a simulated catheter."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from ..model import BeamConfigurationModel
from ..model.checks import as_vector, instance, numeric_array
from ..model.schema import ParameterSet, ParameterSpec, Schema
from ..sim.camera import sampled_backbone
from ..sim.catheter import CatheterState, LinearCatheter, SimulatedCatheter
from ..sim.rod import ROD_PARAMETER_PREFIX, ROD_SCHEMA, CosseratCatheter, RodParameters
from ..sim.spool import SpoolServos
from .backend import DriveState, TendonDriveBackend, check_duration, check_feedforward
from .spool import SPOOL_SCHEMA, SpoolParameters

if (
    TYPE_CHECKING
):  # the CANopen protocol (and its library) is imported only with the simulated CiA 402 drives
    from .cia402 import Cia402Scaling

#: The simulated catheters the ``sim`` backend can drive.
PLANTS = ("linear", "cosserat")
#: The simulation's own parameters, beside :data:`~catheter_control.drive.spool.SPOOL_SCHEMA` (and
#: ``rod.*``).
SIM_SCHEMA: Schema = (
    ParameterSpec("torque_sensor_noise", "double", "torque sensor noise, std", "N", 0.0, 1e3),
    ParameterSpec("torque_sensor_bias", "double", "torque sensor bias", "N", -1e3, 1e3),
    ParameterSpec("seed", "integer", "seed of the simulated sensor noise", "", 0, (1 << 63) - 1),
    ParameterSpec(
        "plant",
        "string",
        "simulated catheter: the slack-aware beam model or a Cosserat rod",
        choices=PLANTS,
    ),
    ParameterSpec(
        "plant_rate",
        "double",
        "Cosserat plant: rod solves per second (tangent compliance in between)",
        "Hz",
        1.0,
        1e5,
    ),
    ParameterSpec(
        "plant_gravity",
        "double_array",
        "Cosserat plant: gravitational acceleration in catheter_base",
        "m/s^2",
    ),
    ParameterSpec(
        "max_advance_wall_time",
        "double",
        "wall-clock budget of one advance(): the servo steps beyond it "
        "are dropped (simulated time falls behind), so a slow plant never stalls the drive "
        "loop; keep it "
        "below the drive's loop_timeout",
        "s",
        1e-3,
        60.0,
    ),
)
#: Default of ``max_advance_wall_time`` [s]: below the drive node's default ``loop_timeout`` (1 s).
DEFAULT_MAX_ADVANCE_WALL_TIME = 0.1
#: Wall-clock window [s] of :meth:`SimDriveBackend.status_values`' ``real_time_factor``.
REAL_TIME_FACTOR_WINDOW = 1.0
#: Nodes per section of :meth:`SimDriveBackend.true_backbone`.
TRUE_BACKBONE_NODES_PER_SECTION = 40
#: Virtual channels used by simulated CiA 402 drives in this process (python-can's virtual bus is
#: per process).
_SIMULATED_CHANNELS: set[str] = set()
_CHANNELS_LOCK = threading.Lock()


class SimDriveBackend(TendonDriveBackend):
    """A :class:`TendonDriveBackend` on simulated spools and a simulated catheter.

    Every servo step (``1/spool.servo_rate``) the catheter gives the tensions
    at the spools' *true* displacements, and the spools take one PD step
    against them (:class:`~catheter_control.sim.spool.SpoolServos`). Time is
    simulated and advances only in :meth:`advance`; nothing sleeps.

    Parameters
    ----------
    catheter : SimulatedCatheter
        The plant (e.g. :class:`~catheter_control.sim.catheter.LinearCatheter`).
    spool : SpoolParameters
        Spool and servo parameters (one spool per tendon).
    torque_sensor_noise : float
        Standard deviation [N] of the Gaussian noise on each tension reading (>= 0).
    torque_sensor_bias : float or array_like, shape (n,)
        Constant bias [N] of the tension readings, one for all or one per tendon.
    seed : int or None
        Seed of the sensor-noise generator (None: fresh entropy).
    max_advance_wall_time : float or None
        Wall-clock budget [s] of one :meth:`advance` (> 0; None: none). Once a call has taken
        longer, its remaining servo steps are dropped: simulated time falls behind real time, as in
        any simulator whose physics cannot keep up, rather than the drive loop stalling behind a
        slow plant (a Cosserat rod's solve). Keep it below the drive's ``loop_timeout``. A call
        overruns it by at most one servo step.
    clock : callable, optional
        The wall clock [s] the budget and the real-time factor are measured on (default
        :func:`time.perf_counter`; a test injects its own).

    Notes
    -----
    The torque sensor measures the shaft torque ``r T``; it is reported as the
    tension ``T + bias + noise`` [N], a new noise sample on every :meth:`read`.

    :meth:`write_feedforward` gives the spools the feed-forward torque
    ``r T_ff`` (positive = pulling, the torque that holds tension ``T_ff``
    against ``J domega/dt = u - b omega - r T``), bounded by
    ``spool.torque_limit``; the servos add it with ``spool.tension_feedforward``
    on (a live parameter: switched off, the feed-forward is kept but not applied).
    """

    supports_feedforward = True

    def __init__(
        self,
        catheter: SimulatedCatheter,
        spool: SpoolParameters = SpoolParameters(),
        torque_sensor_noise: float = 0.01,
        torque_sensor_bias: float | np.ndarray = 0.0,
        seed: int | None = 0,
        max_advance_wall_time: float | None = DEFAULT_MAX_ADVANCE_WALL_TIME,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        instance("catheter", catheter, SimulatedCatheter)
        instance("spool", spool, SpoolParameters)
        self.catheter = catheter
        self.spool_parameters = spool
        self._names = tuple(catheter.tendon_names)
        n = len(self._names)
        if (
            isinstance(torque_sensor_noise, bool)
            or not isinstance(torque_sensor_noise, (int, float, np.number))
            or not math.isfinite(torque_sensor_noise)
            or torque_sensor_noise < 0
        ):
            raise ValueError(
                f"torque_sensor_noise: expected a finite standard deviation >= 0 [N], "
                f"got {torque_sensor_noise!r}"
            )
        self.torque_sensor_noise = float(torque_sensor_noise)
        bias = numeric_array(
            "torque_sensor_bias", torque_sensor_bias, f"a number or {n} numbers [N]"
        )
        self.torque_sensor_bias = as_vector(
            "torque_sensor_bias",
            np.broadcast_to(bias, (n,)) if bias.ndim == 0 else bias,
            n,
            unit="N",
        )
        self._rng = np.random.default_rng(seed)
        budget = max_advance_wall_time
        if budget is not None and (
            isinstance(budget, bool)
            or not isinstance(budget, (int, float, np.number))
            or math.isnan(budget)
            or budget <= 0
        ):
            raise ValueError(
                f"max_advance_wall_time: expected a wall-clock budget > 0 [s] or None "
                f"(no budget), "
                f"got {max_advance_wall_time!r}"
            )
        self.max_advance_wall_time = (
            None if max_advance_wall_time is None else float(max_advance_wall_time)
        )
        if not callable(clock):
            raise ValueError(f"clock: expected a callable returning seconds, got {clock!r}")
        self._clock = clock
        self._dropped_steps = 0  # servo steps asked for but dropped by the budget
        self._overruns = 0  # advance() calls that dropped steps
        self._rtf_window: tuple[float, int] | None = (
            None  # (wall time, steps) at the window's start
        )
        self._real_time_factor = math.nan
        self.spools = SpoolServos(n, spool)
        self._setpoints = np.zeros(n)
        self._feedforward_tensions = np.zeros(n)  # [N], as written
        self._feedforward = np.zeros(
            n
        )  # [N m], r T_ff within the torque limit: what the servos add
        self._enabled = False
        self._closed = False
        self._steps = 0  # servo steps taken; simulated time = steps / rate, exactly
        self._requested_steps = 0.0  # duration asked for, in steps (carries the fraction)
        self._dt = spool.dt
        self._state = self.catheter.state(self.spools.true_displacements)

    # ------------------------------------------------------------ interface
    @property
    def tendon_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def enabled(self) -> bool:
        return self._enabled

    def enable(self) -> None:
        self._check_open()
        if not self._enabled:
            self._setpoints = self.encoder_displacements
            self.write_feedforward(
                None
            )  # the hold of the measured positions carries no model tension
            self._enabled = True

    def disable(self) -> None:
        # Thread-safe by being one flag: advance() reads it at every servo step, so a disable from
        # the loop watchdog's thread takes effect from the next step even in the middle of an
        # advance().
        self._enabled = False

    def write_setpoints(self, positions_m: np.ndarray) -> None:
        self._check_open()
        self._setpoints = as_vector("positions_m", positions_m, len(self._names), unit="m")

    def write_feedforward(self, tensions_n: np.ndarray | None) -> None:
        """Feed-forward tensions [N] (None: zero): the spools add ``r T_ff``, bounded by the torque
        limit."""
        self._check_open()
        tensions = check_feedforward(tensions_n, len(self._names))
        p = self.spool_parameters
        self._feedforward_tensions = tensions
        self._feedforward = np.minimum(p.spool_radius * tensions, p.torque_limit)

    @property
    def feedforward_tensions(self) -> np.ndarray:
        """The feed-forward tensions last written [N] (before the torque-limit bound)."""
        return self._feedforward_tensions.copy()

    @property
    def feedforward_torques(self) -> np.ndarray:
        """The feed-forward torques ``min(r T_ff, torque_limit)`` [N m] the servos add (with
        tension_feedforward on)."""
        return self._feedforward.copy()

    def read(self) -> DriveState:
        self._check_open()
        n = len(self._names)
        noise = (
            self._rng.normal(0.0, self.torque_sensor_noise, n)
            if self.torque_sensor_noise > 0
            else np.zeros(n)
        )
        return DriveState(
            stamp=self.simulated_time,
            positions=self.encoder_displacements,
            velocities=self.spools.velocities,
            tensions=self._state.tensions + self.torque_sensor_bias + noise,
            motor_torques=self.spools.motor_torques,
        )

    # ------------------------------------------------ construction from parameters
    @classmethod
    def parameter_sets(cls, model: BeamConfigurationModel) -> tuple[ParameterSet, ...]:
        """Spool servos and sensors, the plant (``plant``, ``plant_rate``, ``plant_gravity``) and
        ``rod.*``."""
        spool = SpoolParameters()
        defaults = {spec.name: getattr(spool, spec.name) for spec in SPOOL_SCHEMA}
        defaults.update(
            torque_sensor_noise=0.01,
            torque_sensor_bias=0.0,
            seed=0,
            plant="linear",
            plant_rate=100.0,
            plant_gravity=[0.0, 0.0, -9.81],
            max_advance_wall_time=DEFAULT_MAX_ADVANCE_WALL_TIME,
        )
        return (
            ParameterSet("", SPOOL_SCHEMA + SIM_SCHEMA, defaults),
            ParameterSet(
                ROD_PARAMETER_PREFIX,
                ROD_SCHEMA,
                RodParameters.default(model.parameters).to_ros_parameters(),
            ),
        )

    @classmethod
    def shared_schemas(cls) -> dict[str, Schema]:
        """``rod.*``: the Cosserat plant's parameters, which a parameter file gives to every
        node."""
        return {ROD_PARAMETER_PREFIX: ROD_SCHEMA}

    @classmethod
    def from_parameters(
        cls, model: BeamConfigurationModel, values: Mapping[str, Mapping[str, Any]]
    ) -> "SimDriveBackend":
        """The simulated drive of ``model`` from the values of :meth:`parameter_sets`."""
        v = values[""]
        spool = SpoolParameters(**{spec.name: v[spec.name] for spec in SPOOL_SCHEMA})
        gravity = as_vector("plant_gravity", v["plant_gravity"], 3, unit="m/s^2")
        if v["plant"] == "cosserat":
            rod = RodParameters.from_ros_parameters(values[ROD_PARAMETER_PREFIX], model.parameters)
            catheter = CosseratCatheter(
                model,
                rod,
                gravity=gravity.tolist(),
                solve_every=max(1, round(spool.servo_rate / v["plant_rate"])),
            )
        else:
            catheter = LinearCatheter(model)
        return cls(
            catheter,
            spool,
            v["torque_sensor_noise"],
            v["torque_sensor_bias"],
            v["seed"],
            max_advance_wall_time=v.get("max_advance_wall_time", DEFAULT_MAX_ADVANCE_WALL_TIME),
        )

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Live ``kp``, ``kd`` and ``tension_feedforward`` (validated as :class:`SpoolParameters`,
        so an unstable
        servo is refused, with nothing changed)."""
        live = ("kp", "kd", "tension_feedforward")
        unknown = sorted(set(values) - set(live))
        if unknown:
            raise ValueError(
                f"{', '.join(unknown)}: not live parameters of the sim backend "
                f"({', '.join(live)} are)"
            )
        current = self.spool_parameters
        self._set_spool(
            dataclasses.replace(current, **{k: values.get(k, getattr(current, k)) for k in live})
        )

    def status_values(self) -> dict[str, object]:
        """Simulated time [s], servo steps, the tension feed-forward (on/off, the largest torque [N
        m]) and whether the simulation keeps up: ``sim_time_dropped_s`` (simulated time the
        wall-clock budget dropped, in total [s]), ``sim_overruns`` (:meth:`advance` calls that
        dropped steps), ``real_time_factor`` (simulated per wall-clock second over the last
        :data:`REAL_TIME_FACTOR_WINDOW` of wall time between
        :meth:`advance` calls; NaN before the first window) and ``max_advance_wall_time_s``."""
        return {
            "simulated_time": self.simulated_time,
            "servo_steps": self._steps,
            "tension_feedforward": "on" if self.spool_parameters.tension_feedforward else "off",
            "feedforward_torque_max_Nm": float(self._feedforward.max()),
            "sim_time_dropped_s": self.simulated_time_dropped,
            "sim_overruns": self._overruns,
            "real_time_factor": self.real_time_factor,
            "max_advance_wall_time_s": math.inf
            if self.max_advance_wall_time is None
            else self.max_advance_wall_time,
        }

    def true_backbone(self) -> tuple[np.ndarray, np.ndarray]:
        """The plant's true backbone, :data:`TRUE_BACKBONE_NODES_PER_SECTION` nodes per section."""
        state = self._state
        curve = sampled_backbone(
            self.catheter.model, state.configuration, state.curve, TRUE_BACKBONE_NODES_PER_SECTION
        )
        return curve.positions, curve.rotations

    def advance(self, duration_s: float) -> None:
        """Integrate ``duration_s`` [s] of simulated time in whole servo steps, within the
        wall-clock budget.

        The number of steps is ``round(duration_s * servo_rate)``, with the
        rounding remainder carried to the next call, so that after any sequence
        of calls the simulated time is within half a servo period of the total
        duration asked for (and :attr:`simulated_time` is always a whole number
        of periods) -- as long as the plant keeps up. When the call has taken
        more than ``max_advance_wall_time`` of wall-clock time, the steps it has
        not integrated yet are dropped (not caught up on later): simulated time
        falls behind by them, counted in :attr:`simulated_time_dropped` and
        reported by :meth:`status_values`; the spools and the catheter state are
        those of the last step taken. So a call returns within the budget plus
        one servo step's wall time, whatever the plant costs; never an error for it.

        Raises
        ------
        ValueError
            If ``duration_s`` is negative or not finite.
        RuntimeError
            If the catheter cannot produce a state (e.g. its solver did not converge).
        """
        self._check_open()
        check_duration(duration_s)
        self._requested_steps += duration_s * self.spool_parameters.servo_rate
        steps = max(int(round(self._requested_steps)) - self._steps, 0)
        spools, catheter, dt, clock = self.spools, self.catheter, self._dt, self._clock
        budget = math.inf if self.max_advance_wall_time is None else self.max_advance_wall_time
        servo_setpoints = self._setpoints
        start = clock()
        for taken in range(steps):
            if (
                taken and clock() - start > budget
            ):  # the plant cannot keep up: drop the rest, not the drive loop
                dropped = steps - taken
                self._requested_steps -= dropped  # (keeping the fraction carried)
                self._dropped_steps += dropped
                self._overruns += 1
                break
            # Tensions at the displacements at the start of the step (explicit in the load).
            spools.integrate(
                servo_setpoints, self._state.tensions, dt, self._enabled, self._feedforward
            )
            self._state = catheter.state(spools.true_displacements)
            self._steps += 1
        self._track_real_time(clock())

    def _track_real_time(self, now: float) -> None:
        """The real-time factor: simulated time integrated per wall-clock time ``now`` (the end of
        an
        :meth:`advance`) since the window's start (the end of an earlier one), renewed every
        window."""
        if self._rtf_window is None:
            self._rtf_window = (now, self._steps)
            return
        since, steps = self._rtf_window
        if now - since >= REAL_TIME_FACTOR_WINDOW:
            self._real_time_factor = (self._steps - steps) * self._dt / (now - since)
            self._rtf_window = (now, self._steps)

    def set_servo_gains(self, kp: float, kd: float) -> None:
        """Change the PD gains [N m/rad, N m s/rad] of every spool from the next servo step.

        Validated like :class:`SpoolParameters` (an unstable discrete servo is refused) before
        anything changes.
        """
        self._set_spool(dataclasses.replace(self.spool_parameters, kp=kp, kd=kd))

    def _set_spool(self, parameters: SpoolParameters) -> None:
        self.spool_parameters = parameters
        self.spools.parameters = parameters

    def close(self) -> None:
        self._enabled = False
        self._feedforward = np.zeros(len(self._names))
        self._closed = True

    # ----------------------------------------------------------- simulation
    @property
    def simulated_time(self) -> float:
        """Simulated time [s]: servo steps taken divided by the servo rate."""
        return self._steps / self.spool_parameters.servo_rate

    @property
    def simulated_time_dropped(self) -> float:
        """Simulated time [s] :meth:`advance` dropped to stay within ``max_advance_wall_time``, in
        total."""
        return self._dropped_steps / self.spool_parameters.servo_rate

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second over the last window (NaN before the first
        one)."""
        return self._real_time_factor

    @property
    def servo_steps(self) -> int:
        """Servo steps integrated so far."""
        return self._steps

    @property
    def setpoints(self) -> np.ndarray:
        """The set-points the servos track [m]."""
        return self._setpoints.copy()

    def catheter_state(self) -> CatheterState:
        """The true catheter state now (tensions, configuration, slack): ground truth for the
        simulated camera."""
        return self._state

    def true_displacements(self) -> np.ndarray:
        """True (unquantized) tendon displacements [m]: ground truth."""
        return self.spools.true_displacements

    @property
    def encoder_displacements(self) -> np.ndarray:
        """What the encoders read [m]: the quantized spool displacements.

        A drive whose encoder zeros are off is simulated by the plant's own
        ``catheter.tendon_zero_offsets`` (``catheter_sim --plant-params``): both plants place the
        tendons at the reading minus them.
        """
        return self.spools.encoder_displacements

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("SimDriveBackend: the backend is closed")


#: Prefix of the CANopen backend's parameters, named in the messages of
#: :func:`start_simulated_slaves`.
CANOPEN_PREFIX = "canopen"


def start_simulated_slaves(
    model: BeamConfigurationModel,
    node_ids: Sequence[int],
    scaling: Cia402Scaling,
    interface: str,
    channel: str,
    eds: Path,
):
    """Simulated CiA 402 drives for ``model`` on ``virtual:channel``, moving the ``sim`` backend's
    spools and plant.

    The spools have the backend's radius and ``counts_per_rev * gear_ratio`` counts per revolution,
    a torque limit of the rated torque at the spool (``0x6072`` = 1000 per mille), no torque-sensor
    noise, and the linear (slack-aware beam) plant.

    Returns
    -------
    SimulatedCia402Slaves
        Booted (PRE-OPERATIONAL); their ``close()`` frees ``channel`` again.

    Raises
    ------
    ValueError
        Unless ``interface`` is ``virtual``, ``counts_per_rev * gear_ratio`` is a whole number, and
        ``channel`` is not used by other simulated slaves in this process.
    """
    from ..sim.cia402 import SimulatedCia402Slaves  # the CANopen simulation: only for this option

    prefix = CANOPEN_PREFIX
    if interface != "virtual":
        raise ValueError(
            f"{prefix}.simulate_slaves: simulated slaves run only on python-can's virtual "
            "bus in this "
            f"process; expected {prefix}.interface virtual, got {interface!r}"
        )
    spool_counts = scaling.spool_counts_per_rev
    if not float(spool_counts).is_integer():
        raise ValueError(
            f"{prefix}.gear_ratio: the simulated spool encoder needs a whole number of "
            "counts per spool "
            f"revolution; encoder_counts_per_rev x gear_ratio = {spool_counts:g}"
        )
    with _CHANNELS_LOCK:
        if channel in _SIMULATED_CHANNELS:
            raise ValueError(
                f"{prefix}.channel: virtual channel {channel!r} already carries simulated "
                "slaves in this "
                "process; give each drive its own channel"
            )
        _SIMULATED_CHANNELS.add(channel)
    try:
        spool = SpoolParameters(
            spool_radius=scaling.spool_radius,
            encoder_counts_per_rev=int(spool_counts),
            torque_limit=scaling.rated_torque * scaling.gear_ratio,
        )
        plant = SimDriveBackend(LinearCatheter(model), spool, torque_sensor_noise=0.0)
        slaves = SimulatedCia402Slaves(plant, node_ids, scaling, channel, eds)
    except BaseException:
        with _CHANNELS_LOCK:
            _SIMULATED_CHANNELS.discard(channel)
        raise

    def release() -> None:
        with _CHANNELS_LOCK:
            _SIMULATED_CHANNELS.discard(channel)

    slaves.add_close_callback(release)
    return slaves
