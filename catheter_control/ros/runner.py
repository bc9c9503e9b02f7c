"""The main pattern for one node: init, one node per name on the graph, spin, clean shutdown on
SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from typing import Callable, Iterable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from catheter_control.model.parameter_files import node_arguments
from catheter_control.ros.graph import node_names_until
from catheter_control.ros.parameter_files import check_node_parameter_files
from catheter_control.ros.parameters import ParameterError, reject_unknown_parameters
from catheter_control.ros.start import STOP

#: Longest wait of one spin [s]: how soon a stop request is seen when no callback is due.
SPIN_PERIOD = 0.1
#: The signals that stop a node cleanly.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def run(
    make_node: Callable[..., Node],
    name: str,
    args: Iterable[str] | None = None,
    on_stop: Callable[[SingleThreadedExecutor, Node], int] | None = None,
) -> int:
    """Run the node ``make_node(**node_options)`` builds until SIGINT/SIGTERM; returns the exit
    status.

    ``make_node`` is called with ``automatically_declare_parameters_from_overrides=True``
    (node classes forward their keyword arguments to ``Node``), so that every
    parameter given in a file or with ``-p`` is a parameter of the node; once
    it is built, :func:`~catheter_control.ros.parameters.reject_unknown_parameters`
    refuses those it does not know: a misspelt limit must not run at its default.

    SIGINT and SIGTERM only *request* the stop (rclpy's own handlers are not
    installed): the spin ends between two callbacks, then the node is
    destroyed and only then the context shut down. With rclpy's handlers the
    context went down while a timer callback could still be publishing on it
    (the drive logged ``RCLError(context invalid)`` on a clean stop). A second
    signal during the shutdown changes nothing (no ``KeyboardInterrupt`` in
    the middle of tearing the node down, no death by SIGINT during the
    interpreter's teardown: once a stop is requested both signals are
    ignored until the process exits); SIGKILL remains for a node that hangs.

    A stop requested before the node is built (while its modules were
    imported: :mod:`catheter_control.ros.start`, where the console scripts
    begin; or while it starts) ends it at once with status 0, no traceback.

    One node per name: before the node is built, the graph is read while
    discovery completes (:func:`~catheter_control.ros.graph.node_names_until`,
    :data:`~catheter_control.ros.graph.DISCOVERY_TIMEOUT`, 4 s, unless the
    name is seen taken sooner), and if a node of the same fully qualified name
    (namespace and remappings applied) is on it already, the node does not
    start: one line naming it, status 1. (Two drives in one namespace: an
    e-stop answered by the wrong one, one ``/diagnostics`` name for both.)

    A :class:`ParameterError` at start (an unknown parameter among them) prints
    one message naming ``name`` and returns 2, as does an argument or
    parameter file that rcl refuses.

    ``on_stop(executor, node)``, if given, runs once the spin has ended and
    before the node is destroyed, with the context still up (the recorder
    takes the messages still queued and closes its bag there); its return
    value is the exit status.

    Returns
    -------
    int
        0 after a requested stop, 1 if the name is taken, 2 for a bad argument or parameter.
    """
    stop = STOP  # one process, one node: a stop requested while its modules were imported counts
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
    try:
        if stop.is_set():
            return 0
        if not _init_rclpy(name, args):
            return 2
        taken = _name_on_graph(name, stop, list(sys.argv if args is None else args))
        if taken is not None or stop.is_set():
            return _end_before_start(name, taken)
        return _spin(make_node, name, stop, on_stop)
    finally:
        stopped = stop.is_set()
        for sig, handler in previous.items():
            # After a stop the process is on its way out: further stop signals are ignored.
            # (Python's finalization resets a Python handler to SIG_DFL, so a second SIGINT during
            # the interpreter's teardown killed the process with status -2; an ignored signal stays
            # ignored.)
            signal.signal(sig, signal.SIG_IGN if stopped else handler)
        stop.clear()  # a later run in this process (the benchmarks, tests) starts afresh


def _init_rclpy(name: str, args: Iterable[str] | None) -> bool:
    """Check the parameter files of ``args`` and init rclpy without its signal handlers; False
    (one line naming ``name`` printed) if either refuses them."""
    try:
        check_node_parameter_files(
            name, args
        )  # before rcl parses them: sections that reach another node
        rclpy.init(
            args=args, signal_handler_options=SignalHandlerOptions.NO
        )  # returns None: no ``with``
    except (
        Exception
    ) as exc:  # rcl refuses malformed --ros-args or an unreadable/invalid parameter file
        print(f"{name}: error: {exc}", file=sys.stderr)
        return False
    return True


def _end_before_start(name: str, taken: str | None) -> int:
    """Shut rclpy down before the node is built: status 0 after a stop request, 1 (one line
    naming the node already on the graph) if the name is ``taken``."""
    domain = rclpy.get_default_context().get_domain_id()
    rclpy.try_shutdown()
    if taken is None:
        return 0
    print(
        f"{name}: error: a node {taken} is on the graph already (ROS_DOMAIN_ID={domain}); "
        "refusing to "
        f"start a second one",
        file=sys.stderr,
    )
    return 1


def _name_on_graph(name: str, stop: threading.Event, args: list[str]) -> str | None:
    """The fully qualified name the node ``name`` would have (the remapping rules of ``args``
    applied as rcl applies them, :func:`~catheter_control.model.parameter_files.node_arguments`),
    if a node of that name is on the graph already; None otherwise (or when a stop came while the
    graph was read).

    Read through a hidden stand-in (``_<name>_name_check``: no parameter services, no rosout), not
    the node itself: a refused node never offers a topic or a service, and a test or tool waiting
    for ``name`` to appear does not mistake the check for the node.
    """
    own = node_arguments(args, name).fully_qualified_name
    # no global arguments: a global __node rule would give the stand-in the very name it looks for
    probe = Node(
        f"_{name}_name_check",
        start_parameter_services=False,
        enable_rosout=False,
        use_global_arguments=False,
    )
    try:

        def taken(names: list[str]) -> bool:
            return own in names

        return own if taken(node_names_until(probe, taken, stop.is_set)) else None
    finally:
        probe.destroy_node()


def _spin(
    make_node: Callable[..., Node],
    name: str,
    stop: threading.Event,
    on_stop: Callable[[SingleThreadedExecutor, Node], int] | None,
) -> int:
    node = None
    executor = None
    status = 0
    try:
        node = make_node(automatically_declare_parameters_from_overrides=True)
        reject_unknown_parameters(node, name)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD)
        if on_stop is not None:
            status = on_stop(executor, node)
    except ParameterError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status
