"""Simulated tendon spools: DC motor encoder servos under PD position control.

The robot of Camarillo et al. (2009, §IV-A) displaces each tendon by winding
it on a spool; the spool shaft carries a torque sensor and is driven by a DC
motor encoder servo (high-bandwidth current amplifier, PD position control).
One spool per tendon is modelled as a rigid rotor with the motor's inertia
reflected at the spool::

    J domega/dt = u - b omega - r T(y),      dtheta/dt = omega,      y = r theta

``theta`` [rad] is the spool angle (positive winds the tendon on, i.e. pulls
it), ``y`` [m] the tendon displacement, ``T(y)`` [N] the tendon tension the
catheter returns (it resists pulling), ``u`` [N m] the motor torque

    u = sat( kp (theta_d - theta_enc) - kd omega_hat + u_ff,  +-torque_limit )

computed from the *quantized* encoder angle ``theta_enc`` and a velocity
estimate ``omega_hat`` (backward difference of the encoder angle, low-pass
filtered), exactly what a digital servo sees. ``u_ff`` [N m] is the
tension feed-forward: the holding torque ``r T_ff`` of the tension ``T_ff``
the catheter model predicts for the set-point (``tendon_command.effort``),
so that the PD term need not build a position error to carry the load
(parameter ``tension_feedforward``; zero when off). Derivative acts on the
measurement, not on the error, so a set-point step gives no derivative kick.
Integration is semi-implicit (symplectic) Euler at the fixed servo rate: the
velocity is updated first, then the angle with the new velocity. Time is
simulated: nothing here sleeps.

Default tuning
--------------
Load: the default catheter's tension stiffness ``C_m^-1`` has diagonal
1.1e3–1.6e3 N/m and eigenvalues 4.8e2–3.1e3 N/m, i.e. a reflected torsional
stiffness ``r^2 k`` of 0.012–0.078 N m/rad at ``r`` = 5 mm. The gains put the
closed loop's natural frequency at ``omega_n = sqrt(kp / J)`` = 300 rad/s
(48 Hz, ``omega_n dt`` = 0.3 at 1 kHz, well inside the discrete loop's
stability region) with critical damping ``kd + b = 2 J omega_n``:

* ``kp = J omega_n^2`` = 1.8 N m/rad: 23–150 times the load stiffness, so the
  load raises ``omega_n`` and lowers ``zeta`` by at most ~2 %; a 1 mm step
  (0.2 rad) asks for 0.36 N m, inside the 0.5 N m limit, so it is linear.
* ``kd = 2 J omega_n - b`` = 0.011 N m s/rad.
* 2 % settling ``~ 5.8 / omega_n`` ≈ 20 ms for a 1 mm step (simulated on the
  default catheter, all four tendons stepped: 23 ms, overshoot < 1 µm, i.e.
  below one encoder count; see ``test/test_sim.py``).
* Steady-state error (type-0 loop against the tension load):
  ``theta_d - theta = r T / kp``, i.e. ``y_d - y = r^2 T / kp`` = 14 µm per
  newton of tension, plus at most one encoder count (``2 pi r / counts`` =
  1.9 µm) of quantization (simulated: 13.5 µm on the proximal tendons at
  ~1 N, 7.8 µm on the distal ones at ~0.57 N). The loop has no integrator on
  purpose: it is the paper's PD servo. The slack estimator works on the
  encoder displacements, so this error does not bias it; it is the gap
  between commanded and reached displacement.
* Tension feed-forward removes it up to the model's tension error: with
  ``u_ff = r T_ff`` the steady state is ``y_d - y = r^2 (T - T_ff) / kp``
  (:meth:`SpoolParameters.steady_state_error`), i.e. zero (plus the encoder
  count) when the model's tension is the catheter's. It is bounded by
  ``torque_limit``; a wrong ``T_ff`` moves the tendon by ``r^2 dT / kp``
  = 14 um per newton, never more than ``r torque_limit / kp`` = 1.4 mm.
* The velocity filter (``velocity_cutoff`` = 250 Hz) smooths the
  one-count-per-sample quantization steps of the backward difference (one
  count per millisecond is 0.38 rad/s, i.e. 4 mN m of derivative torque)
  at a phase cost of ~11° at ``omega_n``. What remains is a ±1-count dither
  at rest, and the motor torque samples carry ~``kd x 1 count/period`` of
  chatter around the holding torque ``r T``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.checks import as_vector, positive_integer, positive_number
from ..model.schema import ParameterSpec, Schema


def _non_negative(name: str, value: object, unit: str) -> float:
    """``value`` as a finite float >= 0 (ValueError naming ``name`` otherwise)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number [{unit}], got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite value >= 0 [{unit}], got {value}")
    return float(value)


