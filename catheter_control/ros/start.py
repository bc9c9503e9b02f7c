"""Where the console scripts of the nodes and ``catheter_sim`` start: a stop signal from the first
instruction on ends them quietly.

``ros2 run catheter_control shape`` and ``.venv/bin/shape`` run :func:`shape`
here (``setup.py``), not the node module's ``main`` directly: importing a node
(rclpy, numpy, scipy, numba) takes a second or more, and a Ctrl-C in that time
was a ``KeyboardInterrupt`` traceback. This module imports nothing heavy. It
takes SIGINT and SIGTERM as a stop *request* (:data:`STOP`) before the node's
imports begin; the node runner (:func:`catheter_control.ros.runner.run`) keeps
the same request, so a node stopped while it imports or builds itself ends at
once, with status 0 and no traceback, as a node stopped while it spins.
``catheter_sim`` (:func:`catheter_sim`) keeps the request the same way.

``-h``/``--help`` among a node's own arguments (not those of ``--ros-args``)
prints the node's usage and its module docstring (read from the source, not
imported) and exits 0: nothing of ROS is imported or started.

Python's own start-up, before any code of the package runs (its ``site``
import, tens of milliseconds), is not covered: a SIGINT there ends the
interpreter as Python does. ``catheter_sim`` covers that too for its nodes (it
starts them with SIGINT ignored until the runner takes it).
"""

from __future__ import annotations

import importlib
import importlib.util
import signal
import sys
import threading
from typing import Callable

#: Set by SIGINT or SIGTERM: the process is to stop (read and reset by the node runner).
STOP = threading.Event()
#: The signals that request the stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def request_stop(*_args) -> None:
    """Signal handler: request the stop (nothing is raised in the middle of an import)."""
    STOP.set()


def own_arguments(argv: list[str]) -> list[str]:
    """The arguments of ``argv`` that are not ROS arguments (``--ros-args ... [--]``, as rcl reads
    them)."""
    own, in_ros = [], False
    for arg in argv:
        if arg == "--ros-args":
            in_ros = True
        elif in_ros and arg == "--":
            in_ros = False
        elif not in_ros:
            own.append(arg)
    return own


def node_help(name: str, module: str, usage: str = "") -> str:
    """The ``--help`` text of the node console script ``name``: usage and the docstring of
    ``module``."""
    import ast  # only for --help

    with open(importlib.util.find_spec(module).origin, encoding="utf-8") as source:
        doc = ast.get_docstring(ast.parse(source.read())) or ""
    return (
        f"usage: {name} [-h] {usage}[--ros-args [-r FROM:=TO] [-p NAME:=VALUE] "
        "[--params-file FILE] "
        f"[--log-level LEVEL] ...]\n\n{doc}\n"
    )


def start(module: str, name: str | None = None, usage: str = "") -> int:
    """Take the stop signals, import the node ``module``, run its ``main()``; its exit status (0 if
    a stop came while it was imported). With ``name`` (a node's console script), ``-h``/``--help``
    among its own arguments prints :func:`node_help` instead and returns 0."""
    if name is not None and {"-h", "--help"} & set(own_arguments(sys.argv[1:])):
        print(node_help(name, module, usage), end="")
        return 0
    for sig in STOP_SIGNALS:
        signal.signal(sig, request_stop)
    main = importlib.import_module(module).main
    if STOP.is_set():
        return 0
    return main()


def _entry(name: str, module: str, node: bool = True, usage: str = "") -> Callable[[], int]:
    def main() -> int:
        return start(
            module, name if node else None, usage
        )  # catheter_sim has its own argparse --help

    main.__name__ = main.__qualname__ = name
    main.__doc__ = f"The ``{name}`` console script: :func:`start` of ``{module}``."
    return main


# One entry point per console script (setup.py), named as the script.
bag_recorder = _entry(
    "bag_recorder", "catheter_control.nodes.bag_recorder", usage="[--reindex DIR] "
)
configuration_command = _entry(
    "configuration_command", "catheter_control.nodes.configuration_command"
)
foxglove_view = _entry("foxglove_view", "catheter_control.nodes.foxglove_view")
shape = _entry("shape", "catheter_control.nodes.shape")
sim_camera = _entry("sim_camera", "catheter_control.nodes.sim_camera")
slack_estimator = _entry("slack_estimator", "catheter_control.nodes.slack_estimator")
tendon_drive = _entry("tendon_drive", "catheter_control.nodes.tendon_drive")
catheter_sim = _entry("catheter_sim", "catheter_control.tools.launcher", node=False)
