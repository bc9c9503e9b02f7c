"""In-process ROS test helpers: one context, one executor, bounded ``spin_once`` loops."""

from __future__ import annotations

import contextlib
import time
from typing import Callable, Iterator

import rclpy
from rclpy.executors import SingleThreadedExecutor


class RosHarness:
    """A private rclpy context with one executor; nodes are added and spun with ``spin_once``."""

    def __init__(self, args: list[str] | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(args=args, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name: str):
        return self.add(rclpy.create_node(name, context=self.context))

    def spin_until(self, condition: Callable[[], bool], timeout: float = 5.0) -> bool:
        """Spin until ``condition()`` holds or ``timeout`` [s] passes; returns whether it held."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def spin_for(self, duration: float) -> None:
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.shutdown(context=self.context)


def spin_until(executor, condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` [s] passes; returns whether it held."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return condition()


@contextlib.contextmanager
def private_nodes(namespace: str, *names: str) -> Iterator[tuple]:
    """``(executor, node, ...)``: a private context with one executor and plain nodes ``names`` in ``namespace``."""
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = [rclpy.create_node(name, namespace=namespace, context=context) for name in names]
    for node in nodes:
        executor.add_node(node)
    try:
        yield (executor, *nodes)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=context)
