"""The identification's analytic Jacobian (issue 11 §2, catheter_control/identify/jacobian.py)
against differences.

Tolerance. Central differences with step h have a truncation error ~h^2 |f'''| / 6
and a rounding error ~eps |f| / h. With h = 1e-6 in log-stiffness / rad /
free-length coordinates and h = 1e-8 m in tendon locations, offsets and the
tip offset (the residuals are O(1e-2) m, curvature O(10) 1/m) both are below
~1e-7 of a column's largest entry on the default catheter (measured: <= 6e-8),
so a relative 1e-5 of the column's largest entry cannot be met by a wrong term
(a missing factor, sign or term is an O(1) relative error) and does not flake.
A parameter that barely moves the residuals (a random catheter's stiff shaft)
gets 10x the rounding bound eps max|r| / h on top.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from conftest import catheters
from catheter_control.identify import fit
from catheter_control.identify.data import Samples
from catheter_control.identify.fit import (
    GROUPS,
    FitOptions,
    ParameterMap,
    Registration,
    identify,
    predict,
)
from catheter_control.identify.jacobian import batch_tip_jacobians
from catheter_control.identify.synthetic import synthetic_samples
from catheter_control.model import BeamConfigurationModel, CatheterParameters
from catheter_control.model.batch import batch_slack
from catheter_control.model.tip import tip_kinematics

pytestmark = pytest.mark.unit

RELATIVE_TOLERANCE = 1e-5
REGISTRATION = Registration(np.array([0.01, -0.02, 0.3]), np.array([np.pi / 2, 0.1, 0.05]))
#: groups whose coordinates are O(1) (log, rad, m of free length) vs. metres of a few mm
COARSE = ("Kb", "Kt", "registration", "free_lengths")


def _samples(
    params: CatheterParameters, displacements: np.ndarray, rng: np.random.Generator
) -> Samples:
    """Tips, tangents and configurations of ``params`` (noisy, tracker frame) at
    ``displacements``."""
    q, points, tangents = predict(params, displacements)
    N = len(displacements)
    tangent = tangents @ REGISTRATION.rotation.T + rng.normal(0, 1e-3, (N, 3))
    tangent[::3] = np.nan  # some rows without a tangent
    configuration = q + rng.normal(0, 0.1, q.shape)
    return Samples(
        displacements,
        REGISTRATION.apply(points) + rng.normal(0, 2e-4, (N, 3)),
        tangent,
        configuration,
        np.arange(N),
        np.arange(N, dtype=float),
    )


def _residuals(params, samples, slack: bool, prior: bool):
    pivot = predict(params, samples.displacements)[1].mean(axis=0)
    mapping = ParameterMap(params, REGISTRATION, GROUPS, pivot)
    residuals = fit._Residuals(mapping, samples, FitOptions())
    residuals.slack = slack
    if prior:
        residuals.prior = np.linspace(0.1, 1.0, len(mapping))
    return mapping, residuals


def _differences(mapping, residuals, x):
    J = np.empty((residuals.size, x.size))
    for k, e in enumerate(mapping.entries):
        h = 1e-6 if e.group in COARSE else 1e-8
        xa, xb = x.copy(), x.copy()
        xa[k] -= h
        xb[k] += h
        J[:, k] = (residuals(xb) - residuals(xa)) / (2 * h)
    return J


def _random_x(mapping, rng):
    scale = np.array([0.05 if e.group in COARSE else 5e-4 for e in mapping.entries])
    return rng.uniform(-1, 1, len(mapping)) * scale


def _assert_columns_match(mapping, J, Jf, residuals, x, rows=slice(None)):
    r_max = np.abs(residuals(x)).max()
    for k, e in enumerate(mapping.entries):
        column, reference = J[rows, k], Jf[rows, k]
        size = np.abs(reference).max()
        assert (
            size > 0
        ), f"{e.name}: the residuals do not depend on it here; the test would not test it"
        # plus 10x the differences' rounding error eps |r| / h: a parameter that barely moves the
        # residuals
        rounding = 10 * np.finfo(float).eps * r_max / (1e-6 if e.group in COARSE else 1e-8)
        err = np.abs(column - reference).max()
        assert (
            err < RELATIVE_TOLERANCE * size + rounding
        ), f"{e.group}/{e.name}: relative error {err / size:.2e}"


def _taut(params, count, rng):
    model = BeamConfigurationModel(params)
    return rng.uniform(0.2, 3.0, (count, params.n_tendons)) @ model.compliance_matrix.T


@pytest.mark.parametrize("slack", [True, False])
def test_analytic_jacobian_equals_central_differences_on_the_default_catheter(
    default_parameters, slack
):
    rng = np.random.default_rng(4)
    params = dataclasses.replace(
        default_parameters,
        tip_offset=3e-3,
        tendon_free_lengths=np.full(4, 0.5),
        tendon_zero_offsets=np.array([1e-4, -2e-4, 3e-4, 0.0]),
    )
    samples = _samples(params, _taut(params, 60, rng), rng)
    mapping, residuals = _residuals(params, samples, slack, prior=not slack)
    for _ in range(3):
        x = _random_x(mapping, rng)
        _assert_columns_match(
            mapping, residuals.jacobian(x), _differences(mapping, residuals, x), residuals, x
        )


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(catheters(max_sections=3, max_tendons_per_section=3))
def test_analytic_jacobian_equals_central_differences_on_random_catheters(params):
    rng = np.random.default_rng(5)
    params = dataclasses.replace(
        params, tip_offset=2e-3, tendon_free_lengths=np.full(params.n_tendons, 0.3)
    )
    samples = _samples(params, _taut(params, 20, rng), rng)
    # The linear residuals: on a random catheter the random x can take a sample's tendon across its
    # slack switch within a difference step, where the slack-aware residual has a kink and no
    # derivative (a shrunk example: three tendons at one location, a zero offset's column 2.6e-5
    # off). The slack-aware Jacobian is checked where it exists: the default catheter above, and
    # rows whose slack set is fixed below.
    mapping, residuals = _residuals(params, samples, slack=False, prior=False)
    x = _random_x(mapping, rng)
    _assert_columns_match(
        mapping, residuals.jacobian(x), _differences(mapping, residuals, x), residuals, x
    )


def test_samples_with_a_slack_tendon_are_differentiated_through_their_reduced_system(
    default_parameters,
):
    """Rows of samples whose slack set does not change within the difference step must match."""
    rng = np.random.default_rng(6)
    params = dataclasses.replace(
        default_parameters, tip_offset=3e-3, tendon_free_lengths=np.full(4, 0.5)
    )
    displacements = rng.uniform(-4e-3, 6e-3, (200, 4))
    samples = _samples(params, displacements, rng)
    samples = dataclasses.replace(
        samples, tangent=None, configuration=None
    )  # tip rows only: 3 per sample
    mapping, residuals = _residuals(params, samples, slack=True, prior=False)
    x = _random_x(mapping, rng)
    J, Jf = residuals.jacobian(x), _differences(mapping, residuals, x)
    # samples whose slack set is the same at every difference point
    sets = [batch_slack(BeamConfigurationModel(mapping.build(x)[0]), displacements).slack]
    for k, e in enumerate(mapping.entries):
        h = 1e-6 if e.group in COARSE else 1e-8
        for sign in (-1, 1):
            xs = x.copy()
            xs[k] += sign * h
            sets.append(
                batch_slack(BeamConfigurationModel(mapping.build(xs)[0]), displacements).slack
            )
    fixed = np.all([(s == sets[0]).all(axis=1) for s in sets], axis=0)
    slack_any = sets[0].any(axis=1)
    assert (
        fixed & slack_any
    ).sum() > 100, "expected most samples with a slack tendon to keep their slack set"
    _assert_columns_match(mapping, J, Jf, residuals, x, rows=np.repeat(fixed, 3))


@settings(max_examples=10, deadline=None)
@given(catheters(max_sections=4, max_tendons_per_section=2))
def test_batch_tip_jacobians_equal_tip_kinematics(params):
    model = BeamConfigurationModel(params)
    rng = np.random.default_rng(7)
    q = rng.normal(0, 1, (6, model.configuration_size)) * np.tile(
        [20.0, 20.0, 0.01], params.n_sections
    )
    q[0] = 0.0  # straight: the series branch
    q[1, 0::3] *= 1e-4
    point, t, Jp, Jt = batch_tip_jacobians(model, q)
    for k in range(len(q)):
        reference = tip_kinematics(model, q[k])
        np.testing.assert_allclose(point[k], reference.position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t[k], reference.tangent, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jp[k], reference.position_jacobian, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jt[k], reference.tangent_jacobian, rtol=0, atol=1e-10)


def test_the_fit_gives_the_same_answer_with_analytic_and_finite_difference_jacobians(
    default_parameters,
):
    truth = dataclasses.replace(
        default_parameters,
        tendon_zero_offsets=np.array([8e-4, -5e-4, 3e-4, -1e-3]),
        tip_offset=3e-3,
    )
    samples = synthetic_samples(truth, REGISTRATION, 60, 4, 2e-4, np.random.default_rng(1))
    groups = ("Kb", "zero_offsets", "tip_offset", "registration")
    a = identify(default_parameters, samples, FitOptions(groups=groups, jacobian="analytic"))
    b = identify(default_parameters, samples, FitOptions(groups=groups, jacobian="2-point"))
    assert a.values.keys() == b.values.keys() and not a.fixed and not b.fixed
    for name in a.values:
        # the two minimise the same function to scipy's default tolerances: far inside a standard
        # error
        assert abs(a.values[name] - b.values[name]) < 0.01 * a.standard_errors[name], name
        assert a.standard_errors[name] == pytest.approx(b.standard_errors[name], rel=1e-3), name
    assert a.errors["after"]["test"]["median"] == pytest.approx(
        b.errors["after"]["test"]["median"], rel=1e-3
    )


def test_an_unknown_jacobian_option_is_a_clear_error(default_parameters):
    samples = synthetic_samples(
        default_parameters, REGISTRATION, 20, 2, 2e-4, np.random.default_rng(1)
    )
    with pytest.raises(ValueError, match="jacobian: expected one of analytic, 2-point, 3-point"):
        identify(default_parameters, samples, FitOptions(jacobian="numeric"))
