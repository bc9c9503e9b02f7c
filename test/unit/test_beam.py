"""Beam configuration model (eqs. 1–6, 10): structure, mechanics, the paper's Fig. 8, random
catheters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from catheter_control.model import BeamConfigurationModel, bend_plane_angles

from conftest import DATA, catheters, compliance_from_parameters


def test_coupling_matrix_is_upper_block_triangular(default_model):
    D = default_model.D
    assert D.shape == (9, 4)
    # Section-1 tendons (0, 1) load sections 0 and 1 only; section-2 tendons load all three (eq.
    # 10).
    assert np.all(D[6:9, 0:2] == 0)
    assert D[0:3, 2] == pytest.approx(D[6:9, 2])
    # [d_z, -d_x, 1] of tendon 3 at [-0.15, 1.99] mm
    assert D[6:9, 3] == pytest.approx([1.99e-3, 0.15e-3, 1.0])


def test_compliance_matrix_is_eq4(default_model):
    m = default_model
    expected = m.D.T @ m.L_0 @ np.linalg.inv(m.K_m) @ m.D + m.L_t @ np.linalg.inv(m.K_t)
    assert m.C_m == pytest.approx(expected, rel=1e-12)
    assert m.A == pytest.approx(np.linalg.inv(m.K_m) @ m.D @ np.linalg.inv(m.C_m), rel=1e-10)


def test_compliance_matrix_matches_table_one_in_millimetres(default_model):
    """Independent build from Table I in the paper's units (mm, N, N mm^2): C in mm/N = 1000 x C in
    m/N."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("reference", DATA / "make_slack_reference.py")
    reference = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reference)
    _, _, C_mm = reference.matrices()
    assert default_model.C_m * 1e3 == pytest.approx(C_mm, rel=1e-12)


def test_forward_kinematics_is_constitutive_and_conservation(default_model):
    m = default_model
    y = np.array([1e-3, 2e-3, 0.5e-3, 3e-3])
    tau = m.tensions(y)
    q = m.forward_kinematics(y)
    # eq. 2: K_m q = D tau
    assert m.K_m @ q == pytest.approx(m.internal_loads(tau), rel=1e-10)
    # eq. 3: y = D^T L_0 q + L_t K_t^-1 tau
    assert m.D.T @ m.L_0 @ q + np.diag(m.L_t) / np.diag(m.K_t) * tau == pytest.approx(y, rel=1e-10)
    assert m.displacements(tau) == pytest.approx(y, rel=1e-12)
    assert m.configuration_from_tensions(tau) == pytest.approx(q, rel=1e-10)


def test_single_tendon_bends_towards_its_own_side():
    # docs/architecture.md §2: a tendon pulls its section towards its own side.
    from catheter_control.model import CatheterParameters, Section, Tendon

    for loc, sign in (
        ((0.0, 1e-3), (0, 1)),
        ((1e-3, 0.0), (1, 0)),
        ((-1e-3, 0.0), (-1, 0)),
        ((0.0, -1e-3), (0, -1)),
    ):
        p = CatheterParameters(
            [Section(0.05, 500.0, 5e-4)], [Tendon("t", 0, np.array(loc), 4000.0)]
        )
        model = BeamConfigurationModel(p)
        kx, kz, eps = model.configuration_from_tensions([1.0])
        # the section deflects towards (-kappa_z, +kappa_x) in (x, z)
        direction = np.array([-kz, kx])
        assert np.sign(direction).tolist() == list(sign)
        assert eps > 0  # tension compresses (positive strain = compression)
        assert math.degrees(model.bend_planes([kx, kz, eps])[0]) == pytest.approx(
            math.degrees(math.atan2(loc[1], loc[0])) % 360
        )


def test_bend_plane_is_moment_angle_plus_90(default_model):
    tau = np.array([0.2, 3.0, 1.0, 2.5])
    q = default_model.configuration_from_tensions(tau)
    beta = default_model.bend_planes(q)
    moment = default_model.moment_angles(tau)
    assert np.mod(beta - moment, 2 * np.pi) == pytest.approx([np.pi / 2] * 3, abs=1e-12)


