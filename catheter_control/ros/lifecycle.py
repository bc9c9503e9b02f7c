"""Drive a managed (lifecycle) node through its transitions from another process:
``lifecycle_msgs`` services.

What ``ros2 lifecycle set <node> configure`` does, for ``catheter_sim`` (which
configures and activates ``tendon_drive`` as ``sim.launch.py`` does) and the
tests: ``<node>/get_state`` and ``<node>/change_state``, on a private context
so that the caller's own ROS state (if any) is untouched.

The client also watches the node for ``catheter_sim`` (:meth:`LifecycleClient.lost`):
a drive that is finalized (``shutdown``) stays alive as a process, so only its
``transition_event`` topic, or its leaving the graph, says the suite has no drive.
"""

from __future__ import annotations

import itertools
import os
import time
from typing import Callable, Iterable

import rclpy
from lifecycle_msgs.msg import TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

from catheter_control.ros.graph import fully_qualified

#: The transitions, by the label ``ros2 lifecycle set`` takes (sent by label: ``shutdown`` is one
#: label for the three shutdown transitions, whichever state the node is in).
TRANSITIONS = ("configure", "cleanup", "activate", "deactivate", "shutdown")
#: Longest wait for one answer before a request is sent again [s]: a reply sent before the server's
#: reply writer matched the client's reader is lost (service_is_ready() only says the request topic
#: matched).
ATTEMPT = 2.0
#: The primary state a successful transition ends in.
TARGET = {
    "configure": "inactive",
    "cleanup": "unconfigured",
    "activate": "active",
    "deactivate": "inactive",
    "shutdown": "finalized",
}


#: Distinguishes the clients of one process (their node names are hidden:
#: ``_lifecycle_client_<pid>_<n>``).
_CLIENTS = itertools.count()


class LifecycleError(RuntimeError):
    """A transition was refused or failed, or the node's services did not answer in time."""


class LifecycleCancelled(LifecycleError):
    """The wait for an answer was given up because ``cancelled()`` became true (a stop request)."""


class LifecycleClient:
    """The ``get_state``/``change_state`` services of one managed node (fully qualified name, e.g.
    ``/left/tendon_drive``).

    Parameters
    ----------
    node_name : str
        Fully qualified name of the managed node.
    timeout : float
        Longest wait for the services to appear and for each call [s].
    cancelled : callable, optional
        Checked while waiting for an answer: once it returns true, the wait ends with
        :class:`LifecycleCancelled` (``catheter_sim`` passes its stop request).
    """

    def __init__(
        self, node_name: str, timeout: float = 20.0, cancelled: Callable[[], bool] | None = None
    ) -> None:
        if not node_name.startswith("/"):
            raise ValueError(
                f"node_name: expected a fully qualified name such as /catheter/tendon_drive, "
                f"got {node_name!r}"
            )
        self.node_name, self.timeout, self.cancelled = node_name, float(timeout), cancelled
        self._context = rclpy.Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        # hidden (leading _) and unique: not a node of anybody's namespace, never a second node of
        # one name
        self._node = rclpy.create_node(
            f"_lifecycle_client_{os.getpid()}_{next(_CLIENTS)}",
            context=self._context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._get = self._node.create_client(GetState, f"{node_name}/get_state")
        self._change = self._node.create_client(ChangeState, f"{node_name}/change_state")
        self._last_event: str | None = None  # the goal state of the last transition_event received
        self._seen = False  # whether the node has been on this client's graph
        self._node.create_subscription(
            TransitionEvent, f"{node_name}/transition_event", self._on_event, QoSProfile(depth=10)
        )

    @property
    def node(self):
        """The client's own (hidden) node: its view of the graph, for a caller that reads it."""
        return self._node

    def _on_event(self, event: TransitionEvent) -> None:
        self._last_event = event.goal_state.label

    def lost(self, timeout: float = 0.0) -> str | None:
        """Why the node is no longer of any use, after spinning up to ``timeout`` [s]: ``"is
        finalized"`` once it has announced the finalized state, ``"left the graph"`` once it has
        been on the graph and is not any more; None while it is unconfigured, inactive or active
        (or has not been seen yet)."""
        self._spin(timeout)
        if self._last_event == "finalized":
            return "is finalized"
        here = self.node_name in (
            fully_qualified(n, ns) for n, ns in self._node.get_node_names_and_namespaces()
        )
        self._seen = self._seen or here
        return "left the graph" if self._seen and not here else None

    def _spin(self, timeout: float) -> None:
        if self.cancelled is not None and self.cancelled():
            raise LifecycleCancelled(f"{self.node_name}: stopped while waiting for an answer")
        self._executor.spin_once(timeout_sec=timeout)

    def state(self) -> str:
        """The node's current primary state label (``unconfigured``, ``inactive``, ``active``,
        ``finalized``)."""
        return self._call(self._get, GetState.Request()).current_state.label

    def transition(self, label: str) -> str:
        """Trigger ``label`` (:data:`TRANSITIONS`); returns the new state's label.

        Raises
        ------
        LifecycleError
            If the node refused or failed the transition (naming the state it is in), or did not
            answer.
        """
        if label not in TRANSITIONS:
            raise ValueError(
                f"transition: expected one of {', '.join(TRANSITIONS)}, got {label!r}"
            )
        request = ChangeState.Request()
        request.transition.label = label
        # sent once (a second configure of an inactive node is refused): while no answer comes, the
        # node's state says whether the transition happened and its answer was lost
        response, state = self._transition_once(request, label)
        if response is None:
            return state
        if not response.success:
            raise LifecycleError(
                f"{self.node_name}: {label} failed; the node is {state} (its log and "
                f"/diagnostics say why)"
            )
        return state

    def bring_up(self, transitions: Iterable[str] = ("configure", "activate")) -> str:
        """Run ``transitions`` in order from the node's current state, skipping those already done
        (an active
        node is neither configured nor activated again)."""
        state = self.state()
        done = {"configure": ("inactive", "active"), "activate": ("active",)}
        for label in transitions:
            if state in done.get(label, ()):
                continue
            state = self.transition(label)
        return state

    def _transition_once(self, request, label: str):
        """``(response, state)``; ``(None, state)`` once the node is in the transition's target
        state although
        its answer did not come."""
        self._wait_for(self._change)
        deadline = time.monotonic() + self.timeout
        future = self._change.call_async(request)
        while time.monotonic() < deadline:
            attempt = min(deadline, time.monotonic() + ATTEMPT)
            while not future.done() and time.monotonic() < attempt:
                self._spin(0.05)
            if future.done():
                return future.result(), self.state()
            state = self.state()
            if state == TARGET[label]:
                self._change.remove_pending_request(future)
                return None, state
        self._change.remove_pending_request(future)
        raise LifecycleError(
            f"{self.node_name}: {label}: no answer within {self.timeout:g} s; the node is "
            f"{self.state()}"
        )

    def _wait_for(self, client) -> None:
        deadline = time.monotonic() + self.timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise LifecycleError(
                    f"{client.srv_name}: no such service within {self.timeout:g} s "
                    "(is the node running and managed?)"
                )
            self._spin(0.05)

    def _call(self, client, request):
        """The answer to a read ``request``, sent again every :data:`ATTEMPT` s until
        ``timeout``."""
        self._wait_for(client)
        deadline = time.monotonic() + self.timeout
        while True:
            future = client.call_async(request)
            attempt = min(deadline, time.monotonic() + ATTEMPT)
            while not future.done() and time.monotonic() < attempt:
                self._spin(0.05)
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
