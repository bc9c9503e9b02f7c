"""Benchmark of the node suite across processes, each figure beside a baseline measured in the same
run.

``python benchmarks/ros.py`` (``--quick``: a ~15 s smoke run) measures:

* **goal -> tendon_command latency** across processes: this process publishes
  ``configuration_goal`` (Fig. 8 goals, a small unique perturbation per
  sample) and timestamps the matching ``tendon_command``; beside it a bare
  rclpy echo process (this script again, ``python benchmarks/ros.py --echo``) that
  turns the same goal into a JointState of the same size on the same QoS.
  The three targets are interleaved sample by sample, so that they see the
  same machine.
* **slack_estimator sustained rate**: ``tendon_states`` readings (four
  tendons, some slack, a slow random walk) at increasing rates; delivered
  ``slack`` messages and reading -> slack latency, beside the bare echo of
  JointState -> JointState at the same rates.
* **where the time goes**: the nodes' callbacks called in-process (no DDS).
* **simulated drive real-time factor** at 1 kHz with four tendons, beside the
  catheter's tension computation (SlackSolver) and the spool servos alone.

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and one
``ROS_DOMAIN_ID`` for the run (the caller's, else ``10 + pid % 90``;
docs/architecture.md §6). The children are started and stopped by
:class:`catheter_control.tools.launcher.ProcessGroup`, the launcher's own
process handling. The machine is shared and noisy: nothing here asserts a
timing, the targets block only says met or MISS.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

import catheter_control
from catheter_control.model.scenarios import fig8_goal
from catheter_control.tools.launcher import ProcessGroup

from common import readings

#: Targets of the issue (§9).
TARGETS = {"latency_p99_ratio": 1.5, "slack_rate_hz": 1000.0, "rtf": 2.0}

#: Namespaces of the child processes (one process each).
ECHO_NS = "/bench_echo"
COMMAND_NS = "/bench_command"
COMMAND_SLOW_NS = "/bench_command_slow"
ESTIMATOR_NS = "/bench_estimator"

_NS = 1_000_000_000


def harness_qos(qos):
    """``qos`` with a deep history, for this process's readers of the nodes' outputs.

    The harness is measuring equipment: a reader history as shallow as the
    nodes' (sensor data: 5) would drop replies whenever *this* process is
    descheduled for a few periods, and count them against the node. Depth is
    not part of QoS matching, so the deep reader matches the same publishers.
    """
    from rclpy.qos import QoSProfile

    deep = QoSProfile(depth=1000)
    deep.reliability, deep.durability, deep.history = qos.reliability, qos.durability, qos.history
    return deep


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of process ``pid`` so far (Linux ``/proc``; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


# ----------------------------------------------------------------- settings
@dataclass(frozen=True)
class Settings:
    """What one run measures.

    Attributes
    ----------
    samples : int
        Latency samples per target (after ``warmup``).
    warmup : int
        Latency samples sent first and not counted (discovery, caches, JIT-free but cold paths).
    latency_rate : float
        Goals per second per target [Hz].
    rates : tuple of float
        tendon_states rates tried [Hz], increasing.
    rate_duration : float
        Seconds of readings per window [s].
    windows : int
        Windows per rate and path (node and baseline alternate).
    sim_seconds : float
        Simulated seconds of each simulator loop [s].
    """

    samples: int = 500
    warmup: int = 50
    latency_rate: float = 100.0
    rates: tuple[float, ...] = (250.0, 500.0, 1000.0, 2000.0, 4000.0)
    rate_duration: float = 1.0
    windows: int = 3
    sim_seconds: float = 10.0


QUICK = Settings(
    samples=100, warmup=20, rates=(250.0, 1000.0), rate_duration=0.5, windows=2, sim_seconds=2.0
)


def bench_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of every process of the run: loopback discovery, one domain id, this source
    tree.

    The caller's ``ROS_DOMAIN_ID`` is kept (as ``make`` and ``catheter_sim``
    do); without one, ``10 + pid % 90``. ``PYTHONPATH`` puts the copy of
    ``catheter_control`` this process imported first, so the children run the
    code being measured and not another installed copy.
    """
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 90)
    root = str(Path(catheter_control.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(
        [root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    )
    env["PYTHONUNBUFFERED"] = "1"
    return env


# ------------------------------------------------------------ the echo node
def echo_node_class():
    """The bare echo node class (imported lazily: ``--help`` and the sim section need no rclpy)."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from catheter_control.model import BeamConfigurationModel, default_parameters
    from catheter_control.ros.interface import (
        CONFIGURATION_GOAL,
        SLACK,
        TENDON_COMMAND,
        TENDON_STATES,
    )

    class BenchEcho(Node):
        """The baseline: what rclpy + DDS cost on the real paths, with no work in between.

        ``configuration_goal`` (Float64MultiArray, reliable depth 10) ->
        ``tendon_command`` (JointState: tendon names, position = the goal's
        first n values, effort = the same; the size of the real command), and
        ``tendon_states`` (JointState, sensor data) -> ``slack`` (JointState,
        header copied, the size of the real slack message).
        """

        def __init__(self, **kwargs) -> None:
            super().__init__("bench_echo", **kwargs)
            self.names = list(BeamConfigurationModel(default_parameters()).tendon_names)
            n = len(self.names)
            self.n = n
            # The interface's names, types and QoS: the same paths as the nodes under test.
            self.command_pub = self.create_publisher(
                TENDON_COMMAND.type, TENDON_COMMAND.name, TENDON_COMMAND.qos
            )
            self.slack_pub = self.create_publisher(SLACK.type, SLACK.name, SLACK.qos)
            self.create_subscription(
                CONFIGURATION_GOAL.type,
                CONFIGURATION_GOAL.name,
                self.on_goal,
                CONFIGURATION_GOAL.qos,
            )
            self.create_subscription(
                TENDON_STATES.type, TENDON_STATES.name, self.on_states, TENDON_STATES.qos
            )

        def on_goal(self, msg: Float64MultiArray) -> None:
            out = JointState()
            out.header.stamp = self.get_clock().now().to_msg()  # the real node stamps too
            out.name = self.names
            out.position = msg.data[: self.n]
            out.effort = msg.data[: self.n]
            self.command_pub.publish(out)

        def on_states(self, msg: JointState) -> None:
            out = JointState()
            out.header = msg.header
            out.name = self.names
            out.position = msg.position
            out.effort = msg.position
            self.slack_pub.publish(out)

    return BenchEcho


def echo_main(args: Sequence[str]) -> int:
    """``python benchmarks/ros.py --echo --ros-args ...``: run the echo node like the real nodes
    run."""
    from catheter_control.ros.runner import run

    return run(echo_node_class(), "bench_echo", list(args))


# ------------------------------------------------------- child processes
class Children(ProcessGroup):
    """The processes of one run, on the launcher's :class:`ProcessGroup`: logs in a temporary
    directory.

    Parameters
    ----------
    env : dict
        Environment of every child (:func:`bench_environment`).
    """

    def __init__(self, env: dict[str, str]) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="bench_ros_")
        # No stdin: a child never competes with the terminal.
        super().__init__(env, log_dir=self._dir.name, stdin=subprocess.DEVNULL)

    def start_node(
        self,
        name: str,
        command: Sequence[str],
        namespace: str,
        parameters: dict[str, str] | None = None,
    ) -> None:
        """Start ``COMMAND --ros-args -r __ns:=NAMESPACE [-p name:=value ...]`` as ``name``."""
        cmd = [*command, "--ros-args", "-r", f"__ns:={namespace}"]
        for key, value in (parameters or {}).items():
            cmd += ["-p", f"{key}:={value}"]
        self.start(name, cmd)

    def close(self) -> None:
        """Stop every child (SIGINT, SIGTERM, SIGKILL, 5 s apart) and remove the logs."""
        try:
            self.stop_all(timeout=5.0)
        finally:
            self._dir.cleanup()


# ----------------------------------------------------------- statistics
def percentiles_us(latencies_ns: np.ndarray) -> dict[str, float]:
    """p50, p99, max [µs] and the count of ``latencies_ns``."""
    if latencies_ns.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
    us = latencies_ns / 1e3
    return {
        "p50": float(np.percentile(us, 50)),
        "p99": float(np.percentile(us, 99)),
        "max": float(us.max()),
        "n": int(us.size),
    }


def sample_goals(model, count: int) -> np.ndarray:
    """``count`` Fig. 8 goals, each unique: + k·1e-3 1/m on kappa_x of the proximal and the distal
    section.

    The distal one changes the command (so each command can be matched to its
    goal); the proximal one changes ``data[0]`` (so each echo can).
    """
    goals = np.tile(fig8_goal(model), (count, 1))
    bump = 1e-3 * np.arange(1, count + 1)
    goals[:, 0] += bump
    goals[:, 6] += bump
    return goals


def match_first(received: list[tuple[int, Sequence[float]]], expected: np.ndarray) -> np.ndarray:
    """Arrival time [ns] of the first message matching each row of ``expected`` (-1 if none
    arrived).

    A message matches the row nearest to its positions if it is within a
    quarter of the smallest spacing between rows; later matches of the same
    row (periodic re-publishes of the same command) are ignored.
    """
    spacing = np.abs(np.diff(expected, axis=0)).max(axis=1).min() if len(expected) > 1 else 1.0
    tol = 0.25 * spacing
    arrival = np.full(len(expected), -1, dtype=np.int64)
    for t, position in received:
        distance = np.abs(expected - np.asarray(position)).max(axis=1)
        k = int(np.argmin(distance))
        if distance[k] < tol and arrival[k] < 0:
            arrival[k] = t
    return arrival


# -------------------------------------------------------------- the harness
@dataclass
class LatencyTarget:
    """One goal -> tendon_command path under test."""

    label: str
    namespace: str
    expected: np.ndarray  # positions each sample's reply carries, (N, n)
    pid: int = 0  # the process serving this path, for its CPU time
    received: list = field(default_factory=list)
    sent: np.ndarray | None = None
    cpu_s: float = math.nan  # CPU time of that process during the measurement [s]
    publisher: object = None
    subscription: object = None


@dataclass
class StreamTarget:
    """One tendon_states -> slack path under test."""

    label: str
    namespace: str
    pid: int
    received: list = field(default_factory=list)
    publisher: object = None
    subscription: object = None


@dataclass
class RateResult:
    """One stream of readings at one rate."""

    rate: float
    offered: float
    delivered: float
    latency: dict
    first_p50: float
    last_p50: float
    cpu_us: float  # CPU time of the node's process per reading [µs]
    delivered_median: float = math.nan  # over the windows at this rate, when several were run

    @property
    def growing(self) -> bool:
        """Latency grew over the stream: last-quarter p50 above 2 x first-quarter p50 + 0.5 ms."""
        return self.last_p50 > 2.0 * self.first_p50 + 500.0

    @property
    def sustained(self) -> bool:
        return self.delivered >= 0.99 and not self.growing


@contextlib.contextmanager
def no_gc():
    """The cyclic garbage collector off (everything alive frozen first) while a measurement runs.

    A full collection of this process's heap (rclpy, numpy, the model) takes
    tens of milliseconds: it would land on whichever sample happened to be in
    flight, a pause of the harness and not of the node under test. The
    children keep their collectors: their pauses are part of what is measured.
    """
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


class Harness:
    """This process's node and executor, publishing inputs and timestamping outputs.

    One node, one SingleThreadedExecutor, spun with ``spin_once`` between
    time-paced publishes; the same harness drives the node under test and
    its baseline, so its own cost is in both.
    """

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        rclpy.init(args=[])
        self.node = rclpy.create_node("bench_ros")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        self.rclpy.try_shutdown()

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.01))

    def spin_until(
        self, condition: Callable[[], bool], timeout: float, children: Children | None = None
    ) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            if children is not None:
                children.check()
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    # ------------------------------------------------------------- latency
    def latency(
        self, targets: list[LatencyTarget], goals: np.ndarray, rate: float, children: Children
    ) -> None:
        """Send ``goals`` to every target at ``rate`` each, interleaved, and record the replies."""
        from catheter_control.ros.conversions import configuration_message
        from catheter_control.ros.interface import CONFIGURATION_GOAL, TENDON_COMMAND

        for t in targets:
            t.publisher = self.node.create_publisher(
                CONFIGURATION_GOAL.type,
                f"{t.namespace}/{CONFIGURATION_GOAL.name}",
                CONFIGURATION_GOAL.qos,
            )
            # Only the arrival time and the payload in the callback: matching happens afterwards.
            t.subscription = self.node.create_subscription(
                TENDON_COMMAND.type,
                f"{t.namespace}/{TENDON_COMMAND.name}",
                lambda m, box=t.received: box.append((time.perf_counter_ns(), m.position)),
                harness_qos(TENDON_COMMAND.qos),
            )
        if not self.spin_until(
            lambda: all(
                t.publisher.get_subscription_count() > 0
                and t.subscription.get_publisher_count() > 0
                for t in targets
            ),
            30.0,
            children,
        ):
            raise RuntimeError(
                "latency: discovery did not complete in 30 s: "
                + ", ".join(
                    f"{t.namespace}: {t.publisher.get_subscription_count()} goal subscribers, "
                    f"{t.subscription.get_publisher_count()} command publishers"
                    for t in targets
                )
            )
        messages = [configuration_message(g) for g in goals]
        period = int(_NS / rate)
        k = len(targets)
        # One send at a time, k per period, the targets' order rotated every sample: no target
        # always follows the same other one (a systematic bias of the slot would otherwise land on
        # one target).
        schedule = sorted(
            (i * period + ((i + j) % k) * period // k, i, j)
            for i in range(len(goals))
            for j in range(k)
        )
        for t in targets:
            t.sent = np.zeros(len(goals), dtype=np.int64)
        spin = self.executor.spin_once
        cpu = [cpu_seconds(t.pid) for t in targets]
        with no_gc():
            t0 = time.perf_counter_ns() + 20_000_000
            for offset, i, j in schedule:
                due = t0 + offset
                while (now := time.perf_counter_ns()) < due:
                    spin(timeout_sec=(due - now) / _NS)
                target = targets[j]
                target.sent[i] = time.perf_counter_ns()
                target.publisher.publish(messages[i])
            self.spin_for(0.5)  # the last replies
        for t, c in zip(targets, cpu):
            t.cpu_s = cpu_seconds(t.pid) - c
        for t in targets:
            self.node.destroy_subscription(t.subscription)
            self.node.destroy_publisher(t.publisher)

    # --------------------------------------------------------- rate streams
    def open_stream(
        self, target: StreamTarget, names: list[str], first: list[float], children: Children
    ) -> None:
        """Create ``target``'s publisher and reader; send readings at 100 Hz until replies come
        back.

        The warm-up covers discovery of the best-effort path and the node's
        first OSQP set-up; the same publisher and reader serve every window.
        """
        from sensor_msgs.msg import JointState

        from catheter_control.ros.interface import SLACK, TENDON_STATES

        target.publisher = self.node.create_publisher(
            TENDON_STATES.type, f"{target.namespace}/{TENDON_STATES.name}", TENDON_STATES.qos
        )
        box = target.received
        # A reply is matched to its reading by the header stamp, which the nodes copy (frame_id
        # they may not).
        target.subscription = self.node.create_subscription(
            SLACK.type,
            f"{target.namespace}/{SLACK.name}",
            lambda m: box.append(
                (time.perf_counter_ns(), m.header.stamp.sec * _NS + m.header.stamp.nanosec)
            ),
            harness_qos(SLACK.qos),
        )
        msg = JointState()
        msg.name = names
        msg.position = first  # stamp 0: never one of a window's
        deadline = time.monotonic() + 30.0
        while len(box) < 10 and time.monotonic() < deadline:
            children.check()
            target.publisher.publish(msg)
            self.spin_for(0.01)
        if len(box) < 10:
            raise RuntimeError(
                f"{target.namespace}: no slack messages within 30 s of tendon_states"
            )
        self.spin_for(0.1)

    def close_stream(self, target: StreamTarget) -> None:
        self.node.destroy_subscription(target.subscription)
        self.node.destroy_publisher(target.publisher)

    def stream(
        self,
        target: StreamTarget,
        readings: list[list[float]],
        names: list[str],
        rate: float,
        duration: float,
    ) -> RateResult:
        """One window: ``readings`` to ``target`` at ``rate`` for ``duration`` [s]; count and time
        ``slack``.

        Time-based pacing in a tight loop (spin_once until the next send is
        due); each reading's ``header.stamp`` is its send time (unique: this
        process's monotonic clock), which the nodes copy to their reply, so a
        reply is matched to its reading and a late one from an earlier window
        to none.
        """
        from sensor_msgs.msg import JointState

        received = target.received
        received.clear()
        msg = JointState()
        msg.name = names
        count = max(4, int(rate * duration))
        period = _NS / rate
        sent = np.zeros(count, dtype=np.int64)
        spin = self.executor.spin_once
        publish = target.publisher.publish
        m = len(readings)
        cpu = cpu_seconds(target.pid)
        with no_gc():
            t0 = time.perf_counter_ns() + 5_000_000
            i = 0
            while i < count:
                now = time.perf_counter_ns()
                due = t0 + int(i * period)
                if now < due:
                    spin(timeout_sec=(due - now) / _NS)
                    continue
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, _NS)
                msg.position = readings[i % m]
                publish(msg)
                sent[i] = now
                i += 1
                if now - due > period:
                    spin(timeout_sec=0.0)  # behind: take a reply between sends rather than burst
            self.spin_for(
                0.15
            )  # the last replies; later ones carry stamps the next window never sent
        cpu = cpu_seconds(target.pid) - cpu

        index_of = {int(t): i for i, t in enumerate(sent)}
        arrival = np.full(count, -1, dtype=np.int64)
        for t, stamp in received:
            index = index_of.get(stamp)
            if index is not None and arrival[index] < 0:
                arrival[index] = t
        got = arrival >= 0
        latency = (arrival - sent)[got]
        quarter = max(1, count // 4)
        first = (arrival[:quarter] - sent[:quarter])[got[:quarter]]
        last = (arrival[-quarter:] - sent[-quarter:])[got[-quarter:]]
        span = (sent[-1] - sent[0]) / _NS
        return RateResult(
            rate=rate,
            offered=(count - 1) / span if span > 0 else math.nan,
            delivered=float(got.mean()),
            latency=percentiles_us(latency),
            first_p50=percentiles_us(first)["p50"],
            last_p50=percentiles_us(last)["p50"],
            cpu_us=cpu / count * 1e6,
        )


# ------------------------------------------------------------- sections
def measure_latency(
    harness: Harness, children: Children, model, settings: Settings
) -> dict[str, dict]:
    from catheter_control.model import InverseKinematics

    goals = sample_goals(model, settings.warmup + settings.samples)
    n = model.n_tendons
    # The same IK as the node's defaults, so each reply can be matched to its goal by its
    # positions.
    ik = InverseKinematics(model)
    commands = np.array([ik.solve(g).displacements for g in goals])
    targets = [
        LatencyTarget(
            "bare rclpy echo (2 processes)",
            ECHO_NS,
            goals[:, :n].copy(),
            children.pid("bench_echo"),
        ),
        LatencyTarget(
            "configuration_command (command_rate 100 Hz)",
            COMMAND_NS,
            commands,
            children.pid("configuration_command"),
        ),
        LatencyTarget(
            "configuration_command (command_rate 1 Hz)",
            COMMAND_SLOW_NS,
            commands,
            children.pid("configuration_command_slow"),
        ),
    ]
    harness.latency(targets, goals, settings.latency_rate, children)
    results = {}
    for t in targets:
        arrival = match_first(t.received, t.expected)[settings.warmup :]
        sent = t.sent[settings.warmup :]
        got = arrival >= 0
        results[t.label] = percentiles_us((arrival - sent)[got])
        results[t.label]["lost"] = int((~got).sum())
        results[t.label]["cpu_us"] = t.cpu_s / len(goals) * 1e6
        if not got.any():
            raise RuntimeError(f"latency: no reply matched from {t.namespace}")
    return results


def stream_readings(model, count: int = 1000) -> list[list[float]]:
    """Encoder readings with slack, a slow random walk there and back (no jump when the stream
    wraps)."""
    walk = readings(model, count // 2, seed=2, stream=True)
    return [y.tolist() for y in walk + walk[::-1]]


def measure_rates(
    harness: Harness, children: Children, model, settings: Settings
) -> dict[str, list[RateResult]]:
    """Per rate, ``settings.windows`` windows per path, node and baseline alternating; the best
    window each.

    Best, not mean: on a shared machine a window is only ever made worse by
    the neighbours, and the question is what the node can carry. The median
    delivered fraction is kept beside it.
    """
    readings = stream_readings(model)
    names = list(model.tendon_names)
    targets = [
        StreamTarget("bare rclpy echo", ECHO_NS, children.pid("bench_echo")),
        StreamTarget("slack_estimator", ESTIMATOR_NS, children.pid("slack_estimator")),
    ]
    results: dict[str, list[RateResult]] = {t.label: [] for t in targets}
    try:
        for t in targets:
            harness.open_stream(t, names, readings[0], children)
        for rate in settings.rates:
            windows: dict[str, list[RateResult]] = {t.label: [] for t in targets}
            for _ in range(settings.windows):
                for t in targets:
                    children.check()
                    windows[t.label].append(
                        harness.stream(t, readings, names, rate, settings.rate_duration)
                    )
            for label, runs in windows.items():
                best = max(runs, key=lambda x: (x.sustained, x.delivered, -x.latency["p99"]))
                best.delivered_median = float(np.median([x.delivered for x in runs]))
                results[label].append(best)
    finally:
        for t in targets:
            if t.publisher is not None:
                harness.close_stream(t)
    return results


def time_calls(call: Callable[[int], object], count: int) -> float:
    """Median time of one call [µs] over ``count`` calls; ``call(i)`` gets the call index."""
    times = np.empty(count)
    for i in range(count):
        start = time.perf_counter_ns()
        call(i)
        times[i] = time.perf_counter_ns() - start
    return float(np.median(times) / 1e3)


def measure_inprocess(model, settings: Settings) -> dict[str, float]:
    """The nodes' callbacks called directly (this process, no executor, no subscriber): their own
    cost."""
    from sensor_msgs.msg import JointState

    from catheter_control.model import InverseKinematics
    from catheter_control.nodes.configuration_command import ConfigurationCommand
    from catheter_control.nodes.slack_estimator import SlackEstimator
    from catheter_control.ros.conversions import configuration_message

    count = max(200, settings.samples)
    goals = sample_goals(model, count)
    messages = [configuration_message(g) for g in goals]
    readings = stream_readings(model)
    states = []
    for y in readings:
        msg = JointState()
        msg.name = list(model.tendon_names)
        msg.position = y
        states.append(msg)
    ik = InverseKinematics(model)
    f = {}
    f["ik"] = time_calls(lambda i: ik.solve(goals[i]).displacements, count)
    f["ik_predicted"] = time_calls(lambda i: ik.solve(goals[i]).predicted, count)
    ns = "/bench_inprocess"
    command = ConfigurationCommand(namespace=ns)
    estimator = SlackEstimator(namespace=ns)
    echo = echo_node_class()(namespace=ns + "_echo")
    try:
        f["on_goal"] = time_calls(lambda i: command.on_goal(messages[i]), count)
        f["on_timer"] = time_calls(lambda i: command.on_timer(), count)
        f["echo_on_goal"] = time_calls(lambda i: echo.on_goal(messages[i]), count)
        f["on_states"] = time_calls(
            lambda i: estimator.on_states(states[i % len(states)]), 2 * count
        )
        f["echo_on_states"] = time_calls(
            lambda i: echo.on_states(states[i % len(states)]), 2 * count
        )
    finally:
        for node in (command, estimator, echo):
            node.destroy_node()
    return f


class _TimedCatheter:
    """A SimulatedCatheter that records the displacements it is asked about and the time it
    spends."""

    def __init__(self, catheter) -> None:
        self._catheter = catheter
        self.tendon_names = catheter.tendon_names
        self.model = catheter.model
        self.displacements: list[np.ndarray] = []
        self.ns = 0

    def state(self, displacements: np.ndarray):
        start = time.perf_counter_ns()
        out = self._catheter.state(displacements)
        self.ns += time.perf_counter_ns() - start
        self.displacements.append(np.array(displacements))
        return out


def measure_sim(model, settings: Settings) -> dict[str, float]:
    """Real-time factors of the simulated drive (1 kHz, four tendons) and of its parts."""
    from catheter_control.drive.sim import SimDriveBackend
    from catheter_control.model import InverseKinematics, SlackSolver
    from catheter_control.sim.catheter import LinearCatheter
    from catheter_control.sim.spool import SpoolParameters, SpoolServos

    spool = SpoolParameters(servo_rate=1000.0)
    command = InverseKinematics(model).solve(fig8_goal(model)).displacements
    zero = np.zeros(model.n_tendons)
    hold = 0.5  # s simulated per set-point
    steps = int(round(settings.sim_seconds / hold))

    def run(backend, per_step_read: bool) -> float:
        backend.enable()
        start = time.perf_counter()
        for k in range(steps):
            backend.write_setpoints(command if k % 2 == 0 else zero)
            if per_step_read:
                # What a drive node publishing at the servo rate does: 1 ms, read, 1 ms, read ...
                for _ in range(int(round(hold * spool.servo_rate))):
                    backend.advance(spool.dt)
                    backend.read()
            else:
                backend.advance(hold)
        wall = time.perf_counter() - start
        return backend.simulated_time / wall

    f = {"steps": steps * int(round(hold * spool.servo_rate))}
    f["rtf"] = run(SimDriveBackend(LinearCatheter(model), spool=spool), False)
    f["rtf_read"] = run(SimDriveBackend(LinearCatheter(model), spool=spool), True)
    timed = _TimedCatheter(LinearCatheter(model))
    instrumented = SimDriveBackend(timed, spool=spool)
    instrumented.enable()
    timed.ns, timed.displacements = 0, []
    start = time.perf_counter_ns()
    for k in range(steps):
        instrumented.write_setpoints(command if k % 2 == 0 else zero)
        instrumented.advance(hold)
    f["state_fraction"] = timed.ns / (time.perf_counter_ns() - start)
    # The tension computation alone, on the very displacements the servo loop produced.
    ys = timed.displacements
    solver = SlackSolver(model)
    start = time.perf_counter()
    for y in ys:
        solver.solve(y)
    f["rtf_solver"] = len(ys) * spool.dt / (time.perf_counter() - start)
    # The spool servos alone, against a constant load.
    servos = SpoolServos(model.n_tendons, spool)
    load = np.full(model.n_tendons, 0.5)
    start = time.perf_counter()
    for i in range(len(ys)):
        servos.integrate(command if (i // 500) % 2 == 0 else zero, load, spool.dt, True)
    f["rtf_spools"] = len(ys) * spool.dt / (time.perf_counter() - start)
    return f


# ---------------------------------------------------------------- report
def _fmt(value: float, digits: int = 0) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else f"{value:.{digits}f}"
    )


def report_latency(results: dict[str, dict], settings: Settings) -> float:
    print(
        f"\n== goal -> tendon_command latency across processes ({settings.samples} samples "
        "per path at "
        f"{settings.latency_rate:g} Hz, after {settings.warmup} warm-up; interleaved) =="
    )
    row = "  {:<46}{:>9}{:>9}{:>9}{:>6}{:>14}"
    print(row.format("path", "p50 µs", "p99 µs", "max µs", "lost", "CPU µs/goal"))
    for label, s in results.items():
        print(
            row.format(
                label, _fmt(s["p50"]), _fmt(s["p99"]), _fmt(s["max"]), s["lost"], _fmt(s["cpu_us"])
            )
        )
    labels = list(results)
    base = results[labels[0]]
    ratio = results[labels[1]]["p99"] / base["p99"]
    print(
        f"  p99 ratio configuration_command / bare echo: {ratio:.2f} "
        f"(command_rate 1 Hz: {results[labels[2]]['p99'] / base['p99']:.2f}); "
        f"p50 ratio {results[labels[1]]['p50'] / base['p50']:.2f}"
    )
    return ratio


def highest_sustained(rows: list[RateResult]) -> float:
    """The highest rate up to which every rate tried was sustained (0 if the lowest was not)."""
    best = 0.0
    for r in rows:
        if not r.sustained:
            break
        best = r.rate
    return best


def report_rates(results: dict[str, list[RateResult]], settings: Settings) -> dict[str, float]:
    print(
        f"\n== tendon_states -> slack: sustained rate (best of {settings.windows} windows of "
        f"{settings.rate_duration:g} s per rate and path; sustained = >= 99 % delivered and "
        f"last-quarter p50 <= 2 x first-quarter p50 + 0.5 ms) =="
    )
    row = "  {:<16}{:>8}{:>9}{:>11}{:>8}{:>8}{:>8}{:>8}{:>8}{:>8}  {}"
    print(
        row.format(
            "node",
            "rate Hz",
            "offered",
            "delivered",
            "median",
            "p50 µs",
            "p99 µs",
            "q1 p50",
            "q4 p50",
            "CPU µs",
            "",
        )
    )
    best = {}
    for rows in zip(*results.values()):
        for label, r in zip(results, rows):
            verdict = (
                "sustained" if r.sustained else ("latency growing" if r.growing else "dropping")
            )
            print(
                row.format(
                    label,
                    _fmt(r.rate),
                    _fmt(r.offered),
                    f"{100 * r.delivered:.1f} %",
                    f"{100 * r.delivered_median:.1f}",
                    _fmt(r.latency["p50"]),
                    _fmt(r.latency["p99"]),
                    _fmt(r.first_p50),
                    _fmt(r.last_p50),
                    _fmt(r.cpu_us),
                    verdict,
                )
            )
    for label, rows in results.items():
        best[label] = highest_sustained(rows)
    print(
        "  highest sustained rate (every rate up to it sustained): "
        + ", ".join(f"{label} {_fmt(v)} Hz" for label, v in best.items())
    )
    print(
        "  median = median delivered % over the windows; q1/q4 p50 = first/last quarter of "
        "the window; "
        "CPU µs = CPU time of the node's process per reading (/proc)"
    )
    return best


def report_inprocess(f: dict[str, float], latency: dict[str, dict], settings: Settings) -> None:
    print("\n== where the time goes: node callbacks called in-process (no DDS, no executor) ==")
    row = "  {:<62}{:>10}   {}"
    print(row.format("call", "µs/call", "beside"))
    print(row.format("InverseKinematics.solve (eq. 9)", _fmt(f["ik"], 1), ""))
    print(
        row.format("  ... + slack-aware prediction (SlackSolver)", _fmt(f["ik_predicted"], 1), "")
    )
    print(
        row.format(
            "configuration_command.on_goal (IK, 2 messages, diagnostics)",
            _fmt(f["on_goal"], 1),
            f"echo.on_goal {_fmt(f['echo_on_goal'], 1)} µs",
        )
    )
    # The running node's cost of a re-publish tick: CPU per goal period at command_rate 100 Hz
    # minus 1 Hz.
    fast, slow = (latency[k]["cpu_us"] for k in list(latency)[1:3])
    ticks = 100.0 / settings.latency_rate
    print(
        row.format(
            "configuration_command.on_timer (re-publish)",
            _fmt(f["on_timer"], 1),
            f"x 100 Hz = {f['on_timer'] / 100:.1f} % of a core in-process; as a process "
            f"~{(fast - slow) / ticks:.0f} µs CPU per tick = {(fast - slow) / ticks / 100:.1f} %",
        )
    )
    print(
        row.format(
            "slack_estimator.on_states (SlackSolver, 2 messages)",
            _fmt(f["on_states"], 1),
            f"echo.on_states {_fmt(f['echo_on_states'], 1)} µs; "
            f"ceiling {1e6 / f['on_states']:.0f} Hz before executor and DDS",
        )
    )


def report_sim(f: dict[str, float], settings: Settings) -> None:
    print(
        f"\n== simulated drive: real-time factor at 1 kHz, 4 tendons, {settings.sim_seconds:g} "
        "s simulated "
        f"({f['steps']} servo steps; Fig. 8 command and back every 0.5 s) =="
    )
    row = "  {:<62}{:>8}   {}"
    print(row.format("loop", "RTF", "beside"))
    print(
        row.format(
            "SimDriveBackend on LinearCatheter, advance(0.5 s)",
            _fmt(f["rtf"], 1),
            f"{1e6 / (f['rtf'] * 1000):.1f} µs per servo step; "
            f"{100 * f['state_fraction']:.0f} % of it in catheter.state()",
        )
    )
    print(row.format("  the same, advance(1 ms) + read() every step", _fmt(f["rtf_read"], 1), ""))
    print(
        row.format(
            "  tensions alone: SlackSolver.solve on the same displacements",
            _fmt(f["rtf_solver"], 1),
            f"{1e6 / (f['rtf_solver'] * 1000):.1f} µs per step",
        )
    )
    print(
        row.format(
            "  spool servos alone (SpoolServos.integrate, constant load)",
            _fmt(f["rtf_spools"], 1),
            f"{1e6 / (f['rtf_spools'] * 1000):.1f} µs per step",
        )
    )


def report_targets(ratio: float, best: dict[str, float], rtf: float) -> None:
    print("\n== targets ==")
    row = "  {:<58}{:>12}   {}"
    checks = [
        (
            "goal -> tendon_command p99 <= 1.5 x bare echo p99",
            f"{ratio:.2f} x",
            ratio <= TARGETS["latency_p99_ratio"],
            "",
        ),
        (
            "slack_estimator sustains 1 kHz tendon_states",
            f"{_fmt(best['slack_estimator'])} Hz",
            best["slack_estimator"] >= TARGETS["slack_rate_hz"],
            f"bare echo sustained {_fmt(best['bare rclpy echo'])} Hz in the same run",
        ),
        (
            "simulated drive real-time factor >= 2 (1 kHz, 4 tendons)",
            f"{rtf:.1f}",
            rtf >= TARGETS["rtf"],
            "",
        ),
    ]
    for text, value, met, beside in checks:
        print(row.format(text, value, "met " if met else "MISS", beside).rstrip())


# ------------------------------------------------------------------ main
def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--echo" in argv:
        rest = [a for a in argv if a != "--echo"]
        return echo_main([sys.argv[0]] + rest)
    parser = argparse.ArgumentParser(
        prog="python benchmarks/ros.py", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--quick", action="store_true", help="a ~15 s smoke run: fewer samples, two rates"
    )
    parser.add_argument("--samples", type=int, help="latency samples per path")
    parser.add_argument(
        "--rates", type=float, nargs="+", metavar="HZ", help="tendon_states rates to try"
    )
    parser.add_argument(
        "--echo", action="store_true", help="run the bare echo node (used by the benchmark itself)"
    )
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else Settings()
    if args.samples:
        settings = Settings(**{**settings.__dict__, "samples": args.samples})
    if args.rates:
        settings = Settings(**{**settings.__dict__, "rates": tuple(sorted(args.rates))})

    env = bench_environment()
    os.environ.update(
        {k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}
    )  # this process too
    from catheter_control.model import BeamConfigurationModel, default_parameters

    model = BeamConfigurationModel(default_parameters())
    started = time.monotonic()
    print(
        f"bench_ros: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST "
        f"RMW={env.get('RMW_IMPLEMENTATION', 'default')}; {os.cpu_count()} cores; "
        f"default catheter: {model.n_sections} sections, {model.n_tendons} tendons",
        flush=True,
    )
    children = Children(env)
    harness = None
    try:

        def node(name: str) -> list[str]:
            return [sys.executable, "-m", f"catheter_control.nodes.{name}"]

        # The echo is this very script, by path: it is not part of the installed package.
        children.start_node(
            "bench_echo", [sys.executable, str(Path(__file__).resolve()), "--echo"], ECHO_NS
        )
        children.start_node("configuration_command", node("configuration_command"), COMMAND_NS)
        children.start_node(
            "configuration_command_slow",
            node("configuration_command"),
            COMMAND_SLOW_NS,
            parameters={"command_rate": "1.0"},
        )
        children.start_node("slack_estimator", node("slack_estimator"), ESTIMATOR_NS)
        harness = Harness()
        latency = measure_latency(harness, children, model, settings)
        # The command nodes re-publish at 100 Hz: stopped before the rate streams so they do not
        # load them.
        children.stop("configuration_command", timeout=5.0)
        children.stop("configuration_command_slow", timeout=5.0)
        ratio = report_latency(latency, settings)
        rates = measure_rates(harness, children, model, settings)
        best = report_rates(rates, settings)
    except RuntimeError as exc:
        print(f"bench_ros: error: {exc}", file=sys.stderr)
        return 1
    finally:
        children.close()
        if harness is not None:
            harness.close()
    # With no node running: the machine is as quiet as it gets for the in-process figures.
    inprocess = _inprocess_with_rclpy(model, settings)
    report_inprocess(inprocess, latency, settings)
    sim = measure_sim(model, settings)
    report_sim(sim, settings)
    report_targets(ratio, best, sim["rtf"])
    print(f"\nbench_ros: {time.monotonic() - started:.0f} s", flush=True)
    return 0


def _inprocess_with_rclpy(model, settings: Settings) -> dict[str, float]:
    """:func:`measure_inprocess` inside its own rclpy init/shutdown."""
    import rclpy

    rclpy.init(args=[])
    try:
        return measure_inprocess(model, settings)
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
