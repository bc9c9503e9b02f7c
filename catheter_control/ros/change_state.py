"""A managed node's ``~/change_state`` service that refuses a transition the state has not.

rclpy's own handler lets the state machine's RCLError ("Transition is not registered") escape
into the executor, which ends the process; wrapped here, such a request is logged and answered
with ``success = False``: a node never dies on input.
"""

from __future__ import annotations

from typing import Callable

from rclpy.impl.implementation_singleton import rclpy_implementation


def guard_change_state(node, state: Callable[[], str]) -> None:
    """Wrap ``node``'s ``~/change_state`` handler: a request that is not a transition of the
    current state (``state()``: its name, for the log) is refused, not fatal.

    Parameters
    ----------
    node : rclpy.lifecycle.LifecycleNode
        The managed node, its services created.
    state : callable
        The node's current state's name (e.g. ``"inactive"``).
    """
    service = next(srv for srv in node.services if srv.srv_name.endswith("/change_state"))
    handler = service.callback

    def change_state(request, response):
        try:
            return handler(request, response)
        except rclpy_implementation.RCLError as exc:
            node.get_logger().warning(
                f"~/change_state refused: transition id {request.transition.id} "
                f"{request.transition.label!r} is not a transition of state "
                f"{state()} ({exc})"
            )
            response.success = False
            return response

    service.callback = change_state
