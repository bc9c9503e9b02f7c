"""Tendon zero offsets (issue 11 §1): the solvers read and command encoder values, the model works
without them.

An encoder that counts from ``offset`` instead of the model's zero changes no
physics: every answer of the offset catheter is the zero-offset catheter's
answer, with the displacements read or commanded shifted by exactly the
offset; and a displacement limit still bounds what the drive is told.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.control.task_space import TipInverse
from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    SlackSolver,
    TensionConstrainedInverse,
    tip_kinematics,
)

OFFSETS = np.array([1.5e-3, -0.7e-3, 0.4e-3, 2.25e-3])  # [m]: larger than the commands' own spread


@pytest.fixture(scope="module")
def offset_model(default_parameters) -> BeamConfigurationModel:
    p = default_parameters
    return BeamConfigurationModel(
        CatheterParameters(p.sections, p.tendons, p.outer_radius, tendon_zero_offsets=OFFSETS)
    )


@given(st.lists(st.floats(-4e-3, 6e-3, allow_nan=False), min_size=4, max_size=4))
def test_slack_forward_kinematics_reads_encoder_values(default_model, offset_model, values):
    y = np.array(values)
    ours = SlackSolver(offset_model).solve(y + OFFSETS)
    zero = SlackSolver(default_model).solve(y)
    assert ours.converged and zero.converged
    assert ours.slack_tendons == zero.slack_tendons
    scale = max(abs(y).max(), 1e-12)
    # y + offset - offset is y to one rounding of the offset's size, which the matrices carry on
    tol = 4 * np.finfo(float).eps * (abs(OFFSETS).max() + scale)
    assert np.abs(ours.effective_displacements - zero.effective_displacements).max() <= tol
    assert np.abs(ours.slack - zero.slack).max() <= tol
    q_scale = np.abs(default_model.forward_matrix).sum(axis=1).max()
    assert np.abs(ours.configuration - zero.configuration).max() <= q_scale * tol
    assert np.array_equal(ours.measured_displacements, y + OFFSETS)  # the input, as read


def test_slack_fixture_reading_is_slack_somewhere(default_model, offset_model):
    # the property above sees slack readings too: one of them, explicitly
    y = np.array([4e-3, 0.0, -1e-3, 0.0])
    ours, zero = SlackSolver(offset_model).solve(y + OFFSETS), SlackSolver(default_model).solve(y)
    assert zero.slack_tendons and ours.slack_tendons == zero.slack_tendons
    assert ours.configuration == pytest.approx(zero.configuration, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    "method", ["weighted_pinv", "geometric"]
)  # min_norm refuses the underactuated Table I
def test_inverse_commands_shift_by_exactly_the_offset(
    default_model, offset_model, fig8_goal, method
):
    ours = InverseKinematics(offset_model, method).solve(fig8_goal)
    zero = InverseKinematics(default_model, method).solve(fig8_goal)
    assert np.array_equal(ours.displacements, zero.displacements + OFFSETS)
    assert np.array_equal(ours.tensions, zero.tensions)
    assert ours.pushing_tendons == zero.pushing_tendons
    # its prediction reads the command back through the encoder: the same configuration
    assert ours.predicted.configuration == pytest.approx(
        zero.predicted.configuration, rel=1e-12, abs=1e-12
    )


def test_constrained_commands_shift_by_the_offset_and_keep_their_limits(
    default_model, offset_model, fig8_goal
):
    limits = (-0.005, 0.02)
    ours = TensionConstrainedInverse(offset_model, displacement_limits=limits).solve(fig8_goal)
    zero = TensionConstrainedInverse(default_model, displacement_limits=limits).solve(fig8_goal)
    assert ours.converged and zero.converged and not zero.displacement_bounds_active
    assert ours.displacements == pytest.approx(zero.displacements + OFFSETS, rel=0, abs=1e-12)
    assert ours.configuration == pytest.approx(zero.configuration, rel=1e-9, abs=1e-9)
    # an upper limit the zero-offset command stays under, but the offset command would break
    # unshifted: it binds on the command (encoder value), not on the model's displacement
    j = int(np.argmax(zero.displacements))
    upper = float(zero.displacements[j] + OFFSETS[j]) - 0.5e-3
    bound = TensionConstrainedInverse(offset_model, displacement_limits=(-0.005, upper)).solve(
        fig8_goal
    )
    assert bound.converged
    assert bound.displacements.max() <= upper + 1e-12
    assert bound.displacements[j] == pytest.approx(upper, abs=1e-9)
    assert f"{offset_model.tendon_names[j]} upper" in bound.displacement_bounds_active
    assert (bound.tensions >= 0.2 - 1e-6).all()


def _reachable_goal(model) -> np.ndarray:
    """The tip of a taut command: tendon_0 and tendon_3 pulled (a goal the tip inverse can
    reach)."""
    y = model.compliance_matrix @ np.array(
        [2.0, 0.2, 0.2, 1.5]
    )  # model displacements of these tensions [N]
    return tip_kinematics(model, model.forward_matrix @ y, jacobian=False).position


def test_tip_inverse_commands_and_start_are_encoder_values(default_model, offset_model):
    zero_solver, our_solver = TipInverse(default_model), TipInverse(offset_model)
    goal = _reachable_goal(default_model)
    start = default_model.compliance_matrix @ np.full(
        4, 0.5
    )  # model displacements, every tendon at 0.5 N
    zero = zero_solver.solve(goal, start=start)
    assert zero.reachable and zero.iterations > 0
    ours = our_solver.solve(goal, start=start + OFFSETS)  # the same start, as an encoder value
    assert ours.reachable
    assert ours.tip_position == pytest.approx(zero.tip_position, abs=1e-9)
    assert ours.displacements == pytest.approx(zero.displacements + OFFSETS, abs=1e-9)
    # starting from the command it just gave (an encoder value) it is already there
    again = our_solver.solve(goal, start=ours.displacements)
    assert again.iterations == 0 and np.allclose(
        again.displacements, ours.displacements, atol=1e-15
    )


def test_tip_inverse_limits_bound_the_commands(offset_model):
    goal = _reachable_goal(offset_model)
    free = TipInverse(offset_model).solve(goal)
    j = int(np.argmax(free.displacements))
    upper = float(free.displacements[j]) - 0.3e-3
    bound = TipInverse(offset_model, displacement_limits=(-0.005, upper)).solve(goal)
    assert bound.displacements.max() <= upper + 1e-12
    assert f"{offset_model.tendon_names[j]} upper" in bound.displacement_bounds_active
    assert (bound.tensions >= 0.2 - 1e-6).all()
