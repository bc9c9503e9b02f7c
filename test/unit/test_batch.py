"""Batch forward kinematics and tip pose (issue 11 §1): the per-sample solvers' answers, N at
once."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    SlackSolver,
    backbone,
    batch_configurations,
    batch_slack,
    batch_tip,
    tip_kinematics,
)
from catheter_control.model.tip import SERIES_THRESHOLD

from conftest import catheters

OFFSETS = np.array([1.5e-3, -0.7e-3, 0.4e-3, 2.25e-3])


def _offset(
    params: CatheterParameters, seed: int, tip_offset: float = 0.0
) -> BeamConfigurationModel:
    rng = np.random.default_rng(seed)
    return BeamConfigurationModel(
        CatheterParameters(
            params.sections,
            params.tendons,
            params.outer_radius,
            tendon_zero_offsets=rng.uniform(-2e-3, 2e-3, params.n_tendons),
            tendon_free_lengths=rng.uniform(0.0, 0.5, params.n_tendons),
            tip_offset=tip_offset,
        )
    )


def _compare_to_slack_solver(
    model: BeamConfigurationModel, readings: np.ndarray, rel: float
) -> np.ndarray:
    batch = batch_slack(model, readings)
    solver = SlackSolver(model)
    y_hat = model.model_displacements(readings)
    for k, y in enumerate(readings):
        one = solver.solve(y)
        assert one.converged
        # rounding is relative to the terms summed (a fully slack sample has q = 0 from terms of
        # size A y_hat)
        scale = np.abs(model.forward_matrix).max() * np.abs(y_hat[k]).sum()
        assert np.abs(batch.configurations[k] - one.configuration).max() <= rel * scale, k
        assert batch.slack[k].tolist() == (one.slack > 0).tolist(), k
        t_scale = np.abs(model.tension_stiffness_matrix).max() * np.abs(y_hat[k]).sum()
        assert np.abs(batch.tensions[k] - one.tensions).max() <= rel * t_scale, k
    return batch.slack


def test_batch_forward_kinematics_is_the_slack_solver_on_the_default_catheter(default_parameters):
    model = _offset(default_parameters, 1)
    rng = np.random.default_rng(7)
    readings = rng.uniform(-4e-3, 6e-3, (400, 4)) + model.tendon_zero_offsets
    slack = _compare_to_slack_solver(model, readings, 1e-12)
    # the samples are a mix: taut, one slack tendon, several
    counts = np.bincount(slack.sum(axis=1), minlength=4)
    assert counts[0] > 0 and counts[1] > 0 and counts[2:].sum() > 0
    assert np.array_equal(
        batch_configurations(model, readings), batch_slack(model, readings).configurations
    )


@given(catheters(max_sections=4, max_tendons_per_section=3), st.integers(0, 2**32 - 1))
def test_batch_forward_kinematics_is_the_slack_solver_on_random_catheters(params, seed):
    model = _offset(params, seed)
    rng = np.random.default_rng(seed)
    readings = rng.normal(0.0, 2e-3, (30, params.n_tendons)) + model.tendon_zero_offsets
    # both solve the same slack set's linear system, by different factorisations: rounding of
    # cond(C_m^-1)
    cond = np.linalg.cond(model.tension_stiffness_matrix)
    _compare_to_slack_solver(model, readings, max(1e-12, 50 * cond * np.finfo(float).eps))


def test_batch_forward_kinematics_builds_no_osqp_problem(default_model, monkeypatch):
    import osqp

    def refuse(*args, **kwargs):
        raise AssertionError("an OSQP problem was built")

    monkeypatch.setattr(osqp, "OSQP", refuse)
    readings = np.random.default_rng(3).uniform(-4e-3, 6e-3, (200, 4))
    q = batch_configurations(BeamConfigurationModel(default_model.parameters), readings)
    assert q.shape == (200, 9) and np.isfinite(q).all()


def _configurations(
    model: BeamConfigurationModel, rng: np.random.Generator, count: int
) -> np.ndarray:
    """Random configurations: large bends, bends around the series threshold, exactly straight
    sections."""
    m = model.n_sections
    l0 = np.array([s.length for s in model.parameters.sections])
    q = np.zeros((count, m, 3))
    angle = rng.uniform(0, 2 * np.pi, (count, m))
    theta = np.concatenate(
        [
            rng.uniform(0, 3.0, (count // 2, m)),
            SERIES_THRESHOLD * rng.uniform(0.9, 1.1, (count - count // 2 - 2, m)),
            np.zeros((1, m)),
            np.full((1, m), 1e-9),
        ]
    )
    q[:, :, 2] = rng.uniform(-0.05, 0.2, (count, m))
    kappa = theta / (l0 * (1 - q[:, :, 2]))
    q[:, :, 0], q[:, :, 1] = kappa * np.cos(angle), kappa * np.sin(angle)
    return q.reshape(count, 3 * m)


@pytest.mark.parametrize("tip_offset", [0.0, 4.5e-3])
def test_batch_tip_is_tip_kinematics_plus_the_tip_offset(default_parameters, tip_offset):
    model = _offset(default_parameters, 2, tip_offset)
    q = _configurations(model, np.random.default_rng(11), 300)
    positions, tangents = batch_tip(model, q)
    for k in range(q.shape[0]):
        one = tip_kinematics(model, q[k], jacobian=False)
        assert np.abs(positions[k] - (one.position + tip_offset * one.tangent)).max() <= 1e-12, k
        assert np.abs(tangents[k] - one.tangent).max() <= 1e-12, k
    shape = backbone(model, q[0], points_per_section=2)
    assert positions[0] == pytest.approx(
        shape.tip_position + tip_offset * shape.tip_direction, abs=1e-12
    )
    assert np.linalg.norm(tangents, axis=1) == pytest.approx(1.0, abs=1e-12)


@given(catheters(max_sections=6, max_tendons_per_section=1), st.integers(0, 2**32 - 1))
def test_batch_tip_on_random_catheters(params, seed):
    model = BeamConfigurationModel(params)
    q = _configurations(model, np.random.default_rng(seed), 12)
    positions, tangents = batch_tip(model, q)
    for k in range(q.shape[0]):
        one = tip_kinematics(model, q[k], jacobian=False)
        assert np.abs(positions[k] - one.position).max() <= 1e-12
        assert np.abs(tangents[k] - one.tangent).max() <= 1e-12


def test_batch_of_no_samples(default_model):
    assert batch_configurations(default_model, np.zeros((0, 4))).shape == (0, 9)
    positions, tangents = batch_tip(default_model, np.zeros((0, 9)))
    assert positions.shape == tangents.shape == (0, 3)


@pytest.mark.parametrize(
    "call, value, message",
    [
        (
            batch_configurations,
            np.zeros(4),
            r"displacements: expected an array of shape \(N, 4\).*got shape \(4,\)",
        ),
        (
            batch_configurations,
            np.zeros((2, 3)),
            r"displacements: expected an array of shape \(N, 4\)",
        ),
        (
            batch_configurations,
            [[0.0, 0.0, math.nan, 0.0]],
            r"displacements: expected finite values.*row 0, column 2",
        ),
        (batch_configurations, [["a"] * 4], r"displacements: expected an \(N, 4\) array"),
        (batch_tip, np.zeros((1, 8)), r"configurations: expected an array of shape \(N, 9\)"),
        (batch_tip, [[0.0] * 8 + [math.inf]], r"configurations: expected finite values.*column 8"),
        (
            batch_tip,
            [[0.0] * 9, [0.0] * 5 + [1.0] + [0.0] * 3],
            r"configurations\[1\]: axial strain of section 1",
        ),
    ],
)
def test_bad_batches_name_what_is_wrong(default_model, call, value, message):
    with pytest.raises(ValueError, match=message):
        call(default_model, value)
