"""Task-space inverse (control/task_space.py): tip goals -> taut commands, the bounds inside the
loop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from catheter_control.control.task_space import TASK_SPACE_DEFAULTS, TASK_SPACE_SCHEMA, TipInverse
from catheter_control.model import BeamConfigurationModel, backbone, scenarios
from catheter_control.model.schema import check_values
from catheter_control.model.tip import tip_kinematics

from conftest import catheters

BOUNDS = dict(
    min_tension=0.2,
    tension_limit=20.0,
    displacement_limits=(-0.005, 0.02),
    curvature_limit=100.0,
    axial_strain_limit=0.2,
)


def assert_within_bounds(
    model,
    solution,
    min_tension=0.2,
    tension_limit=20.0,
    displacement_limits=(-0.005, 0.02),
    curvature_limit=100.0,
    axial_strain_limit=0.2,
):
    """Every bound exactly (no tolerance: the command must never be beyond a limit), and q = A
    y."""
    y = solution.displacements
    tau = model.tension_stiffness_matrix @ y
    assert tau.min() >= min_tension and tau.max() <= tension_limit
    assert y.min() >= displacement_limits[0] and y.max() <= displacement_limits[1]
    q = (model.forward_matrix @ y).reshape(-1, 3)
    assert np.hypot(q[:, 0], q[:, 1]).max() <= curvature_limit
    assert np.abs(q[:, 2]).max() <= axial_strain_limit
    assert solution.configuration == pytest.approx(model.forward_matrix @ y, rel=1e-12, abs=1e-12)
    assert solution.tensions == pytest.approx(tau, rel=1e-12, abs=1e-12)
    assert solution.tip_position == pytest.approx(
        tip_kinematics(model, solution.configuration).position, abs=1e-15
    )


def feasible_tips(model, count=20000, seed=0, **bounds):
    """Tips of random taut commands within every bound (the reference for 'closest reachable')."""
    b = {**BOUNDS, **bounds}
    rng = np.random.default_rng(seed)
    tau = rng.uniform(b["min_tension"], b["tension_limit"], size=(count, model.n_tendons))
    Y = tau @ model.compliance_matrix.T
    Q = (Y @ model.forward_matrix.T).reshape(count, -1, 3)
    ok = (Y >= b["displacement_limits"][0]).all(1) & (Y <= b["displacement_limits"][1]).all(1)
    ok &= (np.hypot(Q[:, :, 0], Q[:, :, 1]) <= b["curvature_limit"]).all(1)
    ok &= (np.abs(Q[:, :, 2]) <= b["axial_strain_limit"]).all(1)
    return np.array([tip_kinematics(model, q.ravel(), False).position for q in Q[ok]])


@pytest.fixture
def inverse(default_model):
    return TipInverse(default_model)


def test_schema_and_defaults():
    assert check_values(TASK_SPACE_SCHEMA, TASK_SPACE_DEFAULTS) == TASK_SPACE_DEFAULTS
    assert {s.name for s in TASK_SPACE_SCHEMA} == set(TASK_SPACE_DEFAULTS)


def test_reaches_the_fig8_tip_with_every_tendon_taut(default_model, inverse):
    goal = backbone(default_model, scenarios.fig8_goal(default_model)).tip_position
    solution = inverse.solve(goal)
    assert solution.reachable and solution.converged and solution.reason == ""
    assert solution.position_error <= inverse.tolerance
    assert np.linalg.norm(solution.tip_position - goal) == pytest.approx(
        solution.position_error, abs=1e-15
    )
    assert_within_bounds(default_model, solution)
    assert solution.goal_tangent is None and np.isnan(solution.tangent_error)


def test_tangent_weight_matches_the_tangent_too(default_model):
    # the tip pose of a taut command inside every bound is reachable in position and tangent
    q = (
        default_model.forward_matrix
        @ default_model.compliance_matrix
        @ np.array([4.0, 0.5, 3.0, 2.0])
    )
    target = tip_kinematics(default_model, q)
    weight = 0.05  # [m/rad]: 1e-5 m tolerance -> 2e-4 rad
    inverse = TipInverse(default_model, tangent_weight=weight)
    solution = inverse.solve(target.position, 3.0 * target.tangent)  # any length: normalised
    assert solution.reachable
    assert solution.position_error <= inverse.tolerance
    assert weight * solution.tangent_error <= inverse.tolerance
    assert_within_bounds(default_model, solution)
    # position only from a far start reaches the position but, with a redundant DOF, not
    # necessarily the tangent
    plain = TipInverse(default_model).solve(target.position, target.tangent)
    assert plain.position_error <= inverse.tolerance and np.isfinite(plain.tangent_error)


def test_nearby_goals_give_a_continuous_sequence_of_commands(default_model, inverse):
    centre = backbone(default_model, scenarios.fig8_goal(default_model)).tip_position
    first = inverse.solve(centre)
    previous, start = first, first.displacements
    for k in range(
        1, 31
    ):  # a 10 mm circle in the x-y plane through the centre, 30 steps (2.1 mm apart)
        angle = 2 * np.pi * k / 30
        goal = centre + 0.01 * np.array([np.cos(angle) - 1.0, np.sin(angle), 0.0])
        solution = inverse.solve(goal)
        assert solution.reachable, solution.reason
        assert_within_bounds(default_model, solution)
        # the smallest command step that moves the tip by |dp| is |dp| / sigma_min of d tip / d y
        # (a 3 x 4 map): the step taken stays within twice that (no jump to an equivalent solution
        # elsewhere)
        kin = tip_kinematics(default_model, previous.configuration)
        sigma = np.linalg.svd(
            kin.position_jacobian @ default_model.forward_matrix, compute_uv=False
        ).min()
        moved = np.linalg.norm(solution.tip_position - previous.tip_position)
        assert (
            np.linalg.norm(solution.displacements - previous.displacements)
            <= 2.0 * moved / sigma + 1e-9
        )
        previous = solution
    # back at the start: the same command, up to the null-space drift of a revolution (< 0.5 mm of
    # 20 mm)
    assert np.linalg.norm(previous.displacements - start) <= 5e-4


@pytest.mark.parametrize(
    "goal",
    [(0.0, -0.1, 0.0), (0.1, 0.75, -0.05)],
    ids=["behind the base", "where the distal section cannot bend"],
)
def test_unreachable_goal_gives_the_closest_tip_within_bounds(default_model, inverse, goal):
    goal = np.array(goal)
    solution = inverse.solve(goal)
    assert not solution.reachable and solution.reason
    assert_within_bounds(default_model, solution)
    distances = np.linalg.norm(feasible_tips(default_model) - goal, axis=1)
    assert distances.size > 1000
    assert solution.position_error <= distances.min() + 1e-6


def test_unreachable_direction_names_the_slack_bound_and_the_cone(inverse):
    solution = inverse.solve([0.1, 0.75, -0.05])
    assert solution.converged
    assert "tendon_3 min" in solution.tension_bounds_active
    assert "tendon_3 at min tension 0.2 N" in solution.reason
    assert "section 2 bends only towards 94..166 deg (+z..-x" in solution.reason


def test_start_is_where_redundancy_is_resolved_towards(default_model, inverse):
    goal = backbone(default_model, scenarios.fig8_goal(default_model)).tip_position
    starts = [
        default_model.compliance_matrix @ np.full(4, 0.2),
        default_model.compliance_matrix @ np.full(4, 8.0),
    ]
    low, high = (inverse.solve(goal, start=s) for s in starts)
    assert low.reachable and high.reachable
    # two equivalent solutions (4 tendons, 3 tip coordinates), each the nearer to its own start
    assert np.linalg.norm(high.displacements - low.displacements) > 1e-5
    assert np.linalg.norm(low.displacements - starts[0]) < np.linalg.norm(
        high.displacements - starts[0]
    )
    assert np.linalg.norm(high.displacements - starts[1]) < np.linalg.norm(
        low.displacements - starts[1]
    )


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(position=[0.0, 0.8]), "position"),
        (dict(position=[0.0, np.nan, 0.0]), "position"),
        (dict(position=[0.0, 0.8, 0.0], tangent=[0.0, 0.0, 0.0]), "tangent: expected a non-zero"),
        (dict(position=[0.0, 0.8, 0.0], tangent=[1.0, 0.0]), "tangent"),
        (dict(position=[0.0, 0.8, 0.0], start=[0.0] * 3), "start"),
        (dict(position="tip"), "position"),
    ],
)
def test_bad_goal_is_refused_by_name(inverse, kwargs, words):
    with pytest.raises(ValueError, match=words):
        inverse.solve(**kwargs)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(min_tension=-1.0), "min_tension"),
        (dict(tension_limit=0.1), "tension_limit"),
        (dict(displacement_limits=(0.02, -0.005)), "displacement_limits"),
        (dict(tangent_weight=np.nan), "tangent_weight"),
        (dict(tolerance=0.0), "tolerance"),
        (dict(max_iterations=0), "max_iterations"),
        (dict(displacement_limits=(0.1, 0.2)), "bounds: no command"),
    ],
)
def test_bad_settings_are_refused_by_name(default_model, kwargs, words):
    with pytest.raises(ValueError, match=words):
        TipInverse(default_model, **kwargs)


@settings(max_examples=25)
@given(params=catheters(max_sections=3, max_tendons_per_section=3), data=st.data())
def test_bounds_always_respected_on_random_catheters(params, data):
    model = BeamConfigurationModel(params)
    rest = model.compliance_matrix @ np.full(model.n_tendons, 0.2)
    limits = (
        -0.005,
        max(0.02, 3.0 * float(rest.max())),
    )  # room for pre-tension on compliant catheters
    bounds = dict(BOUNDS, displacement_limits=limits)
    inverse = TipInverse(model, max_iterations=30, **bounds)
    tau = np.array([data.draw(st.floats(0.2, 20.0)) for _ in range(model.n_tendons)])
    q = model.forward_matrix @ model.compliance_matrix @ tau
    # a goal the catheter can mean: a random axially compliant catheter under 20 N per tendon can
    # be asked to compress a section by its whole length (hypothesis found strain
    # 1.0000000000000009), which no shape has
    assume(float(q[2::3].max()) < 0.5)
    offset = np.array([data.draw(st.floats(-0.05, 0.05)) for _ in range(3)])
    solution = inverse.solve(tip_kinematics(model, q, False).position + offset)
    assert_within_bounds(model, solution, **bounds)
    assert solution.reachable == (solution.position_error <= inverse.tolerance)
    assert solution.reachable or solution.reason
