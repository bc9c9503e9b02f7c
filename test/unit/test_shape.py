"""Constant-curvature backbone (frames and units of docs/architecture.md §2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import BeamConfigurationModel, arc_points, backbone

from conftest import catheters


def test_straight_catheter_lies_on_y(default_model):
    shape = backbone(default_model, np.zeros(9), points_per_section=10)
    assert shape.points[:, [0, 2]] == pytest.approx(0.0, abs=0)
    assert shape.tip_position == pytest.approx([0.0, 0.825, 0.0])
    assert shape.transition_points[:, 1] == pytest.approx([0.0, 0.7, 0.764, 0.825])
    assert shape.tip_quaternion == pytest.approx([0, 0, 0, 1])


def test_fig8_goal_is_a_quarter_circle_towards_plus_z(default_model, fig8_goal):
    shape = backbone(default_model, fig8_goal, points_per_section=200)
    r = 0.061 / (np.pi / 2)
    start = shape.transition_points[2]
    assert shape.tip_position - start == pytest.approx([0.0, r, r], rel=1e-12)
    assert shape.tip_direction == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)
    distal = shape.points[shape.section_index == 2]
    centre = start + np.array([0.0, 0.0, r])
    assert np.linalg.norm(distal - centre, axis=1) == pytest.approx(r, rel=1e-12)


@pytest.mark.parametrize(
    "kappa, towards",
    [
        ((5.0, 0.0), [0, 0, 1]),
        ((0.0, 5.0), [-1, 0, 0]),
        ((-5.0, 0.0), [0, 0, -1]),
        ((0.0, -5.0), [1, 0, 0]),
    ],
)
def test_curvature_sign_conventions(kappa, towards):
    p = arc_points(kappa[0], kappa[1], np.array([0.1]))[0]
    lateral = p.copy()
    lateral[1] = 0.0
    assert lateral / np.linalg.norm(lateral) == pytest.approx(towards, abs=1e-12)


def test_axial_strain_shortens_the_arc(default_model):
    q = np.zeros(9)
    q[8] = 0.1  # 10 % compression of section 2
    shape = backbone(default_model, q)
    assert shape.arc_length[-1] == pytest.approx(0.764 + 0.061 * 0.9)
    assert shape.tip_position[1] == pytest.approx(0.764 + 0.061 * 0.9)


def test_sections_start_where_their_neighbour_ends(default_model):
    # Section 1 bent 90 deg towards -x: section 2 (straight) continues along -x.
    q = np.zeros(9)
    q[4] = (np.pi / 2) / 0.064
    shape = backbone(default_model, q)
    assert shape.tip_position - shape.transition_points[2] == pytest.approx(
        [-0.061, 0, 0], abs=1e-12
    )


def test_near_straight_is_smooth(default_model):
    tiny = np.array([1e-12, -1e-12, 0.0] * 3)
    assert backbone(default_model, tiny).tip_position == pytest.approx([0, 0.825, 0], abs=1e-12)


@pytest.mark.parametrize(
    "q, points, message",
    [
        ([0.0] * 8, 5, "expected a vector of 9"),
        ([0.0] * 8 + [1.0], 5, "axial strain of section 2 must be < 1"),
        ([0.0] * 9, 0, "points_per_section: expected an integer >= 1"),
        ([0.0] * 9, 2.5, "points_per_section"),
    ],
)
def test_bad_input(default_model, q, points, message):
    with pytest.raises(ValueError, match=message):
        backbone(default_model, q, points)


@given(catheters(max_tendons_per_section=1), st.integers(0, 2**31 - 1))
def test_random_shapes_are_consistent(params, seed):
    """Frames stay orthonormal, the curve is continuous with unit speed, arc length is l0 (1 -
    strain)."""
    model = BeamConfigurationModel(params)
    rng = np.random.default_rng(seed)
    q = np.column_stack(
        [
            rng.uniform(-30, 30, model.n_sections),
            rng.uniform(-30, 30, model.n_sections),
            rng.uniform(0, 0.1, model.n_sections),
        ]
    ).ravel()
    shape = backbone(model, q, points_per_section=400)
    for R in shape.transition_rotations:
        assert R.T @ R == pytest.approx(np.eye(3), abs=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
    lengths = np.array([s.length for s in params.sections]) * (1 - q[2::3])
    assert shape.arc_length[-1] == pytest.approx(lengths.sum())
    chords = np.linalg.norm(np.diff(shape.points, axis=0), axis=1)
    ds = np.diff(shape.arc_length)
    assert np.all(chords <= ds * (1 + 1e-12)) and np.all(chords >= ds * (1 - 1e-3))
    # the tangent of the last frame is the direction of the final chord
    last = (shape.points[-1] - shape.points[-2]) / chords[-1]
    assert last @ shape.tip_direction > 1 - 1e-3


@pytest.mark.parametrize(
    "args, message",
    [
        ((np.nan, 0.0, [0.1]), "kappa_x: expected a finite curvature"),
        ((np.array([1.0, 2.0]), 0.0, [0.1]), "kappa_x: expected a finite curvature"),
        ((1.0, 0.0, [[0.1, 0.2]]), "s: expected a 1-D array"),
        ((1.0, 0.0, [np.inf]), "s: expected a 1-D array of finite"),
    ],
)
def test_arc_points_bad_input(args, message):
    with pytest.raises(ValueError, match=message):
        arc_points(*args)


def test_backbone_needs_a_model(default_parameters):
    with pytest.raises(ValueError, match="model: expected a BeamConfigurationModel"):
        backbone(default_parameters, np.zeros(9))