#: The spool servos' parameters as the ``tendon_drive`` node's ``sim`` backend declares them (kp, kd live).
SPOOL_SCHEMA: Schema = (
    ParameterSpec("servo_rate", "double", "PD servo rate", "Hz", 10.0, 1e5),
    ParameterSpec("spool_radius", "double", "spool radius", "m"),
    ParameterSpec("rotor_inertia", "double", "rotor inertia reflected at the spool", "kg m^2"),
    ParameterSpec("viscous_friction", "double", "viscous friction", "N m s/rad"),
    ParameterSpec("torque_limit", "double", "motor torque limit", "N m"),
    ParameterSpec("encoder_counts_per_rev", "integer", "encoder resolution", "counts/rev", 1, 1 << 30),
    ParameterSpec("kp", "double", "PD proportional gain (gains of an unstable discrete servo are refused)", "N m/rad",
                  0.0, 1e4, read_only=False),
    ParameterSpec("kd", "double", "PD derivative gain", "N m s/rad", 0.0, 1e3, read_only=False),
    ParameterSpec("tension_feedforward", "bool", "add the commanded (model) tension x spool radius to the servo's "
                  "motor torque, removing the PD droop r^2 T / kp under load", read_only=False),
)


@dataclass(frozen=True)
class SpoolParameters:
    """Parameters of one tendon spool and its PD position servo (SI).

    The defaults are a small geared DC motor driving a 5 mm spool, tuned for
    the default (Table I) catheter; see the module docstring for the tuning.

    Parameters
    ----------
    spool_radius : float
        Spool radius ``r`` [m]; tendon displacement ``y = r theta``.
    rotor_inertia : float
        Rotor and spool inertia ``J`` reflected at the spool shaft [kg m^2].
    viscous_friction : float
        Viscous friction ``b`` at the spool shaft [N m s/rad] (>= 0).
    torque_limit : float
        Motor torque saturation at the spool shaft [N m] (symmetric).
    encoder_counts_per_rev : int
        Encoder counts per spool revolution (after gearing and quadrature).
    kp : float
        Proportional gain [N m/rad] on the spool angle error.
    kd : float
        Derivative gain [N m s/rad] on the estimated spool velocity (>= 0).
    servo_rate : float
        Servo (and simulation) rate [Hz]; one integration step is ``1/servo_rate``.
    velocity_cutoff : float
        Cut-off [Hz] of the first-order low-pass filter on the backward-difference
        encoder velocity; ``math.inf`` for the raw difference. Must be below the
        Nyquist frequency ``servo_rate / 2`` unless infinite.
    tension_feedforward : bool
        Add the feed-forward torque given to :meth:`SpoolServos.integrate`
        (``r T_ff``) to the PD torque (True), or ignore it (False: the paper's PD servo).
    """

    spool_radius: float = 5e-3
    rotor_inertia: float = 2e-5
    viscous_friction: float = 1e-3
    torque_limit: float = 0.5
    encoder_counts_per_rev: int = 16384
    kp: float = 1.8
    kd: float = 0.011
    servo_rate: float = 1000.0
    velocity_cutoff: float = 250.0
    tension_feedforward: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.tension_feedforward, (bool, np.bool_)):
            raise ValueError(f"spool.tension_feedforward: expected a bool, got {self.tension_feedforward!r}")
        positive_number("spool.spool_radius", self.spool_radius, "m")
        positive_number("spool.rotor_inertia", self.rotor_inertia, "kg m^2")
        _non_negative("spool.viscous_friction", self.viscous_friction, "N m s/rad")
        positive_number("spool.torque_limit", self.torque_limit, "N m")
        positive_integer("spool.encoder_counts_per_rev", self.encoder_counts_per_rev)
        positive_number("spool.kp", self.kp, "N m/rad")
        _non_negative("spool.kd", self.kd, "N m s/rad")
        positive_number("spool.servo_rate", self.servo_rate, "Hz")
        cutoff = self.velocity_cutoff
        if not (isinstance(cutoff, (int, float, np.integer, np.floating)) and not isinstance(cutoff, bool)
                and cutoff > 0 and (cutoff == math.inf or cutoff < 0.5 * self.servo_rate)):
            raise ValueError(
                f"spool.velocity_cutoff: expected a value > 0 and below the Nyquist frequency "
                f"{0.5 * self.servo_rate} Hz, or inf for no filter [Hz], got {cutoff!r}"
            )
        # The servo is discrete: keep the closed loop well inside the stability region of the
        # semi-implicit Euler step (omega_n dt <= 0.5, damping term (kd + b) dt / J <= 1).
        omega_dt = math.sqrt(self.kp / self.rotor_inertia) / self.servo_rate
        if omega_dt > 0.5:
            raise ValueError(f"spool.kp: {self.kp} N m/rad gives omega_n dt = {omega_dt:.2f} at {self.servo_rate:g} Hz; "
                             f"expected <= 0.5 (kp <= {0.25 * self.rotor_inertia * self.servo_rate ** 2:.3g}) for a "
                             "stable discrete servo")
        damping_dt = (self.kd + self.viscous_friction) / self.rotor_inertia / self.servo_rate
        if damping_dt > 1.0:
            raise ValueError(f"spool.kd: {self.kd} N m s/rad gives (kd + b) dt / J = {damping_dt:.2f}; expected <= 1 "
                             f"(kd <= {self.rotor_inertia * self.servo_rate - self.viscous_friction:.3g}) for a stable "
                             "discrete servo")

    @property
    def dt(self) -> float:
        """Servo period [s]."""
        return 1.0 / self.servo_rate

    @property
    def count_angle(self) -> float:
        """Spool angle of one encoder count [rad]."""
        return 2.0 * math.pi / self.encoder_counts_per_rev

    @property
    def count_displacement(self) -> float:
        """Tendon displacement of one encoder count [m] (the encoder resolution)."""
        return self.spool_radius * self.count_angle

    @property
    def feedforward_tension_limit(self) -> float:
        """Largest feed-forward tension [N]: the one whose holding torque ``r T`` is :attr:`torque_limit`."""
        return self.torque_limit / self.spool_radius

    def steady_state_error(self, tension: object, feedforward: object = 0.0) -> np.ndarray:
        """Tracking error ``y_d - y = r^2 (T - T_ff) / kp`` [m] of the servo holding tension ``T`` [N].

        ``feedforward`` is the tension ``T_ff`` [N] whose torque ``r T_ff`` is fed forward
        (0, the default: the PD droop ``r^2 T / kp``); it counts only with
        :attr:`tension_feedforward` on. Excludes the encoder quantization (at most one count,
        :attr:`count_displacement`).
        """
        tension = np.asarray(tension, dtype=float)
        ff = np.asarray(feedforward, dtype=float) if self.tension_feedforward else 0.0
        return self.spool_radius**2 * (tension - ff) / self.kp


