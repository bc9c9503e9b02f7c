"""Constant-curvature tip kinematics and its analytic Jacobian (model/tip.py) against
shape.backbone and FD."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    Section,
    Tendon,
    backbone,
)
from catheter_control.model.tip import SERIES_THRESHOLD, tip_kinematics

from conftest import catheters

# a curvature component: often exactly zero or ~1e-9 (the series branch), else up to 60 1/m
_curvature = st.one_of(st.just(0.0), st.floats(-1e-9, 1e-9), st.floats(-60.0, 60.0))
_strain = st.one_of(st.just(0.0), st.floats(-0.3, 0.6))


def _configuration(data, model: BeamConfigurationModel) -> np.ndarray:
    return np.array(
        [data.draw(_strain if k % 3 == 2 else _curvature) for k in range(model.configuration_size)]
    )


def _central_differences(model, q, h):
    """dP/dq and dt/dq by central differences with step ``h`` (the reference for the analytic
    Jacobian)."""
    Jp, Jt = np.zeros((3, q.size)), np.zeros((3, q.size))
    for k in range(q.size):
        e = np.zeros(q.size)
        e[k] = h
        plus, minus = tip_kinematics(model, q + e, False), tip_kinematics(model, q - e, False)
        Jp[:, k] = (plus.position - minus.position) / (2 * h)
        Jt[:, k] = (plus.tangent - minus.tangent) / (2 * h)
    return Jp, Jt


@given(params=catheters(max_sections=5, max_tendons_per_section=2), data=st.data())
def test_tip_equals_backbone_tip(params, data):
    model = BeamConfigurationModel(params)
    q = _configuration(data, model)
    tip = tip_kinematics(model, q)
    shape = backbone(model, q, points_per_section=1)
    # both sum the same arcs in double precision: a few ulp of the catheter's length (<= 1.5 m)
    assert np.abs(tip.position - shape.tip_position).max() <= 1e-12
    assert np.abs(tip.rotation - shape.tip_rotation).max() <= 1e-12
    assert tip.tangent == pytest.approx(shape.tip_direction, abs=1e-12)
    assert (
        tip.position_jacobian.shape == tip.tangent_jacobian.shape == (3, model.configuration_size)
    )


@given(params=catheters(max_sections=4, max_tendons_per_section=1), data=st.data())
def test_jacobian_matches_central_differences(params, data):
    model = BeamConfigurationModel(params)
    q = _configuration(data, model)
    tip = tip_kinematics(model, q)
    h = 1e-6
    Jp, Jt = _central_differences(model, q, h)
    # FD error: truncation h^2/6 |d3/dq3| <= h^2/6 * (total length <= 1.2 m, cubed, times (1 +
    # |kappa| L)^3 for a
    # strain) ~ 1e-10, round-off eps * 1.2 m / h ~ 3e-10: 1e-8 leaves a 30x margin; a wrong term is
    # >> 1e-3
    assert np.abs(tip.position_jacobian - Jp).max() <= 1e-8
    assert np.abs(tip.tangent_jacobian - Jt).max() <= 1e-8
    assert (
        np.abs(tip.tangent_jacobian.T @ tip.tangent).max() <= 1e-12
    )  # a unit vector's derivative is orthogonal


@pytest.mark.parametrize(
    "kappa",
    [
        0.0,
        1e-9,
        -1e-9,
        1e-4,
        SERIES_THRESHOLD / 0.061 * (1 - 1e-9),
        SERIES_THRESHOLD / 0.061 * (1 + 1e-9),
        25.75,
    ],
)
def test_jacobian_at_and_near_zero_curvature(default_model, kappa):
    q = np.zeros(9)
    q[[0, 1, 3, 4, 6, 7]] = [kappa, 0.0, 0.0, -kappa, kappa, kappa]
    tip = tip_kinematics(default_model, q)
    Jp, Jt = _central_differences(default_model, q, 1e-6)
    assert np.abs(tip.position_jacobian - Jp).max() <= 1e-8
    assert np.abs(tip.tangent_jacobian - Jt).max() <= 1e-8
    shape = backbone(default_model, q, points_per_section=1)
    assert np.abs(tip.position - shape.tip_position).max() <= 1e-12


def test_straight_catheter_jacobian_is_the_cantilever_one(default_model):
    """Straight: dP/dkappa_x,i = (L_i^2/2 + L_i (distal length)) e_z, dP/dkappa_z,i = -(same) e_x,
    dP/dstrain = -l_i e_y."""
    tip = tip_kinematics(default_model, np.zeros(9))
    lengths = np.array([0.7, 0.064, 0.061])
    for i, L in enumerate(lengths):
        arm = L * L / 2 + L * lengths[i + 1 :].sum()
        assert tip.position_jacobian[:, 3 * i] == pytest.approx([0, 0, arm], abs=1e-15)
        assert tip.position_jacobian[:, 3 * i + 1] == pytest.approx([-arm, 0, 0], abs=1e-15)
        assert tip.position_jacobian[:, 3 * i + 2] == pytest.approx([0, -L, 0], abs=1e-15)
        assert tip.tangent_jacobian[:, 3 * i] == pytest.approx([0, 0, L], abs=1e-15)


@pytest.mark.parametrize("kappa", [1e-8, 0.5, 10.0, 25.75, 80.0])
def test_single_section_hand_case(kappa):
    length = 0.05
    model = BeamConfigurationModel(
        CatheterParameters([Section(length, 500.0, 5e-4)], [Tendon("t", 0, [0.0, 0.002], 4000.0)])
    )
    tip = tip_kinematics(model, [kappa, 0.0, 0.0])
    kl = kappa * length
    half = 2 * math.sin(kl / 2) ** 2  # 1 - cos(kl) without its cancellation at small kl
    assert tip.position == pytest.approx(
        [0.0, math.sin(kl) / kappa, half / kappa], rel=1e-13, abs=1e-18
    )
    assert tip.tangent == pytest.approx([0.0, math.cos(kl), math.sin(kl)], abs=1e-15)
    # d/dkappa of the hand formula
    dp = [
        0.0,
        (kl * math.cos(kl) - math.sin(kl)) / kappa**2,
        (kl * math.sin(kl) - half) / kappa**2,
    ]
    # the hand form of dp_y cancels at small kl (to ~eps / kl^2 relative): checked where it is
    # accurate
    assert tip.position_jacobian[:, 0] == pytest.approx(
        dp, rel=1e-9, abs=1e-16 / max(kl, 1e-4) ** 2 * length**2
    )
    assert tip.tangent_jacobian[:, 0] == pytest.approx(
        [0.0, -length * math.sin(kl), length * math.cos(kl)], abs=1e-15
    )


def test_without_jacobian(default_model, fig8_goal):
    tip = tip_kinematics(default_model, fig8_goal, jacobian=False)
    assert tip.position_jacobian is None and tip.tangent_jacobian is None
    assert tip.position == pytest.approx(tip_kinematics(default_model, fig8_goal).position, abs=0)


@pytest.mark.parametrize(
    "q, words",
    [
        (np.zeros(8), "configuration"),
        ([np.nan] + [0.0] * 8, "configuration"),
        ([0.0] * 8 + [1.0], "axial strain of section 2"),
    ],
)
def test_bad_configuration(default_model, q, words):
    with pytest.raises(ValueError, match=words):
        tip_kinematics(default_model, q)
