"""Inverse kinematics of the beam configuration model (Camarillo et al. 2009, §II-D, §V).

Two closed-form inverses of ``q = A y`` (eq. 5):

``weighted_pinv``
    ``A^+ = pinv(W A) W`` (eq. 9): least squares on the configuration entries
    weighted by the diagonal of ``W``; for underactuated catheters such as the
    paper's, whose default ``W = diag(0,0,0,1,1,0,1,1,0)`` weights only the
    curvatures of the two articulating sections.
``min_norm``
    ``A^+ = C_m D^+ K_m`` (§II-D): the minimum-norm tensions that produce the
    configuration's internal loads, for overactuated catheters (``rank(D) = 3m``);
    refused otherwise, where it would be a least-squares fit mixing moment and
    force rows rather than a solution.
``geometric``
    ``y = D^T L_0 q``: the tendon path lengths of the configuration with no
    modelled compliance (the first term of eq. 3), the purely geometric
    controller the paper compares against in §V ("coupled" in Fig. 8). A
    baseline: it ignores tendon stretch, axial compression under load and the
    load coupling between sections.

Rank of eq. 9
-------------
``W A`` is rank deficient whenever the weighted entries ask for more
independent motions than the tendons provide, e.g. both curvatures of a section
and of the next one weighted while a single tendon terminates on the first:
one combination of the four curvatures is then fixed by the design. In exact
arithmetic ``pinv(W A)`` ignores that combination; in floating point its zero
singular value comes out at rounding level, above ``numpy.linalg.pinv``'s
fixed ``rcond = 1e-15`` cutoff, and inverting it gave commands of ~1e9 m.
:class:`InverseKinematics` therefore decides the rank itself, on the factor
of ``W A`` whose rounding is known (``rank_tolerance``) and on what the
stored ``W A`` resolves (``resolution_limit``), computes the
minimum-norm least-squares inverse of that rank, and reports the rank and the
goal components the command cannot reach.

Neither guarantees positive tension; each solution reports the tendons that
would have to push and the configuration the slack-aware model (eq. 8)
predicts for the command.
"""

from __future__ import annotations

import enum
import math
from typing import Sequence

import numpy as np

from .checks import MAX_STRAIN, as_vector, choice, instance
from .beam import BeamConfigurationModel
from .slack import SlackSolution, SlackSolver


class InverseMethod(str, enum.Enum):
    """The closed-form inverse kinematics methods; members compare equal to their strings (ROS
    parameters)."""

    WEIGHTED_PINV = "weighted_pinv"  # eq. 9
    MIN_NORM = "min_norm"  # minimum-norm tensions
    GEOMETRIC = "geometric"  # y = D^T L0 q, the paper's uncompensated baseline

    def __str__(self) -> str:
        return self.value


#: The methods' names (the schema's and the CLI's choices).
METHODS = tuple(m.value for m in InverseMethod)

#: Names of the three configuration entries of a section, as used in
#: :attr:`InverseSolution.unreachable`.
COMPONENTS = ("kappa_x", "kappa_z", "axial_strain")

#: Safety factor of the default rank tolerance over the rounding bound ``max(p, n) * eps``
#: (InverseKinematics).
RANK_SAFETY_FACTOR = 16.0

#: A weighted goal entry counts as unreachable when its weighted residual exceeds this fraction of
#: ``|W q|_2``.
UNREACHABLE_TOLERANCE = 1e-9


def component_name(index: int) -> str:
    """Name of configuration entry ``index``, e.g. ``"section 1 kappa_z"`` (sections counted from
    0)."""
    return f"section {index // 3} {COMPONENTS[index % 3]}"


def default_weights(model: BeamConfigurationModel) -> np.ndarray:
    """Diagonal of the paper's weight matrix W, generalised (§V).

    Weight 1 on both curvatures of every section on which a tendon terminates
    (an articulating section), 0 on axial strains and on sections with no
    tendon of their own. For the Table I catheter this is the paper's
    ``diag(0, 0, 0, 1, 1, 0, 1, 1, 0)``.
    """
    instance("model", model, BeamConfigurationModel)
    weights = np.zeros(model.configuration_size)
    for section in {t.section for t in model.parameters.tendons}:
        weights[3 * section : 3 * section + 2] = 1.0
    return weights


