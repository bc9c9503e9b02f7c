"""The Jazzy main pattern for one node: init, spin, clean shutdown on SIGINT/SIGTERM."""

from __future__ import annotations

import sys
from typing import Callable, Iterable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from catheter_control.ros.parameters import ParameterError


def run(make_node: Callable[[], Node], name: str, args: Iterable[str] | None = None) -> int:
    """Run the node ``make_node()`` builds until SIGINT/SIGTERM; returns the exit status.

    rclpy's default signal handlers turn both signals into a context shutdown,
    which ends the spin with ``ExternalShutdownException``. A
    :class:`ParameterError` at start prints one message naming ``name`` and
    returns 2, as does an argument or parameter file that rcl refuses.
    """
    try:
        rclpy.init(args=args)  # returns None in this rclpy: no ``with``
    except Exception as exc:  # rcl refuses malformed --ros-args or an unreadable/invalid parameter file
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except ParameterError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # a callback that was running when the signal shut the context down (a publish on the dead
        # context raises RCLError): the stop was asked for, not a failure
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
