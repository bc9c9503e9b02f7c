"""Diagonal equilibration of the slack QP (eq. 8): OSQP itself answers on badly scaled
catheters."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    Section,
    SlackSolver,
    Tendon,
)

from conftest import DATA, catheters

BADLY_SCALED = json.loads((DATA / "slack_badly_scaled.json").read_text())["cases"]


def _model(case: dict) -> BeamConfigurationModel:
    sections = [Section(*s) for s in case["sections"]]
    tendons = [
        Tendon(
            t["name"],
            t["section"],
            np.array(t["location"]),
            math.inf if t["stiffness"] is None else t["stiffness"],
        )
        for t in case["tendons"]
    ]
    return BeamConfigurationModel(CatheterParameters(sections, tendons))


def _tau_scale(model: BeamConfigurationModel, y_hat: np.ndarray) -> float:
    """Size of the terms summed into a tension [N] (tensions may all be zero)."""
    return float(np.abs(model.tension_stiffness_matrix).sum(axis=1).max() * np.abs(y_hat).max())


@pytest.mark.parametrize("case", BADLY_SCALED, ids=lambda c: f"case{c['index']}")
@pytest.mark.parametrize("formulation", ["energy", "eq8"])
def test_badly_scaled_case_osqp_answers_only_when_equilibrated(case, formulation):
    """Inextensible tendons, C_m^-1 diagonal over > 4 decades: unequilibrated OSQP needs NNLS,
    equilibrated does not."""
    model = _model(case)
    y_hat = np.array(case["measured_displacements"])
    h = np.diag(model.tension_stiffness_matrix)
    assert np.log10(h.max() / h.min()) > 4
    if formulation == "energy":  # the defect, as stored: OSQP "converged" on a wrong slack set
        before = SlackSolver(model, reuse_slack_set=False, equilibrate=False).solve(y_hat)
        assert before.method == "nnls", before.status
        assert before.converged and list(before.slack_tendons) == case["slack_tendons"]
    # eq. 8 as written (ADMM stalls on it, module docstring) may still need the fallback: the
    # answer must agree.
    solver = SlackSolver(
        model,
        formulation=formulation,
        reuse_slack_set=False,
        fallback=None if formulation == "energy" else "nnls",
    )
    assert solver.equilibrate
    after = solver.solve(y_hat)
    assert after.converged, after.status
    if formulation == "energy":
        assert after.method == "osqp" and "NNLS" not in after.status, after.status
    assert list(after.slack_tendons) == case["slack_tendons"]
    assert np.max(np.abs(after.slack - case["slack"])) <= 1e-9 * np.abs(y_hat).max()
    assert np.max(np.abs(after.tensions - case["tensions"])) <= 1e-9 * _tau_scale(model, y_hat)


def test_equilibration_does_not_change_the_answer(default_model):
    """Same slack set, slack and configuration with and without the scaling (exact slack-set solve
    in SI)."""
    rng = np.random.default_rng(7)
    on, off = SlackSolver(default_model), SlackSolver(default_model, equilibrate=False)
    for _ in range(50):
        y_hat = rng.uniform(-3e-3, 8e-3, 4)
        a, b = on.solve(y_hat), off.solve(y_hat)
        assert a.converged and b.converged
        assert a.slack_tendons == b.slack_tendons
        assert np.max(np.abs(a.slack - b.slack)) <= 1e-12 * np.abs(y_hat).max()
        assert a.configuration == pytest.approx(b.configuration, rel=1e-12, abs=1e-15)


def test_equilibration_is_jacobi(default_model):
    solver = SlackSolver(default_model)
    h = np.diag(default_model.tension_stiffness_matrix)
    assert solver.equilibration == pytest.approx(h**-0.5, rel=1e-15)
    assert not solver.equilibration.flags.writeable
    assert SlackSolver(default_model, equilibrate=False).equilibration == pytest.approx(
        np.full(4, h.max() ** -0.5)
    )
    with pytest.raises(ValueError, match="equilibrate: expected a bool"):
        SlackSolver(default_model, equilibrate="yes")


def _equilibrated_condition(model: BeamConfigurationModel) -> float:
    H = model.tension_stiffness_matrix
    d = 1 / np.sqrt(np.diag(H))
    w = np.linalg.eigvalsh(d[:, None] * H * d)
    return float(w[-1] / w[0])


@given(catheters(routed=True, inextensible=8), st.integers(0, 2**31 - 1))
def test_random_inextensible_catheters_are_answered_by_osqp(params, seed):
    """Badly scaled but not ill-conditioned: OSQP (no fallback) finds the slack, and eqs. 7-8 hold.

    Diagonal scaling cannot help a catheter whose equilibrated matrix D C_m^-1 D is itself
    ill-conditioned (nearly dependent inextensible tendons), so those designs are left out.
    """
    try:
        model = BeamConfigurationModel(params)
    except ValueError as exc:  # an inextensible design may be singular, and is refused
        assert "singular" in str(exc)
        return
    assume(_equilibrated_condition(model) <= 1e6)
    rng = np.random.default_rng(seed)
    solver = SlackSolver(model, reuse_slack_set=False, fallback=None)
    for _ in range(2):  # the second call is warm started
        y_hat = rng.uniform(-3e-3, 6e-3, model.n_tendons)
        r = solver.solve(y_hat)
        assert r.converged and r.method in ("osqp", "taut"), r.status
        tau_scale = _tau_scale(model, y_hat)
        tau = model.tension_stiffness_matrix @ (y_hat + r.slack)  # recomputed, unscaled
        assert r.slack.min() >= 0  # eq. 8: delta >= 0
        assert tau.min() >= -1e-9 * tau_scale  # eq. 8: C_m^-1 (y_hat + delta) >= 0
        assert (
            np.max(np.abs(r.slack * tau)) <= 1e-9 * tau_scale * np.abs(y_hat).max()
        )  # objective zero
        assert r.effective_displacements == pytest.approx(y_hat + r.slack, rel=1e-15)  # eq. 7
