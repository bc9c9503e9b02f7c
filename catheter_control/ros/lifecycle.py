"""Drive a managed (lifecycle) node through its transitions from another process: ``lifecycle_msgs`` services.

What ``ros2 lifecycle set <node> configure`` does, for ``catheter_sim`` (which
configures and activates ``tendon_drive`` as ``sim.launch.py`` does) and the
tests: ``<node>/get_state`` and ``<node>/change_state``, on a private context
so that the caller's own ROS state (if any) is untouched.
"""

from __future__ import annotations

import time
from typing import Iterable

import rclpy
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

#: The transitions, by the label ``ros2 lifecycle set`` takes (sent by label: ``shutdown`` is one label for the
#: three shutdown transitions, whichever state the node is in).
TRANSITIONS = ("configure", "cleanup", "activate", "deactivate", "shutdown")
#: Longest wait for one answer before a request is sent again [s]: a reply sent before the server's reply
#: writer matched the client's reader is lost (service_is_ready() only says the request topic matched).
ATTEMPT = 2.0
#: The primary state a successful transition ends in.
TARGET = {"configure": "inactive", "cleanup": "unconfigured", "activate": "active", "deactivate": "inactive",
          "shutdown": "finalized"}


class LifecycleError(RuntimeError):
    """A transition was refused or failed, or the node's services did not answer in time."""


class LifecycleClient:
    """The ``get_state``/``change_state`` services of one managed node (fully qualified name, e.g. ``/left/tendon_drive``).

    Parameters
    ----------
    node_name : str
        Fully qualified name of the managed node.
    timeout : float
        Longest wait for the services to appear and for each call [s].
    """

    def __init__(self, node_name: str, timeout: float = 20.0) -> None:
        if not node_name.startswith("/"):
            raise ValueError(f"node_name: expected a fully qualified name such as /catheter/tendon_drive, "
                             f"got {node_name!r}")
        self.node_name, self.timeout = node_name, float(timeout)
        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node("lifecycle_client", context=self._context,
                                       start_parameter_services=False)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._get = self._node.create_client(GetState, f"{node_name}/get_state")
        self._change = self._node.create_client(ChangeState, f"{node_name}/change_state")

    def state(self) -> str:
        """The node's current primary state label (``unconfigured``, ``inactive``, ``active``, ``finalized``)."""
        return self._call(self._get, GetState.Request()).current_state.label

    def transition(self, label: str) -> str:
        """Trigger ``label`` (:data:`TRANSITIONS`); returns the new state's label.

        Raises
        ------
        LifecycleError
            If the node refused or failed the transition (naming the state it is in), or did not answer.
        """
        if label not in TRANSITIONS:
            raise ValueError(f"transition: expected one of {', '.join(TRANSITIONS)}, got {label!r}")
        request = ChangeState.Request()
        request.transition.label = label
        # sent once (a second configure of an inactive node is refused): while no answer comes, the node's
        # state says whether the transition happened and its answer was lost
        response, state = self._transition_once(request, label)
        if response is None:
            return state
        if not response.success:
            raise LifecycleError(f"{self.node_name}: {label} failed; the node is {state} (its log and "
                                 f"/diagnostics say why)")
        return state

    def bring_up(self, transitions: Iterable[str] = ("configure", "activate")) -> str:
        """Run ``transitions`` in order from the node's current state, skipping those already done (an active
        node is neither configured nor activated again)."""
        state = self.state()
        done = {"configure": ("inactive", "active"), "activate": ("active",)}
        for label in transitions:
            if state in done.get(label, ()):
                continue
            state = self.transition(label)
        return state

    def _transition_once(self, request, label: str):
        """``(response, state)``; ``(None, state)`` once the node is in the transition's target state although
        its answer did not come."""
        self._wait_for(self._change)
        deadline = time.monotonic() + self.timeout
        future = self._change.call_async(request)
        while time.monotonic() < deadline:
            attempt = min(deadline, time.monotonic() + ATTEMPT)
            while not future.done() and time.monotonic() < attempt:
                self._executor.spin_once(timeout_sec=0.05)
            if future.done():
                return future.result(), self.state()
            state = self.state()
            if state == TARGET[label]:
                self._change.remove_pending_request(future)
                return None, state
        self._change.remove_pending_request(future)
        raise LifecycleError(f"{self.node_name}: {label}: no answer within {self.timeout:g} s; the node is "
                             f"{self.state()}")

    def _wait_for(self, client) -> None:
        deadline = time.monotonic() + self.timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise LifecycleError(f"{client.srv_name}: no such service within {self.timeout:g} s "
                                     "(is the node running and managed?)")
            self._executor.spin_once(timeout_sec=0.05)

    def _call(self, client, request):
        """The answer to a read ``request``, sent again every :data:`ATTEMPT` s until ``timeout``."""
        self._wait_for(client)
        deadline = time.monotonic() + self.timeout
        while True:
            future = client.call_async(request)
            attempt = min(deadline, time.monotonic() + ATTEMPT)
            while not future.done() and time.monotonic() < attempt:
                self._executor.spin_once(timeout_sec=0.05)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
            if time.monotonic() >= deadline:
                raise LifecycleError(f"{client.srv_name}: no answer within {self.timeout:g} s")

    def close(self) -> None:
        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> "LifecycleClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

