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

The parameters (:class:`~catheter_control.drive.spool.SpoolParameters`, their
default tuning and :data:`~catheter_control.drive.spool.SPOOL_SCHEMA`) are the
drive's, in :mod:`catheter_control.drive.spool`; they are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

# the servo the drive describes; re-exported
from ..drive.spool import SPOOL_SCHEMA, SpoolParameters  # noqa: F401
from ..model.checks import as_vector, positive_integer, positive_number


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
            raise ValueError(
                f"parameters: expected a SpoolParameters, got {type(parameters).__name__}"
            )
        self.parameters = p = parameters
        self.theta = np.zeros(n)
        self.omega = np.zeros(n)
        self._theta_enc = np.zeros(n)
        self._omega_hat = np.zeros(n)
        self._torque = np.zeros(n)
        self._q = p.count_angle
        self._r = p.spool_radius
        # First-order low-pass, discretized exactly for a sample-and-hold input at the servo rate.
        self._alpha = (
            1.0
            if p.velocity_cutoff == math.inf
            else 1.0 - math.exp(-2 * math.pi * p.velocity_cutoff * p.dt)
        )

    # -------------------------------------------------------------- stepping
    def step(
        self,
        setpoints: object,
        tensions: object,
        dt: float | None = None,
        *,
        enabled: bool = True,
        feedforward: object = None,
    ) -> None:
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

    def integrate(
        self,
        y_d: np.ndarray,
        tensions: np.ndarray,
        dt: float,
        enabled: bool,
        feedforward: np.ndarray | None = None,
    ) -> None:
        """:meth:`step` without its input checks, for the simulation loop's hot path.

        ``y_d`` [m] and ``tensions`` [N] must already be finite float vectors of n values, ``dt``
        [s] > 0, ``feedforward`` None or finite torques [N m] within ``+-torque_limit``.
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
                # the load's holding torque: the PD term only corrects what the model missed
                u += feedforward
            np.clip(u, -p.torque_limit, p.torque_limit, out=u)
        else:
            u = np.zeros(self.n)
        self._torque = u
        # Semi-implicit Euler: velocity first, then the angle with the new velocity.
        self.omega += (
            dt * (u - p.viscous_friction * self.omega - self._r * tensions) / p.rotor_inertia
        )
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
        """Estimated tendon velocities ``r omega_hat`` [m/s] (the servo's filtered encoder
        velocity)."""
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
        """Motor torque applied during the last step [N m] (after saturation; zero when
        disabled)."""
        return self._torque.copy()