def test_paper_moment_angle_ranges(default_model):
    """§IV-B: proximal tendons span moment angles 180°–270°, distal 0°–90°."""
    proximal = (
        np.degrees(default_model.moment_angles([1.0, 0.0, 0.0, 0.0])[1]),
        np.degrees(default_model.moment_angles([0.0, 1.0, 0.0, 0.0])[1]),
    )
    distal = (
        np.degrees(default_model.moment_angles([0.0, 0.0, 1.0, 0.0])[2]),
        np.degrees(default_model.moment_angles([0.0, 0.0, 0.0, 1.0])[2]),
    )
    assert all(180 <= a <= 270 for a in proximal)
    assert all(0 <= a <= 90 for a in distal)


def test_straight_section_has_no_bend_plane():
    assert np.isnan(bend_plane_angles(0.0, 0.0))
    assert bend_plane_angles(1.0, 0.0) == pytest.approx(np.pi / 2)


@pytest.mark.parametrize(
    "call, arg, message",
    [
        (
            "forward_kinematics",
            [0.0, 0.0, 0.0],
            r"displacements: expected a vector of 4 values \[m\], got shape \(3,\)",
        ),
        ("forward_kinematics", [0.0, np.nan, 0.0, 0.0], r"displacements: expected finite values"),
        ("tensions", [[0.0] * 4], r"shape \(1, 4\)"),
        ("displacements", ["a", 0, 0, 0], r"tensions: expected 4 numbers"),
        ("bend_planes", [0.0] * 8, r"configuration: expected a vector of 9 values"),
        ("moment_angles", [np.inf] * 4, r"tensions: expected finite values"),
    ],
)
def test_bad_input_is_a_clear_value_error(default_model, call, arg, message):
    with pytest.raises(ValueError, match=message):
        getattr(default_model, call)(arg)


def test_model_rejects_non_parameters():
    with pytest.raises(ValueError, match="expected CatheterParameters"):
        BeamConfigurationModel({"section_lengths": [1.0]})


@pytest.mark.parametrize(
    "args, message",
    [
        ((np.nan, 0.0), "expected finite curvatures"),
        (([1.0, 2.0], [1.0]), "expected the same shape"),
        (("a", 1.0), "kappa_x: expected curvatures"),
        ((1j, 0.0), "real numbers"),
    ],
)
def test_bend_plane_angles_bad_input(args, message):
    with pytest.raises(ValueError, match=message):
        bend_plane_angles(*args)


@pytest.mark.parametrize(
    "value", [[1j, 0, 0, 0], [True, False, False, False], np.array(["1", "2", "3", "4"])]
)
def test_complex_bool_or_text_are_not_numbers(default_model, value):
    with pytest.raises(ValueError, match="displacements: expected 4 numbers"):
        default_model.forward_kinematics(value)


# ------------------------------------------------------------ random catheters
@given(catheters(routed=True, inextensible=2))
def test_compliance_matrix_is_symmetric_positive_definite(params):
    """C_m written out term by term is symmetric positive definite, and the library's C_m equals
    it."""
    try:
        C = BeamConfigurationModel(params).C_m
    except ValueError as exc:  # only a singular design may be refused
        assert "singular" in str(exc)
        return
    reference = compliance_from_parameters(params)
    assert np.array_equal(reference, reference.T) or np.allclose(
        reference, reference.T, rtol=1e-14, atol=0
    )
    assert np.linalg.eigvalsh(reference).min() > 0
    assert C == pytest.approx(reference, rel=1e-9, abs=1e-12 * np.abs(reference).max())


@given(catheters(max_sections=4, max_tendons_per_section=3, finite_tendons=False))
def test_inextensible_catheters_are_spd_or_rejected(params):
    try:
        C = BeamConfigurationModel(params).C_m
    except ValueError as exc:
        assert "singular" in str(exc)
    else:
        assert np.linalg.eigvalsh(C).min() > 0


