"""The simulated tendon drive: PD-servoed spools pulling the tendons of a simulated catheter."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from typing import Any, Mapping

from ..model import BeamConfigurationModel
from ..model.checks import as_vector, instance, numeric_array
from ..model.schema import ParameterSet, ParameterSpec, Schema
from ..sim.camera import sampled_backbone
from ..sim.catheter import CatheterState, LinearCatheter, SimulatedCatheter
from ..sim.rod import ROD_PARAMETER_PREFIX, ROD_SCHEMA, CosseratCatheter, RodParameters
from ..sim.spool import SPOOL_SCHEMA, SpoolParameters, SpoolServos
from .backend import DriveState, TendonDriveBackend

#: The simulated catheters the ``sim`` backend can drive.
PLANTS = ("linear", "cosserat")
#: The simulation's own parameters, beside :data:`~catheter_control.sim.spool.SPOOL_SCHEMA` (and ``rod.*``).
SIM_SCHEMA: Schema = (
    ParameterSpec("torque_sensor_noise", "double", "torque sensor noise, std", "N", 0.0, 1e3),
    ParameterSpec("torque_sensor_bias", "double", "torque sensor bias", "N", -1e3, 1e3),
    ParameterSpec("seed", "integer", "seed of the simulated sensor noise", "", 0, (1 << 63) - 1),
    ParameterSpec("plant", "string", "simulated catheter: the slack-aware beam model or a Cosserat rod",
                  choices=PLANTS),
    ParameterSpec("plant_rate", "double", "Cosserat plant: rod solves per second (tangent compliance in between)",
                  "Hz", 1.0, 1e5),
    ParameterSpec("plant_gravity", "double_array", "Cosserat plant: gravitational acceleration in catheter_base",
                  "m/s^2"),
)
#: Nodes per section of :meth:`SimDriveBackend.true_backbone`.
TRUE_BACKBONE_NODES_PER_SECTION = 40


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

    Notes
    -----
    The torque sensor measures the shaft torque ``r T``; it is reported as the
    tension ``T + bias + noise`` [N], a new noise sample on every :meth:`read`.
    """

    def __init__(
        self,
        catheter: SimulatedCatheter,
        spool: SpoolParameters = SpoolParameters(),
        torque_sensor_noise: float = 0.01,
        torque_sensor_bias: float | np.ndarray = 0.0,
        seed: int | None = 0,
    ) -> None:
        instance("catheter", catheter, SimulatedCatheter)
        instance("spool", spool, SpoolParameters)
        self.catheter = catheter
        self.spool_parameters = spool
        self._names = tuple(catheter.tendon_names)
        n = len(self._names)
        if (isinstance(torque_sensor_noise, bool) or not isinstance(torque_sensor_noise, (int, float, np.number))
                or not math.isfinite(torque_sensor_noise) or torque_sensor_noise < 0):
            raise ValueError(f"torque_sensor_noise: expected a finite standard deviation >= 0 [N], "
                             f"got {torque_sensor_noise!r}")
        self.torque_sensor_noise = float(torque_sensor_noise)
        bias = numeric_array("torque_sensor_bias", torque_sensor_bias, f"a number or {n} numbers [N]")
        self.torque_sensor_bias = as_vector("torque_sensor_bias", np.broadcast_to(bias, (n,)) if bias.ndim == 0
                                            else bias, n, unit="N")
        self._rng = np.random.default_rng(seed)
        self.spools = SpoolServos(n, spool)
        self._setpoints = np.zeros(n)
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
            self._setpoints = self.spools.encoder_displacements
            self._enabled = True

    def disable(self) -> None:
        # Thread-safe by being one flag: advance() reads it at every servo step, so a disable from the
        # loop watchdog's thread takes effect from the next step even in the middle of an advance().
        self._enabled = False

    def write_setpoints(self, positions_m: np.ndarray) -> None:
        self._check_open()
        self._setpoints = as_vector("positions_m", positions_m, len(self._names), unit="m")

    def read(self) -> DriveState:
        self._check_open()
        n = len(self._names)
        noise = self._rng.normal(0.0, self.torque_sensor_noise, n) if self.torque_sensor_noise > 0 else np.zeros(n)
        return DriveState(
            stamp=self.simulated_time,
            positions=self.spools.encoder_displacements,
            velocities=self.spools.velocities,
            tensions=self._state.tensions + self.torque_sensor_bias + noise,
            motor_torques=self.spools.motor_torques,
        )

    # ------------------------------------------------ construction from parameters
    @classmethod
    def parameter_sets(cls, model: BeamConfigurationModel) -> tuple[ParameterSet, ...]:
        """Spool servos and sensors, the plant (``plant``, ``plant_rate``, ``plant_gravity``) and ``rod.*``."""
        spool = SpoolParameters()
        defaults = {spec.name: getattr(spool, spec.name) for spec in SPOOL_SCHEMA}
        defaults.update(torque_sensor_noise=0.01, torque_sensor_bias=0.0, seed=0, plant="linear", plant_rate=100.0,
                        plant_gravity=[0.0, 0.0, -9.81])
        return (ParameterSet("", SPOOL_SCHEMA + SIM_SCHEMA, defaults),
                ParameterSet(ROD_PARAMETER_PREFIX, ROD_SCHEMA, RodParameters.default(model.parameters).to_ros_parameters()))

    @classmethod
    def from_parameters(cls, model: BeamConfigurationModel,
                        values: Mapping[str, Mapping[str, Any]]) -> "SimDriveBackend":
        """The simulated drive of ``model`` from the values of :meth:`parameter_sets`."""
        v = values[""]
        spool = SpoolParameters(**{spec.name: v[spec.name] for spec in SPOOL_SCHEMA})
        gravity = as_vector("plant_gravity", v["plant_gravity"], 3, unit="m/s^2")
        if v["plant"] == "cosserat":
            rod = RodParameters.from_ros_parameters(values[ROD_PARAMETER_PREFIX], model.parameters)
            catheter = CosseratCatheter(model, rod, gravity=gravity.tolist(),
                                        solve_every=max(1, round(spool.servo_rate / v["plant_rate"])))
        else:
            catheter = LinearCatheter(model)
        return cls(catheter, spool, v["torque_sensor_noise"], v["torque_sensor_bias"], v["seed"])

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        """Live ``kp`` and ``kd`` (validated as :class:`SpoolParameters`, so an unstable servo is refused)."""
        unknown = sorted(set(values) - {"kp", "kd"})
        if unknown:
            raise ValueError(f"{', '.join(unknown)}: not live parameters of the sim backend (kp, kd are)")
        self.set_servo_gains(values.get("kp", self.spool_parameters.kp), values.get("kd", self.spool_parameters.kd))

    def status_values(self) -> dict[str, object]:
        """Simulated time [s] and servo steps."""
        return {"simulated_time": self.simulated_time, "servo_steps": self._steps}

    def true_backbone(self) -> tuple[np.ndarray, np.ndarray]:
        """The plant's true backbone, :data:`TRUE_BACKBONE_NODES_PER_SECTION` nodes per section."""
        state = self._state
        curve = sampled_backbone(self.catheter.model, state.configuration, state.curve,
                                 TRUE_BACKBONE_NODES_PER_SECTION)
        return curve.positions, curve.rotations

    def advance(self, duration_s: float) -> None:
        """Integrate ``duration_s`` [s] of simulated time in whole servo steps.

        The number of steps is ``round(duration_s * servo_rate)``, with the
        rounding remainder carried to the next call, so that after any sequence
        of calls the simulated time is within half a servo period of the total
        duration asked for (and :attr:`simulated_time` is always a whole number
        of periods).

        Raises
        ------
        ValueError
            If ``duration_s`` is negative or not finite.
        RuntimeError
            If the catheter cannot produce a state (e.g. its solver did not converge).
        """
        self._check_open()
        if (isinstance(duration_s, bool) or not isinstance(duration_s, (int, float, np.number))
                or not math.isfinite(duration_s) or duration_s < 0):
            raise ValueError(f"duration_s: expected a finite duration >= 0 [s], got {duration_s!r}")
        self._requested_steps += duration_s * self.spool_parameters.servo_rate
        steps = int(round(self._requested_steps)) - self._steps
        spools, catheter, dt = self.spools, self.catheter, self._dt
        for _ in range(max(steps, 0)):
            # Tensions at the displacements at the start of the step (explicit in the load).
            spools.integrate(self._setpoints, self._state.tensions, dt, self._enabled)
            self._state = catheter.state(spools.true_displacements)
            self._steps += 1

    def set_servo_gains(self, kp: float, kd: float) -> None:
        """Change the PD gains [N m/rad, N m s/rad] of every spool from the next servo step.

        Validated like :class:`SpoolParameters` (an unstable discrete servo is refused) before anything changes.
        """
        parameters = dataclasses.replace(self.spool_parameters, kp=kp, kd=kd)
        self.spool_parameters = parameters
        self.spools.parameters = parameters

    def close(self) -> None:
        self._enabled = False
        self._closed = True

    # ----------------------------------------------------------- simulation
    @property
    def simulated_time(self) -> float:
        """Simulated time [s]: servo steps taken divided by the servo rate."""
        return self._steps / self.spool_parameters.servo_rate

    @property
    def servo_steps(self) -> int:
        """Servo steps integrated so far."""
        return self._steps

    @property
    def setpoints(self) -> np.ndarray:
        """The set-points the servos track [m]."""
        return self._setpoints.copy()

    def catheter_state(self) -> CatheterState:
        """The true catheter state now (tensions, configuration, slack): ground truth for the simulated camera."""
        return self._state

    def true_displacements(self) -> np.ndarray:
        """True (unquantized) tendon displacements [m]: ground truth."""
        return self.spools.true_displacements

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("SimDriveBackend: the backend is closed")
