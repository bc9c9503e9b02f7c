"""Forward kinematics with slack (eqs. 7–8, OSQP), pinned against independent solutions."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import BeamConfigurationModel, SlackSolver

from conftest import DATA, catheters, exhaustive_slack

REFERENCE = json.loads((DATA / "slack_reference.json").read_text())["cases"]


def _rel(actual, expected):
    return float(
        np.max(np.abs(np.asarray(actual) - expected)) / max(np.max(np.abs(expected)), 1e-300)
    )


@pytest.mark.parametrize("case", REFERENCE, ids=lambda c: "+".join(c["slack_tendons"]) or "taut")
@pytest.mark.parametrize("formulation", ["energy", "eq8"])
@pytest.mark.parametrize("reuse", [True, False], ids=["reuse", "osqp"])
def test_matches_reference_file(default_model, case, formulation, reuse):
    """Table I catheter, reference from an independent build of the matrices and exhaustive slack
    sets."""
    solver = SlackSolver(
        default_model, formulation=formulation, reuse_slack_set=reuse, fallback=None
    )
    for _ in range(2):  # a second call exercises the warm start / reused slack set
        result = solver.solve(case["measured_displacements"])
        assert result.converged, result.status
        assert "NNLS" not in result.status
        assert list(result.slack_tendons) == case["slack_tendons"]
        scale_y = np.max(np.abs(case["measured_displacements"]))
        assert np.max(np.abs(result.slack - case["slack"])) <= 1e-9 * scale_y
        assert _rel(result.tensions, case["tensions"]) <= 1e-9
        assert _rel(result.configuration, case["configuration"]) <= 1e-9


def test_fig8_slack_estimation(default_model, fig8_command):
    """§V Fig. 8(b): slack on tendon 2 only, no negative tension, objective of eq. 8 zero, proximal
    bias towards -x."""
    predicted = fig8_command.predicted
    assert predicted.converged
    assert predicted.slack_tendons == ("tendon_2",)
    assert predicted.slack[2] > 0 and np.all(predicted.slack[[0, 1, 3]] == 0)
    assert predicted.tensions.min() >= -1e-9 * np.abs(predicted.tensions).max()
    assert abs(predicted.objective) <= 1e-9 * predicted.slack.max() * predicted.tensions.max()
    # The proximal articulating section bends a little, and towards -x: kappa_z > 0 dominates.
    kx, kz, _ = predicted.configuration[3:6]
    bend_deg = np.degrees(np.hypot(kx, kz) * default_model.parameters.sections[1].length)
    assert 0.5 < bend_deg < 10.0
    assert kz > 0 and abs(kz) > 3 * abs(kx)
    # The slack-aware prediction is what the model of tensions alone gives (eq. 2).
    assert default_model.configuration_from_tensions(predicted.tensions) == pytest.approx(
        predicted.configuration, rel=1e-9
    )


def test_coupled_geometric_command_bends_the_proximal_section(default_model, fig8_command):
    """§V Fig. 8(a): pulling only tendon 3 by the distal bend's path length couples into a proximal
    bend."""
    l0 = default_model.parameters.sections[2].length
    y = np.zeros(4)
    y[3] = (
        1.99e-3 * np.pi / 2
    )  # d_z of tendon 3 times the 90 deg bend (path length of the distal bend)
    assert y[3] == pytest.approx(1.99e-3 * (np.pi / 2 / l0) * l0)
    coupled = SlackSolver(default_model).solve(y)
    assert coupled.converged
    proximal = np.degrees(
        np.hypot(*coupled.configuration[3:5]) * default_model.parameters.sections[1].length
    )
    decoupled = np.degrees(
        np.hypot(*fig8_command.predicted.configuration[3:5])
        * default_model.parameters.sections[1].length
    )
    assert proximal > 10.0 and proximal > 4 * decoupled
    # ... towards +z, the side of tendon 3: bend plane near 90 deg.
    assert np.degrees(default_model.bend_planes(coupled.configuration)[1]) == pytest.approx(
        90.0, abs=15.0
    )
    # The distal section reaches far less than the 90 deg asked for.
    distal = np.degrees(np.hypot(*coupled.configuration[6:8]) * l0)
    assert distal < 60.0


def test_no_slack_when_all_tendons_are_taut(default_model):
    y = np.full(4, 1e-3)
    result = SlackSolver(default_model).solve(y)
    assert result.status == "no slack" and result.iterations == 0
    assert np.all(result.slack == 0)
    assert result.configuration == pytest.approx(default_model.forward_kinematics(y), rel=1e-14)


@pytest.mark.parametrize("formulation", ["energy", "eq8"])
def test_non_convergence_is_reported_never_returned(default_model, formulation):
    solver = SlackSolver(
        default_model, formulation=formulation, max_iter=1, reuse_slack_set=False, fallback=None
    )
    result = solver.solve(REFERENCE[0]["measured_displacements"])
    assert not result.converged
    assert "did not converge" in result.status
    assert (
        np.all(np.isnan(result.configuration))
        and np.all(np.isnan(result.tensions))
        and np.isnan(result.objective)
    )


def test_non_convergence_falls_back_to_checked_nnls(default_model):
    solver = SlackSolver(default_model, max_iter=1, reuse_slack_set=False)
    case = REFERENCE[0]
    result = solver.solve(case["measured_displacements"])
    assert result.converged
    assert "OSQP did not converge" in result.status and "solved by NNLS" in result.status
    assert list(result.slack_tendons) == case["slack_tendons"]
    assert _rel(result.tensions, case["tensions"]) <= 1e-9


def test_unknown_options_are_rejected(default_model):
    with pytest.raises(ValueError, match="formulation: expected one of 'energy', 'eq8'"):
        SlackSolver(default_model, formulation="kkt")
    with pytest.raises(ValueError, match="fallback"):
        SlackSolver(default_model, fallback="simplex")


def test_changing_slack_sets_in_sequence(default_model):
    """Successive readings with different slack sets: the reused set is rejected when it no longer
    holds."""
    solver = SlackSolver(default_model)
    for case in REFERENCE * 2:
        result = solver.solve(case["measured_displacements"])
        assert list(result.slack_tendons) == case["slack_tendons"]
        assert _rel(result.tensions, case["tensions"]) <= 1e-9


@pytest.mark.parametrize("bad", [[0.0] * 3, [0.0, np.nan, 0.0, 0.0], "abcd", [[1e-3] * 4]])
def test_bad_input(default_model, bad):
    with pytest.raises(ValueError, match="measured_displacements"):
        SlackSolver(default_model).solve(bad)


@given(catheters(max_sections=4, max_tendons_per_section=3), st.integers(0, 2**31 - 1))
def test_random_catheters_match_exhaustive_slack_sets(params, seed):
    model = BeamConfigurationModel(params)
    rng = np.random.default_rng(seed)
    solver = SlackSolver(model)
    for _ in range(3):
        y_hat = rng.uniform(-3e-3, 6e-3, model.n_tendons)
        result = solver.solve(y_hat)
        assert result.converged and "NNLS" not in result.status, result.status
        delta, tau = exhaustive_slack(model.tension_stiffness_matrix, y_hat)
        assert np.max(np.abs(result.slack - delta)) <= 1e-9 * np.abs(y_hat).max()
        # relative to the terms summed into a tension (all tensions may be zero)
        tau_scale = np.abs(model.tension_stiffness_matrix).sum(axis=1).max() * np.abs(y_hat).max()
        assert np.max(np.abs(result.tensions - tau)) <= 1e-9 * tau_scale


@given(catheters(routed=True, inextensible=2), st.integers(0, 2**31 - 1))
def test_random_catheters_satisfy_complementarity(params, seed):
    """Up to 48 tendons: delta >= 0, tau >= 0, delta_j tau_j = 0, y = y_hat + delta, q = A y."""
    try:
        model = BeamConfigurationModel(params)
    except ValueError as exc:  # an inextensible design may be singular, and is refused
        assert "singular" in str(exc)
        return
    y_hat = np.random.default_rng(seed).uniform(-3e-3, 6e-3, model.n_tendons)
    r = SlackSolver(model).solve(y_hat)
    assert r.converged and "NNLS" not in r.status, r.status
    tau_scale = np.abs(model.tension_stiffness_matrix).sum(axis=1).max() * np.abs(y_hat).max()
    tau = model.tension_stiffness_matrix @ (
        y_hat + r.slack
    )  # recomputed, not the solver's rounded-off zeros
    assert r.slack.min() >= 0
    assert tau.min() >= -1e-9 * tau_scale
    assert np.max(np.abs(r.slack * tau)) <= 1e-9 * tau_scale * np.abs(y_hat).max()
    assert r.tensions == pytest.approx(tau, abs=1e-9 * tau_scale)
    assert r.effective_displacements == pytest.approx(y_hat + r.slack, rel=1e-15)
    assert r.configuration == pytest.approx(
        model.A @ r.effective_displacements, rel=1e-12, abs=1e-15
    )
    assert set(r.slack_tendons) == {model.tendon_names[j] for j in np.flatnonzero(r.slack > 0)}


@given(
    catheters(max_sections=4, max_tendons_per_section=3, routed=True),
    st.floats(1e-2, 1e3),
    st.integers(0, 2**31 - 1),
)
def test_slack_is_dimensionally_consistent(params, scale, seed):
    """The same catheter in other length units: slack scales with length, tensions and strains do
    not."""
    si, scaled = BeamConfigurationModel(params), BeamConfigurationModel(params.scaled(scale))
    y_hat = np.random.default_rng(seed).uniform(-3e-3, 6e-3, si.n_tendons)
    a, b = SlackSolver(si).solve(y_hat), SlackSolver(scaled).solve(y_hat * scale)
    assert a.slack_tendons == b.slack_tendons
    assert b.slack == pytest.approx(
        a.slack * scale, rel=1e-7, abs=1e-9 * np.abs(y_hat).max() * scale
    )
    tau_scale = np.abs(si.tension_stiffness_matrix).sum(axis=1).max() * np.abs(y_hat).max()
    assert b.tensions == pytest.approx(a.tensions, rel=1e-7, abs=1e-9 * tau_scale)


def test_osqp_is_set_up_once(default_model, monkeypatch):
    """One OSQP set-up per catheter; later calls only update vectors and solve."""
    import osqp

    counts = {"setup": 0, "update": 0, "solve": 0}

    class Counting(osqp.OSQP):
        def setup(self, *args, **kwargs):
            counts["setup"] += 1
            return super().setup(*args, **kwargs)

        def update(self, *args, **kwargs):
            counts["update"] += 1
            return super().update(*args, **kwargs)

        def solve(self, *args, **kwargs):
            counts["solve"] += 1
            return super().solve(*args, **kwargs)

    monkeypatch.setattr("catheter_control.model.slack.osqp.OSQP", Counting)
    solver = SlackSolver(default_model, reuse_slack_set=False)
    methods = [solver.solve(case["measured_displacements"]).method for case in REFERENCE]
    assert counts["setup"] == 1
    assert (
        counts["solve"]
        == counts["update"]
        == methods.count("osqp")
        == sum(bool(c["slack_tendons"]) for c in REFERENCE)
    )
    assert set(methods) == {"osqp", "taut"}


def test_method_says_what_found_the_slack(default_model):
    solver = SlackSolver(default_model)
    y = REFERENCE[0]["measured_displacements"]
    assert solver.solve(np.full(4, 1e-3)).method == "taut"
    assert solver.solve(y).method == "osqp"
    assert solver.solve(y).method == "reused"


def test_results_keep_their_inputs(default_model):
    y = np.array(REFERENCE[0]["measured_displacements"])
    result = SlackSolver(default_model).solve(y)
    y[:] = 0.0
    assert result.measured_displacements == pytest.approx(REFERENCE[0]["measured_displacements"])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"eps": float("nan")}, "eps: expected a finite value > 0"),
        ({"eps": -1.0}, "eps: expected a finite value > 0"),
        ({"max_iter": 0}, "max_iter: expected an integer >= 1"),
        ({"check_termination": "x"}, "check_termination: expected an integer >= 1"),
    ],
)
def test_solver_options_are_validated(default_model, kwargs, message):
    with pytest.raises(ValueError, match=message):
        SlackSolver(default_model, **kwargs)


def test_solver_needs_a_model(default_parameters):
    with pytest.raises(ValueError, match="model: expected a BeamConfigurationModel"):
        SlackSolver(default_parameters)
