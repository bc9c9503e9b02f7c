"""Constant-curvature tip kinematics with the analytic Jacobian (Camarillo et al. 2009, §II-A, Fig.
2).

The same arcs as :func:`~catheter_control.model.shape.backbone`: section ``i``
is a torsion-free arc of length ``L_i = l0_i (1 - axial_strain_i)`` whose
curvature vector in its proximal frame is ``w_i = (kappa_x, 0, kappa_z)``. With
``phi_i = L_i w_i`` (its rotation vector, ``theta = |phi|``):

* rotation over the section ``R_i = exp([phi_i]x)`` (Rodrigues),
* its end point ``p_i = L_i J_l(phi_i) e_y``, where
  ``J_l(phi) = I + beta [phi]x + gamma [phi]x^2`` is the SO(3) left Jacobian,
  ``alpha = sin(theta)/theta``, ``beta = (1 - cos theta)/theta^2``,
  ``gamma = (theta - sin theta)/theta^3``; since ``w_i . e_y = 0`` this is
  ``L_i (alpha e_y + beta (-phi_z, 0, phi_x))``, the ``arc_points`` formula,
* tip ``P = sum_i R_0..R_{i-1} p_i`` and ``R = R_0 R_1 ... R_{m-1}``.

Jacobian: a change ``d phi_i`` turns everything distal to section ``i`` by the
world rotation ``omega = R_end,i J_r(phi_i) d phi_i`` (``J_r`` the SO(3) right
Jacobian ``I - beta [phi]x + gamma [phi]x^2``) about the end point of section
``i``, and moves that end point by ``R_start,i d p_i``; so
``dP = R_start,i d p_i + omega x (P - P_end,i)`` and ``dt = omega x t``. An
axial strain shortens the arc: ``d p_i / d strain_i = -l0_i R_i e_y`` and
``omega = -l0_i R_end,i w_i`` (``J_r phi = phi``). Every coefficient is a power
series below :data:`SERIES_THRESHOLD`, so the kinematics and the Jacobian are
exact and smooth through ``kappa = 0`` (a straight section).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .beam import BeamConfigurationModel
from .checks import instance

#: Below this bend angle theta = |kappa| L [rad] the coefficients use their Taylor series (to
#: theta^10): the closed forms lose up to ~eps/theta^2 there to cancellation, the series' first
#: omitted term is < 1e-19.
SERIES_THRESHOLD = 0.1


@dataclass(frozen=True)
class TipKinematics:
    """Tip pose of a configuration and its derivatives, in ``catheter_base``.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Tip position ``P`` [m].
    rotation : ndarray, shape (3, 3)
        Tip material frame (columns: x, y = tangent, z axes).
    position_jacobian : ndarray, shape (3, 3m) or None
        ``dP/dq``: [m per 1/m] for the curvatures, [m per unit strain] for the axial strains.
    tangent_jacobian : ndarray, shape (3, 3m) or None
        ``dt/dq`` of the unit tangent: [per 1/m] and [per unit strain].
    """

    position: np.ndarray
    rotation: np.ndarray
    position_jacobian: np.ndarray | None
    tangent_jacobian: np.ndarray | None

    @property
    def tangent(self) -> np.ndarray:
        """Unit tangent at the tip (the y column of :attr:`rotation`)."""
        return self.rotation[:, 1]


def _coefficients(theta: float) -> tuple[float, float, float, float]:
    """``alpha, beta, gamma`` (module docstring) and ``delta = beta'(theta)/theta = (alpha - 2
    beta)/theta^2``.

    Scalars with :mod:`math`: for a handful of sections this is ~20x faster than numpy on tiny
    arrays.
    """
    if theta < SERIES_THRESHOLD:
        t2 = theta * theta
        # sum_k (-1)^k theta^2k / (2k + j)!  for j = 1, 2, 3; delta: sum_k (-1)^(k+1) (2k + 2)
        # theta^2k / (2k + 4)!
        alpha = 1.0 - t2 * (
            1 / 6 - t2 * (1 / 120 - t2 * (1 / 5040 - t2 * (1 / 362880 - t2 / 39916800)))
        )
        beta = 0.5 - t2 * (
            1 / 24 - t2 * (1 / 720 - t2 * (1 / 40320 - t2 * (1 / 3628800 - t2 / 479001600)))
        )
        gamma = 1 / 6 - t2 * (
            1 / 120 - t2 * (1 / 5040 - t2 * (1 / 362880 - t2 * (1 / 39916800 - t2 / 6227020800)))
        )
        delta = -(
            2 / 24 - t2 * (4 / 720 - t2 * (6 / 40320 - t2 * (8 / 3628800 - t2 * 10 / 479001600)))
        )
        return alpha, beta, gamma, delta
    sin, cos = math.sin(theta), math.cos(theta)
    t2 = theta * theta
    return (
        sin / theta,
        (1.0 - cos) / t2,
        (theta - sin) / (t2 * theta),
        (theta * sin - 2.0 * (1.0 - cos)) / (t2 * t2),
    )


def arc_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``alpha = sin(theta)/theta`` and ``beta = (1 - cos theta)/theta^2`` (module docstring) of an
    array of angles.

    The vectorised form of the coefficients :func:`tip_kinematics` uses (the
    same Taylor series below :data:`SERIES_THRESHOLD`, the same closed forms
    above it), for :mod:`~catheter_control.model.batch`.

    Parameters
    ----------
    theta : ndarray
        Bend angles ``|phi| >= 0`` [rad].

    Returns
    -------
    alpha, beta : ndarray
        Same shape as ``theta`` (dimensionless; ``beta`` per rad^0, as in Rodrigues' formula).
    """
    t2 = theta * theta
    small = theta < SERIES_THRESHOLD
    alpha_s = 1.0 - t2 * (
        1 / 6 - t2 * (1 / 120 - t2 * (1 / 5040 - t2 * (1 / 362880 - t2 / 39916800)))
    )
    beta_s = 0.5 - t2 * (
        1 / 24 - t2 * (1 / 720 - t2 * (1 / 40320 - t2 * (1 / 3628800 - t2 / 479001600)))
    )
    if small.all():
        return alpha_s, beta_s
    safe = np.where(small, 1.0, theta)  # the closed forms only where theta is not small: no 0/0
    alpha = np.where(small, alpha_s, np.sin(safe) / safe)
    beta = np.where(small, beta_s, (1.0 - np.cos(safe)) / (safe * safe))
    return alpha, beta


