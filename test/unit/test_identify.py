"""Identification (issue 11 §2–§3): synthetic recovery on the linear model, identifiability, bad
inputs (no ROS).

The "true" catheter is the default one with the articulating sections' bending
stiffness changed by +30 % / -30 %, tendon zero offsets of up to 1 mm, a
4 mm tip offset and a tracker frame turned ~90 degrees (z along the undeformed
axis) and shifted; the data are random taut commands (tensions 0.2-3 N) with
0.2 mm Gaussian noise on the tracked point and 1 % outliers of 10 mm.
Tolerances come from the fit's own standard errors, never from the values one
machine happened to give (issue 16 §0): a recovered value is within
:data:`SIGMAS` standard errors of the truth, and the issue's targets (2 % on
the stiffnesses) as "the data determine it to half of that" (one standard
error). 1000 samples at 0.2 mm determine the stiffnesses to ~0.4-0.8 % and
the offsets to ~0.02-0.05 mm (one standard error).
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
#: A normal estimate is farther than this many standard errors from the truth with probability
#: 6e-5.
SIGMAS = 4.0


@pytest.fixture(scope="module")
def true_catheter(default_parameters):
    sections = list(default_parameters.sections)
    for i, factor in ((1, 1.3), (2, 0.7)):
        s = sections[i]
        sections[i] = Section(s.length, s.axial_stiffness, s.bending_stiffness * factor)
    return dataclasses.replace(
        default_parameters, sections=sections, tendon_zero_offsets=OFFSETS, tip_offset=0.004
    )


@pytest.fixture(scope="module")
def recorded(true_catheter):
    return synthetic_samples(
        true_catheter, TRUE_REGISTRATION, 250, 4, NOISE, np.random.default_rng(1)
    )


@pytest.fixture(scope="module")
def stiffness_fit(default_parameters, recorded):
    return identify(default_parameters, recorded, FitOptions(groups=PRESETS["stiffness"]))


def _within_standard_errors(result, truth: dict) -> None:
    """Every ``truth`` entry fitted (not fixed) and recovered within SIGMAS of its standard
    errors."""
    for name, value in truth.items():
        se = result.standard_errors[name]
        assert abs(result.values[name] - value) < SIGMAS * se, (
            name,
            result.values[name],
            value,
            se,
        )


def test_recovers_stiffness_offsets_and_tip_offset_from_the_nominal_start(
    stiffness_fit, true_catheter
):
    assert not stiffness_fit.fixed, stiffness_fit.fixed
    truth = {
        f"section_bending_stiffness[{i}]": true_catheter.sections[i].bending_stiffness
        for i in (1, 2)
    }
    _within_standard_errors(
        stiffness_fit,
        truth
        | {f"tendon_zero_offsets[tendon_{j}]": OFFSETS[j] for j in range(4)}
        | {"tip_offset": 0.004},
    )
    for (
        name,
        value,
    ) in (
        truth.items()
    ):  # this excitation determines K_b to 1 % (one standard error; 0.4-0.8 % here)
        assert stiffness_fit.standard_errors[name] < 0.01 * value, name


def test_fitted_model_predicts_the_true_tips_on_held_out_commands(
    stiffness_fit, recorded, true_catheter
):
    # noise-free: the fitted model and registration against the true ones, on the commands the fit
    # never saw. Least squares of p parameters from N samples predicts a sample to ~ NOISE sqrt(p /
    # N) rms (0.13 NOISE here)
    y = recorded.displacements[stiffness_fit.per_sample["test"]]
    miss = np.linalg.norm(
        predict_tips(stiffness_fit.parameters, stiffness_fit.registration, y)
        - predict_tips(true_catheter, TRUE_REGISTRATION, y),
        axis=1,
    )
    expected = NOISE * np.sqrt(
        (len(stiffness_fit.values) + len(stiffness_fit.fixed)) / stiffness_fit.n_train
    )
    assert np.median(miss) < 2 * expected and miss.max() < 8 * expected, (
        np.median(miss),
        miss.max(),
        expected,
    )


def test_standard_errors_are_consistent_with_the_actual_errors(stiffness_fit, true_catheter):
    # every recovered value within 4 of its standard errors of the truth (and the errors are not
    # vacuous)
    truth = {
        "section_bending_stiffness[1]": true_catheter.sections[1].bending_stiffness,
        "section_bending_stiffness[2]": true_catheter.sections[2].bending_stiffness,
        "tip_offset": 0.004,
    }
    truth.update({f"tendon_zero_offsets[tendon_{j}]": OFFSETS[j] for j in range(4)})
    for name, value in truth.items():
        se = stiffness_fit.standard_errors[name]
        assert 0 < se < 0.01 * abs(value) + 5e-5, (name, se)
        assert abs(stiffness_fit.values[name] - value) < SIGMAS * se, (
            name,
            stiffness_fit.values[name],
            value,
            se,
        )


def test_held_out_tip_error_is_within_1_5_times_the_noise_floor(
    stiffness_fit, recorded, true_catheter
):
    test = stiffness_fit.per_sample["test"]
    assert stiffness_fit.n_test > 0 and stiffness_fit.test_commands >= 40
    # the noise floor: the true catheter's own error on the same held-out samples (median: the
    # outliers aside)
    floor = np.linalg.norm(
        predict_tips(true_catheter, TRUE_REGISTRATION, recorded.displacements[test])
        - recorded.tip[test],
        axis=1,
    )
    after = stiffness_fit.errors["after"]["test"]
    assert after["median"] <= 1.5 * np.median(floor), (after, np.median(floor))
    assert (
        stiffness_fit.errors["before"]["test"]["median"] > 10 * after["median"]
    )  # the nominal model is far off
    assert (
        abs(stiffness_fit.noise - NOISE) < 0.2 * NOISE
    )  # the MAD of the residuals finds the noise


def test_tendon_stiffness_and_free_length_are_reported_inseparable_and_fixed(
    default_parameters, true_catheter
):
    samples = synthetic_samples(
        true_catheter, TRUE_REGISTRATION, 150, 2, NOISE, np.random.default_rng(2)
    )
    result = identify(
        default_parameters,
        samples,
        FitOptions(groups=("Kt", "free_lengths", "zero_offsets", "tip_offset", "registration")),
    )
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
    result = identify(
        default_parameters,
        recorded,
        FitOptions(
            groups=("Kb", "zero_offsets", "tip_offset", "registration"),
            registration=TRUE_REGISTRATION,
        ),
    )
    assert not any(name.startswith("registration") for name in result.values)
    np.testing.assert_array_equal(result.registration.position, TRUE_REGISTRATION.position)
    _within_standard_errors(
        result, {f"tendon_zero_offsets[tendon_{j}]": OFFSETS[j] for j in range(4)}
    )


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
    samples = synthetic_samples(
        true_catheter, TRUE_REGISTRATION, 6, 1, NOISE, np.random.default_rng(3)
    )
    with pytest.raises(
        ValueError,
        match=r"too few samples for the chosen parameters: 5 training samples \(15 "
        r"residuals\) for 29 parameters",
    ):
        identify(default_parameters, samples, FitOptions(groups=PRESETS["full"]))


def test_samples_of_another_catheter_are_refused(default_parameters):
    samples = Samples(
        np.zeros((10, 3)), np.zeros((10, 3)), None, None, np.arange(10), np.arange(10.0)
    )
    with pytest.raises(
        ValueError, match="3 tendon displacements per sample, the catheter has 4 tendons"
    ):
        identify(default_parameters, samples)


def test_identifies_the_suites_excitation_bag(default_parameters):
    """The simulated plant of test/data/identify_bag: K_b x1.2 on both articulating sections,
    encoder zero errors
    [0.5, -0.5, 0.3, 0] mm, recorded through the real suite (camera noise, latency) -- the issue's
    §3 recovery."""
    import json
    from pathlib import Path

    from catheter_control.identify import read_bag

    root = Path(__file__).resolve().parents[1] / "data"
    truth = json.loads((root / "identify_bag.json").read_text())
    samples = read_bag(root / "identify_bag", default_parameters.tendon_names)
    result = identify(default_parameters, samples, FitOptions(groups=PRESETS["stiffness"]))
    true_kb = truth["true_catheter"]["section_bending_stiffness"]
    # the targets (2 %, 0.05 mm): here 15-25 standard errors wide (the fit's ~0.07 % and ~2
    # um), not a statistical bound -- the suite's camera and latency are model error a standard
    # error does not cover
    for i in (1, 2):
        assert abs(result.parameters.sections[i].bending_stiffness / true_kb[i] - 1) < 0.02
        assert result.standard_errors[f"section_bending_stiffness[{i}]"] < 0.02 / 10 * true_kb[i]
    np.testing.assert_allclose(
        result.parameters.tendon_zero_offsets, truth["tendon_zero_offsets"], atol=5e-5
    )
    assert (
        max(
            result.standard_errors[f"tendon_zero_offsets[{n}]"]
            for n in default_parameters.tendon_names
        )
        < 5e-6
    )
    assert (
        result.errors["after"]["test"]["median"] < 0.5 * result.errors["before"]["test"]["median"]
    )


# ------------------------------------------------------------------------------------- issue 16 §4
def test_samples_in_another_order_give_the_same_fit(default_parameters, true_catheter):
    samples = synthetic_samples(
        true_catheter, TRUE_REGISTRATION, 60, 4, NOISE, np.random.default_rng(5)
    )
    order = np.random.default_rng(6).permutation(len(samples))
    options = FitOptions(groups=("zero_offsets", "tip_offset", "registration"))
    a = identify(default_parameters, samples, options)
    shuffled = samples.subset(
        order
    )  # and its commands numbered otherwise: the split must follow their content
    shuffled = Samples(
        shuffled.displacements,
        shuffled.tip,
        None,
        None,
        shuffled.command.max() - shuffled.command,
        shuffled.time,
    )
    b = identify(default_parameters, shuffled, options)
    assert np.array_equal(
        np.sort(a.per_sample["test"].nonzero()[0]), np.sort(order[b.per_sample["test"]])
    )
    # The same residuals in another order: the two fits differ only by rounding and by where
    # least_squares stops. It stops when the cost falls by less than ftol = 1e-8 of itself; the
    # cost is ~ m sigma^2 / 2 over m residuals and rises by (delta / se)^2 sigma^2 / 2 a step delta
    # from the minimum, so each stops within sqrt(ftol m) standard errors of it, and the two within
    # twice that.
    m = 3 * a.n_train
    for name, value in a.values.items():
        assert abs(value - b.values[name]) <= 2 * np.sqrt(1e-8 * m) * a.standard_errors[name], name


def test_a_log_the_catheter_cannot_have_produced_is_refused_naming_the_unit(
    default_parameters, true_catheter
):
    from catheter_control.identify.fit import check_plausible

    good = synthetic_samples(
        true_catheter, TRUE_REGISTRATION, 20, 1, NOISE, np.random.default_rng(4)
    )
    check_plausible(default_parameters, good)
    for scale, message in (
        (1e3, r"sample 0, tendon tendon_\d: encoder reading .* beyond what the catheter can mean"),
        (
            1e-3,
            "the tracked points lie within .* mm of their median, less than 1% of the "
            "articulated length",
        ),
    ):
        wrong = Samples(
            good.displacements * scale, good.tip * scale, None, None, good.command, good.time
        )
        with pytest.raises(ValueError, match=message + ".*--units"):
            check_plausible(default_parameters, wrong)
    tip = good.tip.copy()
    tip[7] += 10.0  # 10 m: a mm value in a metre log
    with pytest.raises(
        ValueError,
        match="sample 7, tip_x,tip_y,tip_z: the tracked point is .* farther than the "
        "catheter reaches",
    ):
        check_plausible(
            default_parameters,
            Samples(good.displacements, tip, None, None, good.command, good.time),
        )


def test_a_registration_the_data_do_not_determine_is_a_clear_error(default_parameters):
    from catheter_control.identify.fit import ParameterMap, _select_fixed

    mapping = ParameterMap(default_parameters, TRUE_REGISTRATION, ("tip_offset", "registration"))
    J = np.random.default_rng(0).normal(size=(60, len(mapping)))
    J[:, -1] = J[
        :, -2
    ]  # two rotations the data cannot tell apart: only the registration is unseen
    with pytest.raises(
        ValueError,
        match="the registration is not determined at the parameters the fit reached .* "
        "registration.rotation",
    ):
        _select_fixed(mapping, list(range(len(mapping))), J, np.full(60, 1e-4), 1e-3, mapping.x0)


def test_fitted_parameters_on_a_bound_or_not_determined_are_warned_of(default_parameters):
    from catheter_control.identify.fit import ParameterMap, fit_warnings

    mapping = ParameterMap(
        default_parameters, TRUE_REGISTRATION, ("Kb", "zero_offsets", "registration")
    )
    names = mapping.names
    x = mapping.x0.copy()
    kb = names.index("section_bending_stiffness[1]")
    x[kb] = mapping.upper[kb]
    values = {n: e.value(float(v)) for n, e, v in zip(names, mapping.entries, x)}
    errors = {n: 0.0 for n in names}
    offset, rotation = "tendon_zero_offsets[tendon_2]", "registration.rotation.y"
    values[offset], errors[offset] = 1e-5, 3e-5
    values[rotation], errors[rotation] = (
        0.0,
        1e-3,
    )  # an increment on the start rotation: its SE is no warning
    warnings = fit_warnings(mapping, range(len(mapping)), x, {kb: 1}, values, errors)
    assert len(warnings) == 2, warnings
    assert (
        warnings[0].startswith("section_bending_stiffness[1] = ")
        and "on its upper bound" in warnings[0]
    )
    assert warnings[1].startswith(
        f"{offset} = 1e-05 m has a standard error (3e-05 m) larger than itself"
    )


def test_the_fit_reports_its_progress(default_parameters, true_catheter):
    samples = synthetic_samples(
        true_catheter, TRUE_REGISTRATION, 30, 2, NOISE, np.random.default_rng(8)
    )
    lines = []
    identify(
        default_parameters,
        samples,
        FitOptions(groups=("zero_offsets", "registration"), progress=lines.append),
    )
    assert len(lines) >= 3 and all(
        line.startswith("fit pass ") and "evaluations" in line for line in lines
    )
