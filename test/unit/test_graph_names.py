"""How the node runner names the node it checks on the graph: rcl's remapping rules (pure: no
graph)."""

from __future__ import annotations

import pytest

from catheter_control.model.parameter_files import node_arguments


@pytest.mark.parametrize(
    "args, expected",
    [
        ([], ("shape", "/")),
        (["--ros-args", "-r", "__ns:=/a"], ("shape", "/a")),
        (["--ros-args", "-r", "shape:__ns:=/a"], ("shape", "/a")),  # addressed to this node
        (["--ros-args", "-r", "tendon_drive:__ns:=/a"], ("shape", "/")),  # addressed to another
        (
            ["--ros-args", "-r", "shape:__node:=shape2", "-r", "__node:=x"],
            ("shape2", "/"),
        ),  # the first rule wins
        (
            ["--ros-args", "--remap", "__name:=x", "-r", "shape:__node:=y"],
            ("x", "/"),
        ),  # __name: old spelling
        (
            ["-r", "__ns:=/a", "--ros-args", "-p", "a:=1", "--", "-r", "__ns:=/b"],
            ("shape", "/"),
        ),  # not ROS args
        (["--ros-args", "-r", "__ns:=rel"], ("shape", "/rel")),
    ],
)
def test_the_rules_rcl_applies_name_the_node(args, expected):
    named = node_arguments(args, "shape")
    assert (named.name, named.namespace) == expected