def tip_kinematics(
    model: BeamConfigurationModel, configuration: object, jacobian: bool = True
) -> TipKinematics:
    """Tip pose of ``configuration`` and, with ``jacobian``, its analytic derivatives (module
    docstring).

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (its section lengths ``l0``).
    configuration : array_like, shape (3m,)
        ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section.
    jacobian : bool
        Also compute ``dP/dq`` and ``dt/dq`` (else they are None).

    Returns
    -------
    TipKinematics
        Equal to :func:`~catheter_control.model.shape.backbone`'s tip pose.

    Raises
    ------
    ValueError
        On a configuration of the wrong size, NaN/inf or an axial strain >= 1.
    """
    instance("model", model, BeamConfigurationModel)
    q = model.check_configuration(configuration).reshape(-1, 3)
    if (q[:, 2] >= 1.0).any():
        i = int(np.flatnonzero(q[:, 2] >= 1.0)[0])
        raise ValueError(
            f"configuration: axial strain of section {i} must be < 1 (compression of its whole "
            f"length), got {q[i, 2]}"
        )
    l0 = np.diag(model.section_length_matrix)[::3].tolist()
    m = q.shape[0]
    rotations, local, dp, om = [], [], [], []
    for i, (kx, kz, strain) in enumerate(q.tolist()):
        R_i, p_i, dp_i, om_i = _section_arc(l0[i], kx, kz, strain, jacobian)
        rotations.append(R_i)
        local.append(p_i)
        if jacobian:
            dp.append(dp_i)
            om.append(om_i)
    starts, ends, point = _frame_chain(np.array(rotations), np.array(local))
    frame = starts[m]
    if not jacobian:
        return TipKinematics(point, frame, None, None)
    Jp, Jt = _tip_jacobian(starts, ends, point, np.array(dp), np.array(om))
    # (m, 3, 3) [section, component, parameter] -> (3, 3m), columns section by section
    return TipKinematics(
        point,
        frame,
        Jp.transpose(1, 0, 2).reshape(3, 3 * m),
        Jt.transpose(1, 0, 2).reshape(3, 3 * m),
    )


