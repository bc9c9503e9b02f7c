"""A tendon spool's servo as the drive describes it: spool, motor and PD position servo parameters
(SI).

The robot of Camarillo et al. (2009, §IV-A) displaces each tendon by winding
it on a spool driven by a DC motor encoder servo under PD position control.
:class:`SpoolParameters` describes one such spool and servo, whoever runs it:
the simulated spools of :mod:`catheter_control.sim.spool` integrate it, and a
client of a running drive reads it from the drive's parameters
(:data:`SPOOL_SCHEMA`) to know how far a settled spool may be from its command
(:func:`settle_tolerance`). Pure Python; no ROS import.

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

from ..model.checks import positive_integer, positive_number
from ..model.schema import ParameterSpec, Schema


def _non_negative(name: str, value: object, unit: str) -> float:
    """``value`` as a finite float >= 0 (ValueError naming ``name`` otherwise)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name}: expected a number [{unit}], got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite value >= 0 [{unit}], got {value}")
    return float(value)


#: The spool servos' parameters as the ``tendon_drive`` node's ``sim`` backend declares them (kp,
#: kd live).
SPOOL_SCHEMA: Schema = (
    ParameterSpec("servo_rate", "double", "PD servo rate", "Hz", 10.0, 1e5),
    ParameterSpec("spool_radius", "double", "spool radius", "m"),
    ParameterSpec("rotor_inertia", "double", "rotor inertia reflected at the spool", "kg m^2"),
    ParameterSpec("viscous_friction", "double", "viscous friction", "N m s/rad"),
    ParameterSpec("torque_limit", "double", "motor torque limit", "N m"),
    ParameterSpec(
        "encoder_counts_per_rev", "integer", "encoder resolution", "counts/rev", 1, 1 << 30
    ),
    ParameterSpec(
        "kp",
        "double",
        "PD proportional gain (gains of an unstable discrete servo are refused)",
        "N m/rad",
        0.0,
        1e4,
        read_only=False,
    ),
    ParameterSpec("kd", "double", "PD derivative gain", "N m s/rad", 0.0, 1e3, read_only=False),
    ParameterSpec(
        "tension_feedforward",
        "bool",
        "add the commanded (model) tension x spool radius to the servo's "
        "motor torque, removing the PD droop r^2 T / kp under load",
        read_only=False,
    ),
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
            raise ValueError(
                f"spool.tension_feedforward: expected a bool, got {self.tension_feedforward!r}"
            )
        positive_number("spool.spool_radius", self.spool_radius, "m")
        positive_number("spool.rotor_inertia", self.rotor_inertia, "kg m^2")
        _non_negative("spool.viscous_friction", self.viscous_friction, "N m s/rad")
        positive_number("spool.torque_limit", self.torque_limit, "N m")
        positive_integer("spool.encoder_counts_per_rev", self.encoder_counts_per_rev)
        positive_number("spool.kp", self.kp, "N m/rad")
        _non_negative("spool.kd", self.kd, "N m s/rad")
        positive_number("spool.servo_rate", self.servo_rate, "Hz")
        cutoff = self.velocity_cutoff
        if not (
            isinstance(cutoff, (int, float, np.integer, np.floating))
            and not isinstance(cutoff, bool)
            and cutoff > 0
            and (cutoff == math.inf or cutoff < 0.5 * self.servo_rate)
        ):
            raise ValueError(
                f"spool.velocity_cutoff: expected a value > 0 and below the Nyquist frequency "
                f"{0.5 * self.servo_rate} Hz, or inf for no filter [Hz], got {cutoff!r}"
            )
        # The servo is discrete: keep the closed loop well inside the stability region of the
        # semi-implicit Euler step (omega_n dt <= 0.5, damping term (kd + b) dt / J <= 1).
        omega_dt = math.sqrt(self.kp / self.rotor_inertia) / self.servo_rate
        if omega_dt > 0.5:
            raise ValueError(
                f"spool.kp: {self.kp} N m/rad gives omega_n dt = {omega_dt:.2f} at "
                f"{self.servo_rate:g} Hz; "
                "expected <= 0.5 (kp <= "
                f"{0.25 * self.rotor_inertia * self.servo_rate ** 2:.3g}) for a "
                "stable discrete servo"
            )
        damping_dt = (self.kd + self.viscous_friction) / self.rotor_inertia / self.servo_rate
        if damping_dt > 1.0:
            raise ValueError(
                f"spool.kd: {self.kd} N m s/rad gives (kd + b) dt / J = {damping_dt:.2f}; "
                "expected <= 1 "
                f"(kd <= {self.rotor_inertia * self.servo_rate - self.viscous_friction:.3g}) "
                "for a stable "
                "discrete servo"
            )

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
        """Largest feed-forward tension [N]: the one whose holding torque ``r T`` is
        :attr:`torque_limit`."""
        return self.torque_limit / self.spool_radius

    def steady_state_error(self, tension: object, feedforward: object = 0.0) -> np.ndarray:
        """Tracking error ``y_d - y = r^2 (T - T_ff) / kp`` [m] of the servo holding tension ``T``
        [N].

        ``feedforward`` is the tension ``T_ff`` [N] whose torque ``r T_ff`` is fed forward
        (0, the default: the PD droop ``r^2 T / kp``); it counts only with
        :attr:`tension_feedforward` on. Excludes the encoder quantization (at most one count,
        :attr:`count_displacement`).
        """
        tension = np.asarray(tension, dtype=float)
        ff = np.asarray(feedforward, dtype=float) if self.tension_feedforward else 0.0
        return self.spool_radius**2 * (tension - ff) / self.kp


def settle_tolerance(
    spool: SpoolParameters,
    tensions: object,
    margin: float = 1.2,
    extra_tension: float = 0.0,
    counts: float = 5.0,
) -> float:
    """How far [m] a settled spool of ``spool`` may be from its command, holding ``tensions``.

    The PD servo has no integrator: holding tension ``T`` it stays ``r^2 T / kp``
    short of its set-point (:meth:`SpoolParameters.steady_state_error`), plus encoder
    quantization. The tolerance is that error at ``margin * max(tensions) + extra_tension``
    (at least 0) plus ``counts`` encoder counts (:attr:`SpoolParameters.count_displacement`).

    Parameters
    ----------
    spool : SpoolParameters
        The servo that holds the tendons.
    tensions : array_like
        Tendon tensions [N] to hold (NaN entries are ignored).
    margin : float
        Factor on the largest tension (a plant's tensions differ from the model's).
    extra_tension : float
        Tension [N] added to it (a plant the model does not describe, e.g. a rod under gravity).
    counts : float
        Encoder counts added for quantization and dither.
    """
    load = margin * float(np.nanmax(np.asarray(tensions, dtype=float))) + extra_tension
    return float(spool.steady_state_error(max(load, 0.0))) + counts * spool.count_displacement
