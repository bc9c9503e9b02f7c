"""Issue 10 §1: a single 4-tendon section asked for 20 1/m reaches only ~72 % through slack with
min-norm.

The catheter is one of Table I's articulating sections (l0 = 0.064 m, K_a = 530 N,
K_b = 5.3e-4 N m^2) with four tendons of K_t = 4450 N at 2 mm, 90 deg apart.
``min_norm`` (§II-D) inverts all three entries exactly, the axial strain of 0
included: a pure moment, so it pulls on one side and pushes on the other. The
pushing tendons go slack and the section bends less: 79.3 % of the goal along a
tendon, 72.0 % at 22.5 deg from one, 66.3 % midway between two. The
tension-constrained inverse, weighted on the curvatures (the default ``W``),
reaches the curvature with every tendon taut; the axial strain is then what it
must be: every tendon pulls, so the section is compressed by the sum of the
tensions over K_a.

The slack-aware prediction is checked against the closed form of eq. 4 written
out from the parameters (``conftest.compliance_from_parameters``), not only
against the library's own solver.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    Section,
    SlackSolver,
    Tendon,
)
from catheter_control.model.constrained import BOUND_TOLERANCE, TensionConstrainedInverse

from conftest import compliance_from_parameters

LENGTH, AXIAL, BENDING, RADIUS, TENDON = (
    0.064,
    530.0,
    5.3e-4,
    2e-3,
    4450.0,
)  # Table I's articulating section
GOAL_CURVATURE = 20.0  # [1/m]


@pytest.fixture(scope="module")
def params() -> CatheterParameters:
    tendons = [
        Tendon(
            f"t{k}",
            0,
            RADIUS * np.array([math.cos(k * math.pi / 2), math.sin(k * math.pi / 2)]),
            TENDON,
        )
        for k in range(4)
    ]
    return CatheterParameters([Section(LENGTH, AXIAL, BENDING)], tendons)


@pytest.fixture(scope="module")
def model(params) -> BeamConfigurationModel:
    return BeamConfigurationModel(params)


def goal_at(angle: float) -> np.ndarray:
    """``GOAL_CURVATURE`` with the bend-plane ``angle`` [rad] from the kappa_x axis, axial strain
    0."""
    return np.array([GOAL_CURVATURE * math.cos(angle), GOAL_CURVATURE * math.sin(angle), 0.0])


def taut_configuration(
    params: CatheterParameters, y: np.ndarray, taut: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4 from the parameters with only the ``taut`` tendons carrying load: tensions and
    configuration.

    ``tau_S = C_SS^-1 y_S``; the section's curvature is the tendons' moment
    ``sum tau_j m_j`` (``m = [d_z, -d_x]``) over K_b and its compression their
    sum over K_a.
    """
    C = compliance_from_parameters(params)
    tau = np.zeros(len(y))
    tau[taut] = np.linalg.solve(C[np.ix_(taut, taut)], y[taut])
    arms = np.array([[t.location[0, 1], -t.location[0, 0]] for t in params.tendons])
    return tau, np.concatenate([arms.T @ tau / BENDING, [tau.sum() / AXIAL]])


@pytest.mark.parametrize("degrees, expected", [(0.0, None), (22.5, 0.72), (45.0, None)])
def test_min_norm_loses_curvature_through_slack(params, model, degrees, expected):
    """The defect: min_norm pushes, the pushing tendons go slack, the section reaches a fraction of
    the goal."""
    goal = goal_at(math.radians(degrees))
    command = InverseKinematics(model, "min_norm").solve(goal)
    np.testing.assert_allclose(
        model.forward_matrix @ command.displacements, goal, atol=1e-9
    )  # exact if it could push
    assert command.pushing_tendons
    predicted = command.predicted
    assert predicted.converged and predicted.slack_tendons
    taut = [j for j, name in enumerate(model.tendon_names) if name not in predicted.slack_tendons]
    tau, configuration = taut_configuration(params, command.displacements, taut)
    assert (tau[taut] > 0).all()
    np.testing.assert_allclose(predicted.configuration, configuration, rtol=1e-9, atol=1e-12)
    reached = math.hypot(*predicted.configuration[:2]) / GOAL_CURVATURE
    if degrees == 0.0:
        # along a tendon only it pulls: reached = (2 r^2/K_b + 1/K_t) / (2 (r^2/K_b + 1/K_a +
        # 1/K_t)) = 0.793
        bend = RADIUS**2 / BENDING
        assert reached == pytest.approx(
            (2 * bend + 1 / TENDON) / (2 * (bend + 1 / AXIAL + 1 / TENDON)), rel=1e-9
        )
    if expected is not None:
        assert reached == pytest.approx(expected, abs=0.005)  # the 72 %
    assert reached < 0.8


@pytest.mark.parametrize("degrees", [0.0, 22.5, 45.0, 100.0, 200.0, 300.0])
def test_constrained_inverse_reaches_the_curvature_with_every_tendon_taut(params, model, degrees):
    goal = goal_at(math.radians(degrees))
    solver = TensionConstrainedInverse(
        model
    )  # W on the curvatures: the axial strain is left to the tendons
    solution = solver.solve(goal)
    assert solution.converged, solution.status
    np.testing.assert_allclose(
        solution.configuration[:2], goal[:2], rtol=1e-6, atol=1e-6 * GOAL_CURVATURE
    )
    assert (solution.tensions >= 0.2 - BOUND_TOLERANCE).all()
    # taut: the slack-aware model (eq. 8) predicts A y, and so does eq. 4 from the parameters with
    # all four loaded
    predicted = SlackSolver(model).solve(solution.displacements)
    assert predicted.slack_tendons == ()
    np.testing.assert_allclose(
        predicted.configuration, solution.configuration, rtol=1e-9, atol=1e-12
    )
    tau, configuration = taut_configuration(params, solution.displacements, [0, 1, 2, 3])
    np.testing.assert_allclose(tau, solution.tensions, rtol=1e-9)
    np.testing.assert_allclose(configuration, solution.configuration, rtol=1e-9, atol=1e-12)
    # bending with pulling tendons only compresses the section: strain sum(tau) / K_a > 0 (positive
    # = compression)
    assert solution.configuration[2] == pytest.approx(solution.tensions.sum() / AXIAL, rel=1e-9)
    assert solution.configuration[2] > 0
    # a tendon whose moment arm does not point along the bend holds the pre-tension, no more (more
    # would only compress the section and cost command); the others pull
    arms = np.array([[t.location[0, 1], -t.location[0, 0]] for t in params.tendons])
    idle = [f"{t.name} min" for t, arm in zip(params.tendons, arms) if arm @ goal[:2] <= 1e-12]
    assert list(solution.tension_bounds_active) == idle
