"""The beam configuration model (Camarillo et al. 2009, §II–III, eqs. 1–6, 10).

Configuration ``q`` holds a triple ``[kappa_x, kappa_z, axial_strain]`` per
section, proximal to distal (curvature in 1/m, axial strain dimensionless,
positive = compression). Tendon displacements ``y`` [m] are positive when a
tendon is pulled; tensions ``tau`` [N] are positive in tension.

Model and encoder displacements. The matrices act on the *model*
displacement ``y``, zero where every tendon is just straight and unloaded. A
drive's encoder counts from its own zero: a reading ``y_enc`` is
``y = y_enc - offset`` with the catheter's ``tendon_zero_offsets``.
:meth:`BeamConfigurationModel.model_displacements` and
:meth:`~BeamConfigurationModel.encoder_displacements` are the one place that
converts; the solvers take and give encoder values at their boundaries
(:class:`~catheter_control.model.slack.SlackSolver` reads encoder
displacements, the inverses command them) and work in model displacements
inside. With zero offsets (the default) the two are the same.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.linalg

from .checks import as_vector, numeric_array
from .parameters import CatheterParameters

#: Relative size below which an eigenvalue of C_m counts as zero (a singular design).
SINGULAR_TOLERANCE = 1e-12


class BeamConfigurationModel:
    """Linear beam configuration model of an m-section, n-tendon catheter.

    All matrices are computed once, at construction, from ``parameters``.

    Parameters
    ----------
    parameters : CatheterParameters
        The catheter.

    Raises
    ------
    ValueError
        If the compliance matrix ``C_m`` (eq. 4) is singular, i.e. some
        combination of tendons can be displaced without any tension (e.g.
        inextensible tendons with linearly dependent moment arms).
    """

    def __init__(self, parameters: CatheterParameters) -> None:
        if not isinstance(parameters, CatheterParameters):
            raise ValueError(
                f"parameters: expected CatheterParameters, got {type(parameters).__name__}"
            )
        self.parameters = parameters
        self.n_sections = m = parameters.n_sections
        self.n_tendons = n = parameters.n_tendons
        self.tendon_names = parameters.tendon_names

        sections = parameters.sections
        self.coupling_matrix = _coupling_matrix(parameters)
        self.manipulator_stiffness = np.diag(
            np.array(
                [[s.bending_stiffness, s.bending_stiffness, s.axial_stiffness] for s in sections]
            ).ravel()
        )
        lengths = np.array([s.length for s in sections])
        self.section_length_matrix = np.diag(np.repeat(lengths, 3))
        cumulative = np.cumsum(lengths)
        # eq. 4's tendon term: the whole length that stretches, inside the catheter and outside it
        # (drive, sheath)
        self.tendon_length_matrix = np.diag(
            np.array([cumulative[t.section] for t in parameters.tendons])
            + parameters.tendon_free_lengths
        )
        self.tendon_zero_offsets = parameters.tendon_zero_offsets  # read-only (n,) [m]
        self._offset = bool(np.any(self.tendon_zero_offsets != 0.0))
        self.tip_offset = parameters.tip_offset
        self.tendon_stiffness = np.diag([t.stiffness for t in parameters.tendons])

        D = self.coupling_matrix
        # K_m is diagonal: its inverse is elementwise; 1/inf = 0 for an inextensible tendon.
        self._km_inv = 1.0 / np.diag(self.manipulator_stiffness)
        tendon_compliance = np.diag(self.tendon_length_matrix) / np.diag(self.tendon_stiffness)
        C = D.T @ ((np.repeat(lengths, 3) * self._km_inv)[:, None] * D) + np.diag(
            tendon_compliance
        )
        C = 0.5 * (C + C.T)
        self.compliance_matrix = C
        _check_not_singular(C, self.tendon_names)
        cho = scipy.linalg.cho_factor(C)
        H = scipy.linalg.cho_solve(cho, np.eye(n))
        self.tension_stiffness_matrix = 0.5 * (H + H.T)
        self.forward_matrix = (self._km_inv[:, None] * D) @ self.tension_stiffness_matrix
        self._tension_only = self._km_inv[:, None] * D  # K_m^-1 D: tensions -> configuration
        self.configuration_size = 3 * m

    # ---------------------------------------------------------------- matrices
    @property
    def D(self) -> np.ndarray:
        """Tendon coupling matrix ``D`` (eq. 10), shape (3m, n), upper block-triangular."""
        return self.coupling_matrix

    @property
    def K_m(self) -> np.ndarray:
        """Manipulator stiffness ``K_m`` (eq. 2): ``diag(K_b, K_b, K_a)`` per section."""
        return self.manipulator_stiffness

    @property
    def L_0(self) -> np.ndarray:
        """Section length matrix ``L_0`` (eq. 3), shape (3m, 3m) [m]."""
        return self.section_length_matrix

    @property
    def L_t(self) -> np.ndarray:
        """Tendon length matrix ``L_t`` (§III-B) [m]: the length of each tendon that stretches
        under its tension.

        The sections up to the tendon's termination (the paper's ``l_t``) plus
        the tendon's free length outside the catheter
        (``CatheterParameters.tendon_free_lengths``, default 0), which carries
        the same tension and so adds ``l_free / K_t`` to eq. 4's diagonal.
        """
        return self.tendon_length_matrix

    @property
    def K_t(self) -> np.ndarray:
        """Tendon stiffness matrix ``K_t`` [N] (inf for an inextensible tendon)."""
        return self.tendon_stiffness

    @property
    def C_m(self) -> np.ndarray:
        """Compliance matrix ``C_m = D^T L_0 K_m^-1 D + L_t K_t^-1`` (eq. 4) [m/N]."""
        return self.compliance_matrix

    @property
    def A(self) -> np.ndarray:
        """Forward kinematics matrix ``A = K_m^-1 D C_m^-1`` (eq. 5)."""
        return self.forward_matrix

    @cached_property
    def moment_arm_pinv(self) -> np.ndarray:
        """Moore–Penrose pseudoinverse ``D^+`` of the coupling matrix."""
        return np.linalg.pinv(self.coupling_matrix)

    # ------------------------------------------------------------------ checks
    def check_configuration(self, q: object, name: str = "configuration") -> np.ndarray:
        """``q`` as a finite vector of 3 values per section (ValueError otherwise)."""
        return as_vector(name, q, self.configuration_size, unit="1/m, 1/m, - per section")

    def check_displacements(self, y: object, name: str = "displacements") -> np.ndarray:
        """``y`` as a finite vector of one displacement [m] per tendon."""
        return as_vector(name, y, self.n_tendons, unit="m")

    def check_tensions(self, tau: object, name: str = "tensions") -> np.ndarray:
        """``tau`` as a finite vector of one tension [N] per tendon."""
        return as_vector(name, tau, self.n_tendons, unit="N")

    # ------------------------------------------- encoder and model displacements
    def model_displacements(
        self, encoder_displacements: object, name: str = "encoder_displacements"
    ) -> np.ndarray:
        """Model displacements ``y = y_enc - offset`` [m] of encoder readings
        (``tendon_zero_offsets``).

        Parameters
        ----------
        encoder_displacements : array_like, shape (n,) or (N, n)
            Encoder readings ``y_enc`` [m], one per tendon (per row for N samples).
        name : str
            Name used in the error message.

        Returns
        -------
        ndarray, same shape
            A new array; equal to the input when every offset is zero.

        Raises
        ------
        ValueError
            If the input is not finite, or not one value per tendon (per row).
        """
        y = self._displacement_array(encoder_displacements, name)
        return y - self.tendon_zero_offsets if self._offset else y

    def encoder_displacements(
        self, model_displacements: object, name: str = "model_displacements"
    ) -> np.ndarray:
        """Encoder readings ``y_enc = y + offset`` [m] of model displacements: what a drive is
        commanded.

        The inverse of :meth:`model_displacements`; same shapes, same errors.
        """
        y = self._displacement_array(model_displacements, name)
        return y + self.tendon_zero_offsets if self._offset else y

    def model_displacement_limits(
        self, lower: float, upper: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Limits ``[lower, upper]`` [m] on the *encoder* displacements, as per-tendon limits on
        model ones.

        A command limit is a limit on what the drive is told (the encoder
        value); in the model it is ``lower - offset <= y <= upper - offset``.
        ``-inf``/``inf`` stay infinite.

        Returns
        -------
        lower, upper : ndarray, shape (n,)
            [m].
        """
        lo = np.full(self.n_tendons, float(lower))
        hi = np.full(self.n_tendons, float(upper))
        if self._offset:
            lo, hi = lo - self.tendon_zero_offsets, hi - self.tendon_zero_offsets
        return lo, hi

    def _displacement_array(self, value: object, name: str) -> np.ndarray:
        if isinstance(value, np.ndarray) and value.ndim == 1:
            return self.check_displacements(value, name)
        y = numeric_array(
            name, value, f"one displacement [m] per tendon ({self.n_tendons}), per row"
        )
        if y.ndim not in (1, 2) or y.shape[-1] != self.n_tendons:
            raise ValueError(
                f"{name}: expected shape ({self.n_tendons},) or (N, {self.n_tendons}) "
                "[m] (one value "
                f"per tendon: {', '.join(self.tendon_names)}), got shape {y.shape}"
            )
        if not np.isfinite(y).all():
            bad = np.argwhere(~np.isfinite(y))[0].tolist()
            raise ValueError(
                f"{name}: expected finite displacements [m], got {y[tuple(bad)]} at index {bad}"
            )
        return y

    # ------------------------------------------------------------- kinematics
    def forward_kinematics(self, displacements: object) -> np.ndarray:
        """Configuration ``q = A y`` (eq. 5), ignoring slack.

        Parameters
        ----------
        displacements : array_like, shape (n,)
            Model tendon displacements ``y`` [m] (:meth:`model_displacements` of encoder readings).

        Returns
        -------
        ndarray, shape (3m,)
            ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section.
        """
        return self.forward_matrix @ self.check_displacements(displacements)

    def tensions(self, displacements: object) -> np.ndarray:
        """Tendon tensions ``tau = C_m^-1 y`` [N] (inverse of eq. 4), negative where a tendon would
        push."""
        return self.tension_stiffness_matrix @ self.check_displacements(displacements)

    def displacements(self, tensions: object) -> np.ndarray:
        """Tendon displacements ``y = C_m tau`` [m] (eq. 4)."""
        return self.compliance_matrix @ self.check_tensions(tensions)

    def internal_loads(self, tensions: object) -> np.ndarray:
        """Internal loads ``D tau`` (eq. 2): ``[M_x, M_z]`` [N·m] and axial force [N] per
        section."""
        return self.coupling_matrix @ self.check_tensions(tensions)

    def configuration_from_tensions(self, tensions: object) -> np.ndarray:
        """Configuration ``q = K_m^-1 D tau`` (eq. 2) for given tensions [N]."""
        return self._tension_only @ self.check_tensions(tensions)

    def bend_planes(self, configuration: object) -> np.ndarray:
        """Bend plane ``beta_i = atan(kappa_z,i / kappa_x,i) + pi/2`` per section (§IV-B) [rad].

        Evaluated with the quadrant-aware ``atan2`` and wrapped to ``[0, 2 pi)``,
        ``beta_i`` is the direction in the x–z plane, measured from +x towards +z,
        in which section ``i`` deflects. NaN for a straight section, whose bend
        plane is undefined.
        """
        q = self.check_configuration(configuration).reshape(-1, 3)
        return bend_plane_angles(q[:, 0], q[:, 1])

    def moment_angles(self, tensions: object) -> np.ndarray:
        """Moment angle ``∠M_i`` per section (§IV-B) [rad], in ``[0, 2 pi)``.

        The polar angle of the first two elements ``[M_x, M_z]`` of section i's
        block of ``D tau``. The model predicts ``beta_i = ∠M_i + pi/2``: the
        section bends perpendicular to its moment, which is the 1:1 line of
        Fig. 7 (the paper's quoted ranges, proximal 180°–270° and distal
        0°–90°, are those of ``∠M``). NaN for a section that carries no moment.
        """
        loads = self.internal_loads(tensions).reshape(-1, 3)
        angle = np.mod(np.arctan2(loads[:, 1], loads[:, 0]), 2 * np.pi)
        return np.where(np.hypot(loads[:, 0], loads[:, 1]) > 0, angle, np.nan)


