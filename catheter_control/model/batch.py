"""Slack-aware forward kinematics and tip pose of N samples at once (for identification).

A fit evaluates the model on every recorded sample once per residual
evaluation, so the per-sample work of :class:`~catheter_control.model.slack.SlackSolver`
and :func:`~catheter_control.model.tip.tip_kinematics` (Python per sample)
is done here in numpy over the samples, looping over the ``m`` sections only.
Nothing here builds an OSQP problem: a model re-parameterised during a fit
costs only its :class:`~catheter_control.model.beam.BeamConfigurationModel`.

Forward kinematics with slack (eqs. 7–8) of encoder readings ``Y`` (N, n):

1. model displacements ``y_hat = y_enc - tendon_zero_offsets``;
2. tensions ``tau_hat = C_m^-1 y_hat`` (eq. 4) of every sample in one product;
   where all are >= 0 (within the same rounding tolerance as the
   :class:`~catheter_control.model.slack.SlackSolver`) nothing is slack and
   ``q = A y_hat`` (eq. 5);
3. the others solve eq. 8's complementarity problem ``tau = C_m^-1 (y_hat +
   delta) >= 0, delta >= 0, delta_j tau_j = 0`` (unique: ``C_m^-1`` is SPD) by
   block principal pivoting over the slack set, vectorised over the samples
   that share a candidate set: start from the tendons whose ``tau_hat`` is
   negative, solve ``H_SS delta_S = -tau_hat_S`` exactly, and move a tendon out
   of the set if its slack is negative, into it if its tension is; a sample is
   done when its set passes the complementarity check (the SlackSolver's). The
   few that cycle are solved per sample by Lawson–Hanson NNLS (checked the same
   way) and, should that fail too, by a SlackSolver.

The tip pose is the constant-curvature chain of :mod:`~catheter_control.model.tip`
(Rodrigues' rotation per section, the arc's end point ``L J_l(phi) e_y``, the
same series below ``SERIES_THRESHOLD``), plus the catheter's ``tip_offset``
along the tip tangent: the tracked point (a sensor, a marker band).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .beam import BeamConfigurationModel
from .checks import instance, numeric_array
from .slack import COMPLEMENTARITY_TOLERANCE, SlackSolver
from .tip import arc_coefficients


@dataclass(frozen=True)
class BatchSlack:
    """Forward kinematics with slack (eqs. 7–8) of N samples.

    Attributes
    ----------
    effective_displacements : ndarray, shape (N, n)
        Model displacements ``y = y_hat + delta`` [m] that do work (``y_hat`` = encoder minus zero
        offsets).
    tensions : ndarray, shape (N, n)
        ``tau = C_m^-1 y >= 0`` [N]; exactly 0 on the slack tendons.
    slack : ndarray of bool, shape (N, n)
        Which tendons are slack in each sample.
    configurations : ndarray, shape (N, 3m)
        ``q = A y`` per sample: ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section.
    """

    effective_displacements: np.ndarray
    tensions: np.ndarray
    slack: np.ndarray
    configurations: np.ndarray


def batch_slack(model: BeamConfigurationModel, displacements: object) -> BatchSlack:
    """Slack-aware forward kinematics (eq. 8) of N encoder readings, with tensions and slack sets.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (its ``tendon_zero_offsets`` convert the readings).
    displacements : array_like, shape (N, n)
        Encoder readings [m], one row per sample.

    Returns
    -------
    BatchSlack

    Raises
    ------
    ValueError
        If ``displacements`` is not a finite (N, n) array.
    """
    instance("model", model, BeamConfigurationModel)
    encoder = _samples("displacements", displacements, model.n_tendons, "m")
    y_hat = model.model_displacements(encoder, "displacements")
    H = model.tension_stiffness_matrix
    tau = y_hat @ H  # H is symmetric: row i is C_m^-1 y_hat_i
    scale = np.abs(y_hat).max(axis=1) if y_hat.size else np.zeros(0)
    # the SlackSolver's tolerances: rounding of a tension is relative to the terms summed into it
    tension_tol = COMPLEMENTARITY_TOLERANCE * float(np.abs(H).sum(axis=1).max()) * scale
    slack_tol = COMPLEMENTARITY_TOLERANCE * scale
    slack = np.zeros(y_hat.shape, dtype=bool)
    y = y_hat.copy()
    pending = np.flatnonzero(tau.min(axis=1, initial=np.inf) < -tension_tol)
    if pending.size:
        guess = tau[pending] < -tension_tol[pending, None]
        for _ in range(2 * model.n_tendons + 2):  # block principal pivoting, capped (it may cycle)
            pending, guess = _pivot(
                H, y_hat, tau, y, slack, pending, guess, tension_tol, slack_tol
            )
            if not pending.size:
                break
        if pending.size:
            _per_sample(model, encoder, y_hat, tau, y, slack, pending, tension_tol, slack_tol)
    return BatchSlack(y, tau, slack, y @ model.forward_matrix.T)


def batch_configurations(model: BeamConfigurationModel, displacements: object) -> np.ndarray:
    """Configurations of N encoder readings by slack-aware forward kinematics (eqs. 7–8),
    vectorised.

    Equal (to rounding) to ``SlackSolver(model).solve(y).configuration`` for every row ``y``.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    displacements : array_like, shape (N, n)
        Encoder readings [m] (the model's are these minus ``tendon_zero_offsets``).

    Returns
    -------
    ndarray, shape (N, 3m)
        ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section, per sample.

    Raises
    ------
    ValueError
        If ``displacements`` is not a finite (N, n) array.
    """
    return batch_slack(model, displacements).configurations


def batch_tip(
    model: BeamConfigurationModel, configurations: object
) -> tuple[np.ndarray, np.ndarray]:
    """Tracked point and unit tip tangent of N configurations (constant curvature), vectorised.

    The tracked point is the distal end plus ``tip_offset`` [m] along the tip
    tangent; with ``tip_offset = 0`` it is
    :func:`~catheter_control.model.tip.tip_kinematics`'s ``position``.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (section lengths ``l0``, ``tip_offset``).
    configurations : array_like, shape (N, 3m)
        ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section, per sample.

    Returns
    -------
    positions : ndarray, shape (N, 3)
        Tracked points in ``catheter_base`` [m].
    tangents : ndarray, shape (N, 3)
        Unit tangents at the tip.

    Raises
    ------
    ValueError
        If ``configurations`` is not a finite (N, 3m) array, or an axial strain is >= 1.
    """
    instance("model", model, BeamConfigurationModel)
    q = _samples(
        "configurations", configurations, model.configuration_size, "1/m, 1/m, - per section"
    )
    strain = q[:, 2::3]
    if (strain >= 1.0).any():
        k, i = (int(v) for v in np.argwhere(strain >= 1.0)[0])
        raise ValueError(
            f"configurations[{k}]: axial strain of section {i} must be < 1 (compression "
            "of its whole "
            f"length), got {strain[k, i]}"
        )
    N = q.shape[0]
    point = np.zeros((N, 3))
    frame = np.broadcast_to(np.eye(3), (N, 3, 3))
    R = np.empty((N, 3, 3))
    for i, l0 in enumerate(np.diag(model.section_length_matrix)[::3].tolist()):
        L = l0 * (1.0 - q[:, 3 * i + 2])
        a, c = (
            q[:, 3 * i] * L,
            q[:, 3 * i + 1] * L,
        )  # phi = (a, 0, c), the section's rotation vector
        theta = np.hypot(a, c)
        alpha, beta = arc_coefficients(theta)
        # p_i = L J_l(phi) e_y in the section's proximal frame, moved into catheter_base
        px, py, pz = -beta * c * L, alpha * L, beta * a * L
        point = (
            point
            + frame[:, :, 0] * px[:, None]
            + frame[:, :, 1] * py[:, None]
            + frame[:, :, 2] * pz[:, None]
        )
        # R_i = I + alpha [phi]x + beta [phi]x^2 (Rodrigues), [phi]x^2 = phi phi^T - theta^2 I
        R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1.0 - beta * c * c, -alpha * c, beta * a * c
        R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = alpha * c, 1.0 - beta * theta * theta, -alpha * a
        R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = beta * a * c, alpha * a, 1.0 - beta * a * a
        frame = np.matmul(frame, R)
    tangents = frame[:, :, 1].copy()
    positions = point + model.tip_offset * tangents if model.tip_offset else point
    return positions, tangents


# ----------------------------------------------------------------- helpers
def _samples(name: str, value: object, width: int, unit: str) -> np.ndarray:
    """``value`` as a finite float array of shape (N, width); ValueError naming ``name``
    otherwise."""
    x = numeric_array(name, value, f"an (N, {width}) array [{unit}]")
    if x.ndim != 2 or x.shape[1] != width:
        raise ValueError(
            f"{name}: expected an array of shape (N, {width}) [{unit}], one row per sample, "
            f"got shape {x.shape}"
        )
    if not np.isfinite(x).all():
        bad = np.argwhere(~np.isfinite(x))[0].tolist()
        raise ValueError(
            f"{name}: expected finite values [{unit}], got {x[tuple(bad)]} at row {bad[0]}, "
            f"column {bad[1]}"
        )
    return x


def _accept(
    H, y_hat, tau, y, slack, rows, index, delta, tension_tol, slack_tol
) -> tuple[np.ndarray, np.ndarray]:
    """Check complementarity of slack ``delta`` on tendons ``index`` for samples ``rows``; store
    those that pass.

    Returns the mask of the rows that passed, and their trial tensions (all rows).
    """
    trial = y_hat[rows].copy()
    trial[:, index] += delta
    t = trial @ H
    ok = t.min(axis=1) >= -tension_tol[rows]
    if index.size:
        ok &= delta.min(axis=1) >= -slack_tol[rows]
    good = rows[ok]
    if good.size:
        t_ok = t[ok]
        t_ok[:, index] = 0.0  # exactly, not rounding noise around it (as the SlackSolver)
        y[good], tau[good] = trial[ok], t_ok
        slack[good[:, None], index[None, :]] = True
    return ok, t


def _pivot(
    H, y_hat, tau, y, slack, pending, guess, tension_tol, slack_tol
) -> tuple[np.ndarray, np.ndarray]:
    """One block-principal-pivoting round over the pending samples, grouped by candidate slack
    set."""
    n = guess.shape[1]
    if (
        n <= 62
    ):  # a set as the bits of an integer: np.unique on integers is ~100x faster than on rows
        codes = guess @ (np.int64(1) << np.arange(n, dtype=np.int64))
        _, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
        keys = guess[first]
    else:
        keys, inverse = np.unique(guess, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    keep, next_guess = [], []
    for k, key in enumerate(keys):
        rows = pending[inverse == k]
        index = np.flatnonzero(key)
        if index.size:
            # slack tendons carry no tension: H_SS delta_S = -tau_hat_S (H_SS is SPD)
            delta = -np.linalg.solve(H[np.ix_(index, index)], tau[rows][:, index].T).T
        else:
            delta = np.zeros((rows.size, 0))
        ok, t = _accept(H, y_hat, tau, y, slack, rows, index, delta, tension_tol, slack_tol)
        if (~ok).any():
            g = np.zeros((int((~ok).sum()), y_hat.shape[1]), dtype=bool)
            g[:, index] = (
                delta[~ok] >= -slack_tol[rows[~ok], None]
            )  # negative slack: leave the set
            g |= t[~ok] < -tension_tol[rows[~ok], None]  # pushing: join it
            keep.append(rows[~ok])
            next_guess.append(g)
    if not keep:
        return np.zeros(0, dtype=int), np.zeros((0, y_hat.shape[1]), dtype=bool)
    return np.concatenate(keep), np.vstack(next_guess)


def _per_sample(model, encoder, y_hat, tau, y, slack, pending, tension_tol, slack_tol) -> None:
    """The samples pivoting did not settle: Lawson–Hanson NNLS each (checked), else a
    SlackSolver."""
    H = model.tension_stiffness_matrix
    R = np.linalg.cholesky(H).T  # H = R^T R
    solver = None
    for row in pending.tolist():
        rows = np.array([row])
        delta, _ = scipy.optimize.nnls(R, -(R @ y_hat[row]))
        index = np.flatnonzero(delta > 0)
        if index.size:
            exact = -np.linalg.solve(H[np.ix_(index, index)], tau[row, index])
        else:
            exact = np.zeros(0)
        ok, _ = _accept(
            H, y_hat, tau, y, slack, rows, index, exact[None, :], tension_tol, slack_tol
        )
        if ok[0]:
            continue
        solver = (
            SlackSolver(model) if solver is None else solver
        )  # the last resort: OSQP, then its own checks
        answer = solver.solve(encoder[row])
        y[row], tau[row] = answer.effective_displacements, answer.tensions
        slack[row] = answer.slack > 0
