"""Where the console scripts of the nodes and ``catheter_sim`` start: a stop signal from the first instruction on
ends them quietly.

``ros2 run catheter_control shape`` and ``.venv/bin/shape`` run :func:`shape`
here (``setup.py``), not the node module's ``main`` directly: importing a node
(rclpy, numpy, scipy, numba) takes a second or more, and a Ctrl-C in that time
was a ``KeyboardInterrupt`` traceback. This module imports nothing heavy. It
takes SIGINT and SIGTERM as a stop *request* (:data:`STOP`) before the node's
imports begin; the node runner (:func:`catheter_control.ros.runner.run`) keeps
the same request, so a node stopped while it imports or builds itself ends at
once, with status 0 and no traceback, as a node stopped while it spins.
``catheter_sim`` (:func:`catheter_sim`) keeps the request the same way.

Python's own start-up, before any code of the package runs (its ``site``
import, tens of milliseconds), is not covered: a SIGINT there ends the
interpreter as Python does. ``catheter_sim`` covers that too for its nodes (it
starts them with SIGINT ignored until the runner takes it).
"""

from __future__ import annotations

import importlib
import signal
import threading
from typing import Callable

#: Set by SIGINT or SIGTERM: the process is to stop (read and reset by the node runner).
STOP = threading.Event()
#: The signals that request the stop.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def request_stop(*_args) -> None:
    """Signal handler: request the stop (nothing is raised in the middle of an import)."""
    STOP.set()


def start(module: str) -> int:
    """Take the stop signals, import the node ``module``, run its ``main()``; its exit status (0 if a stop came
    while it was imported)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, request_stop)
    main = importlib.import_module(module).main
    if STOP.is_set():
        return 0
    return main()


def _entry(name: str, module: str) -> Callable[[], int]:
    def main() -> int:
        return start(module)

    main.__name__ = main.__qualname__ = name
    main.__doc__ = f"The ``{name}`` console script: :func:`start` of ``{module}``."
    return main


# One entry point per console script (setup.py), named as the script.
bag_recorder = _entry("bag_recorder", "catheter_control.nodes.bag_recorder")
configuration_command = _entry("configuration_command", "catheter_control.nodes.configuration_command")
foxglove_view = _entry("foxglove_view", "catheter_control.nodes.foxglove_view")
shape = _entry("shape", "catheter_control.nodes.shape")
sim_camera = _entry("sim_camera", "catheter_control.nodes.sim_camera")
slack_estimator = _entry("slack_estimator", "catheter_control.nodes.slack_estimator")
tendon_drive = _entry("tendon_drive", "catheter_control.nodes.tendon_drive")
catheter_sim = _entry("catheter_sim", "catheter_control.tools.launcher")
