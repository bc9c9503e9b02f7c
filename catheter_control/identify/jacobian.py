"""Analytic derivatives of the identification's prediction, for a fixed slack set.

A fit's residuals depend on the parameters through (eqs. 4, 5, 8, 10):

* the model displacement ``y_hat = y_enc - o`` (zero offsets ``o``);
* the tensions: with the slack set ``S`` of a sample fixed, the taut tendons
  ``T`` carry ``tau_T = C_TT^-1 y_hat_T`` and ``tau_S = 0`` (eq. 8 with
  ``delta_S`` absorbing the slack: the reduced system). With no tendon slack
  (``T`` = all) this is ``tau = C_m^-1 y_hat`` and ``q = A y_hat`` (eq. 5);
* ``q = K_m^-1 D tau`` (eq. 2) with ``C_m = D^T L_0 K_m^-1 D + L_t K_t^-1`` (eq. 4).

Differentiating, per parameter ``k`` (``d`` = ``d/dx_k``)::

    dC = dD^T L_0 K_m^-1 D + D^T L_0 K_m^-1 dD + D^T L_0 d(K_m^-1) D + d(L_t K_t^-1) dtau_T =
    C_TT^-1 (dy_hat_T - (dC tau)_T), dtau_S = 0 dq = d(K_m^-1) D tau + K_m^-1 dD tau + K_m^-1 D
    dtau

(i.e. ``dA = d(K_m^-1 D) C_m^-1 - K_m^-1 D C_m^-1 dC C_m^-1`` on a taut sample).
The derivative is exact wherever the slack set does not change under the
perturbation, i.e. everywhere except on the measure-zero boundaries where a
tension is exactly 0; the fit's samples with a slack tendon are differentiated
through their reduced system, not by finite differences.

The tip's derivatives ``dP/dq``, ``dt/dq`` are those of
:func:`catheter_control.model.tip.tip_kinematics` (same formulas), vectorised
over the samples here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.batch import batch_slack
from ..model.beam import BeamConfigurationModel
from ..model.tip import SERIES_THRESHOLD, arc_coefficients


@dataclass(frozen=True)
class ParameterDerivatives:
    """Derivatives of the model's ingredients with respect to P fit coordinates.

    Attributes
    ----------
    km_inv : ndarray, shape (P, 3m)
        ``d diag(K_m^-1)`` [1/(N m^2) for bending, 1/N for axial, per fit unit].
    coupling : ndarray, shape (P, 3m, n)
        ``dD`` (eq. 10) [m per fit unit].
    tendon_compliance : ndarray, shape (P, n)
        ``d diag(L_t K_t^-1)`` [m/N per fit unit].
    zero_offsets : ndarray, shape (P, n)
        ``d o`` [m per fit unit].
    """

    km_inv: np.ndarray
    coupling: np.ndarray
    tendon_compliance: np.ndarray
    zero_offsets: np.ndarray

    @classmethod
    def zeros(cls, count: int, model: BeamConfigurationModel) -> "ParameterDerivatives":
        """All-zero derivatives of ``count`` coordinates (filled in by the caller)."""
        m3, n = model.configuration_size, model.n_tendons
        return cls(
            np.zeros((count, m3)),
            np.zeros((count, m3, n)),
            np.zeros((count, n)),
            np.zeros((count, n)),
        )


def configuration_sensitivities(
    model: BeamConfigurationModel,
    displacements: np.ndarray,
    derivatives: ParameterDerivatives,
    slack: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Configurations of N encoder readings and their derivatives with respect to P fit
    coordinates.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter at the current fit vector.
    displacements : ndarray, shape (N, n)
        Encoder readings [m].
    derivatives : ParameterDerivatives
        ``d K_m^-1``, ``dD``, ``d L_t K_t^-1``, ``d o`` per coordinate.
    slack : bool
        Slack-aware (eq. 8, each sample's slack set held fixed); False: ``q = A y_hat`` (eq. 5) for
        every sample.

    Returns
    -------
    q : ndarray, shape (N, 3m)
        ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section.
    dq : ndarray, shape (N, 3m, P)
        ``dq / dx`` (module docstring).
    """
    y_hat = model.model_displacements(displacements)
    if slack:
        out = batch_slack(model, displacements)
        tau, slack_set = out.tensions, out.slack
    else:
        tau = y_hat @ model.tension_stiffness_matrix
        slack_set = np.zeros(y_hat.shape, dtype=bool)
    D = model.coupling_matrix
    km_inv = np.diag(model.manipulator_stiffness) ** -1.0
    w = np.diag(model.section_length_matrix) * km_inv  # L_0 K_m^-1 (diagonal)
    dD = derivatives.coupling
    # dC per coordinate (P, n, n), eq. 4 differentiated
    cross = np.einsum("pik,i,il->pkl", dD, w, D)
    dC = cross + cross.transpose(0, 2, 1)
    dC += np.einsum(
        "ik,pi,il->pkl", D, np.diag(model.section_length_matrix) * derivatives.km_inv, D
    )
    dC[:, np.arange(D.shape[1]), np.arange(D.shape[1])] += derivatives.tendon_compliance
    rhs = -derivatives.zero_offsets[:, :, None] - np.matmul(dC, tau.T)  # (P, n, N)
    C = model.compliance_matrix
    if not slack_set.any():  # every tendon taut: dtau = C_m^-1 rhs
        dtau = np.matmul(model.tension_stiffness_matrix, rhs)
    else:
        dtau = np.zeros_like(rhs)
        codes = slack_set @ (
            2 ** np.arange(slack_set.shape[1], dtype=float)
        )  # one code per slack set
        for code in np.unique(codes):
            rows = np.flatnonzero(codes == code)
            taut = np.flatnonzero(~slack_set[rows[0]])
            if taut.size:  # the reduced system of the taut tendons: tau_T = C_TT^-1 y_hat_T
                H_TT = np.linalg.inv(C[np.ix_(taut, taut)])
                dtau[np.ix_(np.arange(rhs.shape[0]), taut, rows)] = np.matmul(
                    H_TT, rhs[:, taut][:, :, rows]
                )
    loads = tau @ D.T  # D tau (N, 3m)
    # (P, 3m, N): d(K_m^-1) D tau + K_m^-1 dD tau + K_m^-1 D dtau
    dq = derivatives.km_inv[:, :, None] * loads.T[None] + km_inv[:, None] * (
        np.matmul(dD, tau.T) + np.matmul(D, dtau)
    )
    q = km_inv * loads
    return q, np.ascontiguousarray(dq.transpose(2, 1, 0))


