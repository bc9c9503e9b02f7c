"""The default parameter file read the way a node reads it (rcl's parser through ``--params-file``)."""

from __future__ import annotations

import rclpy
from rclpy.node import Node

from catheter_control.model import PARAMETER_TYPES, CatheterParameters, load_parameters

from conftest import DEFAULT_YAML


def test_a_node_reads_the_default_file_with_the_declared_types():
    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(DEFAULT_YAML)], context=context)
    try:
        node = Node("parameter_probe", context=context, automatically_declare_parameters_from_overrides=True)
        names = [f"catheter.{k}" for k in PARAMETER_TYPES]
        values = {p.name: p for p in node.get_parameters(names)}
        for key, kind in PARAMETER_TYPES.items():
            assert values[f"catheter.{key}"].type_.name == kind.upper(), key
        # arrays arrive as array.array / list; scalars as float
        plain = {k: v.value if isinstance(v.value, float) else list(v.value) for k, v in values.items()}
        from_node = CatheterParameters.from_ros_parameters(plain)
        assert from_node.to_ros_parameters() == load_parameters(DEFAULT_YAML).to_ros_parameters()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
