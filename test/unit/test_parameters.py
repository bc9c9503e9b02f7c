"""Catheter parameters: the default file, the ROS form, and validation messages."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    Section,
    Tendon,
    default_parameters,
    load_parameters,
)

from conftest import DEFAULT_YAML


def test_default_file_is_table_one_in_si(default_parameters):
    p = default_parameters
    assert [s.length for s in p.sections] == pytest.approx([0.700, 0.064, 0.061])
    assert [s.axial_stiffness for s in p.sections] == pytest.approx([8890.0, 530.0, 530.0])
    # Table I "K_b (N/mm^2)" is EI in N mm^2: 1e7 N mm^2 = 10 N m^2, 530 N mm^2 = 5.3e-4 N m^2.
    assert [s.bending_stiffness for s in p.sections] == pytest.approx([10.0, 5.3e-4, 5.3e-4])
    assert [t.section for t in p.tendons] == [1, 1, 2, 2]
    expected_mm = [[1.98, -0.21], [0.01, -2.00], [-1.94, 0.48], [-0.15, 1.99]]
    for tendon, loc in zip(p.tendons, expected_mm):
        assert tendon.location == pytest.approx(
            np.tile(np.array(loc) * 1e-3, (tendon.section + 1, 1))
        )
        assert tendon.stiffness == 4450.0
    assert p.outer_radius == pytest.approx(2e-3)


def test_default_tendon_lengths_are_table_one(default_model):
    # Table I l_t: 764 mm for the section-1 tendons, 825 mm for the section-2 tendons.
    assert np.diag(default_model.L_t) == pytest.approx([0.764, 0.764, 0.825, 0.825])


def test_default_parameters_found_without_arguments():
    assert default_parameters().tendon_names == ("tendon_0", "tendon_1", "tendon_2", "tendon_3")


def test_ros_form_round_trips(default_parameters):
    again = CatheterParameters.from_ros_parameters(default_parameters.to_ros_parameters())
    assert again.to_ros_parameters() == default_parameters.to_ros_parameters()


def test_ros_form_accepts_prefixed_names(default_parameters):
    prefixed = {f"catheter.{k}": v for k, v in default_parameters.to_ros_parameters().items()}
    assert (
        CatheterParameters.from_ros_parameters(prefixed).tendon_names
        == default_parameters.tendon_names
    )


def test_per_section_tendon_locations(tmp_path):
    values = _valid()
    # tendon_0, tendon_1 end on section 1 (2 locations each), tendon_2, tendon_3 on 2 (3 each)
    values["tendon_locations_x"] = [
        1e-3,
        1.1e-3,
        0.0,
        0.0,
        -1e-3,
        -1e-3,
        -1.2e-3,
        0.0,
        0.1e-3,
        0.2e-3,
    ]
    values["tendon_locations_z"] = [0.0, 0.0, -1e-3, -1e-3, 0.0, 0.0, 0.1e-3, 1e-3, 1e-3, 1e-3]
    p = CatheterParameters.from_ros_parameters(values)
    assert p.tendons[0].location.tolist() == [[1e-3, 0.0], [1.1e-3, 0.0]]
    assert p.tendons[2].location.shape == (3, 2)
    assert not p.tendons[2].routed_straight
    model = BeamConfigurationModel(p)
    # D uses each section's own location: column 2, section 2 block = [d_z, -d_x, 1] there.
    assert model.D[6:9, 2] == pytest.approx([0.1e-3, 1.2e-3, 1.0])
    assert model.D[0:3, 2] == pytest.approx([0.0, 1e-3, 1.0])
    round_trip = CatheterParameters.from_ros_parameters(p.to_ros_parameters())
    assert round_trip.to_ros_parameters() == p.to_ros_parameters()


def test_infinite_tendon_stiffness_means_inextensible(tmp_path):
    values = _valid()
    values["tendon_stiffness"] = [math.inf] * 4
    model = BeamConfigurationModel(CatheterParameters.from_ros_parameters(values))
    assert np.all(np.isinf(np.diag(model.K_t)))
    # No tendon stretch term in C_m (eq. 4): C_m = D^T L_0 K_m^-1 D.
    expected = model.D.T @ model.L_0 @ np.linalg.inv(model.K_m) @ model.D
    assert model.C_m == pytest.approx(expected, rel=1e-12)


def test_yaml_infinity_loads(tmp_path):
    doc = yaml.safe_load(DEFAULT_YAML.read_text())
    text = DEFAULT_YAML.read_text().replace(
        "tendon_stiffness: [4450.0, 4450.0, 4450.0, 4450.0]",
        "tendon_stiffness: [.inf, 4450.0, .inf, 4450.0]",
    )
    assert doc  # the file parses
    path = tmp_path / "c.yaml"
    path.write_text(text)
    p = load_parameters(path)
    assert [t.stiffness for t in p.tendons] == [math.inf, 4450.0, math.inf, 4450.0]


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda v: v.update(section_lengths=[0.7, -0.064, 0.061]),
            r"catheter.section_lengths\[1\].*> 0.*-0.064",
        ),
        (
            lambda v: v.update(section_axial_stiffness=[8890.0, 0.0, 530.0]),
            r"section_axial_stiffness\[1\].*> 0",
        ),
        (
            lambda v: v.update(section_bending_stiffness=[10.0, 5.3e-4, math.nan]),
            r"section_bending_stiffness\[2\].*nan",
        ),
        (
            lambda v: v.update(section_bending_stiffness=[10.0, 5.3e-4]),
            r"section_bending_stiffness: expected 3 values",
        ),
        (lambda v: v.update(tendon_sections=[1, 1, 2]), r"tendon_sections: expected 4 values"),
        (
            lambda v: v.update(tendon_sections=[1, 1, 2, 3]),
            r"tendon_sections\[3\].*section 3.*sections 0..2",
        ),
        (lambda v: v.update(tendon_sections=[1, 2, 1, 2]), r"tendon_sections\[2\].*grouped"),
        (lambda v: v.update(tendon_names=["a", "b", "a", "c"]), r"duplicate name 'a'"),
        (
            lambda v: v.update(tendon_stiffness=[4450.0, -1.0, 4450.0, 4450.0]),
            r"tendon_stiffness\[1\].*K_t > 0",
        ),
        (
            lambda v: v.update(tendon_stiffness=[4450.0, math.nan, 4450.0, 4450.0]),
            r"tendon_stiffness\[1\]",
        ),
        (
            lambda v: v.update(tendon_locations_x=[0.0, 0.0, math.inf, 0.0]),
            r"tendon_locations_x\[2\].*finite",
        ),
        (
            lambda v: v.update(tendon_locations_x=[0.0, 0.0, 0.0]),
            r"tendon_locations_z: expected as many",
        ),
        (
            lambda v: v.update(tendon_locations_x=[0.0] * 5, tendon_locations_z=[0.0] * 5),
            r"expected 4 values.*or 10",
        ),
        (
            lambda v: v.update(section_axial_stiffness=[8890, 530.0, 530.0]),
            r"section_axial_stiffness\[0\].*8890.0",
        ),
        (lambda v: v.update(tendon_names="tendon_0"), r"tendon_names: expected a list"),
        (lambda v: v.update(outer_radius=-1.0), r"outer_radius.*> 0"),
        (lambda v: v.pop("tendon_stiffness"), r"catheter.tendon_stiffness: missing"),
        (lambda v: v.update(tendon_stifness=[1.0]), r"tendon_stifness: unknown parameter"),
        (
            lambda v: v.update(
                section_lengths=[],
                section_axial_stiffness=[],
                section_bending_stiffness=[],
                tendon_sections=[0, 0, 0, 0],
            ),
            r"section_lengths: expected at least one section",
        ),
        (
            lambda v: v.update(tendon_zero_offsets=[0.0, 0.0, 0.0]),
            r"tendon_zero_offsets: expected 4 values",
        ),
        (
            lambda v: v.update(tendon_zero_offsets=[0.0, math.nan, 0.0, 0.0]),
            r"tendon_zero_offsets\[1\].*finite",
        ),
        (
            lambda v: v.update(tendon_zero_offsets=[0.0, 0.0, math.inf, 0.0]),
            r"tendon_zero_offsets\[2\].*finite",
        ),
        (
            lambda v: v.update(tendon_zero_offsets=[0, 0.0, 0.0, 0.0]),
            r"tendon_zero_offsets\[0\].*0.0",
        ),
        (
            lambda v: v.update(tendon_free_lengths=[0.0, -1e-3, 0.0, 0.0]),
            r"tendon_free_lengths\[1\].*>= 0",
        ),
        (
            lambda v: v.update(tendon_free_lengths=[0.1] * 5),
            r"tendon_free_lengths: expected 4 values",
        ),
        (
            lambda v: v.update(tendon_free_lengths=[0.0, 0.0, 0.0, math.inf]),
            r"tendon_free_lengths\[3\].*finite",
        ),
        (lambda v: v.update(tip_offset=-1e-3), r"tip_offset: expected a finite distance >= 0"),
        (lambda v: v.update(tip_offset=math.inf), r"tip_offset: expected a finite distance >= 0"),
        (lambda v: v.update(tip_offset=0), r"tip_offset: expected a double"),
        (lambda v: v.update(tip_offset=[0.0]), r"tip_offset: expected a double"),
    ],
)
def test_invalid_ros_parameters_name_the_field(change, message):
    values = _valid()
    change(values)
    with pytest.raises(ValueError, match=message):
        CatheterParameters.from_ros_parameters(values)


def test_singular_design_is_rejected_at_load(tmp_path):
    text = DEFAULT_YAML.read_text()
    text = text.replace(
        "tendon_stiffness: [4450.0, 4450.0, 4450.0, 4450.0]",
        "tendon_stiffness: [.inf, .inf, .inf, .inf]",
    )
    text = text.replace(
        "tendon_locations_x: [1.98e-3, 0.01e-3, -1.94e-3, -0.15e-3]",
        "tendon_locations_x: [1.0e-3, 1.0e-3, -1.94e-3, -0.15e-3]",
    )
    text = text.replace(
        "tendon_locations_z: [-0.21e-3, -2.00e-3, 0.48e-3, 1.99e-3]",
        "tendon_locations_z: [0.0, 0.0, 0.48e-3, 1.99e-3]",
    )
    path = tmp_path / "singular.yaml"
    path.write_text(text)
    with pytest.raises(
        ValueError,
        match=rf"{path}: catheter design: the compliance matrix C_m \(eq. 4\) is singular",
    ):
        load_parameters(path)


def test_singular_design_is_rejected():
    # Two inextensible tendons at the same place move together without tension.
    values = _valid()
    values["tendon_locations_x"] = [1e-3, 1e-3, -1e-3, 0.0]
    values["tendon_locations_z"] = [0.0, 0.0, 0.0, 1e-3]
    values["tendon_stiffness"] = [math.inf] * 4
    with pytest.raises(
        ValueError, match=r"compliance matrix C_m \(eq. 4\) is singular.*tendon_0, tendon_1"
    ):
        BeamConfigurationModel(CatheterParameters.from_ros_parameters(values))


def test_python_construction_validates():
    with pytest.raises(ValueError, match=r"section.length.*> 0"):
        Section(0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"tendon 'a' location: expected \[d_x, d_z\]"):
        Tendon("a", 1, np.zeros(3))
    with pytest.raises(ValueError, match=r"tendon 'a' stiffness"):
        Tendon("a", 0, np.zeros(2), "stiff")
    with pytest.raises(
        ValueError, match=r"terminates on section 2, but the catheter has sections 0..0"
    ):
        CatheterParameters([Section(0.1, 1.0, 1.0)], [Tendon("a", 2, np.zeros(2), 1.0)])
    with pytest.raises(ValueError, match=r"sections\[0\]: expected a Section, got float"):
        CatheterParameters([1.0], [Tendon("a", 0, np.zeros(2), 1.0)])
    with pytest.raises(ValueError, match=r"tendons\[0\]: expected a Tendon, got NoneType"):
        CatheterParameters([Section(0.1, 1.0, 1.0)], [None])
    with pytest.raises(ValueError, match=r"tendon 'a' location: expected \[d_x, d_z\] in metres"):
        Tendon("a", 0, ["x", "y"])
    with pytest.raises(ValueError, match="length_scale: expected a number"):
        load_parameters(DEFAULT_YAML).scaled("a")
    with pytest.raises(ValueError, match="expected a mapping of parameter names"):
        CatheterParameters.from_ros_parameters([1, 2])
    with pytest.raises(ValueError, match="path: expected a parameter file path"):
        load_parameters(None)
    with pytest.raises(ValueError, match="unknown tendon 'x'"):
        CatheterParameters(
            [Section(0.1, 1.0, 1.0)], [Tendon("a", 0, np.zeros(2), 1.0)]
        ).tendon_index("x")


@pytest.mark.parametrize(
    "text, message",
    [
        ("not: [valid", "not valid YAML"),
        ("- a\n- b\n", "expected a ROS 2 parameter file"),
        (
            "/**:\n  ros__parameters:\n    other: 1\n",
            "no '/\\*\\*: ros__parameters: catheter:' block",
        ),
        ("/**:\n  ros__parameters:\n    catheter: 3\n", "catheter: expected a mapping"),
    ],
)
def test_bad_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_parameters(path)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read the parameter file"):
        load_parameters(tmp_path / "nothing.yaml")


def test_node_specific_block_is_read(tmp_path):
    doc = yaml.safe_load(DEFAULT_YAML.read_text())
    block = doc["/**"]
    path = tmp_path / "node.yaml"
    path.write_text(yaml.safe_dump({"configuration_command": block}))
    assert load_parameters(path).n_tendons == 4


def test_scaled_catheter_is_the_same_design(default_parameters):
    mm = default_parameters.scaled(1000.0)
    assert mm.sections[1].length == pytest.approx(64.0)
    assert mm.sections[1].bending_stiffness == pytest.approx(530.0)  # Table I in N mm^2
    assert mm.tendons[3].location[0] == pytest.approx([-0.15, 1.99])


def _valid() -> dict:
    return copy.deepcopy(load_parameters(DEFAULT_YAML).to_ros_parameters())


# ------------------------------------------------ optional identification parameters (issue 11 §1)
_OFFSETS = [1.5e-3, -0.7e-3, 0.0, 2.25e-3]
_FREE = [0.3, 0.3, 0.25, 0.0]


def test_optional_parameters_default_to_zero_and_are_in_the_schema(default_parameters):
    from catheter_control.model import CATHETER_SCHEMA, OPTIONAL_PARAMETERS

    p = default_parameters
    assert p.tendon_zero_offsets.tolist() == [0.0] * 4
    assert p.tendon_free_lengths.tolist() == [0.0] * 4
    assert p.tip_offset == 0.0
    specs = {s.name: s for s in CATHETER_SCHEMA}
    for name, kind in (
        ("tendon_zero_offsets", "double_array"),
        ("tendon_free_lengths", "double_array"),
        ("tip_offset", "double"),
    ):
        assert name in OPTIONAL_PARAMETERS
        assert specs[name].type == kind and specs[name].unit == "m" and specs[name].description
    # the ROS descriptor refuses what the loader refuses: negative lengths, and a non-finite one
    # with it
    with pytest.raises(ValueError, match=r"tendon_free_lengths\[1\]"):
        specs["tendon_free_lengths"].check([0.0, -1.0], "catheter")
    with pytest.raises(ValueError, match="tip_offset"):
        specs["tip_offset"].check(math.inf, "catheter")
    # a file that leaves them out (today's files) gives zeros
    values = _valid()
    for name in ("tendon_zero_offsets", "tendon_free_lengths", "tip_offset"):
        values.pop(name)
    bare = CatheterParameters.from_ros_parameters(values)
    assert bare.to_ros_parameters() == p.to_ros_parameters()


def test_optional_parameters_round_trip_through_ros_form_and_file(tmp_path):
    values = _valid()
    values.update(tendon_zero_offsets=_OFFSETS, tendon_free_lengths=_FREE, tip_offset=4.5e-3)
    p = CatheterParameters.from_ros_parameters(values)
    assert p.tendon_zero_offsets.tolist() == _OFFSETS
    assert p.tendon_free_lengths.tolist() == _FREE
    assert p.tip_offset == 4.5e-3
    assert (
        CatheterParameters.from_ros_parameters(p.to_ros_parameters()).to_ros_parameters()
        == p.to_ros_parameters()
    )
    path = tmp_path / "fitted.yaml"
    path.write_text(
        yaml.safe_dump({"/**": {"ros__parameters": {"catheter": p.to_ros_parameters()}}})
    )
    loaded = load_parameters(path)
    assert loaded.to_ros_parameters() == p.to_ros_parameters()
    from catheter_control.model import parameter_block

    block = parameter_block(path, "catheter")
    assert block["tendon_zero_offsets"] == _OFFSETS and block["tip_offset"] == 4.5e-3


def test_optional_parameters_are_read_only_arrays_and_checked_in_python():
    sections, tendon = [Section(0.1, 1.0, 1.0)], [Tendon("a", 0, np.zeros(2), 1.0)]
    p = CatheterParameters(
        sections, tendon, tendon_zero_offsets=[1e-3], tendon_free_lengths=(0.2,), tip_offset=1e-3
    )
    with pytest.raises(ValueError):
        p.tendon_zero_offsets[0] = (
            0.0  # a parameter set does not change under a model built from it
        )
    with pytest.raises(ValueError, match=r"catheter.tendon_zero_offsets: expected 1 values"):
        CatheterParameters(sections, tendon, tendon_zero_offsets=[0.0, 0.0])
    with pytest.raises(
        ValueError, match=r"catheter.tendon_free_lengths\[0\]: expected a finite length >= 0"
    ):
        CatheterParameters(sections, tendon, tendon_free_lengths=[-0.1])
    with pytest.raises(ValueError, match=r"catheter.tendon_zero_offsets: expected one length"):
        CatheterParameters(sections, tendon, tendon_zero_offsets=["x"])
    with pytest.raises(ValueError, match=r"catheter.tip_offset"):
        CatheterParameters(sections, tendon, tip_offset=True)


def test_scaled_catheter_scales_the_optional_lengths():
    values = _valid()
    values.update(tendon_zero_offsets=_OFFSETS, tendon_free_lengths=_FREE, tip_offset=4.5e-3)
    mm = CatheterParameters.from_ros_parameters(values).scaled(1000.0)
    assert mm.tendon_zero_offsets == pytest.approx(np.array(_OFFSETS) * 1e3, rel=1e-15)
    assert mm.tendon_free_lengths == pytest.approx(np.array(_FREE) * 1e3, rel=1e-15)
    assert mm.tip_offset == pytest.approx(4.5, rel=1e-15)


def test_a_cli_refuses_a_file_whose_sections_give_two_different_catheters(tmp_path):
    """Was: a file with /left/tendon_drive and /right/tendon_drive carrying different catheter
    blocks (and no /**)
    gave catheter_model and catheter_identify the first one, without a word."""
    from catheter_control.model import parameter_block

    left = _valid()
    right = dict(
        _valid(), section_bending_stiffness=[v * 1.5 for v in left["section_bending_stiffness"]]
    )
    path = tmp_path / "two.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "/left/tendon_drive": {"ros__parameters": {"catheter": left}},
                "/right/tendon_drive": {"ros__parameters": {"catheter": right}},
            }
        )
    )
    with pytest.raises(
        ValueError, match=r"/left/tendon_drive.*/right/tendon_drive.*different catheter"
    ):
        parameter_block(path, "catheter")
    # the same block in several sections is one catheter
    path.write_text(
        yaml.safe_dump(
            {
                "/left/tendon_drive": {"ros__parameters": {"catheter": left}},
                "/left/shape": {"ros__parameters": {"catheter": _valid()}},
            }
        )
    )
    assert parameter_block(path, "catheter") == left
    # /** and a node's own section that differ: the node would run the latter (rcl applies it
    # last), so which catheter the file means depends on the node: refused too
    path.write_text(
        yaml.safe_dump(
            {
                "/**": {"ros__parameters": {"catheter": left}},
                "/right/tendon_drive": {"ros__parameters": {"catheter": right}},
            }
        )
    )
    with pytest.raises(ValueError, match=r"/\*\*.*/right/tendon_drive.*different catheter"):
        parameter_block(path, "catheter")
