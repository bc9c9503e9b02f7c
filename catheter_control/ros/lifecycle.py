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
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

#: Transition ids by the label ``ros2 lifecycle set`` takes.
TRANSITIONS = {
    "configure": Transition.TRANSITION_CONFIGURE,
    "cleanup": Transition.TRANSITION_CLEANUP,
    "activate": Transition.TRANSITION_ACTIVATE,
    "deactivate": Transition.TRANSITION_DEACTIVATE,
    "shutdown": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
}
#: The primary state a successful transition ends in.
TARGET = {"configure": State.PRIMARY_STATE_INACTIVE, "cleanup": State.PRIMARY_STATE_UNCONFIGURED,
          "activate": State.PRIMARY_STATE_ACTIVE, "deactivate": State.PRIMARY_STATE_INACTIVE}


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
        request.transition.id = TRANSITIONS[label]
        if label == "shutdown":
            request.transition.id = 0
            request.transition.label = "shutdown"
        response = self._call(self._change, request)
        state = self.state()
        if not response.success:
            raise LifecycleError(f"{self.node_name}: {label} failed; the node is {state} (its log and "
                                 f"/diagnostics say why)")
        return state

    def bring_up(self, transitions: Iterable[str] = ("configure", "activate")) -> str:
        """Run ``transitions`` in order from the node's current state, skipping those already done."""
        state = self.state()
        for label in transitions:
            if label in TARGET and state == _label(TARGET[label]):
                continue
            state = self.transition(label)
        return state

    def _call(self, client, request):
        deadline = time.monotonic() + self.timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise LifecycleError(f"{client.srv_name}: no such service within {self.timeout:g} s "
                                     "(is the node running and managed?)")
            self._executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                raise LifecycleError(f"{client.srv_name}: no answer within {self.timeout:g} s")
            self._executor.spin_once(timeout_sec=0.05)
        return future.result()

    def close(self) -> None:
        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> "LifecycleClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _label(state_id: int) -> str:
    return {State.PRIMARY_STATE_UNCONFIGURED: "unconfigured", State.PRIMARY_STATE_INACTIVE: "inactive",
            State.PRIMARY_STATE_ACTIVE: "active", State.PRIMARY_STATE_FINALIZED: "finalized"}[state_id]