def _gamma_delta(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``gamma = (theta - sin theta)/theta^3`` and ``delta = (theta sin theta - 2(1 - cos
    theta))/theta^4``
    (:mod:`catheter_control.model.tip`), series below ``SERIES_THRESHOLD`` as there."""
    t2 = theta * theta
    small = theta < SERIES_THRESHOLD
    gamma = 1 / 6 - t2 * (
        1 / 120 - t2 * (1 / 5040 - t2 * (1 / 362880 - t2 * (1 / 39916800 - t2 / 6227020800)))
    )
    delta = -(
        2 / 24 - t2 * (4 / 720 - t2 * (6 / 40320 - t2 * (8 / 3628800 - t2 * 10 / 479001600)))
    )
    if small.all():
        return gamma, delta
    s = np.where(small, 1.0, theta)
    s2 = s * s
    gamma = np.where(small, gamma, (s - np.sin(s)) / (s2 * s))
    delta = np.where(small, delta, (s * np.sin(s) - 2.0 * (1.0 - np.cos(s))) / (s2 * s2))
    return gamma, delta


def _section_arc_derivatives(
    kx: np.ndarray,
    kz: np.ndarray,
    strain: np.ndarray,
    l0_i: float,
    dp: np.ndarray,
    om: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One section's rotation and chord over N samples; fills its derivatives in place.

    Parameters
    ----------
    kx, kz, strain : ndarray, shape (N,)
        The section's configuration ``q_i`` [1/m, 1/m, unit strain].
    l0_i : float
        The section's unstrained length [m].
    dp, om : ndarray, shape (N, 3, 3)
        Filled with ``dp/dq_i`` (chord, section frame) and the angular derivative ``omega``
        (zeros where not written).

    Returns
    -------
    R : ndarray, shape (N, 3, 3)
        Section rotation.
    local : ndarray, shape (N, 3)
        Chord in the section's start frame [m].
    """
    L = l0_i * (1.0 - strain)
    a, c = kx * L, kz * L
    theta = np.hypot(a, c)
    alpha, beta = arc_coefficients(theta)
    gamma, delta = _gamma_delta(theta)
    R = np.empty((kx.shape[0], 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1.0 - beta * c * c, -alpha * c, beta * a * c
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = alpha * c, 1.0 - beta * theta * theta, -alpha * a
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = beta * a * c, alpha * a, 1.0 - beta * a * a
    local = np.column_stack([-beta * c * L, alpha * L, beta * a * L])
    L2, A1 = L * L, gamma - beta
    dp[:, 0, 0], dp[:, 0, 1], dp[:, 0, 2] = (
        -L2 * c * a * delta,
        L2 * (-beta - c * c * delta),
        -l0_i * R[:, 0, 1],
    )
    dp[:, 1, 0], dp[:, 1, 1], dp[:, 1, 2] = L2 * a * A1, L2 * c * A1, -l0_i * R[:, 1, 1]
    dp[:, 2, 0], dp[:, 2, 1], dp[:, 2, 2] = (
        L2 * (beta + a * a * delta),
        L2 * a * c * delta,
        -l0_i * R[:, 2, 1],
    )
    om[:, 0, 0], om[:, 0, 1], om[:, 0, 2] = (
        L * (1.0 - gamma * c * c),
        L * gamma * a * c,
        -l0_i * kx,
    )
    om[:, 1, 0], om[:, 1, 1] = -L * beta * c, L * beta * a
    om[:, 2, 0], om[:, 2, 1], om[:, 2, 2] = (
        L * gamma * a * c,
        L * (1.0 - gamma * a * a),
        -l0_i * kz,
    )
    return R, local


def batch_tip_jacobians(
    model: BeamConfigurationModel, configurations: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distal end, unit tangent and their analytic derivatives for N configurations (vectorised).

    The formulas of :func:`catheter_control.model.tip.tip_kinematics` (its module docstring), over
    samples. The distal end is the arc's end, without ``tip_offset`` (the caller adds ``tip_offset
    * t``).

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (section lengths).
    configurations : ndarray, shape (N, 3m)

    Returns
    -------
    positions : ndarray, shape (N, 3)
        Distal end [m].
    tangents : ndarray, shape (N, 3)
        Unit tip tangent.
    position_jacobian : ndarray, shape (N, 3, 3m)
        ``dP/dq`` [m per 1/m; m per unit strain].
    tangent_jacobian : ndarray, shape (N, 3, 3m)
        ``dt/dq``.
    """
    q = np.asarray(configurations, dtype=float)
    N, m = q.shape[0], q.shape[1] // 3
    l0 = np.diag(model.section_length_matrix)[::3]
    starts = np.empty((m + 1, N, 3, 3))
    starts[0] = np.eye(3)
    ends = np.empty((m, N, 3))
    dps, oms = np.zeros((m, N, 3, 3)), np.zeros((m, N, 3, 3))
    point = np.zeros((N, 3))
    for i in range(m):
        kx, kz, strain = q[:, 3 * i], q[:, 3 * i + 1], q[:, 3 * i + 2]
        R, local = _section_arc_derivatives(kx, kz, strain, l0[i], dps[i], oms[i])
        point = point + np.einsum("nij,nj->ni", starts[i], local)
        starts[i + 1] = np.matmul(starts[i], R)
        ends[i] = point
    t = starts[m][:, :, 1]
    Jp = np.empty((N, 3, 3 * m))
    Jt = np.empty((N, 3, 3 * m))
    for i in range(m):
        move = np.matmul(starts[i], dps[i])  # (N, 3, 3) [component, parameter]
        omega = np.matmul(starts[i + 1], oms[i])
        lever = point - ends[i]
        # omega x lever, omega x t, column by column
        Jp[:, :, 3 * i : 3 * i + 3] = move + np.cross(omega, lever[:, :, None], axis=1)
        Jt[:, :, 3 * i : 3 * i + 3] = np.cross(omega, t[:, :, None], axis=1)
    return point, t.copy(), Jp, Jt


def rotation_left_jacobian(rotation_vector: np.ndarray) -> np.ndarray:
    """SO(3) left Jacobian ``J_l(w) = I + beta [w]x + gamma [w]x^2``: ``exp(w + dw) = exp(J_l dw)
    exp(w)``."""
    w = np.asarray(rotation_vector, dtype=float)
    theta = np.array([np.linalg.norm(w)])
    _, beta = arc_coefficients(theta)
    gamma, _ = _gamma_delta(theta)
    W = skew(w)
    return np.eye(3) + beta[0] * W + gamma[0] * (W @ W)


def skew(v: np.ndarray) -> np.ndarray:
    """``[v]x`` of vectors (..., 3) -> (..., 3, 3): ``[v]x u = v x u``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out
