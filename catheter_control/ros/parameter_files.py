"""The suite's parameter files checked against its nodes: at a node's start and before
``catheter_sim`` starts any.

The rules (rcl's, and what is refused) are
:mod:`catheter_control.model.parameter_files`; this module knows the suite's
node names and reads a node's own command line. No rclpy: a node checks its
files before ``rclpy.init`` lets rcl parse them.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

from catheter_control.model.parameter_files import (
    check_node_files,
    check_suite_files,
    node_arguments,
)
from catheter_control.ros.interface import FOXGLOVE_VIEW, SUITE_NODES, TENDON_DRIVE

#: Every node name of the suite (the recorder's is ``catheter_control.nodes.bag_recorder.NAME``): a
#: section naming another node is refused.
SUITE_NODE_NAMES = (*SUITE_NODES, "bag_recorder", FOXGLOVE_VIEW)


def check_node_parameter_files(name: str, args: Sequence[str] | None = None) -> None:
    """Check the ``--params-file`` arguments of the node ``name`` against its own fully qualified
    name.

    Its namespace and name are read from ``args`` (``sys.argv`` when None) as
    rcl reads them (``-r [node:]__ns:=``, ``-r [node:]__node:=``). A file none
    of whose sections reaches the node prints one warning line on stderr (the
    node runs on its defaults).

    Raises
    ------
    catheter_control.model.parameter_files.ParameterFileError
        A ValueError naming the file, the section and its line: what
        :func:`~catheter_control.model.parameter_files.check_node_files` refuses.
    """
    arguments = node_arguments(sys.argv if args is None else args, name)
    for warning in check_node_files(
        arguments.params_files, arguments.fully_qualified_name, SUITE_NODE_NAMES
    ):
        print(f"{name}: warning: {warning}", file=sys.stderr)


def check_suite_parameter_files(
    params_file: str | Path, namespace: str, plant_params_file: str | Path | None = None
) -> None:
    """Check that every section of a suite's files reaches one of its nodes in ``namespace`` (fully
    qualified).

    ``plant_params_file`` goes to ``tendon_drive`` only: each of its sections must reach it.

    Raises
    ------
    catheter_control.model.parameter_files.ParameterFileError
        Naming the file, the section, its line, where it reaches instead and the suite's nodes.
    """
    check_suite_files(params_file, namespace, SUITE_NODE_NAMES, plant_params_file, TENDON_DRIVE)