def check_goal_limits(
    goal: np.ndarray, curvature_limit: float, axial_strain_limit: float, name: str = "goal"
) -> None:
    """ValueError naming the section and field of ``goal`` beyond ``curvature_limit`` [1/m] or
    ``axial_strain_limit``.

    Each component is compared first, so that ``|kappa|`` is only formed from
    bounded values: a goal of 1e308 is refused by its name, without an
    overflow (no RuntimeWarning).
    """
    q = np.asarray(goal, dtype=float).reshape(-1, 3)
    for i, (kx, kz, strain) in enumerate(q):
        for field, value in (("kappa_x", kx), ("kappa_z", kz)):
            if abs(value) > curvature_limit:
                raise ValueError(
                    f"{name} section {i} {field} = {value:.4g} 1/m: beyond curvature_limit "
                    f"{curvature_limit:g} 1/m (expected |kappa| <= it)"
                )
        kappa = math.hypot(kx, kz)  # both within the limit: no overflow
        if kappa > curvature_limit:
            raise ValueError(
                f"{name} section {i} kappa_x, kappa_z = {kx:.4g}, {kz:.4g} 1/m: |kappa| = "
                f"{kappa:.4g} 1/m "
                f"beyond curvature_limit {curvature_limit:g} 1/m"
            )
        if abs(strain) > axial_strain_limit:
            raise ValueError(
                f"{name} section {i} axial_strain = {strain:.4g}: expected |axial strain| <= "
                f"axial_strain_limit {axial_strain_limit:g} (beyond axial_strain_limit)"
            )


def goal_bounds(model: BeamConfigurationModel) -> tuple[float, float]:
    """The largest ``|kappa|`` [1/m] and ``|axial strain|`` of a section that the model can mean.

    ``MAX_STRAIN`` (:mod:`.checks`) as the bending strain at the catheter's
    outer radius (or the farthest tendon, if that is farther out), and as the
    axial strain: the paper's model is linear-elastic, small-strain.
    """
    params = model.parameters
    radius = max(
        [float(params.outer_radius)] + [float(np.abs(t.location).max()) for t in params.tendons]
    )
    return MAX_STRAIN / radius, MAX_STRAIN


def check_goal_plausible(
    model: BeamConfigurationModel, goal: np.ndarray, name: str = "goal"
) -> np.ndarray:
    """``goal`` (finite, 3 per section) if every section is within :func:`goal_bounds`, else a
    ValueError.

    For callers facing users (``catheter_model``), before any arithmetic: a goal of
    1e300 1/m would otherwise overflow the inverse and be reported as an axial
    strain of some section.
    """
    q = model.check_configuration(goal, name)
    kappa_max, strain_max = goal_bounds(model)
    sections = q.reshape(-1, 3)
    for i, (kx, kz, strain) in enumerate(sections):
        big = max(abs(kx), abs(kz))
        kappa = (
            big * math.hypot(kx / big, kz / big) if big > 0 else 0.0
        )  # no overflow of the squares
        if kappa > kappa_max:
            raise ValueError(
                f"{name}: section {i}: |kappa| = {kappa:.4g} 1/m is beyond what the "
                "model can mean, "
                f"<= {kappa_max:.4g} 1/m (a bending strain of {MAX_STRAIN:g} at the "
                "catheter's radius)"
            )
        if abs(strain) > strain_max:
            raise ValueError(
                f"{name}: section {i}: axial strain {strain:.4g} is beyond what the "
                "model can mean, "
                f"|strain| <= {strain_max:g}"
            )
    return q


