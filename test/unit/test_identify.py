"""Identification (issue 11 §2–§3): synthetic recovery on the linear model, identifiability, bad inputs (no ROS).

The "true" catheter is the default one with the articulating sections' bending
stiffness changed by +30 % / -30 %, tendon zero offsets of up to 1 mm, a
4 mm tip offset and a tracker frame turned ~90 degrees (z along the undeformed
axis) and shifted; the data are random taut commands (tensions 0.2-3 N) with
0.2 mm Gaussian noise on the tracked point and 1 % outliers of 10 mm.
Tolerances: 1000 samples at 0.2 mm determine the stiffnesses to ~0.5 % and
the offsets to ~0.01-0.05 mm (the fit's own standard errors, checked below),
so 2 % and 0.05 mm are the issue's targets with that margin.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catheter_control.identify import FitOptions, Registration, identify, parse_groups
from catheter_control.identify.data import Samples
from catheter_control.identify.fit import PRESETS, fit_registration, predict_tips
from catheter_control.identify.synthetic import synthetic_samples
from catheter_control.model import Section

pytestmark = pytest.mark.unit

NOISE = 2e-4
TRUE_REGISTRATION = Registration(np.array([0.01, -0.02, 0.3]), np.array([np.pi / 2, 0.1, 0.05]))
OFFSETS = np.array([1e-3, -0.7e-3, 0.5e-3, -1e-3])


@pytest.fixture(scope="module")
def true_catheter(default_parameters):
    sections = list(default_parameters.sections)
    for i, factor in ((1, 1.3), (2, 0.7)):
        s = sections[i]
        sections[i] = Section(s.length, s.axial_stiffness, s.bending_stiffness * factor)
    return dataclasses.replace(default_parameters, sections=sections, tendon_zero_offsets=OFFSETS, tip_offset=0.004)


@pytest.fixture(scope="module")
def recorded(true_catheter):
    return synthetic_samples(true_catheter, TRUE_REGISTRATION, 250, 4, NOISE, np.random.default_rng(1))


@pytest.fixture(scope="module")
def stiffness_fit(default_parameters, recorded):
    return identify(default_parameters, recorded, FitOptions(groups=PRESETS["stiffness"]))


def test_recovers_stiffness_offsets_and_tip_offset_from_the_nominal_start(stiffness_fit, true_catheter):
    fitted = stiffness_fit.parameters
    assert not stiffness_fit.fixed, stiffness_fit.fixed
    for i in (1, 2):
        ratio = fitted.sections[i].bending_stiffness / true_catheter.sections[i].bending_stiffness
        assert abs(ratio - 1) < 0.02, (i, ratio)
    np.testing.assert_allclose(fitted.tendon_zero_offsets, OFFSETS, atol=5e-5)
    assert abs(fitted.tip_offset - 0.004) < 5e-5



def test_fitted_model_predicts_the_true_tips_on_held_out_commands(stiffness_fit, recorded, true_catheter):
    # noise-free: the fitted model and registration against the true ones, on the commands the fit never saw
    y = recorded.displacements[stiffness_fit.per_sample["test"]]
    miss = np.linalg.norm(predict_tips(stiffness_fit.parameters, stiffness_fit.registration, y)
                          - predict_tips(true_catheter, TRUE_REGISTRATION, y), axis=1)
    assert np.median(miss) < 0.25 * NOISE and miss.max() < NOISE, (np.median(miss), miss.max())


def test_standard_errors_are_consistent_with_the_actual_errors(stiffness_fit, true_catheter):
    # every recovered value within 4 of its standard errors of the truth (and the errors are not vacuous)
    truth = {"section_bending_stiffness[1]": true_catheter.sections[1].bending_stiffness,
             "section_bending_stiffness[2]": true_catheter.sections[2].bending_stiffness,
             "tip_offset": 0.004}
    truth.update({f"tendon_zero_offsets[tendon_{j}]": OFFSETS[j] for j in range(4)})
    for name, value in truth.items():
        se = stiffness_fit.standard_errors[name]
        assert 0 < se < 0.01 * abs(value) + 5e-5, (name, se)
        assert abs(stiffness_fit.values[name] - value) < 4 * se + 1e-9, (name, stiffness_fit.values[name], value, se)


def test_held_out_tip_error_is_within_1_5_times_the_noise_floor(stiffness_fit, recorded, true_catheter):
    test = stiffness_fit.per_sample["test"]
    assert stiffness_fit.n_test > 0 and stiffness_fit.test_commands >= 40
    # the noise floor: the true catheter's own error on the same held-out samples (median: the outliers aside)
    floor = np.linalg.norm(predict_tips(true_catheter, TRUE_REGISTRATION, recorded.displacements[test])
                           - recorded.tip[test], axis=1)
    after = stiffness_fit.errors["after"]["test"]
    assert after["median"] <= 1.5 * np.median(floor), (after, np.median(floor))
    assert stiffness_fit.errors["before"]["test"]["median"] > 10 * after["median"]  # the nominal model is far off
    assert abs(stiffness_fit.noise - NOISE) < 0.2 * NOISE  # the MAD of the residuals finds the noise


def test_tendon_stiffness_and_free_length_are_reported_inseparable_and_fixed(default_parameters, true_catheter):
    samples = synthetic_samples(true_catheter, TRUE_REGISTRATION, 150, 2, NOISE, np.random.default_rng(2))
    result = identify(default_parameters, samples,
                      FitOptions(groups=("Kt", "free_lengths", "zero_offsets", "tip_offset", "registration")))
    fixed = {f.name: f for f in result.fixed}
    # L_t / K_t is what the data see: (L_t + free length) / K_t with either one free, never both
    for name in default_parameters.tendon_names:
        pair = {f"tendon_free_lengths[{name}]", f"tendon_stiffness[{name}]"}
        assert len(pair & set(fixed)) == 1, (name, sorted(fixed))
        (which,) = pair & set(fixed)
        other = (pair - {which}).pop()
        assert other in fixed[which].reason and "cannot separate" in fixed[which].reason
        assert fixed[which].value == result.start_values.get(which, fixed[which].value)
    assert not set(fixed) & set(result.values)
    assert result.errors["after"]["test"]["median"] < 2 * NOISE * 1.6


def test_registration_given_is_not_fitted(default_parameters, true_catheter, recorded):
    result = identify(default_parameters, recorded,
                      FitOptions(groups=("Kb", "zero_offsets", "tip_offset", "registration"),
                                 registration=TRUE_REGISTRATION))
    assert not any(name.startswith("registration") for name in result.values)
    np.testing.assert_array_equal(result.registration.position, TRUE_REGISTRATION.position)
    np.testing.assert_allclose(result.parameters.tendon_zero_offsets, OFFSETS, atol=5e-5)


def test_kabsch_registration_is_exact_on_exact_points():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(20, 3))
    found = fit_registration(points, TRUE_REGISTRATION.apply(points))
    np.testing.assert_allclose(found.apply(points), TRUE_REGISTRATION.apply(points), atol=1e-12)


def test_registration_file_round_trip_and_errors(tmp_path):
    import yaml

    path = tmp_path / "reg.yaml"
    path.write_text(yaml.safe_dump(TRUE_REGISTRATION.to_dict()))
    back = Registration.from_file(path)
    np.testing.assert_allclose(back.rotation, TRUE_REGISTRATION.rotation, atol=1e-15)
    np.testing.assert_allclose(back.position, TRUE_REGISTRATION.position)
    path.write_text("registration: {position: [0, 0, 0], quaternion_xyzw: [0, 0, 0, 1]}\n")
    assert np.allclose(Registration.from_file(path).rotation, np.eye(3))
    path.write_text("registration: {rotation_vector: [0, 0, 0]}\n")
    with pytest.raises(ValueError, match="missing position"):
        Registration.from_file(path)
    path.write_text("registration: {position: [0, 0], rotation_vector: [0, 0, 0]}\n")
    with pytest.raises(ValueError, match="registration.position: expected 3 finite values"):
        Registration.from_file(path)


def test_groups_and_presets():
    assert parse_groups("basic") == ("zero_offsets", "tip_offset", "registration")
    assert parse_groups("Kb, tip_offset") == ("Kb", "tip_offset")
    with pytest.raises(ValueError, match="unknown parameter group 'Kx'"):
        parse_groups("Kb,Kx")
    with pytest.raises(ValueError, match="expected a preset"):
        parse_groups(" , ")


def test_too_few_samples_for_the_parameters_is_a_clear_error(default_parameters, true_catheter):
    samples = synthetic_samples(true_catheter, TRUE_REGISTRATION, 6, 1, NOISE, np.random.default_rng(3))
    with pytest.raises(ValueError, match=r"too few samples for the chosen parameters: 5 training samples \(15 "
                                         r"residuals\) for 29 parameters"):
        identify(default_parameters, samples, FitOptions(groups=PRESETS["full"]))


def test_samples_of_another_catheter_are_refused(default_parameters):
    samples = Samples(np.zeros((10, 3)), np.zeros((10, 3)), None, None, np.arange(10), np.arange(10.0))
    with pytest.raises(ValueError, match="3 tendon displacements per sample, the catheter has 4 tendons"):
        identify(default_parameters, samples)


def test_identifies_the_suites_excitation_bag(default_parameters):
    """The simulated plant of test/data/identify_bag: K_b x1.2 on both articulating sections, encoder zero errors
    [0.5, -0.5, 0.3, 0] mm, recorded through the real suite (camera noise, latency) -- the issue's §3 recovery."""
    import json
    from pathlib import Path

    from catheter_control.identify import read_bag

    root = Path(__file__).resolve().parents[1] / "data"
    truth = json.loads((root / "identify_bag.json").read_text())
    samples = read_bag(root / "identify_bag", default_parameters.tendon_names)
    result = identify(default_parameters, samples, FitOptions(groups=PRESETS["stiffness"]))
    true_kb = truth["true_catheter"]["section_bending_stiffness"]
    for i in (1, 2):
        assert abs(result.parameters.sections[i].bending_stiffness / true_kb[i] - 1) < 0.02
    np.testing.assert_allclose(result.parameters.tendon_zero_offsets, truth["tendon_zero_offsets"], atol=5e-5)
    assert result.errors["after"]["test"]["median"] < 0.5 * result.errors["before"]["test"]["median"]