def bend_plane_angles(kappa_x: object, kappa_z: object) -> np.ndarray:
    """Bend plane ``atan2(kappa_z, kappa_x) + pi/2`` wrapped to ``[0, 2 pi)``; NaN where straight.

    ``kappa_x`` and ``kappa_z`` [1/m] are finite arrays (or scalars) of the same shape.
    """
    kappa_x = numeric_array("kappa_x", kappa_x, "curvatures [1/m]")
    kappa_z = numeric_array("kappa_z", kappa_z, "curvatures [1/m]")
    if kappa_x.shape != kappa_z.shape:
        raise ValueError(
            f"kappa_x, kappa_z: expected the same shape, got {kappa_x.shape} and {kappa_z.shape}"
        )
    if not (np.isfinite(kappa_x).all() and np.isfinite(kappa_z).all()):
        raise ValueError("kappa_x, kappa_z: expected finite curvatures [1/m], found NaN or inf")
    beta = np.mod(np.arctan2(kappa_z, kappa_x) + 0.5 * np.pi, 2 * np.pi)
    return np.where(np.hypot(kappa_x, kappa_z) > 0, beta, np.nan)


def _coupling_matrix(parameters: CatheterParameters) -> np.ndarray:
    """Tendon coupling matrix ``D`` of eq. 10: column j has ``[d_z, -d_x, 1]`` in every section i
    <= s_j."""
    D = np.zeros((3 * parameters.n_sections, parameters.n_tendons))
    for j, tendon in enumerate(parameters.tendons):
        for i in range(tendon.section + 1):
            d_x, d_z = tendon.location[i]
            D[3 * i : 3 * i + 3, j] = (d_z, -d_x, 1.0)
    return D


def _check_not_singular(C: np.ndarray, names: tuple[str, ...]) -> None:
    eigenvalues, vectors = np.linalg.eigh(C)
    if eigenvalues[0] > SINGULAR_TOLERANCE * max(eigenvalues[-1], 0.0) and eigenvalues[0] > 0:
        return
    null = vectors[:, 0]
    involved = [names[j] for j in np.flatnonzero(np.abs(null) > 1e-6 * np.abs(null).max())]
    raise ValueError(
        "catheter design: the compliance matrix C_m (eq. 4) is singular "
        "(smallest/largest eigenvalue "
        f"{eigenvalues[0]:.3g}/{eigenvalues[-1]:.3g}): tendons {', '.join(involved)} can "
        "move together "
        "without any tension; expected linearly independent tendon moment arms [d_z, -d_x, "
        "1] or finite "
        "tendon stiffness K_t"
    )
