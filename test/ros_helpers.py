"""In-process ROS test helpers: one context, one executor, bounded ``spin_once`` loops."""

from __future__ import annotations

import contextlib
import time
from typing import Callable, Iterator

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn


class RosHarness:
    """A private rclpy context with one executor; nodes are added and spun with ``spin_once``."""

    def __init__(self, args: list[str] | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(args=args, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node, activate: bool = True):
        """Add ``node`` to the executor; a lifecycle node (``tendon_drive``) is configured and
        activated,
        as ``catheter_sim`` does, unless ``activate`` is False (it stays unconfigured)."""
        self.nodes.append(node)
        self.executor.add_node(node)
        if activate and isinstance(node, LifecycleNode):
            assert (
                node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            ), node.diagnostics.message
            assert (
                node.trigger_activate() == TransitionCallbackReturn.SUCCESS
            ), node.diagnostics.message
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
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` [s] passes; returns whether it
    held."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return condition()


@contextlib.contextmanager
def private_nodes(namespace: str, *names: str) -> Iterator[tuple]:
    """``(executor, node, ...)``: a private context with one executor and plain nodes ``names`` in
    ``namespace``."""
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


#: The default catheter's tendons (config/catheter.yaml).
TENDONS = ("tendon_0", "tendon_1", "tendon_2", "tendon_3")


def call_service(harness: RosHarness, node, srv_type, name: str, request):
    """Call ``/tendon_drive/<name>`` from ``node`` once the service is ready; the response."""
    client = node.create_client(srv_type, f"/tendon_drive/{name}")
    assert harness.spin_until(client.service_is_ready)
    future = client.call_async(request)
    assert harness.spin_until(future.done)
    return future.result()


class DriveProbe:
    """A node that commands ``tendon_drive`` and collects its tendon_states, clouds and
    diagnostics."""

    def __init__(self, harness: RosHarness, name: str = "drive_probe") -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState, PointCloud2

        from catheter_control.ros.interface import (
            DIAGNOSTICS,
            SENSOR_QOS,
            TENDON_COMMAND,
            TENDON_STATES,
            VISION_POINTS,
        )

        self._joint_state = JointState
        self.h = harness
        self.node = harness.node(name)
        self.command = self.node.create_publisher(
            JointState, TENDON_COMMAND.name, TENDON_COMMAND.qos
        )
        self.states: list = []
        self.clouds: list = []
        self.diagnostics: list = []
        self.node.create_subscription(
            JointState, TENDON_STATES.name, self.states.append, SENSOR_QOS
        )
        self.node.create_subscription(
            PointCloud2, VISION_POINTS.name, self.clouds.append, SENSOR_QOS
        )
        self.node.create_subscription(
            DiagnosticArray, DIAGNOSTICS.name, self.diagnostics.append, DIAGNOSTICS.qos
        )

    def send(self, positions, names=TENDONS) -> None:
        self.command.publish(
            self._joint_state(name=list(names), position=[float(p) for p in positions])
        )

    def call(self, srv_type, name: str, request):
        return call_service(self.h, self.node, srv_type, name, request)

    def connected(self) -> bool:
        return self.h.spin_until(lambda: self.command.get_subscription_count() > 0)

    def settle(self, target, tolerance: float, timeout: float = 5.0) -> bool:
        """Spin until the newest encoder reading is within ``tolerance`` [m] of ``target``."""

        def close():
            return self.states and np.all(
                np.abs(np.array(self.states[-1].position) - target) <= tolerance
            )

        return self.h.spin_until(close, timeout)


class RecordingLogger:
    """A node's logger, stood in for (``monkeypatch.setattr(node, "get_logger", lambda:
    recorder)``): records the
    WARN and ERROR lines it is given, and passes every call on."""

    def __init__(self, logger) -> None:
        self.logger, self.warnings, self.errors = logger, [], []

    def warning(self, message, **kwargs):
        self.warnings.append(message)
        return self.logger.warning(message, **kwargs)

    def error(self, message, **kwargs):
        self.errors.append(message)
        return self.logger.error(message, **kwargs)

    def __getattr__(self, name):
        return getattr(self.logger, name)


def read_bag(path) -> dict[str, list]:
    """Deserialized messages per topic, in order, read back with rosbags' Reader and the Jazzy type
    store (an
    independent reader of what the recorder wrote)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype)
            )
    return out
