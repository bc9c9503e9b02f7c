"""tendon_drive's reports: a refused command named under its own topic, the achieved publish rate
counted
over the node's clock (defects found in review, issue 8; each test failed before its fix)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from sensor_msgs.msg import JointState

from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.interface import SENSOR_STREAM_QOS, TENDON_COMMAND, TENDON_STATES


def test_a_refused_tendon_command_is_reported_under_its_own_topic(harness):
    node = harness.add(TendonDrive(context=harness.context))
    probe = harness.node("probe")
    pub = probe.create_publisher(JointState, TENDON_COMMAND.name, TENDON_COMMAND.qos)
    assert harness.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(JointState(name=["tendon_0"], position=[0.001]))
    assert harness.spin_until(lambda: node.rejected == 1)
    # was "tendon_command refused: tendon_states: missing tendons ..."
    assert node.diagnostics.message.startswith(
        "tendon_command refused: tendon_command: missing tendons"
    )
    assert "tendon_states" not in node.diagnostics.message


def test_the_achieved_publish_rate_is_messages_over_time(harness):
    """Was a smoothed mean of 1/dt, which overstates the rate when ticks come late (288-333 Hz for
    240-247 Hz).

    Checked on the node's own clock, whatever the machine's load: the rate reported is the number
    of messages published over a window of at least 1 s of ticks divided by that window's length,
    exactly."""
    node = harness.add(TendonDrive(context=harness.context))
    probe = harness.node("probe")
    stamps: list = []
    probe.create_subscription(
        JointState,
        TENDON_STATES.name,
        lambda msg: stamps.append(msg.header.stamp),
        SENSOR_STREAM_QOS,
    )
    deadline = time.monotonic() + 10.0
    while node.states_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(
            0.01
        )  # matched before the first tick (no spinning yet: no tick, no message lost)
    assert node.states_pub.get_subscription_count() > 0
    ticks: list[float] = []  # the node's steady time at each tick, as its rate counts it
    count = node._count_tick

    def recorded(
        now: float,
    ) -> None:  # the tick reads its clock more than once: record what is counted
        ticks.append(now)
        count(now)

    node._count_tick = recorded
    rates: list[float] = []  # every new achieved rate, as a window closes
    assert harness.spin_until(
        lambda: (node.achieved_rate in rates[-1:] or rates.append(node.achieved_rate))
        and len(set(rates) - {0.0}) >= 2,
        timeout=60.0,
    )
    assert float(node.diagnostics.values["publish_rate_achieved_hz"]) == pytest.approx(
        node.achieved_rate, rel=1e-5
    )
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS  # no more ticks
    assert harness.spin_until(lambda: len(stamps) == len(ticks), timeout=10.0), (
        len(stamps),
        len(ticks),
    )
    # one message per tick: the ticks are the messages, counted on the node's clock
    t = np.array(ticks)
    windows = set()
    for i in range(len(t)):  # a window opens at a tick and closes at the first tick >= 1 s later
        closing = np.flatnonzero(t[i:] - t[i] >= 1.0)
        if closing.size:
            j = i + int(closing[0])
            windows.add((j - i) / (t[j] - t[i]))
    reported = [r for r in rates if r > 0]
    assert all(r in windows for r in reported), (
        reported,
        sorted(windows)[:3],
        sorted(windows)[-3:],
    )
