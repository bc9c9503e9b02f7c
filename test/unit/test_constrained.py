"""The tension-constrained inverse (issue 10 §1): every tendon taut, never worse than eq. 9 through
slack."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import BeamConfigurationModel, InverseKinematics, SlackSolver
from catheter_control.model.constrained import (
    BOUND_TOLERANCE,
    TensionConstrainedInverse,
    weighted_error,
)
from catheter_control.model.scenarios import FIG9_TENSIONS, curvature_goal

from conftest import catheters

WIDE = dict(tension_limit=math.inf, displacement_limits=(-math.inf, math.inf))


def bend_degrees(model, configuration):
    q = np.asarray(configuration).reshape(-1, 3)
    return [
        math.degrees(math.hypot(q[i, 0], q[i, 1]) * s.length)
        for i, s in enumerate(model.parameters.sections)
    ]


def test_fig8_keeps_the_proximal_section_straight(default_model, fig8_goal):
    """Eq. 9 bends the proximal section 3.1 deg through slack; the taut command keeps it
    straight."""
    solution = TensionConstrainedInverse(default_model).solve(fig8_goal)
    assert solution.converged
    _, proximal, distal = bend_degrees(default_model, solution.configuration)
    assert proximal <= 0.5 and abs(distal - 90.0) <= 1.0
    assert (solution.tensions >= 0.2 - 1e-9).all()
    predicted = SlackSolver(default_model).solve(solution.displacements)
    assert predicted.slack_tendons == ()
    np.testing.assert_allclose(predicted.configuration, solution.configuration, atol=1e-9)
    eq9 = bend_degrees(
        default_model, InverseKinematics(default_model).solve(fig8_goal).predicted.configuration
    )
    assert eq9[1] > 2.5  # the defect it fixes
    assert "tendon_2 min" in solution.tension_bounds_active


def test_reduces_to_eq9_when_its_tensions_are_feasible(default_model):
    goal = curvature_goal(
        default_model, FIG9_TENSIONS
    )  # eq. 9 needs 4, 0.5, 3, 2 N: all within bounds
    solution = TensionConstrainedInverse(default_model).solve(goal)
    eq9 = InverseKinematics(default_model).solve(goal)
    np.testing.assert_allclose(solution.displacements, eq9.displacements, rtol=1e-6, atol=1e-12)
    assert solution.tension_bounds_active == ()


def test_bad_bounds_are_refused_naming_them(default_model):
    with pytest.raises(ValueError, match="min_tension"):
        TensionConstrainedInverse(default_model, min_tension=-1.0)
    with pytest.raises(ValueError, match="tension_limit"):
        TensionConstrainedInverse(default_model, min_tension=5.0, tension_limit=1.0)
    with pytest.raises(ValueError, match="displacement_limits"):
        TensionConstrainedInverse(default_model, displacement_limits=(0.01, 0.0))


@given(params=catheters(max_sections=4, max_tendons_per_section=4), data=st.data())
def test_random_catheters_are_taut_within_bounds_and_never_worse_than_eq9(params, data):
    model = BeamConfigurationModel(params)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    # a goal the tendons could produce if they could push: eq. 9 then asks some to push
    goal = model.forward_matrix @ rng.normal(0.0, 2e-3, model.n_tendons)
    bounded = TensionConstrainedInverse(
        model, min_tension=0.2, tension_limit=30.0, displacement_limits=(-0.05, 0.05)
    ).solve(goal)
    if bounded.converged:
        # the contract: taut within BOUND_TOLERANCE (1e-6 N), whichever solver answered
        assert (bounded.tensions >= 0.2 - BOUND_TOLERANCE).all() and (
            bounded.tensions <= 30.0 + BOUND_TOLERANCE
        ).all()
        assert (np.abs(bounded.displacements) <= 0.05 + 1e-12).all()
    free = TensionConstrainedInverse(model, min_tension=0.0, **WIDE)
    solution = free.solve(goal)
    assert solution.converged, solution.status
    eq9 = InverseKinematics(model).solve(goal)
    predicted = (
        eq9.predicted
    )  # what eq. 9's command reaches through slack, and the taut command that does it
    eq9_error = weighted_error(free.weights, predicted.configuration, goal)
    scale = float(np.sum(free.weights * goal**2))
    # that taut command is feasible for the QP, so its objective is at least the QP's:
    # err^2 + eps |y|^2 <= err_eq9^2 + eps |y_eq9 + slack|^2 (rounding aside)
    bound = eq9_error**2 + free.regularization_weight * float(
        np.sum(predicted.effective_displacements**2)
    )
    assert solution.weighted_error**2 <= bound * (1 + 1e-6) + 1e-12 * scale
    assert (solution.tensions >= -BOUND_TOLERANCE).all()


BOUNDED = dict(min_tension=0.2, tension_limit=30.0, displacement_limits=(-0.05, 0.05))


def objective(solver, solution):
    """The QP's objective ``||W^1/2 (A y - q*)||^2 + eps ||y||^2`` (module docstring), y in
    metres."""
    return solution.weighted_error**2 + solver.regularization_weight * float(
        np.sum(solution.displacements**2)
    )


@given(params=catheters(max_sections=4, max_tendons_per_section=4), data=st.data())
def test_warm_active_set_gives_the_answer_of_a_cold_osqp_solve(params, data):
    """A stream of nearby goals on one solver (the previous active set, solved exactly) against a
    fresh solver
    that runs OSQP on each goal: the same minimiser of the same strictly convex QP."""
    model = BeamConfigurationModel(params)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    start = model.forward_matrix @ rng.normal(0.0, 2e-3, model.n_tendons)
    step = model.forward_matrix @ rng.normal(0.0, 3e-4, model.n_tendons)
    goals = [start + k * step for k in range(5)]
    warm = TensionConstrainedInverse(model, **BOUNDED)
    methods = []
    for goal in goals + [goals[-1]]:
        a = warm.solve(goal)
        cold_solver = TensionConstrainedInverse(model, reuse_active_set=False, **BOUNDED)
        b = cold_solver.solve(goal)
        assert b.method != "active_set" or "OSQP's point" in b.status  # OSQP ran
        if not b.converged:
            methods.append(a.method)
            continue
        assert a.converged, a.status
        assert (a.tensions >= 0.2 - BOUND_TOLERANCE).all() and (
            a.tensions <= 30.0 + BOUND_TOLERANCE
        ).all()
        assert (np.abs(a.displacements) <= 0.05 + 1e-12).all()
        # Both pass the KKT check, to multiplier tolerances of 1e-9 (warm) and 1e-6 (OSQP's
        # refinement) of the linear term, which is of order ||W^1/2 q*||: objectives and reached
        # configurations agree to that order. (On redundant catheters the regularisation, 1e-8
        # relative, is all that separates equally good commands: the displacements themselves may
        # differ along such nearly flat directions.)
        scale = float(np.sum(warm.weights * goal**2))
        assert abs(objective(warm, a) - objective(cold_solver, b)) <= 1e-6 * scale
        gap = math.sqrt(float(np.sum(warm.weights * (a.configuration - b.configuration) ** 2)))
        assert gap <= 1e-5 * math.sqrt(scale)
        methods.append(a.method)
    if (
        methods[-2] == "active_set"
    ):  # an exact answer's active set answers the same goal again: OSQP not run
        assert methods[-1] == "active_set"


@given(angle=st.floats(0.0, 2 * math.pi), kappa=st.floats(0.0, 30.0), drift=st.floats(-0.05, 0.05))
def test_warm_path_equals_osqp_on_the_default_catheter(default_model, angle, kappa, drift):
    """Table I: a goal for the distal section in any direction (each quadrant a different set of
    tendons on
    their bounds), then a nearby one: warm and cold answers agree to rounding (a well-conditioned
    QP)."""
    goal = np.zeros(9)
    goal[6:8] = kappa * math.cos(angle), kappa * math.sin(angle)
    warm = TensionConstrainedInverse(default_model)
    for q in (goal, goal * (1 + drift) + np.array([0, 0, 0, drift, -drift, 0, 0, 0, 0])):
        a = warm.solve(q)
        b = TensionConstrainedInverse(default_model, reuse_active_set=False).solve(q)
        assert a.converged and b.converged
        np.testing.assert_allclose(a.displacements, b.displacements, rtol=1e-9, atol=1e-12)
        assert a.tension_bounds_active == b.tension_bounds_active
    assert warm.solve(q).method == "active_set"


def test_bound_rows_reads_back_the_names_active_bounds_gives():
    from catheter_control.model.constrained import (
        DISPLACEMENT_BOUND_WORDS,
        TENSION_BOUND_WORDS,
        active_bounds,
        bound_rows,
    )

    names = ("tendon_0", "tendon_1", "tendon_2", "tendon_3")
    tensions = active_bounds(
        names, [False, False, True, False], [True, False, False, False], TENSION_BOUND_WORDS
    )
    displacements = active_bounds(
        names, [False, False, False, False], [False, False, False, True], DISPLACEMENT_BOUND_WORDS
    )
    assert bound_rows(names, tensions, displacements).tolist() == [
        True,
        False,
        True,
        False,
        False,
        False,
        False,
        True,
    ]
    assert not bound_rows(names, (), ()).any()
