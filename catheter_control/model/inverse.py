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

Neither guarantees positive tension; each solution reports the tendons that
would have to push and the configuration the slack-aware model (eq. 8)
predicts for the command.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ._checks import as_vector, choice, instance
from .beam import BeamConfigurationModel
from .slack import SlackSolution, SlackSolver

#: Inverse kinematics methods.
METHODS = ("weighted_pinv", "min_norm", "geometric")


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


def check_goal_limits(goal: np.ndarray, curvature_limit: float, axial_strain_limit: float) -> None:
    """ValueError naming the section if any ``|kappa|`` [1/m] or ``|axial strain|`` of ``goal`` exceeds its limit."""
    q = np.asarray(goal, dtype=float).reshape(-1, 3)
    kappa = np.hypot(q[:, 0], q[:, 1])
    if (kappa > curvature_limit).any():
        i = int(np.argmax(kappa))
        raise ValueError(f"section {i}: |kappa| = {kappa[i]:.4g} 1/m beyond curvature_limit {curvature_limit:g} 1/m")
    strain = np.abs(q[:, 2])
    if (strain > axial_strain_limit).any():
        i = int(np.argmax(strain))
        raise ValueError(f"section {i}: |axial strain| = {strain[i]:.4g} beyond axial_strain_limit {axial_strain_limit:g}")


class InverseSolution:
    """Tendon command for a configuration goal.

    Attributes
    ----------
    goal : ndarray, shape (3m,)
        The configuration asked for.
    displacements : ndarray, shape (n,)
        Commanded tendon displacements ``y`` [m].
    tensions : ndarray, shape (n,)
        Tensions ``C_m^-1 y`` [N] the command needs, negative where a tendon would push.
    pushing_tendons : tuple of str
        Names of the tendons whose needed tension is negative.
    predicted : SlackSolution
        Slack-aware forward kinematics (eq. 8) of the command: what the catheter
        actually reaches. Computed on first access.
    """

    __slots__ = ("goal", "displacements", "tensions", "_pushing", "_names", "_solver", "_predicted")

    def __init__(self, goal, displacements, tensions, pushing, names, solver) -> None:
        self.goal = goal
        self.displacements = displacements
        self.tensions = tensions
        self._pushing = pushing
        self._names = names
        self._solver = solver
        self._predicted: SlackSolution | None = None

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
            f"pushing_tendons={self.pushing_tendons!r})"
        )


class InverseKinematics:
    """Configuration goal -> tendon displacements, with the inverse matrix computed once.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    method : {"weighted_pinv", "min_norm"}
        Which inverse (module docstring).
    weights : sequence of float, optional
        Diagonal of ``W`` (3 per section, >= 0, not all zero) for
        ``weighted_pinv``; default :func:`default_weights`. Not used by ``min_norm``.
    slack_solver : SlackSolver, optional
        Solver for the predicted configuration; one is made for ``model`` if not given.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        method: str = "weighted_pinv",
        weights: Sequence[float] | None = None,
        slack_solver: SlackSolver | None = None,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        self.method = choice("method", method, METHODS)
        if method != "weighted_pinv" and weights is not None:
            raise ValueError(f"weights: apply to method 'weighted_pinv' only; {method!r} takes none")
        if method == "geometric":
            self.weights = None
            self.inverse_matrix = model.coupling_matrix.T * np.repeat(
                [s.length for s in model.parameters.sections], 3)[None, :]
        elif method == "min_norm":
            rank = np.linalg.matrix_rank(model.coupling_matrix)
            if rank < model.configuration_size:
                # D^+ K_m q is then a least-squares fit that mixes moment and force rows: not a solution.
                raise ValueError(
                    f"method 'min_norm': needs an overactuated catheter, rank(D) = 3m = {model.configuration_size}, "
                    f"but rank(D) = {rank}; use 'weighted_pinv' (eq. 9)"
                )
            self.weights = None
            # A^+ = C_m D^+ K_m
            self.inverse_matrix = model.compliance_matrix @ model.moment_arm_pinv @ model.manipulator_stiffness
        else:
            w = default_weights(model) if weights is None else as_vector("weights", weights, model.configuration_size)
            if (w < 0).any() or not w.any():
                raise ValueError(f"weights: expected values >= 0, not all zero, got {w.tolist()}")
            self.weights = w
            # A^+ = pinv(W A) W  (eq. 9), W diagonal
            self.inverse_matrix = np.linalg.pinv(w[:, None] * model.forward_matrix) * w[None, :]
        if slack_solver is not None and (not isinstance(slack_solver, SlackSolver) or slack_solver.model is not model):
            raise ValueError("slack_solver: expected a SlackSolver of this same model")
        self.slack_solver = slack_solver if slack_solver is not None else SlackSolver(model)
        self._H = model.tension_stiffness_matrix
        self._abs_rowsum = float(np.abs(self._H).sum(axis=1).max())
        self._names = np.array(model.tendon_names, dtype=object)

    def solve(self, goal: object) -> InverseSolution:
        """Tendon displacements for configuration ``goal`` (3 values per section, SI).

        Raises
        ------
        ValueError
            If ``goal`` is not a finite vector of 3 values per section.
        """
        q = self.model.check_configuration(goal, "goal")
        y = self.inverse_matrix @ q
        tau = self._H @ y
        # A tension counts as pushing beyond rounding of the sum that forms it.
        pushing = tau < -1e-9 * self._abs_rowsum * abs(y).max()
        return InverseSolution(q, y, tau, pushing, self._names, self.slack_solver)