class InverseSolution:
    """Tendon command for a configuration goal.

    Attributes
    ----------
    goal : ndarray, shape (3m,)
        The configuration asked for.
    displacements : ndarray, shape (n,)
        Commanded tendon displacements [m], as the drive's encoders count
        them: the model's ``y`` plus the tendon zero offsets (``y`` itself with
        zero offsets).
    tensions : ndarray, shape (n,)
        Tensions ``C_m^-1 y`` [N] the command needs, negative where a tendon would push.
    pushing_tendons : tuple of str
        Names of the tendons whose needed tension is negative.
    predicted : SlackSolution
        Slack-aware forward kinematics (eq. 8) of the command: what the catheter
        actually reaches. Computed on first access.
    rank : int or None
        Rank of the matrix the method inverts (:attr:`InverseKinematics.rank`):
        of ``W A`` for ``weighted_pinv``, of ``D`` (= 3m) for ``min_norm``,
        None for ``geometric``, which inverts nothing.
    residual : ndarray, shape (3m,) or None
        ``weighted_pinv`` only: the weighted residual ``W (A y - q)`` of eq. 9's
        least-squares problem, in the units of ``W q`` (0 on unweighted entries).
        Evaluated as ``-(I - P) W q`` with ``P`` the orthogonal projector onto
        the range of ``W A`` (equal in exact arithmetic, and free of the
        ``cond(W A)`` rounding of forming ``A y``). None for the other methods.
    unreachable : tuple of str
        The weighted goal entries the command misses, named as ``"section 1
        kappa_z"`` (sections counted from 0, proximal first): the entries ``i``
        with ``w_i > 0`` and ``|residual_i| > UNREACHABLE_TOLERANCE * |W q|_2``,
        i.e. where the part of ``W q`` outside the range of ``W A`` (in its left
        null space: what no command can produce) is not negligible in the
        metric eq. 9 minimises. Empty when the goal is reachable, even on a
        rank-deficient ``W A``; non-empty also for a full-rank but
        overdetermined ``W A`` (more weighted entries than tendons) whenever the
        goal is not a configuration the tendons can produce. Always empty for
        ``min_norm`` (exact) and ``geometric`` (no target to miss).

    ``predicted``, ``residual`` and ``unreachable`` are computed on first
    access: a command alone costs the matrix products of eq. 9.
    """

    __slots__ = (
        "goal",
        "displacements",
        "tensions",
        "rank",
        "_pushing",
        "_names",
        "_solver",
        "_predicted",
        "_inverse",
        "_residual",
    )

    def __init__(
        self, goal, displacements, tensions, pushing, names, solver, rank=None, inverse=None
    ) -> None:
        self.goal = goal
        self.displacements = displacements
        self.tensions = tensions
        self.rank = rank
        self._pushing = pushing
        self._names = names
        self._solver = solver
        self._predicted: SlackSolution | None = None
        self._inverse = (
            inverse  # the InverseKinematics that made it: residual and unreachable on demand
        )
        self._residual: tuple[np.ndarray | None, tuple[str, ...]] | None = None

    @property
    def residual(self) -> np.ndarray | None:
        return self._goal_residual()[0]

    @property
    def unreachable(self) -> tuple[str, ...]:
        return self._goal_residual()[1]

    def _goal_residual(self) -> tuple[np.ndarray | None, tuple[str, ...]]:
        if self._residual is None:
            self._residual = (
                (None, ()) if self._inverse is None else self._inverse.goal_residual(self.goal)
            )
        return self._residual

    @property
    def pushing_tendons(self) -> tuple[str, ...]:
        return tuple(self._names[self._pushing])

    @property
    def predicted(self) -> SlackSolution:
        if self._predicted is None:
            self._predicted = self._solver.solve(self.displacements)
        return self._predicted

    @property
    def predicted_configuration(self) -> np.ndarray:
        """Configuration the slack-aware model predicts for the command (see :attr:`predicted`)."""
        return self.predicted.configuration

    def __repr__(self) -> str:
        return (
            f"InverseSolution(displacements={self.displacements!r}, tensions={self.tensions!r}, "
            f"pushing_tendons={self.pushing_tendons!r}, rank={self.rank!r}, "
            f"unreachable={self.unreachable!r})"
        )