def _section_arc(
    l0_i: float, kx: float, kz: float, strain: float, jacobian: bool
) -> tuple[list, list, list | None, list | None]:
    """Rotation ``R_i``, end point ``p_i`` and (with ``jacobian``) their derivatives of one arc.

    Parameters
    ----------
    l0_i : float
        Unstrained section length ``l0_i`` [m].
    kx, kz : float
        Curvatures ``kappa_x``, ``kappa_z`` [1/m].
    strain : float
        Axial strain [-] (< 1).
    jacobian : bool
        Also compute the derivative columns (else they are None).

    Returns
    -------
    R_i : list, 3 x 3
        Rotation over the section, ``exp([phi_i]x)``.
    p_i : list, 3
        End point ``L_i J_l(phi_i) e_y`` [m] in the section's proximal frame.
    dp_i : list, 3 x 3 or None
        Columns kappa_x, kappa_z, strain of ``d p_i`` (proximal frame).
    om_i : list, 3 x 3 or None
        Columns kappa_x, kappa_z, strain of ``omega`` (distal frame).
    """
    L = l0_i * (1.0 - strain)
    a, c = kx * L, kz * L  # phi = (a, 0, c)
    theta = math.hypot(a, c)
    alpha, beta, gamma, delta = _coefficients(theta)
    # R_i = I + alpha [phi]x + beta [phi]x^2 with [phi]x^2 = phi phi^T - theta^2 I (Rodrigues)
    R_i = [
        [1.0 - beta * c * c, -alpha * c, beta * a * c],
        [alpha * c, 1.0 - beta * theta * theta, -alpha * a],
        [beta * a * c, alpha * a, 1.0 - beta * a * a],
    ]
    p_i = [-beta * c * L, alpha * L, beta * a * L]  # p_i = L J_l(phi) e_y, proximal frame
    if not jacobian:
        return R_i, p_i, None, None
    # columns kappa_x, kappa_z, strain of d p_i (proximal frame) and of omega (distal frame)
    L2 = L * L
    A1 = gamma - beta  # alpha'(theta)/theta = (cos theta - alpha)/theta^2 = gamma - beta
    dp_i = [
        [-L2 * c * a * delta, L2 * (-beta - c * c * delta), -l0_i * R_i[0][1]],
        [L2 * a * A1, L2 * c * A1, -l0_i * R_i[1][1]],
        [L2 * (beta + a * a * delta), L2 * a * c * delta, -l0_i * R_i[2][1]],
    ]
    om_i = [
        [L * (1.0 - gamma * c * c), L * gamma * a * c, -l0_i * kx],
        [-L * beta * c, L * beta * a, 0.0],
        [L * gamma * a * c, L * (1.0 - gamma * a * a), -l0_i * kz],
    ]
    return R_i, p_i, dp_i, om_i


def _frame_chain(
    R: np.ndarray, local_points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chain the arcs: the frame at each section's proximal end and each section's end point.

    Parameters
    ----------
    R : ndarray, shape (m, 3, 3)
        Rotation over each section.
    local_points : ndarray, shape (m, 3)
        End point of each section in its proximal frame [m].

    Returns
    -------
    starts : ndarray, shape (m + 1, 3, 3)
        ``starts[i]`` the frame at the proximal end of section ``i``; ``starts[m]`` the tip's.
    ends : ndarray, shape (m, 3)
        World end point of each section [m].
    point : ndarray, shape (3,)
        Tip position ``P`` [m].
    """
    m = R.shape[0]
    starts = np.empty((m + 1, 3, 3))
    ends = np.empty((m, 3))
    frame = starts[0] = np.eye(3)
    point = np.zeros(3)
    for i in range(m):
        point = point + frame @ local_points[i]
        frame = starts[i + 1] = frame @ R[i]
        ends[i] = point
    return starts, ends, point


def _tip_jacobian(
    starts: np.ndarray, ends: np.ndarray, point: np.ndarray, dp: np.ndarray, om: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``dP`` and ``dt`` of every section's parameters: ``R_start,i d p_i + omega x (P - P_end,i)``
    and ``omega x t``.

    Parameters
    ----------
    starts : ndarray, shape (m + 1, 3, 3)
        Frames from :func:`_frame_chain`.
    ends : ndarray, shape (m, 3)
        Section end points from :func:`_frame_chain` [m].
    point : ndarray, shape (3,)
        Tip position ``P`` [m].
    dp : ndarray, shape (m, 3, 3)
        ``d p_i`` per section, proximal frame.
    om : ndarray, shape (m, 3, 3)
        ``omega`` per section, distal frame.

    Returns
    -------
    Jp, Jt : ndarray, shape (m, 3, 3)
        ``dP/dq`` and ``dt/dq``, [section, component, parameter].
    """
    m = ends.shape[0]
    frame = starts[m]
    move = np.matmul(starts[:-1], dp)  # R_start,i d p_i [section, component, parameter], world
    omega = np.matmul(starts[1:], om)  # world rotation of everything distal to section i
    # omega x lever = -[lever]x omega and omega x t = -[t]x omega (np.cross is slow on small
    # arrays)
    lever = point - ends
    skew = np.zeros((m, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -lever[:, 2], lever[:, 1], -lever[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = lever[:, 2], -lever[:, 1], lever[:, 0]
    t = frame[:, 1]
    t_skew = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    Jp = move - np.matmul(skew, omega)
    Jt = -np.matmul(t_skew, omega)
    return Jp, Jt
