"""What is on the ROS graph, read while discovery completes: the nodes' fully qualified names.

DDS discovery is asynchronous, and slow in a way a short settle window does
not catch: a process that joins sees each participant already there either
at once (~0.2 s) or only after that participant's next announcement or
heartbeat of its discovery data, which Fast DDS (the default middleware)
sends every 3 s. Measured here, on loopback, a fresh process saw a running
node after 0.1-3.7 s (12 tries; half of them over 0.6 s, when the node list
had long looked settled). So :func:`node_names_until` reads the graph until
what is looked for is seen (at once, then) or for :data:`DISCOVERY_TIMEOUT`
(one announcement period and a margin): the node runner (one node per name)
and ``catheter_sim`` (one suite per namespace) check against it.
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.node import Node

#: How long a check reads the graph when what it looks for is not there [s]: Fast DDS's 3 s
#: announcement and discovery-heartbeat period, plus a margin for a busy machine.
DISCOVERY_TIMEOUT = 4.0
#: How often the graph is read while waiting [s].
POLL = 0.05


def fully_qualified(name: str, namespace: str) -> str:
    """``/ns/name`` from a node's name and namespace (``/name`` in the root namespace)."""
    return f"{namespace.rstrip('/')}/{name}"


def node_names_until(
    node: Node,
    found: Callable[[list[str]], bool],
    stop: Callable[[], bool] | None = None,
    timeout: float = DISCOVERY_TIMEOUT,
) -> list[str]:
    """The fully qualified names of the nodes on ``node``'s graph (``node`` itself included, one
    entry per node: a name twice is two nodes), read until ``found(names)`` is true or for
    ``timeout`` [s].

    Parameters
    ----------
    node : Node
        The node whose view of the graph is read (its middleware updates it; no spinning needed).
    found : callable
        What is looked for: ends the wait as soon as it returns true for the names.
    stop : callable, optional
        Ends the wait early when it returns true (a stop signal while a node starts).
    timeout : float
        See :data:`DISCOVERY_TIMEOUT` [s].
    """
    deadline = time.monotonic() + timeout
    while True:
        names = sorted(fully_qualified(n, ns) for n, ns in node.get_node_names_and_namespaces())
        if found(names) or time.monotonic() >= deadline or (stop is not None and stop()):
            return names
        time.sleep(POLL)