class InverseKinematics:
    """Configuration goal -> tendon displacements, with the inverse matrix computed once.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    method : {"weighted_pinv", "min_norm", "geometric"}
        Which inverse (module docstring).
    weights : sequence of float, optional
        Diagonal of ``W`` (3 per section, >= 0, not all zero) for
        ``weighted_pinv``; default :func:`default_weights`. Not used by the other methods.
    slack_solver : SlackSolver, optional
        Solver for the predicted configuration; one is made for ``model`` if not given.
    rank_tolerance : float, optional
        ``weighted_pinv`` only. Relative cutoff of the rank decision for eq. 9:
        singular values of the equilibrated geometric factor ``E`` (below) at or
        under ``rank_tolerance * s_max(E)`` count as zero. In ``[0, 1)``;
        default ``RANK_SAFETY_FACTOR * max(p, n) * eps`` (``p`` weighted
        entries, ``n`` tendons, ``eps`` the float64 machine epsilon), ~1.4e-14
        for the Table I catheter.

    Notes
    -----
    *Where the rank is decided.* ``W A = W K_m^-1 D C_m^-1`` (eq. 5) and
    ``C_m^-1`` is nonsingular (the model refuses a singular ``C_m``), so
    ``rank(W A) = rank(G)`` with ``G = W K_m^-1 D`` restricted to the weighted
    rows, and both have the same left null space (the goal combinations no
    command produces). ``G`` is formed from the parameters with at most three
    roundings per entry (``1/K``, ``x d``, ``x w``): an *entrywise* relative error
    below ``1.5 eps`` (subnormal entries, below ``finfo(float).tiny``, have no
    relative accuracy and are taken as 0). ``A`` itself carries the rounding of the Cholesky
    inverse of ``C_m``, amplified by ``cond(C_m)`` (6e4 for the defect's catheter, far
    more for stiff inextensible designs), which is why its exact zero singular
    value came out at 2.5e-15 of the largest: no fixed cutoff on ``W A`` separates
    that from a genuine small singular value.

    *Why equilibrate.* The rows of ``G`` differ by orders of magnitude (the
    weights, ``1/K_b`` vs ``1/K_a``, curvature [1/m] vs strain [-]) and its
    columns by tendon radius; a cutoff relative to ``s_max(G)`` would call a
    well-determined but small row (a lightly weighted entry) dependent. Rank is
    invariant under nonsingular diagonal scaling and so is an entrywise
    relative error, so the decision is made on ``E = R G S`` with ``R`` and ``S``
    the powers of two that bring every row's, then every column's, largest
    entry to ``[1, 2)`` (exact scalings: no rounding added). Then
    ``|dE|_2 <= |dE|_F <= 1.5 eps |E|_F <= 1.5 eps sqrt(min(p, n)) s_max(E)``,
    and LAPACK's SVD adds a backward error of order ``max(p, n) eps s_max(E)``:
    a singular value below ``max(p, n) eps s_max(E)`` is indistinguishable from
    zero, and the factor 16 is the margin over the constants of those bounds.
    A geometry closer to dependent than ~1e-14 relative (tendons 1e-14 rad
    apart) is below any manufacturing tolerance: calling it dependent loses
    nothing. Well-posed catheters are unaffected: every singular value of the
    Table I catheter's ``E`` is above 0.1 of the largest.

    *Resolvable in floating point.* A direction that ``E`` shows to be
    independent may still be lost in the stored ``W A``, whose rounding is
    ``|d(W A)|_2 <~ max(p, n) eps cond(C_m) |G|_2 |C_m^-1|_2`` (the normwise
    bound of the Cholesky inverse, times the product): singular values of
    ``W A`` at or below that :attr:`resolution_limit` (units of ``W A``) are
    dropped too. This alone would also have caught the defect (its spurious
    singular value, 1.4e-9, is 6e6 below the limit, 9.1e-3; the smallest
    genuine one, 5.0e3, 5e5 above); the
    structural test on ``E`` makes exact deficiencies independent of how loose
    ``cond(C_m)`` is as a bound, and the second test keeps rows whose weights
    differ by 1e190 from producing 1e166 m commands.

    *The inverse of that rank* (eq. 9, minimum-norm least squares):
    ``A^+ = V_r Sigma_r^-1 U_r^T W`` from the SVD of ``W A`` truncated to
    ``r = min(structural rank, resolvable rank)`` (:attr:`rank`); the dropped
    singular values are never inverted. On a full-rank ``W A`` this is exactly
    numpy's ``pinv(W A) W`` (5.6e-16 relative on the paper's Fig. 8 command).
    ``rank_deficient`` is ``rank < min(p, n)``.

    Attributes
    ----------
    rank : int or None
        Rank used (above); 3m for ``min_norm``; None for ``geometric``.
    rank_tolerance : float or None
        The relative cutoff used on ``E`` (``weighted_pinv`` only).
    resolution_limit : float or None
        The absolute cutoff used on the singular values of ``W A`` (``weighted_pinv`` only).
    singular_values : ndarray or None
        Singular values of ``E`` (dimensionless, descending; ``weighted_pinv`` only), for
        diagnostics.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        method: str | InverseMethod = InverseMethod.WEIGHTED_PINV,
        weights: Sequence[float] | None = None,
        slack_solver: SlackSolver | None = None,
        rank_tolerance: float | None = None,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        self.method = InverseMethod(choice("method", method, METHODS))
        method = self.method.value  # the plain name in the messages below
        if method != InverseMethod.WEIGHTED_PINV and weights is not None:
            raise ValueError(
                f"weights: apply to method 'weighted_pinv' only; {method!r} takes none"
            )
        if method != InverseMethod.WEIGHTED_PINV and rank_tolerance is not None:
            raise ValueError(
                f"rank_tolerance: applies to method 'weighted_pinv' only; {method!r} takes none"
            )
        self._projector: np.ndarray | None = None  # onto range(W A), weighted rows only
        self._weight_exponent = 0  # W is used as 2**-e W, the largest weight in [1, 2)
        self.singular_values: np.ndarray | None = None
        self.rank_tolerance: float | None = None
        self.resolution_limit: float | None = None
        if method == InverseMethod.GEOMETRIC:
            self.weights = None
            self.rank: int | None = None
            self.inverse_matrix = (
                model.coupling_matrix.T
                * np.repeat([s.length for s in model.parameters.sections], 3)[None, :]
            )
        elif method == InverseMethod.MIN_NORM:
            rank = np.linalg.matrix_rank(model.coupling_matrix)
            if rank < model.configuration_size:
                # D^+ K_m q is then a least-squares fit that mixes moment and force rows: not a
                # solution.
                raise ValueError(
                    "method 'min_norm': needs an overactuated catheter, rank(D) = 3m = "
                    f"{model.configuration_size}, "
                    f"but rank(D) = {rank}; use 'weighted_pinv' (eq. 9)"
                )
            self.weights = None
            self.rank = int(rank)
            # A^+ = C_m D^+ K_m
            self.inverse_matrix = (
                model.compliance_matrix @ model.moment_arm_pinv @ model.manipulator_stiffness
            )
        else:
            w = (
                default_weights(model)
                if weights is None
                else as_vector("weights", weights, model.configuration_size)
            )
            if (w < 0).any() or not w.any():
                raise ValueError(f"weights: expected values >= 0, not all zero, got {w.tolist()}")
            self.weights = w
            # eq. 9 is invariant to a common scale of W: bring the largest weight to [1, 2) by a
            # power of two (exact), so that W A neither overflows (weights of 1e300) nor underflows
            self._weight_exponent = int(np.frexp(w.max())[1]) - 1
            scaled = np.ldexp(w, -self._weight_exponent)
            if (scaled[w > 0] < np.finfo(float).tiny).any():  # a nonzero weight lost to underflow
                raise ValueError(
                    f"weights: their spread (largest / smallest nonzero = {w.max():.3g} / "
                    f"{w[w > 0].min():.3g}) is beyond what float64 represents; use weights closer "
                    f"together"
                )
            self._weighted_pinv(scaled, rank_tolerance)
        if slack_solver is not None and (
            not isinstance(slack_solver, SlackSolver) or slack_solver.model is not model
        ):
            raise ValueError("slack_solver: expected a SlackSolver of this same model")
        self.slack_solver = slack_solver if slack_solver is not None else SlackSolver(model)
        self._H = model.tension_stiffness_matrix
        self._abs_rowsum = float(np.abs(self._H).sum(axis=1).max())
        self._names = np.array(model.tendon_names, dtype=object)
        self._offset = bool(np.any(model.tendon_zero_offsets != 0.0))

    def _weighted_pinv(self, w: np.ndarray, rank_tolerance: float | None) -> None:
        """``A^+ = pinv(W A) W`` (eq. 9) of the rank decided on ``E = R W K_m^-1 D S`` (class
        Notes)."""
        model = self.model
        rows = np.flatnonzero(w > 0)
        n = model.n_tendons
        p = len(rows)
        if rank_tolerance is None:
            rank_tolerance = RANK_SAFETY_FACTOR * max(p, n) * np.finfo(float).eps
        elif (
            isinstance(rank_tolerance, (bool, np.bool_))
            or not isinstance(rank_tolerance, (int, float, np.floating))
            or not 0.0 <= rank_tolerance < 1.0
        ):
            raise ValueError(
                f"rank_tolerance: expected a number in [0, 1) (relative to the largest singular "
                f"value), got {rank_tolerance!r}"
            )
        self.rank_tolerance = float(rank_tolerance)
        km_inv = 1.0 / np.diag(model.manipulator_stiffness)
        G = (w * km_inv)[rows, None] * model.coupling_matrix[rows]
        # Subnormal entries (e.g. a moment arm of 1e-314 m) carry no relative accuracy and would
        # overflow the equilibration: they are zero.
        G[np.abs(G) < np.finfo(float).tiny] = 0.0
        # Power-of-two equilibration: exact, so E keeps G's entrywise rounding. Zero rows/columns
        # stay zero.
        R = _power_of_two_scale(np.abs(G).max(axis=1))
        S = _power_of_two_scale(np.abs(R[:, None] * G).max(axis=0))
        E = (R[:, None] * G) * S[None, :]
        sigma = np.linalg.svd(E, compute_uv=False)
        self.singular_values = sigma
        structural = (
            int(np.count_nonzero(sigma > self.rank_tolerance * sigma[0]))
            if sigma.size and sigma[0] > 0
            else 0
        )
        # (2) W A as stored carries the rounding of C_m^-1: |d(W A)| <~ max(p, n) eps cond(C_m) |G|
        # |C_m^-1|.
        # A direction whose singular value is below that is not resolved by the float W A: dropped
        # as well.
        H = model.tension_stiffness_matrix
        WA = w[rows, None] * model.forward_matrix[rows]
        eig = np.linalg.eigvalsh(model.compliance_matrix)
        g_norm = float(np.linalg.norm(G, 2)) if G.size else 0.0
        self.resolution_limit = (
            max(p, n)
            * np.finfo(float).eps
            * (eig[-1] / eig[0])
            * g_norm
            * float(np.linalg.norm(H, 2))
        )
        U, s_wa, Vt = np.linalg.svd(WA, full_matrices=False)
        resolved = int(np.count_nonzero(s_wa > self.resolution_limit))
        if resolved < structural:
            self._check_weight_spread(w, rows, resolved, structural, eig[-1] / eig[0])
        r = min(structural, resolved)
        self.rank = r
        self._n_weighted = p
        self.inverse_matrix = np.zeros((n, model.configuration_size))
        # A^+ = pinv_r(W A) W: the rank-r truncated SVD, never inverting a dropped singular value
        self.inverse_matrix[:, rows] = (Vt[:r].T / s_wa[:r]) @ U[:, :r].T * w[None, rows]
        self._projector = U[:, :r] @ U[:, :r].T

    def _check_weight_spread(
        self, w: np.ndarray, rows: np.ndarray, resolved: int, structural: int, cond: float
    ) -> None:
        """ValueError if the weights' spread alone drops directions of eq. 9 that equal weights
        resolve.

        The resolution limit is normwise: the heaviest weighted row sets it, so
        weights 1e200 apart left only the heavy entry's direction, and eq. 9 then
        answered a zero command for a reachable goal. Which directions a near-
        singular ``C_m`` loses is the design's (kept, reported as ``rank``); which
        ones the weights' ratio loses is a ``W`` that float64 cannot represent
        together with ``A``: refused.
        """
        model = self.model
        p, n = len(rows), model.n_tendons
        km_inv = 1.0 / np.diag(model.manipulator_stiffness)
        G1 = km_inv[rows, None] * model.coupling_matrix[rows]
        limit = (
            max(p, n)
            * np.finfo(float).eps
            * cond
            * float(np.linalg.norm(G1, 2))
            * float(np.linalg.norm(model.tension_stiffness_matrix, 2))
        )
        equal = int(
            np.count_nonzero(np.linalg.svd(model.forward_matrix[rows], compute_uv=False) > limit)
        )
        if resolved < min(structural, equal):
            nonzero = w[rows]
            raise ValueError(
                "weights: their spread (largest / smallest nonzero = "
                f"{nonzero.max() / nonzero.min():.3g}) is beyond "
                f"what float64 resolves in W A: eq. 9 would keep {resolved} of the "
                f"{min(structural, equal)} "
                f"independent directions the same entries give with equal weights; use weights "
                f"closer together"
            )

    @property
    def rank_deficient(self) -> bool:
        """True if ``rank(W A)`` < min(weighted entries, tendons): some weighted combination cannot
        be commanded.

        Always False for ``min_norm`` (rank 3m is required) and ``geometric``.
        """
        if self.method != InverseMethod.WEIGHTED_PINV:
            return False
        return self.rank < min(self._n_weighted, self.model.n_tendons)

    def solve(self, goal: object) -> InverseSolution:
        """Tendon displacements for configuration ``goal`` (3 values per section, SI).

        The command is in encoder displacements (model ``y = A^+ q`` plus the
        tendon zero offsets); its ``predicted`` reads it back through the slack
        solver, which takes encoder readings.

        Raises
        ------
        ValueError
            If ``goal`` is not a finite vector of 3 values per section. (Goals beyond what the
            model can mean are the caller's to refuse, :func:`check_goal_plausible`: the linear
            algebra here holds for any finite goal.)
        """
        q = self.model.check_configuration(goal, "goal")
        y = self.inverse_matrix @ q
        tau = self._H @ y
        # A tension counts as pushing beyond rounding of the sum that forms it.
        pushing = tau < -1e-9 * self._abs_rowsum * abs(y).max()
        command = (
            self.model.encoder_displacements(y) if self._offset else y
        )  # what the drive is told
        return InverseSolution(
            q, command, tau, pushing, self._names, self.slack_solver, self.rank, self
        )

    def goal_residual(self, goal: np.ndarray) -> tuple[np.ndarray | None, tuple[str, ...]]:
        """``(residual, unreachable)`` of eq. 9 for ``goal`` (see :class:`InverseSolution`);
        ``(None, ())``
        for the methods other than ``weighted_pinv``."""
        if self._projector is None:
            return None, ()
        q = np.asarray(goal, dtype=float)
        rows = np.flatnonzero(self.weights > 0)
        wq = (
            np.ldexp(self.weights[rows], -self._weight_exponent) * q[rows]
        )  # the scaled W of the inverse
        scaled = self._projector @ wq - wq  # W (A y - q) = -(I - P) W q
        missed = rows[np.abs(scaled) > UNREACHABLE_TOLERANCE * _norm(wq)]
        residual = np.zeros(self.model.configuration_size)
        with np.errstate(
            over="ignore"
        ):  # in the given W's units: inf only if it is beyond float64
            residual[rows] = np.ldexp(scaled, self._weight_exponent)
        return residual, tuple(component_name(int(i)) for i in missed)


def _norm(v: np.ndarray) -> float:
    """Euclidean norm without underflow of the squares (goals of 1e-200 are legal)."""
    top = float(np.abs(v).max()) if v.size else 0.0
    return top * float(np.linalg.norm(v / top)) if top > 0 else 0.0


def _power_of_two_scale(magnitudes: np.ndarray) -> np.ndarray:
    """Powers of two ``2^-e`` bringing each nonzero magnitude to ``[1, 2)``; 1 where it is 0."""
    scale = np.ones_like(magnitudes)
    nonzero = magnitudes > 0
    scale[nonzero] = np.ldexp(1.0, -np.floor(np.log2(magnitudes[nonzero])).astype(int))
    return scale
