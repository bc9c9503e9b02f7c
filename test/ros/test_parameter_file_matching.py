"""The pure-Python reading of rcl's section rules (``catheter_control.model.parameter_files``)
against rclpy itself.

Every section name of the table goes to real nodes through ``--params-file``:
which names rcl refuses, and which nodes a section reaches, must be what the
package's checks assume (a drive in ``/fz`` never gets a bare
``tendon_drive:`` section's limits, whatever the checks say).
"""

from __future__ import annotations

import pytest
import rclpy
from rclpy.node import Node

from catheter_control.model.parameter_files import name_matches, name_problem

pytestmark = pytest.mark.ros

#: (namespace, node name) of the probe nodes.
NODES = (
    ("/", "tendon_drive"),
    ("/fz", "tendon_drive"),
    ("/ab/fz", "tendon_drive"),
    ("/fz", "shape"),
    ("/fz", "fz"),
    ("/", "fz"),
)
NAMES = (
    "tendon_drive",
    "/tendon_drive",
    "fz/tendon_drive",
    "/fz/tendon_drive",
    "/**",
    "**",
    "/**/tendon_drive",
    "/*/tendon_drive",
    "/*",
    "*",
    "/fz/*",
    "/**/*",
    "/fz/**",
    "/fz/**/tendon_drive",
    "/**/fz/tendon_drive",
    "/ab/fz/tendon_drive",
    "/*/*",
    "/fz/*/**",
    "/**/fz",
    "fz",
    "/fz/tendon_*",
    "/9fz/x",
    "/fz/9x",
    "/tendon-drive",
    "//x",
    "/fz//x",
    "x/",
    "_/_",
)


@pytest.fixture(scope="module")
def context():
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    yield context
    rclpy.shutdown(context=context)


def _reaches(context, path, namespace: str, name: str) -> bool:
    """Whether rclpy gives the node ``namespace/name`` the file's parameter ``probe``; raises if
    rcl refuses it."""
    node = Node(
        name,
        namespace=namespace,
        context=context,
        use_global_arguments=False,
        cli_args=["--ros-args", "--params-file", str(path)],
        automatically_declare_parameters_from_overrides=True,
    )
    try:
        return node.has_parameter("probe")
    finally:
        node.destroy_node()


@pytest.mark.parametrize("name", NAMES)
def test_rcl_accepts_and_matches_sections_as_the_package_reads_them(context, tmp_path, name):
    path = tmp_path / "probe.yaml"
    path.write_text(f'"{name}":\n  ros__parameters:\n    probe: 1\n')
    if name_problem(name) is not None:
        with pytest.raises(Exception, match="Couldn't parse params file"):
            _reaches(context, path, "/", "tendon_drive")
        return
    for namespace, node in NODES:
        fqn = f"{namespace.rstrip('/')}/{node}"
        assert _reaches(context, path, namespace, node) == name_matches(name, fqn), (name, fqn)


def test_a_node_reads_its_namespace_from_its_arguments_and_warns_of_a_file_that_gives_it_nothing(
    tmp_path, capsys
):
    from catheter_control.model.parameter_files import ParameterFileError
    from catheter_control.ros.parameter_files import check_node_parameter_files

    path = tmp_path / "shape_only.yaml"
    path.write_text("/fz/shape:\n  ros__parameters:\n    spacing: 0.002\n")
    check_node_parameter_files(
        "tendon_drive", ["prog", "--ros-args", "-r", "__ns:=/fz", "--params-file", str(path)]
    )
    assert capsys.readouterr().err == (
        f"tendon_drive: warning: {path}: no section reaches this node "
        "/fz/tendon_drive (sections: '/fz/shape' (line 1)): it runs on its defaults; "
        "write '/**:' (every node) or '/fz/tendon_drive:'\n"
    )
    path.write_text("tendon_drive:\n  ros__parameters:\n    tension_limit: 5.0\n")
    check_node_parameter_files(
        "tendon_drive", ["prog", "--ros-args", "--params-file", str(path)]
    )  # root: reached
    with pytest.raises(
        ParameterFileError,
        match="rcl reads it as /tendon_drive, a node in the root namespace only, "
        "not this node /fz/tendon_drive",
    ):
        check_node_parameter_files(
            "tendon_drive", ["prog", "--ros-args", "-r", "__ns:=/fz", "--params-file", str(path)]
        )
    assert capsys.readouterr().err == ""
