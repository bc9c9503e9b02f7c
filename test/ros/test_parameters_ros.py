"""The default parameter file read the way a node reads it (rcl's parser through
``--params-file``); unknown
parameters refused."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from catheter_control.model import PARAMETER_TYPES, CatheterParameters, load_parameters
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.parameters import (
    ParameterError,
    declare_parameters,
    declared_names,
    reject_unknown_parameters,
)

from conftest import DEFAULT_YAML


def test_a_node_reads_the_default_file_with_the_declared_types():
    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(DEFAULT_YAML)], context=context)
    try:
        node = Node(
            "parameter_probe",
            context=context,
            automatically_declare_parameters_from_overrides=True,
        )
        names = [f"catheter.{k}" for k in PARAMETER_TYPES]
        values = {p.name: p for p in node.get_parameters(names)}
        for key, kind in PARAMETER_TYPES.items():
            assert values[f"catheter.{key}"].type_.name == kind.upper(), key
        # arrays arrive as array.array / list; scalars as float
        plain = {
            k: v.value if isinstance(v.value, float) else list(v.value) for k, v in values.items()
        }
        from_node = CatheterParameters.from_ros_parameters(plain)
        assert from_node.to_ros_parameters() == load_parameters(DEFAULT_YAML).to_ros_parameters()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


# --------------------------------------------- unknown parameters (issue 9: a typo ran the drive
# at 20 N)
def _node_with(context, cls, **overrides):
    """``cls`` built as :func:`catheter_control.ros.runner.run` builds it, with ``-p``-like
    overrides."""
    return cls(
        context=context,
        automatically_declare_parameters_from_overrides=True,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def test_a_misspelt_limit_is_refused_with_the_name_it_resembles(context):
    from catheter_control.nodes.tendon_drive import TendonDrive

    node = _node_with(context, TendonDrive, tension_limt=5.0)
    try:
        with pytest.raises(ParameterError) as info:
            reject_unknown_parameters(node)
        assert (
            str(info.value)
            == "tension_limt: not a parameter of tendon_drive (did you mean tension_limit?)"
        )
    finally:
        node.destroy_node()


def test_an_overridden_parameter_is_declared_with_its_descriptor_and_value(context):
    from catheter_control.nodes.tendon_drive import TendonDrive

    node = _node_with(
        context, TendonDrive, tension_limit=5.0, **{"rod.steps_per_section": [10, 10, 10]}
    )
    try:
        reject_unknown_parameters(node)  # nothing unknown
        assert node.get_parameter("tension_limit").value == 5.0
        assert node.limits.tension_limit == 5.0
        # the schema's descriptor (range, read-only flag) replaced the untyped auto-declared one
        descriptor = node.describe_parameter("tension_limit")
        assert descriptor.floating_point_range[0].to_value == pytest.approx(1e4)
        assert node.describe_parameter("catheter.section_lengths").read_only
        assert {
            "tension_limit",
            "rod.steps_per_section",
            "catheter.section_lengths",
        } <= declared_names(node)
    finally:
        node.destroy_node()


def test_unknown_shared_fields_are_refused_by_every_node_and_known_unused_ones_dropped(context):
    from catheter_control.nodes.sim_camera import SimCamera

    node = _node_with(context, SimCamera, **{"catheter.outer_radiu": 0.1})
    try:
        with pytest.raises(
            ParameterError,
            match=r"^catheter.outer_radiu: not a parameter of sim_camera "
            r"\(did you mean catheter.outer_radius\?\)$",
        ):
            reject_unknown_parameters(node)
    finally:
        node.destroy_node()
    node = _node_with(context, SimCamera, **{"rod.fooo": 1.0})
    try:
        with pytest.raises(ParameterError, match=r"^rod.fooo: not a parameter of sim_camera$"):
            reject_unknown_parameters(node)
    finally:
        node.destroy_node()
    # rod.* of the shared file is valid but sim_camera has no rod: accepted, and not left as a dead
    # parameter
    node = _node_with(
        context, SimCamera, **{"rod.steps_per_section": [10, 10, 10], "use_sim_time": False}
    )
    try:
        reject_unknown_parameters(node)
        assert not node.has_parameter("rod.steps_per_section")
        assert node.has_parameter("use_sim_time")
    finally:
        node.destroy_node()


def test_every_unknown_name_is_in_the_one_message(context):
    node = rclpy.create_node(
        "probe",
        context=context,
        automatically_declare_parameters_from_overrides=True,
        parameter_overrides=[Parameter("ratee", value=1.0), Parameter("zzz", value=1)],
    )
    try:
        declare_parameters(
            node, [ParameterSpec("rate", "double", "a rate", "Hz", 0.0, 10.0)], {"rate": 2.0}
        )
        assert (
            node.get_parameter("rate").value == 2.0
        )  # "ratee" is not "rate": the default stays, and is refused
        with pytest.raises(ParameterError) as info:
            reject_unknown_parameters(node)
        assert str(info.value) == (
            "ratee: not a parameter of probe (did you mean rate?); "
            "zzz: not a parameter of probe"
        )
    finally:
        node.destroy_node()
