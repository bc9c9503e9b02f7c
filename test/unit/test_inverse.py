"""Inverse kinematics (eq. 9 and the minimum-norm tension inverse), the paper's Fig. 8 command."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    Section,
    SlackSolver,
    Tendon,
    default_weights,
)

from conftest import catheters


def test_paper_default_weights(default_model):
    assert default_weights(default_model).tolist() == [0, 0, 0, 1, 1, 0, 1, 1, 0]


def test_fig8_unbounded_inverse(fig8_command):
    """§V Fig. 8(b) "command": tendon 2 must push, tendons 1 and 3 carry nearly equal load, tendon
    0 almost none."""
    tau = fig8_command.tensions
    assert tau[2] < 0 and "tendon_2" in fig8_command.pushing_tendons
    assert tau[1] > 0 and tau[3] > 0
    assert tau[1] == pytest.approx(tau[3], rel=0.05)
    assert abs(tau[0]) < 0.02 * tau[1]
    assert abs(tau[2]) > 5 * abs(tau[0])


def test_fig8_displacements_follow_the_paper(fig8_command):
    """§V Fig. 8(c): tendon 3 displaces the most, tendon 1 more than tendon 0 (its own stretch),
    all pull."""
    y = fig8_command.displacements
    assert np.argmax(y) == 3
    assert y[1] > y[0] > 0 and y.min() > 0


def test_fig8_weighted_goal_is_reached_ignoring_slack(default_model, fig8_goal, fig8_command):
    q = default_model.forward_kinematics(fig8_command.displacements)
    w = default_weights(default_model)
    assert w * q == pytest.approx(w * fig8_goal, abs=1e-9 * np.abs(fig8_goal).max())


def test_predicted_configuration_is_slack_aware(default_model, fig8_command):
    assert fig8_command.predicted_configuration == pytest.approx(
        default_model.A @ (fig8_command.displacements + fig8_command.predicted.slack), rel=1e-12
    )


def test_min_norm_on_an_overactuated_section():
    """Six tendons on one section: the inverse is exact and uses the minimum-norm tensions (A^+ =
    C_m D^+ K_m)."""
    angles = np.arange(6) * np.pi / 3
    tendons = [
        Tendon(f"t{k}", 0, 1.5e-3 * np.array([np.cos(a), np.sin(a)]), 4000.0)
        for k, a in enumerate(angles)
    ]
    model = BeamConfigurationModel(CatheterParameters([Section(0.05, 500.0, 5e-4)], tendons))
    goal = np.array([10.0, -4.0, 0.02])
    solution = InverseKinematics(model, "min_norm").solve(goal)
    assert model.forward_kinematics(solution.displacements) == pytest.approx(goal, rel=1e-10)
    # The same internal loads with any other tensions have a larger norm: tau is in the row space
    # of D.
    tau = solution.tensions
    null = np.linalg.svd(model.D)[2][3:]
    assert np.abs(null @ tau).max() <= 1e-9 * np.abs(tau).max()
    assert solution.pushing_tendons == ()  # enough axial strain keeps every tendon taut


def test_weights_are_validated(default_model):
    with pytest.raises(ValueError, match="weights: expected a vector of 9 values"):
        InverseKinematics(default_model, weights=[1.0] * 4)
    with pytest.raises(ValueError, match="weights: expected values >= 0, not all zero"):
        InverseKinematics(default_model, weights=[0.0] * 9)
    with pytest.raises(ValueError, match="weights: expected values >= 0"):
        InverseKinematics(default_model, weights=[-1.0] + [1.0] * 8)
    with pytest.raises(ValueError, match="apply to method 'weighted_pinv' only"):
        InverseKinematics(default_model, "min_norm", weights=[1.0] * 9)
    with pytest.raises(
        ValueError, match="method: expected one of 'weighted_pinv', 'min_norm', 'geometric'"
    ):
        InverseKinematics(default_model, "jacobian")


@pytest.mark.parametrize("goal", [[0.0] * 8, [0.0] * 8 + [np.nan], None, "q"])
def test_bad_goal(default_model, goal):
    with pytest.raises(ValueError, match="goal"):
        InverseKinematics(default_model).solve(goal)


@given(catheters(), st.integers(0, 2**31 - 1), st.booleans())
def test_forward_of_inverse_reproduces_reachable_goals(params, seed, identity_weights):
    """Where actuation suffices (goal = A y0), forward(inverse(goal)) equals the goal on the
    weighted entries."""
    model = BeamConfigurationModel(params)
    rng = np.random.default_rng(seed)
    goal = model.A @ rng.uniform(-2e-3, 5e-3, model.n_tendons)
    w = np.ones(model.configuration_size) if identity_weights else default_weights(model)
    solution = InverseKinematics(model, weights=w).solve(goal)
    reached = model.forward_kinematics(solution.displacements)
    # Least squares loses ~cond(WA) x machine epsilon; near-duplicate random tendons make WA
    # ill-conditioned.
    tolerance = (1e-9 + 1e-14 * np.linalg.cond(w[:, None] * model.A)) * np.abs(goal).max()
    assert np.abs(w * (reached - goal)).max() <= tolerance


@given(catheters(max_sections=3, max_tendons_per_section=6), st.integers(0, 2**31 - 1))
def test_inverse_is_dimensionally_consistent(params, seed):
    """Curvature-only weights: the same goal in mm reaches the same configuration; the command is
    1000x
    the command in m wherever the weighted problem is well conditioned (elsewhere y is not
    determined)."""
    si = BeamConfigurationModel(params)
    mm = BeamConfigurationModel(params.scaled(1000.0))
    goal = si.A @ np.random.default_rng(seed).uniform(-2e-3, 5e-3, si.n_tendons)
    to_mm = np.tile([1e-3, 1e-3, 1.0], si.n_sections)
    y_si = InverseKinematics(si).solve(goal).displacements
    y_mm = InverseKinematics(mm).solve(goal * to_mm).displacements
    w = default_weights(si)
    # both reach the goal to within least squares' ~cond(WA) x machine epsilon
    tolerance = (1e-9 + 1e-14 * np.linalg.cond(w[:, None] * si.A)) * np.abs(goal * to_mm).max()
    assert (
        np.abs(w * (mm.forward_kinematics(y_mm) - si.forward_kinematics(y_si) * to_mm)).max()
        <= tolerance
    )
    singular = np.linalg.svd(w[:, None] * si.A, compute_uv=False)
    if singular[singular > 0].min() > 1e-6 * singular.max():
        assert y_mm == pytest.approx(
            1000.0 * y_si, rel=1e-6, abs=1e-6 * np.abs(1000.0 * y_si).max()
        )


def test_min_norm_refuses_underactuated_catheters(default_model):
    with pytest.raises(
        ValueError, match=r"needs an overactuated catheter, rank\(D\) = 3m = 9, but rank\(D\) = 4"
    ):
        InverseKinematics(default_model, "min_norm")


def test_arguments_are_checked(default_model, default_parameters):
    with pytest.raises(ValueError, match="model: expected a BeamConfigurationModel"):
        InverseKinematics(default_parameters)
    with pytest.raises(ValueError, match="model: expected a BeamConfigurationModel"):
        default_weights(default_parameters)
    other = BeamConfigurationModel(default_parameters)
    with pytest.raises(
        ValueError, match="slack_solver: expected a SlackSolver of this same model"
    ):
        InverseKinematics(default_model, slack_solver=SlackSolver(other))


def test_complex_goal_is_rejected(default_model, fig8_goal):
    with pytest.raises(ValueError, match="real numbers"):
        InverseKinematics(default_model).solve(fig8_goal + 1j)


def test_geometric_inverse_is_the_tendon_path_length(default_model, fig8_goal):
    """y = D^T L_0 q: for the Fig. 8 goal only the distal tendons' paths change, by l0 (d_z kappa_x
    - d_x kappa_z)."""
    y = InverseKinematics(default_model, "geometric").solve(fig8_goal).displacements
    kappa = fig8_goal[6]
    assert y[:2] == pytest.approx([0.0, 0.0], abs=0)
    assert y[2:] == pytest.approx([0.061 * 0.48e-3 * kappa, 0.061 * 1.99e-3 * kappa], rel=1e-12)
    with pytest.raises(ValueError, match="weights: apply to method 'weighted_pinv' only"):
        InverseKinematics(default_model, "geometric", weights=[1.0] * 9)


def test_goal_limits_name_the_section():
    from catheter_control.model import check_goal_limits

    check_goal_limits([0, 0, 0, 3, 4, 0.1], 5.0, 0.2)  # |kappa| = 5 is within
    with pytest.raises(
        ValueError,
        match=r"section 1 kappa_x, kappa_z = 3, 4.123 1/m: \|kappa\| = 5.099 1/m beyond "
        r"curvature_limit 5 1/m",
    ):
        check_goal_limits([0, 0, 0, 3, 4.1234, 0.1], 5.0, 0.2)
    with pytest.raises(
        ValueError,
        match=r"section 0 axial_strain = -0.3: expected \|axial strain\| <= "
        r"axial_strain_limit 0.2",
    ):
        check_goal_limits([0, 0, -0.3, 0, 0, 0], 5.0, 0.2)


# ------------------------------------------------------------------ issue 9: weights and goals
# beyond float64
@pytest.mark.parametrize(
    "scale", [3.0, 1e308, 1e-310], ids=["3", "1e308-overflowed", "1e-310-subnormal"]
)
def test_a_common_scale_of_the_weights_changes_nothing(default_model, fig8_goal, scale):
    """Eq. 9 is invariant to W -> c W: before, 1e308 overflowed W A ('SVD did not converge') and
    subnormal
    weights gave an all-zero command."""
    reference = InverseKinematics(default_model).solve(fig8_goal)
    ik = InverseKinematics(default_model, weights=scale * default_weights(default_model))
    command = ik.solve(fig8_goal)
    assert ik.rank == 4 and command.unreachable == ()
    assert command.displacements == pytest.approx(reference.displacements, rel=1e-12)
    assert (
        ik.weights.tolist() == (scale * default_weights(default_model)).tolist()
    )  # reported as given


def test_weights_whose_spread_float64_cannot_resolve_are_refused(default_model, fig8_goal):
    """1e200 on section 0's kappa_x left one direction of W A: an all-zero command for a reachable
    goal."""
    with pytest.raises(
        ValueError,
        match=r"^weights: their spread \(largest / smallest nonzero = 1e\+200\) is "
        r"beyond what float64 resolves in W A: eq. 9 would keep 1 of the 4",
    ):
        InverseKinematics(default_model, weights=[1e200, 0, 0, 1, 1, 0, 1, 1, 0])
    with pytest.raises(
        ValueError, match=r"^weights: their spread .* is beyond what float64 represents"
    ):
        InverseKinematics(default_model, weights=[1e300, 0, 0, 1e-300, 1, 0, 1, 1, 0])
    # a large spread that W A still resolves is eq. 9 as asked for (here identical: section 0
    # hardly bends)
    command = InverseKinematics(default_model, weights=[1e12, 0, 0, 1, 1, 0, 1, 1, 0]).solve(
        fig8_goal
    )
    assert command.displacements == pytest.approx(
        InverseKinematics(default_model).solve(fig8_goal).displacements, rel=1e-9
    )


def test_goals_beyond_what_the_model_means_are_named(default_model, fig8_goal):
    from catheter_control.model.inverse import check_goal_plausible, goal_bounds

    assert goal_bounds(default_model) == (pytest.approx(250.0), 0.5)  # 0.5 / 2 mm outer radius
    assert check_goal_plausible(default_model, fig8_goal).tolist() == fig8_goal.tolist()
    for goal, message in [
        (
            np.r_[1e300, np.zeros(8)],
            r"^--goal: section 0: \|kappa\| = 1e\+300 1/m is beyond what the model can mean",
        ),
        (
            np.r_[np.zeros(6), 1e308, 1e308, 0.0],
            r"^--goal: section 2: \|kappa\| = 1.414e\+308 1/m",
        ),  # no overflow
        (
            np.r_[np.zeros(5), -0.6, np.zeros(3)],
            r"^--goal: section 1: axial strain -0.6 is beyond",
        ),
        (np.r_[np.nan, np.zeros(8)], r"^--goal: expected finite values"),
    ]:
        with pytest.raises(ValueError, match=message):
            check_goal_plausible(default_model, goal, "--goal")
