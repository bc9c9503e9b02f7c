"""tendon_drive's safety (issue 9) in-process: atomic parameter sets, steady clock and loop
watchdog, bumpless
holds under load, refusals and stale commands on /diagnostics."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from catheter_control.nodes.tendon_drive import TendonDrive

from ros_helpers import DriveProbe, RosHarness

NAMES = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]
LOADED = [
    0.0,
    0.0,
    0.0,
    0.01,
]  # tendon_3 pulled 10 mm: ~6 N, ~85 um of PD load error behind its set-point


def drive(harness, **overrides):
    params = [Parameter("torque_sensor_noise", value=0.0)] + [
        Parameter(k, value=v) for k, v in overrides.items()
    ]
    return harness.add(TendonDrive(context=harness.context, parameter_overrides=params))


# ------------------------------------------------------------------ 1. atomic parameter sets
LIVE = (
    "displacement_lower_limit",
    "displacement_upper_limit",
    "tension_limit",
    "command_timeout",
    "max_setpoint_speed",
    "kp",
    "kd",
    "publish_rate",
    "loop_timeout",
    "tension_feedforward",
)


def snapshot(node):
    """What the node says (its parameters) and what its objects enforce, side by side."""
    sup, spool = node.supervisor, node.backend.spool_parameters
    enforced = {
        "displacement_lower_limit": float(sup.lower_limits.max()),
        "displacement_upper_limit": float(sup.upper_limits.min()),
        "tension_limit": sup.tension_limit,
        "command_timeout": sup.command_timeout,
        "max_setpoint_speed": sup.max_speed,
        "kp": spool.kp,
        "kd": spool.kd,
        "publish_rate": 1e9 / node.tick_timer.timer_period_ns,
        "loop_timeout": node.loop_watchdog.timeout,
        "tension_feedforward": spool.tension_feedforward,
    }
    said = {name: node.get_parameter(name).value for name in LIVE}
    assert (
        float(sup.lower_limits.min()) == enforced["displacement_lower_limit"]
    )  # one limit for every tendon
    return said, enforced


def consistent(said, enforced):
    for name in LIVE:
        value = said[name]
        if name in ("command_timeout", "max_setpoint_speed") and value == 0:
            value = math.inf
        if isinstance(value, bool):
            assert enforced[name] is value, name
            continue
        assert enforced[name] == pytest.approx(value, rel=1e-12), name


MIXES = [
    pytest.param(
        [("tension_limit", 5.0), ("max_setpoint_speed", -1.0)], False, id="the-issue-call"
    ),
    pytest.param([("tension_limit", 5.0), ("kp", 100.0)], False, id="limit+unstable-kp"),
    pytest.param([("displacement_upper_limit", 0.01), ("kd", 1.0)], False, id="limit+unstable-kd"),
    pytest.param([("kp", 2.0), ("displacement_lower_limit", 0.03)], False, id="kp+lower>=upper"),
    pytest.param(
        [("displacement_lower_limit", 0.01), ("displacement_upper_limit", 0.005)],
        False,
        id="lower>upper-both-given",
    ),
    pytest.param(
        [("displacement_lower_limit", 0.004), ("displacement_upper_limit", 0.004)],
        False,
        id="lower==upper",
    ),
    pytest.param([("tension_limit", math.nan), ("kp", 2.0)], False, id="nan-limit+kp"),
    pytest.param([("tension_limit", 5.0), ("servo_rate", 500.0)], False, id="limit+read-only"),
    pytest.param(
        [("tension_limit", 5.0), ("command_timeout", "0.3")], False, id="limit+wrong-type"
    ),
    pytest.param(
        [("publish_rate", 2.0), ("tension_limit", 5.0)], False, id="rate-too-slow-for-loop_timeout"
    ),
    pytest.param(
        [
            ("tension_limit", 5.0),
            ("kp", 2.0),
            ("command_timeout", 0.3),
            ("max_setpoint_speed", 0.02),
        ],
        True,
        id="accepted-limits+gains",
    ),
    pytest.param(
        [("displacement_lower_limit", -0.002), ("displacement_upper_limit", 0.004), ("kd", 0.012)],
        True,
        id="accepted-limits-both",
    ),
    pytest.param(
        [("publish_rate", 10.0), ("loop_timeout", 0.5), ("command_timeout", 0.0)],
        True,
        id="accepted-rate+loop_timeout+no-watchdog",
    ),
    pytest.param(
        [("tension_feedforward", False), ("kp", 100.0)], False, id="feedforward+unstable-kp"
    ),
    pytest.param(
        [("tension_feedforward", False), ("tension_limit", 5.0)],
        True,
        id="accepted-feedforward-off+limit",
    ),
]


@pytest.mark.parametrize("changes, accepted", MIXES)
def test_an_atomic_set_applies_all_or_nothing(harness, changes, accepted):
    """Was: a refused set_parameters_atomically([tension_limit=5, max_setpoint_speed=-1]) left the
    supervisor at 5 N."""
    node = drive(harness)
    said_before, enforced_before = snapshot(node)
    consistent(said_before, enforced_before)
    result = node.set_parameters_atomically([Parameter(k, value=v) for k, v in changes])
    assert result.successful is accepted, result.reason
    said, enforced = snapshot(node)
    consistent(said, enforced)  # the node and its objects agree, whatever the outcome
    if accepted:
        for name, value in changes:
            assert said[name] == value
    else:
        assert result.reason  # names what was wrong
        assert said == said_before and enforced == enforced_before  # nothing changed, anywhere
    # and it holds in operation: the limit enforced is the limit the parameter says
    harness.spin_for(0.1)
    assert node.supervisor.tension_limit == node.get_parameter("tension_limit").value


def test_refused_set_names_the_parameters(harness):
    node = drive(harness)
    reason = node.set_parameters_atomically([Parameter("publish_rate", value=2.0)]).reason
    assert "loop_timeout" in reason and "publish_rate" in reason and "1.5 s at 2 Hz" in reason
    reason = node.set_parameters_atomically(
        [Parameter("kp", value=2.0), Parameter("displacement_lower_limit", value=0.03)]
    ).reason
    assert "displacement_lower_limit" in reason and "lower < upper" in reason


# ---------------------------------------------------------- 2. steady clock, loop watchdog
def test_use_sim_time_without_clock_does_not_stop_the_drive(harness):
    """Was: use_sim_time set live with no /clock stopped tendon_states, diagnostics, watchdog and
    tension checks."""
    node = drive(harness, command_timeout=0.2)
    probe = DriveProbe(harness, "drive_safety_probe")
    assert probe.connected()
    assert harness.spin_until(lambda: len(probe.states) > 10)
    assert node.set_parameters([Parameter("use_sim_time", value=True)])[0].successful
    assert node.get_clock().ros_time_is_active  # ROS time is now /clock's, and there is none
    states, diagnostics = len(probe.states), len(probe.diagnostics)
    # 250 Hz nominal (far fewer on a loaded machine, never none); diagnostics every second on the
    # steady clock
    assert harness.spin_until(
        lambda: len(probe.states) - states > 100 and len(probe.diagnostics) - diagnostics >= 2,
        timeout=30.0,
    )
    # the command watchdog still runs
    probe.send([1e-3] * 4)
    assert harness.spin_until(
        lambda: node.status is not None and node.status.stale_command, timeout=3.0
    )
    # and the tension check
    probe.send(LOADED)
    assert node.set_parameters([Parameter("tension_limit", value=2.0)])[0].successful
    assert harness.spin_until(lambda: node.supervisor.fault_reason == "tension_limit", timeout=3.0)
    assert node.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
    count = len(probe.states)
    assert harness.spin_until(lambda: len(probe.states) > count + 10)


def test_a_loop_that_is_not_spun_disables_the_motors(harness):
    node = drive(harness, loop_timeout=0.1)
    probe = DriveProbe(harness, "drive_safety_probe")
    assert harness.spin_until(lambda: len(probe.states) > 10) and node.backend.enabled
    time.sleep(1.0)  # nobody spins the executor: no tick for 10 timeouts
    assert not node.backend.enabled  # the watchdog thread did it, with the executor stopped
    assert harness.spin_until(
        lambda: node.diagnostics.level == "ERROR"
    )  # the next tick reports it
    assert node.supervisor.fault_reason == "loop_timeout"
    assert "loop_timeout 0.1 s" in node.diagnostics.values["fault_detail"]
    assert not probe.call(SetBool, "enable", SetBool.Request(data=True)).success  # latched
    assert probe.call(Trigger, "reset_fault", Trigger.Request()).success
    # a loop that runs is left alone: with a timeout a loaded host cannot miss (0.1 s it can: a
    # real stall)
    assert node.set_parameters([Parameter("loop_timeout", value=5.0)])[0].successful
    assert probe.call(SetBool, "enable", SetBool.Request(data=True)).success
    harness.spin_for(0.3)
    assert node.backend.enabled and node.supervisor.mode.name == "ENABLED"


def test_a_tick_held_up_by_a_busy_host_keeps_the_motors_on_and_is_reported(harness):
    """Was: with the default loop_timeout (0.25 s) the watchdog tripped in normal use on a busy
    host (two suites and two CPU-bound processes on two cores: ticks 0.33-0.47 s apart), latching
    loop_timeout mid-motion. Another callback of the same executor holds the tick up for 0.45 s;
    the default keeps the motors on."""
    node = drive(harness)  # the default loop_timeout
    probe = DriveProbe(harness, "drive_busy_probe")
    assert harness.spin_until(lambda: len(probe.states) > 10) and node.backend.enabled
    held = []

    # a callback of another node hogging the executor, as a cloud fit on a loaded host does
    def busy():
        if not held:
            held.append(time.monotonic())
            time.sleep(0.45)

    timer = probe.node.create_timer(0.01, busy)
    assert harness.spin_until(lambda: held)
    probe.node.destroy_timer(timer)
    assert harness.spin_until(
        lambda: float(node.diagnostics.values.get("longest_tick_gap_s", 0.0)) >= 0.45
    )
    assert (
        node.backend.enabled
        and node.supervisor.mode.name == "ENABLED"
        and not node.supervisor.fault_reason
    )
    assert node.diagnostics.values["loop_stalls"] == "0"


def test_a_blocked_tick_disables_the_motors(harness):
    node = drive(harness, loop_timeout=0.1)
    assert harness.spin_until(lambda: node.status is not None)
    advance, blocked = node.backend.advance, []

    def stuck(duration):  # one tick blocked for 0.6 s inside the backend
        if not blocked:
            blocked.append(node.backend.enabled)
            time.sleep(0.6)
        advance(duration)

    node.backend.advance = stuck
    assert harness.spin_until(lambda: blocked)
    assert blocked == [True]
    assert not node.backend.enabled
    assert harness.spin_until(lambda: node.supervisor.fault_reason == "loop_timeout")


# ------------------------------------------------------------------ 3, 4. bumpless holds under
# load
def settled(harness, node, probe, command=LOADED):
    assert probe.connected()
    probe.send(command)
    assert harness.spin_until(lambda: node.backend.setpoints[3] == command[3])
    harness.spin_for(0.3)  # the servo settles in ~25 ms of simulated time
    probe.send(command)
    harness.spin_for(0.05)


def test_watchdog_timeout_does_not_move_a_loaded_tendon(harness):
    node = drive(harness, command_timeout=0.3)
    probe = DriveProbe(harness, "drive_safety_probe")
    settled(harness, node, probe)
    count = node.backend.spool_parameters.count_displacement
    assert (
        node.backend.catheter_state().tensions[3] > 4.0
    )  # loaded: > 55 um of load error to release
    before = node.backend.true_displacements()
    assert harness.spin_until(
        lambda: node.status is not None and node.status.stale_command, timeout=3.0
    )
    harness.spin_for(0.3)
    assert np.abs(node.backend.true_displacements() - before).max() < count


def test_tension_fault_does_not_move_a_loaded_tendon(harness):
    node = drive(harness, command_timeout=0.0)
    probe = DriveProbe(harness, "drive_safety_probe")
    settled(harness, node, probe)
    count = node.backend.spool_parameters.count_displacement
    before = node.backend.true_displacements()
    assert node.set_parameters([Parameter("tension_limit", value=3.0)])[0].successful
    assert harness.spin_until(lambda: node.supervisor.fault_reason == "tension_limit")
    harness.spin_for(0.3)
    assert node.backend.enabled
    assert np.abs(node.backend.true_displacements() - before).max() < count


def test_a_commander_slower_than_the_watchdog_does_not_move_the_tendons(harness):
    """Was: stale and fresh alternated every cycle and the loaded tendon moved ~94 um each time."""
    node = drive(harness, command_timeout=0.5)
    probe = DriveProbe(harness, "drive_safety_probe")
    settled(harness, node, probe)
    assert node.set_parameters([Parameter("command_timeout", value=0.1)])[0].successful
    count = node.backend.spool_parameters.count_displacement
    before = node.backend.true_displacements()
    stale, worst = 0, 0.0
    for _ in range(6):  # a command every 0.25 s, 2.5 watchdog timeouts apart
        probe.send(LOADED)
        deadline = time.monotonic() + 0.25
        while time.monotonic() < deadline:
            harness.executor.spin_once(timeout_sec=0.01)
            stale += bool(node.status.stale_command)
            worst = max(worst, float(np.abs(node.backend.true_displacements() - before).max()))
    assert stale > 0  # it did flip to stale between commands
    assert worst < count


# ------------------------------------------------------------------ 6, 7. refusals and stale
# inputs
def test_the_last_refusal_stays_in_the_status(harness):
    """Was: overwritten within one tick; with the drive already WARN only a counter reached
    /diagnostics."""
    node = drive(harness)
    probe = DriveProbe(harness, "drive_safety_probe")
    assert probe.connected()
    probe.send([0.0, 0.0, 0.0, 0.5])  # clipped: the drive is WARN
    assert harness.spin_until(lambda: node.diagnostics.level == "WARN")
    probe.send([0.0, 0.0, 0.0], names=NAMES[:3])
    assert harness.spin_until(lambda: node.rejected == 1)
    harness.spin_for(0.5)  # a hundred ticks
    values = node.diagnostics.values
    assert values[
        "last_refused_command"
    ] == "tendon_command: missing tendons tendon_3; expected " + ", ".join(NAMES)
    assert 0.0 < float(values["last_refused_command_age_s"]) < 10.0
    assert (
        "tendon_command refused: tendon_command: missing tendons tendon_3"
        in node.diagnostics.message
    )
    assert "command clipped" in node.diagnostics.message  # the other warning is still said too
    # and it is what /diagnostics carries
    assert harness.spin_until(
        lambda: any(
            kv.key == "last_refused_command" and "missing tendons" in kv.value
            for msg in probe.diagnostics
            for st in msg.status
            if st.name == "tendon_drive"
            for kv in st.values
        ),
        timeout=3.0,
    )


def test_a_stopped_commander_is_reported_stale_by_name_and_age(harness):
    node = drive(harness, command_timeout=0.2)
    probe = DriveProbe(harness, "drive_safety_probe")
    assert probe.connected()
    probe.send([1e-3] * 4)
    assert harness.spin_until(
        lambda: node.status is not None and node.status.stale_command, timeout=3.0
    )
    harness.spin_for(0.3)
    assert node.diagnostics.level == "WARN"
    message = node.diagnostics.message
    assert "stale tendon_command: last " in message and " s ago, timeout 0.2 s" in message
    age = float(message.split("stale tendon_command: last ")[1].split(" s ago")[0])
    assert age > 0.2 + 0.3 * 0.5  # it had stopped for the timeout plus most of the wait
    assert float(node.diagnostics.values["command_age_s"]) >= age
    assert node.diagnostics.values["watchdog"] == "stale"


# ------------------------------------------------------------------ 5. shutdown order
def test_a_tick_on_a_context_shut_down_by_a_signal_is_no_estop():
    """Was: 'drive tick failed, e-stopped: RCLError(context invalid)' on a clean SIGTERM (a tick
    running while the signal handler shut the context down published on the dead context).

    rclpy's signal handler shuts the context down from C, without the Python on_shutdown callbacks;
    the raw handle's shutdown does the same, here in the middle of a tick (before its publish)."""
    import rclpy

    h = RosHarness()
    try:
        node = drive(h)
        assert h.spin_until(lambda: node.status is not None) and node.backend.enabled
        advance, shut = node.backend.advance, []

        def advance_then_signal(duration):
            advance(duration)
            if not shut:
                shut.append(True)
                h.context.handle.shutdown()  # what SIGTERM does, from the signal handler's thread

        node.backend.advance = advance_then_signal
        try:
            h.executor.spin_once(timeout_sec=1.0)
        except (
            Exception
        ):  # the executor may notice the dead context itself: the runner's shutdown path
            pass
        assert shut
        assert (
            node.supervisor.fault_reason != "estop"
        )  # no e-stop (nor its error log) for a requested stop
        assert node.diagnostics.level != "ERROR"
        assert not node.backend.enabled  # motors off first
    finally:
        for n in h.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=h.context)
