"""Predictions of the model and the residual vector of a fit (module docstring of :mod:`.fit`).

The prediction is the paper's model end to end: encoder readings -> configurations (eqs. 7-8, or
eq. 5 without slack) -> tracked points and tangents (§II-A arcs plus the tip offset); the residuals
are predicted minus measured tips in the tracker's frame (and tangents, configurations where
measured).
"""

from __future__ import annotations

import numpy as np

from ..model.batch import batch_configurations, batch_tip
from ..model.beam import BeamConfigurationModel
from ..model.parameters import CatheterParameters
from .data import Samples
from .jacobian import (
    batch_tip_jacobians,
    configuration_sensitivities,
    rotation_left_jacobian,
    skew,
)
from .options import FitOptions
from .parameter_map import ParameterMap
from .registration import Registration


def predict(
    parameters: CatheterParameters,
    displacements: np.ndarray,
    model: BeamConfigurationModel | None = None,
    slack: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Configurations (N, 3m), tracked points (N, 3) and unit tangents (N, 3) in ``catheter_base``.

    Parameters
    ----------
    parameters : CatheterParameters
        The catheter (zero offsets, free lengths and tip offset included).
    displacements : ndarray, shape (N, n)
        Encoder readings [m].
    model : BeamConfigurationModel, optional
        The beam model of ``parameters`` if already built.
    slack : bool
        Slack-aware (eqs. 7-8); False: ``q = A (y_enc - offset)`` (eq. 5) as if tendons could push.
    """
    model = model or BeamConfigurationModel(parameters)
    if slack:
        q = batch_configurations(model, displacements)  # eqs. 7-8, zero offsets applied
    else:
        q = model.model_displacements(displacements) @ model.forward_matrix.T
    points, tangents = batch_tip(
        model, q
    )  # the tracked point: distal end + tip_offset along the tangent
    return q, points, tangents


def predict_tips(
    parameters: CatheterParameters, registration: Registration, displacements: np.ndarray
) -> np.ndarray:
    """Predicted tracked points (N, 3) in the tracker's frame [m]."""
    return registration.apply(predict(parameters, displacements)[1])


class Residuals:
    """Residual vector of a sample set for fit vectors of a :class:`ParameterMap`."""

    def __init__(self, mapping: ParameterMap, samples: Samples, options: FitOptions) -> None:
        self.mapping, self.samples = mapping, samples
        self.slack = True
        self.prior: np.ndarray | None = (
            None  # weights [m per fit unit] of rows pulling x towards the start
        )
        self.tangent_rows = None
        if samples.tangent is not None:
            rows = np.isfinite(samples.tangent).all(axis=1)
            self.tangent_rows = rows if rows.any() else None
        self.tangent_weight = options.tangent_weight
        self.q_mask = None
        if samples.configuration is not None:
            lengths = np.repeat([s.length for s in mapping.start.sections], 3)
            per = np.tile([0.5, 0.5, 1.0], mapping.start.n_sections)
            self.q_weight = (
                options.configuration_weight
                * per
                * lengths ** np.tile([2, 2, 1], mapping.start.n_sections)
            )
            # the articulating sections' curvatures only (the entries eq. 9 weighs): the shaft is
            # seen over its last few cm only and its fitted arc is dominated by what the camera
            # cannot see; strains are tiny
            articulating = np.zeros(3 * mapping.start.n_sections, dtype=bool)
            for i in {t.section for t in mapping.start.tendons}:
                articulating[3 * i : 3 * i + 2] = True
            self.q_mask = np.isfinite(samples.configuration) & articulating
            self.q_measured = np.where(self.q_mask, samples.configuration, 0.0)

    def parts(self, x: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """Tip residuals (N, 3) [m] in the tracker frame (None without tips), configurations,
        tangents (base frame)."""
        params, registration = self.mapping.build(x)
        q, points, tangents = predict(params, self.samples.displacements, slack=self.slack)
        tip = None if self.samples.tip is None else registration.apply(points) - self.samples.tip
        return tip, q, tangents @ registration.rotation.T

    def __call__(self, x: np.ndarray) -> np.ndarray:
        try:
            tip, q, tangents = self.parts(x)
        except (
            ValueError
        ):  # a trial step outside the model's domain (singular C_m): a large, finite residual
            return np.full(self.size, 1.0)
        out = []
        if tip is not None:
            out.append(tip.ravel())
        if self.tangent_rows is not None:
            rows = self.tangent_rows
            out.append(self.tangent_weight * (tangents[rows] - self.samples.tangent[rows]).ravel())
        if self.q_mask is not None:
            out.append(((q - self.q_measured) * self.q_weight)[self.q_mask])
        if self.prior is not None:
            out.append(self.prior * (x - self.mapping.x0))
        r = np.concatenate(out)
        return np.where(np.isfinite(r), r, 1.0)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Analytic Jacobian (rows of :meth:`__call__`, columns of ``x``) by the chain rule
        (:mod:`.jacobian`).

        x -> (K_m, D, L_t K_t^-1, o) -> q (eqs. 2, 4, 5, 8; each sample's slack set fixed, the
        reduced system of its taut tendons) -> tracked point ``P(q) + tip_offset t(q)``
        (model.tip's derivatives) -> tracker frame ``R (P - pivot) + position``, ``R = exp(w)
        R_start``: ``d(R u)/dw = -[R u]x J_l(w)``.
        """
        mapping = self.mapping
        P = len(mapping)
        try:
            params, registration = mapping.build(x)
            model = BeamConfigurationModel(params)
            q, dq = configuration_sensitivities(
                model, self.samples.displacements, mapping.derivatives(x, model), slack=self.slack
            )
            end, t, Jp, Jt = batch_tip_jacobians(model, q)
        except ValueError:  # the residual is a constant there (see __call__)
            return np.zeros((self.size, P))
        R = registration.rotation
        groups = [e.group for e in mapping.entries]
        tip_col = [k for k, g in enumerate(groups) if g == "tip_offset"]
        pos_cols = [
            k for k, e in enumerate(mapping.entries) if e.name.startswith("registration.position")
        ]
        rot_cols = [
            k for k, e in enumerate(mapping.entries) if e.name.startswith("registration.rotation")
        ]
        Jl = rotation_left_jacobian(mapping.rotation_increment(x)) if rot_cols else None
        dt = np.matmul(Jt, dq)  # (N, 3, P) base frame
        out = []
        if self.samples.tip is not None:
            d_point = np.matmul(Jp, dq) + params.tip_offset * dt
            if tip_col:
                d_point[:, :, tip_col[0]] += t
            d_tip = np.einsum("ij,njp->nip", R, d_point)
            if pos_cols:
                for axis, k in zip("xyz", pos_cols):
                    d_tip[:, "xyz".index(mapping.entries[k].name[-1]), k] += 1.0
            if rot_cols:
                lever = (
                    end + params.tip_offset * t - mapping.pivot
                ) @ R.T  # R (P - pivot), P the tracked point
                d_rot = -np.matmul(skew(lever), Jl)  # (N, 3, 3) columns w_x, w_y, w_z
                for k in rot_cols:
                    d_tip[:, :, k] += d_rot[:, :, "xyz".index(mapping.entries[k].name[-1])]
            out.append(d_tip.reshape(-1, P))
        if self.tangent_rows is not None:
            rows = self.tangent_rows
            d_tan = np.einsum("ij,njp->nip", R, dt[rows])
            if rot_cols:
                d_rot = -np.matmul(skew(t[rows] @ R.T), Jl)
                for k in rot_cols:
                    d_tan[:, :, k] += d_rot[:, :, "xyz".index(mapping.entries[k].name[-1])]
            out.append(self.tangent_weight * d_tan.reshape(-1, P))
        if self.q_mask is not None:
            out.append((dq * self.q_weight[None, :, None])[self.q_mask])
        if self.prior is not None:
            out.append(np.diag(self.prior))
        J = np.concatenate(out)
        return np.where(np.isfinite(J), J, 0.0)

    def noise_rows(self, r: np.ndarray) -> np.ndarray:
        """The tip rows of residual vector ``r`` (all of it without tips): where the noise is
        estimated."""
        return r[: 3 * len(self.samples)] if self.samples.tip is not None else r

    @property
    def size(self) -> int:
        n = 0 if self.samples.tip is None else 3 * len(self.samples)
        n += 0 if self.tangent_rows is None else 3 * int(self.tangent_rows.sum())
        n += 0 if self.q_mask is None else int(self.q_mask.sum())
        return n + (0 if self.prior is None else self.prior.size)