class SpoolServos:
    """``n`` identical spools, each under PD position control of its tendon displacement.

    State: true spool angles ``theta`` [rad] and velocities ``omega`` [rad/s],
    starting at rest at ``theta = 0`` (the homed position, ``y = 0``). The
    servo's own state is the previous encoder angle and the filtered velocity.

    Parameters
    ----------
    n : int
        Number of spools (one per tendon).
    parameters : SpoolParameters
        Spool and servo parameters, shared by all spools.
    """

    def __init__(self, n: int, parameters: SpoolParameters = SpoolParameters()) -> None:
        self.n = positive_integer("n", n)
        if not isinstance(parameters, SpoolParameters):
            raise ValueError(f"parameters: expected a SpoolParameters, got {type(parameters).__name__}")
        self.parameters = p = parameters
        self.theta = np.zeros(n)
        self.omega = np.zeros(n)
        self._theta_enc = np.zeros(n)
        self._omega_hat = np.zeros(n)
        self._torque = np.zeros(n)
        self._q = p.count_angle
        self._r = p.spool_radius
        # First-order low-pass, discretized exactly for a sample-and-hold input at the servo rate.
        self._alpha = 1.0 if p.velocity_cutoff == math.inf else 1.0 - math.exp(-2 * math.pi * p.velocity_cutoff * p.dt)

    # -------------------------------------------------------------- stepping
    def step(self, setpoints: object, tensions: object, dt: float | None = None, *, enabled: bool = True,
             feedforward: object = None) -> None:
        """Advance every spool by one servo period.

        Parameters
        ----------
        setpoints : array_like, shape (n,)
            Set-point tendon displacements ``y_d`` [m] (positive = pulled).
        tensions : array_like, shape (n,)
            Tendon tensions ``T`` [N] acting on the spools during the step
            (evaluated at the current displacements).
        dt : float, optional
            Step [s]; default ``1/servo_rate``. The controller is a discrete
            servo, so its velocity filter assumes this step.
        enabled : bool
            False: the motors produce no torque (amplifiers off); the encoder
            and the velocity estimate keep running.
        feedforward : array_like, shape (n,), optional
            Feed-forward motor torques ``u_ff`` [N m] (positive = pulling, the
            holding torque ``r T_ff`` of a tension); clipped to
            ``+-torque_limit``; ignored with ``tension_feedforward`` off.
            None: zero.
        """
        y_d = as_vector("setpoints", setpoints, self.n, unit="m")
        tau = as_vector("tensions", tensions, self.n, unit="N")
        dt = self.parameters.dt if dt is None else positive_number("dt", dt, "s")
        ff = None
        if feedforward is not None:
            limit = self.parameters.torque_limit
            ff = np.clip(as_vector("feedforward", feedforward, self.n, unit="N m"), -limit, limit)
        self.integrate(y_d, tau, dt, enabled, ff)

    def integrate(self, y_d: np.ndarray, tensions: np.ndarray, dt: float, enabled: bool,
                  feedforward: np.ndarray | None = None) -> None:
        """:meth:`step` without its input checks, for the simulation loop's hot path.

        ``y_d`` [m] and ``tensions`` [N] must already be finite float vectors of n values, ``dt`` [s] > 0,
        ``feedforward`` None or finite torques [N m] within ``+-torque_limit``.
        """
        p = self.parameters
        theta_enc = self._quantize(self.theta)
        # Backward-difference velocity of the encoder angle, low-pass filtered.
        raw = (theta_enc - self._theta_enc) / dt
        self._omega_hat += self._alpha * (raw - self._omega_hat)
        self._theta_enc = theta_enc
        if enabled:
            u = p.kp * (y_d / self._r - theta_enc) - p.kd * self._omega_hat
            if feedforward is not None and p.tension_feedforward:
                u += feedforward  # the load's holding torque: the PD term only corrects what the model missed
            np.clip(u, -p.torque_limit, p.torque_limit, out=u)
        else:
            u = np.zeros(self.n)
        self._torque = u
        # Semi-implicit Euler: velocity first, then the angle with the new velocity.
        self.omega += dt * (u - p.viscous_friction * self.omega - self._r * tensions) / p.rotor_inertia
        self.theta += dt * self.omega

    def _quantize(self, theta: np.ndarray) -> np.ndarray:
        # Nearest count: an incremental encoder whose index is offset by half a count.
        return np.round(theta / self._q) * self._q

    # --------------------------------------------------------------- readings
    @property
    def encoder_angles(self) -> np.ndarray:
        """Encoder spool angles [rad], quantized to whole counts."""
        return self._quantize(self.theta)

    @property
    def encoder_displacements(self) -> np.ndarray:
        """Encoder tendon displacements ``r theta_enc`` [m] (quantized; what a drive reports)."""
        return self._r * self._quantize(self.theta)

    @property
    def velocities(self) -> np.ndarray:
        """Estimated tendon velocities ``r omega_hat`` [m/s] (the servo's filtered encoder velocity)."""
        return self._r * self._omega_hat

    @property
    def true_displacements(self) -> np.ndarray:
        """True tendon displacements ``r theta`` [m] (ground truth; not measurable on hardware)."""
        return self._r * self.theta

    @property
    def true_velocities(self) -> np.ndarray:
        """True tendon velocities ``r omega`` [m/s]."""
        return self._r * self.omega

    @property
    def motor_torques(self) -> np.ndarray:
        """Motor torque applied during the last step [N m] (after saturation; zero when disabled)."""
        return self._torque.copy()