@given(catheters(routed=True), st.floats(1e-2, 1e3), st.integers(0, 2**31 - 1))
def test_dimensional_consistency(params, scale, seed):
    """The same catheter in other length units: tensions equal, curvature scales 1/c, strain
    unchanged."""
    rng = np.random.default_rng(seed)
    si, scaled = BeamConfigurationModel(params), BeamConfigurationModel(params.scaled(scale))
    y = rng.uniform(-2e-3, 5e-3, si.n_tendons)
    q_si, q_c = (
        si.forward_kinematics(y).reshape(-1, 3),
        scaled.forward_kinematics(y * scale).reshape(-1, 3),
    )
    assert scaled.tensions(y * scale) == pytest.approx(
        si.tensions(y), rel=1e-8, abs=1e-12 * np.abs(si.tensions(y)).max()
    )
    atol = 1e-9 * np.abs(q_si).max()
    assert q_c[:, :2] * scale == pytest.approx(q_si[:, :2], rel=1e-7, abs=atol)
    assert q_c[:, 2] == pytest.approx(q_si[:, 2], rel=1e-7, abs=atol)


# ----------------------------------------- free tendon lengths and encoder zero offsets (issue 11
# §1)
def _with(params, **optional):
    from catheter_control.model import CatheterParameters

    return CatheterParameters(params.sections, params.tendons, params.outer_radius, **optional)


def test_free_lengths_add_to_L_t_and_stretch_the_tendons(default_parameters, default_model):
    free = np.array([0.3, 0.2, 0.0, 0.45])
    model = BeamConfigurationModel(_with(default_parameters, tendon_free_lengths=free))
    assert np.diag(model.L_t) == pytest.approx(np.diag(default_model.L_t) + free, rel=1e-15)
    # eq. 4: only the tendon term changes, by l_free / K_t on the diagonal
    assert model.C_m - default_model.C_m == pytest.approx(
        np.diag(free / 4450.0), rel=1e-9, abs=1e-18
    )
    # a longer tendon stretches more, so the same pull bends less
    y = np.array([2e-3, 0.0, 0.0, 0.0])
    assert abs(model.forward_kinematics(y)[3]) < abs(default_model.forward_kinematics(y)[3])


def test_free_length_of_an_inextensible_tendon_changes_nothing(default_parameters):
    from catheter_control.model import CatheterParameters, Tendon

    rigid = CatheterParameters(
        default_parameters.sections,
        [Tendon(t.name, t.section, t.location, math.inf) for t in default_parameters.tendons],
    )
    base = BeamConfigurationModel(rigid)
    longer = BeamConfigurationModel(_with(rigid, tendon_free_lengths=[1.0, 1.0, 1.0, 1.0]))
    assert np.array_equal(longer.C_m, base.C_m)  # L_t K_t^-1 with K_t = inf is 0 whatever L_t is


def test_zero_offsets_convert_between_encoder_and_model(default_parameters, default_model):
    offsets = np.array([1.5e-3, -0.7e-3, 0.0, 2.25e-3])
    model = BeamConfigurationModel(_with(default_parameters, tendon_zero_offsets=offsets))
    y_enc = np.array([3e-3, 1e-3, -2e-3, 0.5e-3])
    assert np.array_equal(model.model_displacements(y_enc), y_enc - offsets)
    assert np.array_equal(
        model.encoder_displacements(y_enc - offsets), (y_enc - offsets) + offsets
    )
    batch = np.vstack([y_enc, 2 * y_enc])
    assert np.array_equal(model.model_displacements(batch), batch - offsets)
    assert model.model_displacements([0.0, 0.0, 0.0, 0.0]).tolist() == (-offsets).tolist()
    # the default (zero offsets): readings are the model's displacements, unchanged, in a new array
    same = default_model.model_displacements(y_enc)
    assert np.array_equal(same, y_enc) and same is not y_enc
    assert np.array_equal(default_model.encoder_displacements(y_enc), y_enc)
    lower, upper = model.model_displacement_limits(-0.005, math.inf)
    assert np.array_equal(lower, -0.005 - offsets) and np.all(upper == math.inf)
    with pytest.raises(ValueError, match=r"encoder_displacements: expected a vector of 4 values"):
        model.model_displacements(np.zeros(3))
    with pytest.raises(ValueError, match=r"readings: expected shape \(4,\) or \(N, 4\)"):
        model.model_displacements([[0.0, 0.0, 0.0]], "readings")
    with pytest.raises(ValueError, match=r"expected finite displacements.*nan at index \[1, 2\]"):
        model.model_displacements([[0.0] * 4, [0.0, 0.0, math.nan, 0.0]])
