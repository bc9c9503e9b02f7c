"""Fault kinds of the tendon drive: bad tendon_command messages, live parameters, service races,
clocks, SIGTERM.

Each kind runs a fresh in-process ``tendon_drive`` on the simulated backend (the SIGTERM kind: the
node as a process) and asserts what the standards ask: the node alive (tendon_states keep coming),
the reason named (``last_refused_command`` / the parameter result's reason), the last good state
kept (target and set-points), limits never exceeded (the backend's set-points within the
displacement limits, the true displacements too, but for a few encoder counts of servo overshoot).
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.lifecycle import LifecycleClient
from catheter_control.ros.interface import COMMAND_QOS, SENSOR_QOS

from ros_helpers import RosHarness, call_service

NAMES = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]
GOOD = [1e-3, 0.5e-3, 0.0, 2e-3]
LOWER, UPPER = -0.005, 0.02  # the default displacement limits [m]
TOPICS, PARAMS, SERVICES, CLOCK, PROCESSES = (
    "drive: topics",
    "drive: live parameters",
    "drive: services",
    "drive: clock",
    "drive: processes",
)


@pytest.fixture
def rig(request):
    """A running drive and a probe commanding it; ``indirect`` parameters: more parameter overrides
    (a dict)."""
    h = RosHarness()
    overrides = {"torque_sensor_noise": 0.0, **getattr(request, "param", {})}
    node = h.add(
        TendonDrive(
            context=h.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
    )
    probe = h.node("drive_fault_probe")
    pub = probe.create_publisher(JointState, "tendon_command", COMMAND_QOS)
    states: list[JointState] = []
    probe.create_subscription(JointState, "tendon_states", states.append, SENSOR_QOS)
    assert h.spin_until(lambda: pub.get_subscription_count() > 0)
    pub.publish(JointState(name=NAMES, position=GOOD))  # the last good command
    assert h.spin_until(lambda: np.array_equal(node.supervisor.target, GOOD))
    # and the loop has ticked (the loop watchdog is armed by the first tick; discovery can beat it)
    assert h.spin_until(lambda: node.status is not None and len(states) > 2)
    rig = Rig(h, node, probe, pub, states)
    yield rig
    h.close()


class Rig:
    def __init__(self, h, node, probe, pub, states):
        self.h, self.node, self.probe, self.pub, self.states = h, node, probe, pub, states

    def send(self, names, positions, **fields):
        self.pub.publish(JointState(name=list(names), position=list(positions), **fields))

    def call(self, srv_type, name, request):
        return call_service(self.h, self.probe, srv_type, name, request)

    def alive(self):
        count = len(self.states)
        assert self.h.spin_until(
            lambda: len(self.states) > count + 5
        ), "tendon_drive stopped publishing"

    def within_limits(self):
        node = self.node
        lower, upper = node.supervisor.lower_limits, node.supervisor.upper_limits
        assert (node.backend.setpoints >= lower).all() and (node.backend.setpoints <= upper).all()
        margin = (
            5 * node.backend.spool_parameters.count_displacement
        )  # servo overshoot, a few counts
        truth = node.backend.true_displacements()
        assert (truth >= lower - margin).all() and (truth <= upper + margin).all()

    def kept(self, target=GOOD):
        assert self.node.supervisor.target == pytest.approx(target, abs=0)

    def refused(self, *words):
        before = self.node.rejected
        assert self.h.spin_until(lambda: self.node.rejected > before)
        reason = self.node.supervisor.last_refused[0]
        assert reason.startswith("tendon_command: ")
        for word in words:
            assert word in reason, reason
        self.h.spin_for(0.05)
        assert self.node.diagnostics.values["last_refused_command"] == reason  # kept in the status
        return reason


def fault(area, kind, slow=False):
    marks = [pytest.mark.fault(area, kind)]
    return (lambda f: pytest.mark.slow_fault(marks[0](f))) if slow else marks[0]


# ------------------------------------------------------------------------------------------ topics
REFUSED = [
    pytest.param(
        NAMES,
        [0.0, 0.0, 0.0],
        ("4 names but 3 positions",),
        id="fewer-positions",
        marks=pytest.mark.fault(TOPICS, "tendon_command with fewer positions than names"),
    ),
    pytest.param(
        NAMES,
        [0.0] * 5,
        ("4 names but 5 positions",),
        id="more-positions",
        marks=pytest.mark.fault(TOPICS, "tendon_command with more positions than names"),
    ),
    pytest.param(
        NAMES[:3],
        [0.0] * 3,
        ("missing tendons tendon_3",),
        id="missing-name",
        marks=pytest.mark.fault(TOPICS, "tendon_command missing a tendon"),
    ),
    pytest.param(
        NAMES + ["tendon_9"],
        [0.0] * 5,
        ("unknown tendons tendon_9",),
        id="unknown-name",
        marks=pytest.mark.fault(TOPICS, "tendon_command naming an unknown tendon"),
    ),
    pytest.param(
        NAMES + ["tendon_3"],
        [0.0] * 4 + [0.019],
        ("more than once: tendon_3",),
        id="duplicated-name",
        marks=pytest.mark.fault(TOPICS, "tendon_command naming a tendon twice"),
    ),
    pytest.param(
        NAMES,
        [0.0, math.nan, 0.0, 0.0],
        ("non-finite",),
        id="nan",
        marks=pytest.mark.fault(TOPICS, "tendon_command with a NaN position"),
    ),
    pytest.param(
        NAMES,
        [0.0, 0.0, math.inf, 0.0],
        ("non-finite",),
        id="inf",
        marks=pytest.mark.fault(TOPICS, "tendon_command with an infinite position"),
    ),
    pytest.param(
        [],
        [],
        ("missing tendons tendon_0",),
        id="empty",
        marks=pytest.mark.fault(TOPICS, "empty tendon_command"),
    ),
]


@pytest.mark.parametrize("names, positions, words", REFUSED)
def test_bad_tendon_command_is_refused_and_changes_nothing(rig, names, positions, words):
    rig.send(names, positions)
    rig.refused(*words)
    rig.kept()
    rig.alive()
    rig.within_limits()
    assert (
        rig.node.diagnostics.level == "WARN"
        and "tendon_command refused" in rig.node.diagnostics.message
    )


# (tendon_3 at the 20 mm upper limit pulls ~12 N, within the 20 N tension limit; tendon_0 there
# would fault)
CLIPPED = [
    pytest.param(
        [0.0, 0.0, 0.0, 1e308],
        [0.0, 0.0, 0.0, UPPER],
        "tendon_3",
        id="1e308",
        marks=pytest.mark.fault(TOPICS, "tendon_command at the largest finite double"),
    ),
    pytest.param(
        [-1e308, 0.0, 0.0, -1e300],
        [LOWER, 0.0, 0.0, LOWER],
        "tendon_0,tendon_3",
        id="negative-huge",
        marks=pytest.mark.fault(TOPICS, "tendon_command hugely negative (pay out 1e308 m)"),
    ),
    pytest.param(
        [-0.3, 0.0, 0.0, 0.5],
        [LOWER, 0.0, 0.0, UPPER],
        "tendon_0,tendon_3",
        id="beyond-limits",
        marks=pytest.mark.fault(TOPICS, "tendon_command beyond the displacement limits"),
    ),
]


@pytest.mark.parametrize("positions, clipped, tendons", CLIPPED)
def test_command_beyond_limits_is_clipped_never_commanded_beyond(rig, positions, clipped, tendons):
    rig.send(NAMES, positions)
    assert rig.h.spin_until(lambda: np.array_equal(rig.node.supervisor.target, clipped))
    for _ in range(30):  # while the set-points slew there (0.05 m/s) and after
        rig.h.spin_for(0.02)
        rig.within_limits()
    rig.alive()
    assert rig.node.supervisor.mode.name == "ENABLED"
    assert "command clipped to limits" in rig.node.diagnostics.message
    assert rig.node.diagnostics.values["clipped_tendons"] == tendons


@fault(TOPICS, "tendon_command with NaN in its unused velocity field")
def test_garbage_in_the_unused_velocity_field_is_ignored(rig):
    rig.send(NAMES, [2e-3, 0.0, 0.0, 1e-3], velocity=[math.nan] * 4)
    assert rig.h.spin_until(
        lambda: np.array_equal(rig.node.supervisor.target, [2e-3, 0.0, 0.0, 1e-3])
    )
    rig.alive()
    rig.within_limits()


@fault(
    TOPICS, "tendon_command whose effort (the feed-forward tensions) holds inf and a huge negative"
)
def test_garbage_feedforward_refuses_the_command(rig):
    """effort is the model's tension, fed forward into the servo (issue 10): garbage there is a
    corrupt command,
    refused whole (the set-point and the feed-forward stay), not applied without it."""
    rig.send(NAMES, GOOD)
    assert rig.h.spin_until(lambda: np.array_equal(rig.node.supervisor.target, GOOD))
    before = rig.node.rejected
    rig.send(NAMES, [2e-3, 0.0, 0.0, 1e-3], effort=[math.inf, -1e308, 0.0, 0.0])
    assert rig.h.spin_until(lambda: rig.node.rejected > before)
    assert np.array_equal(rig.node.supervisor.target, GOOD)
    assert "effort" in rig.node.diagnostics.message
    rig.alive()
    rig.within_limits()


@fault(
    TOPICS,
    "tendon_command flood: 20000 messages as fast as possible, a third of them bad",
    slow=True,
)
def test_a_flood_of_commands_keeps_the_drive_within_limits(rig):
    rng = np.random.default_rng(9)
    bad = [[math.nan, 0, 0, 0], [0, 0, 0], [1e308, -1e308, 0, 0]]
    for k in range(20000):
        positions = list(bad[k % 3]) if k % 3 == 0 else rng.uniform(-0.1, 0.1, 4).tolist()
        rig.send(NAMES[: len(positions)] if len(positions) == 4 else NAMES, positions)
        if k % 50 == 0:
            rig.h.executor.spin_once(timeout_sec=0)
            rig.within_limits()
    rig.send(NAMES, GOOD)
    assert rig.h.spin_until(lambda: np.array_equal(rig.node.supervisor.target, GOOD), timeout=30.0)
    rig.alive()
    rig.within_limits()
    assert rig.node.supervisor.mode.name == "ENABLED"


# ---------------------------------------------------------------------------------- live
# parameters
LIVE_DOUBLES = {  # name: (below its range, above its range)
    "displacement_lower_limit": (-2.0, 2.0),
    "displacement_upper_limit": (-2.0, 2.0),
    "tension_limit": (0.0, 1e5),
    "command_timeout": (-1.0, 1e4),
    "max_setpoint_speed": (-1.0, 100.0),
    "publish_rate": (0.5, 1e5),
    "true_shape_rate": (-1.0, 1e4),
    "loop_timeout": (0.0, 100.0),
}
LIMIT_NAMES = (
    "displacement_lower_limit",
    "displacement_upper_limit",
    "tension_limit",
    "command_timeout",
    "max_setpoint_speed",
    "kp",
    "kd",
    "publish_rate",
    "true_shape_rate",
    "loop_timeout",
)


def _state(node):
    sup, spool = node.supervisor, node.backend.spool_parameters
    return (
        {n: node.get_parameter(n).value for n in LIMIT_NAMES},
        (
            sup.lower_limits.tolist(),
            sup.upper_limits.tolist(),
            sup.tension_limit,
            sup.command_timeout,
            sup.max_speed,
            spool.kp,
            spool.kd,
            node.tick_timer.timer_period_ns,
            node.loop_watchdog.timeout,
            node.supervisor.target.tolist(),
        ),
    )


def _all_refused(rig, values):
    before = _state(rig.node)
    for name, value in values.items():
        result = rig.node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and result.reason, (name, value)
        assert _state(rig.node) == before, name  # nothing changed, anywhere
    rig.alive()
    rig.within_limits()
    rig.kept()


@fault(PARAMS, "every live double parameter below its range")
def test_live_parameter_below_range(rig):
    _all_refused(rig, {n: lo for n, (lo, _) in LIVE_DOUBLES.items()} | {"kp": -1.0, "kd": -1.0})


@fault(PARAMS, "every live double parameter above its range")
def test_live_parameter_above_range(rig):
    _all_refused(rig, {n: hi for n, (_, hi) in LIVE_DOUBLES.items()} | {"kp": 1e6, "kd": 1e6})


@fault(PARAMS, "every live parameter given a string")
def test_live_parameter_wrong_type(rig):
    _all_refused(rig, {n: "20" for n in LIMIT_NAMES})


@fault(PARAMS, "every live parameter given an integer for a double")
def test_live_parameter_integer_for_double(rig):
    _all_refused(rig, {n: 1 for n in LIMIT_NAMES})


@fault(PARAMS, "every live parameter NaN")
def test_live_parameter_nan(rig):
    _all_refused(rig, {n: math.nan for n in LIMIT_NAMES})


@fault(PARAMS, "every live parameter infinite")
def test_live_parameter_inf(rig):
    _all_refused(rig, {n: math.inf for n in LIMIT_NAMES})


@fault(PARAMS, "read-only parameters set live (servo_rate, backend, plant, catheter.*)")
def test_read_only_parameters(rig):
    _all_refused(
        rig,
        {
            "servo_rate": 500.0,
            "backend": "sim",
            "plant": "cosserat",
            "enable_on_start": False,
            "catheter.section_lengths": [0.1, 0.1],
        },
    )


@fault(PARAMS, "undeclared parameter set live (a misspelt tension_limt)")
def test_undeclared_parameter(rig):
    before = _state(rig.node)
    from rclpy.exceptions import ParameterNotDeclaredException

    with pytest.raises(
        ParameterNotDeclaredException
    ):  # rclpy's own refusal (its message lists no name)
        rig.node.set_parameters([Parameter("tension_limt", value=5.0)])
    assert _state(rig.node) == before
    rig.alive()


ATOMIC = [
    pytest.param(
        [("tension_limit", 5.0), ("max_setpoint_speed", -1.0)],
        id="limit+out-of-range",
        marks=pytest.mark.fault(PARAMS, "atomic set: a valid limit with an out-of-range one"),
    ),
    pytest.param(
        [("tension_limit", 5.0), ("kp", 100.0)],
        id="limit+unstable-gain",
        marks=pytest.mark.fault(PARAMS, "atomic set: a valid limit with an unstable servo gain"),
    ),
    pytest.param(
        [("displacement_lower_limit", 0.01), ("displacement_upper_limit", 0.004)],
        id="lower>upper",
        marks=pytest.mark.fault(PARAMS, "atomic set: lower limit above the upper one"),
    ),
    pytest.param(
        [("publish_rate", 2.0), ("tension_limit", 5.0)],
        id="rate-vs-loop_timeout",
        marks=pytest.mark.fault(PARAMS, "atomic set: a tick rate too slow for the loop watchdog"),
    ),
]


@pytest.mark.parametrize("changes", ATOMIC)
def test_atomic_mix_changes_nothing(rig, changes):
    before = _state(rig.node)
    result = rig.node.set_parameters_atomically([Parameter(k, value=v) for k, v in changes])
    assert not result.successful and result.reason
    assert _state(rig.node) == before
    rig.alive()
    rig.within_limits()


@fault(PARAMS, "a tightened upper limit below where the drive is")
def test_tightened_limit_moves_the_setpoints_inside(rig):
    assert rig.node.set_parameters([Parameter("displacement_upper_limit", value=1e-3)])[
        0
    ].successful
    rig.h.spin_for(0.3)
    assert rig.node.backend.setpoints.max() <= 1e-3 and rig.node.supervisor.target.max() <= 1e-3
    rig.within_limits()
    rig.alive()


# ------------------------------------------------------------------------------------------
# services
@fault(SERVICES, "enable while e-stopped")
def test_enable_while_estopped(rig):
    assert rig.call(Trigger, "estop", Trigger.Request()).success
    response = rig.call(SetBool, "enable", SetBool.Request(data=True))
    assert not response.success and "estop" in response.message
    assert not rig.node.backend.enabled
    rig.alive()


def _tension_fault(rig):
    """tendon_3 pulled to ~6 N, then the tension limit lowered to 2 N under it: the tension fault
    latches."""
    rig.send(NAMES, [0.0, 0.0, 0.0, 0.01])
    assert rig.h.spin_until(lambda: rig.node.status.drive.tensions.max() > 4.0, timeout=5.0)
    assert rig.node.set_parameters([Parameter("tension_limit", value=2.0)])[0].successful
    assert rig.h.spin_until(lambda: rig.node.supervisor.fault_reason == "tension_limit")


@fault(SERVICES, "reset_fault while a tendon is over the tension limit")
def test_reset_while_over_tension(rig):
    _tension_fault(rig)
    held = rig.node.backend.setpoints
    response = rig.call(Trigger, "reset_fault", Trigger.Request())
    assert not response.success and "tension above" in response.message
    assert rig.node.supervisor.fault_reason == "tension_limit" and rig.node.backend.enabled
    np.testing.assert_array_equal(rig.node.backend.setpoints, held)  # still holding, not moved
    rig.alive()


@fault(SERVICES, "estop twice")
def test_estop_twice(rig):
    for _ in range(2):
        assert rig.call(Trigger, "estop", Trigger.Request()).success
        assert not rig.node.backend.enabled and rig.node.supervisor.fault_reason == "estop"
    assert rig.call(Trigger, "reset_fault", Trigger.Request()).success
    assert rig.node.supervisor.mode.name == "DISABLED"
    rig.alive()


@fault(SERVICES, "disable while faulted")
def test_disable_while_faulted(rig):
    assert rig.call(Trigger, "estop", Trigger.Request()).success
    assert rig.call(SetBool, "enable", SetBool.Request(data=False)).success
    assert (
        rig.node.supervisor.fault_reason == "estop" and not rig.node.backend.enabled
    )  # stays latched
    rig.alive()


@fault(SERVICES, "reset_fault with no fault")
def test_reset_without_fault(rig):
    assert rig.call(Trigger, "reset_fault", Trigger.Request()).success
    assert rig.node.supervisor.mode.name == "ENABLED" and rig.node.backend.enabled
    rig.kept()  # still going where the last good command said
    rig.alive()


@fault(SERVICES, "enable/disable/estop/reset calls racing (100 calls, 5 in flight)")
def test_service_races(rig):
    clients = {
        name: rig.probe.create_client(t, f"/tendon_drive/{name}")
        for name, t in (("enable", SetBool), ("estop", Trigger), ("reset_fault", Trigger))
    }
    for c in clients.values():
        assert rig.h.spin_until(c.service_is_ready)
    rng = np.random.default_rng(3)

    def call():
        k = rng.integers(4)
        if k < 2:
            return clients["enable"].call_async(SetBool.Request(data=bool(k)))
        return clients["estop" if k == 2 else "reset_fault"].call_async(Trigger.Request())

    futures, sent = [], 0
    deadline = time.monotonic() + 60.0
    while (sent < 100 or not all(f.done() for f in futures)) and time.monotonic() < deadline:
        while (
            sent < 100 and sum(not f.done() for f in futures) < 5
        ):  # within the services' queue depth
            futures.append(call())
            sent += 1
        rig.h.executor.spin_once(timeout_sec=0.01)
        sup = rig.node.supervisor
        assert not (
            sup.mode.name == "FAULT"
            and sup.fault_reason != "tension_limit"
            and rig.node.backend.enabled
        )
        assert not (sup.mode.name == "DISABLED" and rig.node.backend.enabled)
        rig.within_limits()
    assert sent == 100 and all(f.done() for f in futures)
    rig.alive()
    # it ends usable: reset and enable bring it back, at the held position
    rig.call(Trigger, "reset_fault", Trigger.Request())
    assert rig.call(SetBool, "enable", SetBool.Request(data=True)).success
    rig.send(NAMES, GOOD)
    assert rig.h.spin_until(lambda: np.array_equal(rig.node.supervisor.target, GOOD))


# ---------------------------------------------------------------------------------------------
# clock
@fault(CLOCK, "use_sim_time set live with no /clock")
def test_use_sim_time_without_clock(rig):
    assert rig.node.set_parameters([Parameter("use_sim_time", value=True)])[0].successful
    rig.alive()
    rig.send(NAMES, [0.0] * 4)
    assert rig.h.spin_until(lambda: np.array_equal(rig.node.supervisor.target, [0.0] * 4))
    assert rig.node.backend.enabled and rig.node.supervisor.mode.name == "ENABLED"


@fault(CLOCK, "use_sim_time flipped true/false 50 times")
def test_use_sim_time_flips(rig):
    for k in range(50):
        assert rig.node.set_parameters([Parameter("use_sim_time", value=k % 2 == 0)])[0].successful
        rig.h.executor.spin_once(timeout_sec=0.005)
    rig.alive()
    assert rig.node.supervisor.mode.name == "ENABLED" and rig.node.backend.enabled
    rig.kept()


@fault(CLOCK, "/clock jumping backwards and forwards under use_sim_time")
def test_clock_jumps(rig):
    clock_pub = rig.probe.create_publisher(ClockMsg, "/clock", 10)
    assert rig.node.set_parameters([Parameter("use_sim_time", value=True)])[0].successful
    assert rig.h.spin_until(lambda: clock_pub.get_subscription_count() > 0)
    for t in (1000.0, 10.0, 1e6, 0.0, 5.0):
        msg = ClockMsg()
        msg.clock.sec = int(t)
        clock_pub.publish(msg)
        rig.send(
            NAMES, GOOD
        )  # the commander goes on (the command watchdog is on the steady clock: not stale)
        rig.h.spin_for(0.05)
    rig.alive()
    rig.kept()
    assert rig.node.supervisor.mode.name == "ENABLED" and not rig.node.status.stale_command


@fault(CLOCK, "executor stops spinning the drive (its loop stalls)")
def test_loop_stall(rig):
    assert rig.node.backend.enabled
    # nothing spins the node now; the watchdog thread (steady clock) must disable the motors by
    # itself. It trips after one to two timeouts; a loaded machine may delay the thread, so allow
    # it time (no timing is asserted)
    deadline = time.monotonic() + 20 * rig.node.loop_watchdog.timeout
    while rig.node.backend.enabled and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not rig.node.backend.enabled  # the watchdog thread disabled the motors
    rig.alive()
    assert (
        rig.node.supervisor.fault_reason == "loop_timeout"
        and rig.node.diagnostics.level == "ERROR"
    )


# -----------------------------------------------------------------------------------------
# processes
@fault(PROCESSES, "SIGTERM under load, 24 times: no e-stop error, clean exit", slow=True)
def test_sigterm_under_load_is_a_clean_stop():
    """Was: 'drive tick failed, e-stopped: RCLError(context invalid)' on some clean stops (a tick
    on a dead context)."""
    h = RosHarness()
    try:
        probe = h.node("sigterm_probe")
        states: list = []
        probe.create_subscription(JointState, "/t91/tendon_states", states.append, SENSOR_QOS)
        failures = []
        for attempt in range(24):
            states.clear()
            proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "catheter_control.nodes.tendon_drive",
                    "--ros-args",
                    "-r",
                    "__ns:=/t91",
                    "-p",
                    "publish_rate:=2000.0",
                    "-p",
                    "plant:=cosserat",
                    "-p",
                    "plant_rate:=200.0",
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            try:
                with LifecycleClient(
                    "/t91/tendon_drive", timeout=60.0
                ) as lifecycle:  # alone, it starts unconfigured
                    assert lifecycle.bring_up() == "active"
                assert h.spin_until(
                    lambda: len(states) > 20, timeout=30.0
                ), "the drive never published"
                time.sleep(0.05 * (attempt % 4))  # land the signal at different points of the tick
                proc.send_signal(signal.SIGTERM)
                output, _ = proc.communicate(timeout=20.0)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.communicate()
            if proc.returncode != 0 or "drive tick failed" in output or "Traceback" in output:
                failures.append((attempt, proc.returncode, output[-2000:]))
        assert not failures, failures
    finally:
        h.close()


# ------------------------------------------------------------------- e-stop latch across the
# lifecycle (issue 16 §1)
def _cycle(node, *transitions):
    for name in transitions:
        assert getattr(node, f"trigger_{name}")() == TransitionCallbackReturn.SUCCESS, (
            name,
            node.diagnostics.message,
        )


def _stays_latched(rig, reason="estop"):
    """After activate with a latched fault: motors off, nothing commanded, the status says so and
    how to clear it."""
    node = rig.node
    held = node.backend.setpoints
    refused = node.supervisor.refused_count
    rig.send(
        NAMES, [7.8e-3, 0.0, 0.0, 0.0]
    )  # the commander's command, as configuration_command re-publishes it
    assert rig.h.spin_until(
        lambda: node.supervisor.refused_count > refused
    )  # it arrived, and was refused
    rig.alive()
    assert not node.backend.enabled and node.supervisor.fault_reason == reason
    np.testing.assert_array_equal(node.backend.setpoints, held)  # nothing commanded
    assert node.diagnostics.level == "ERROR" and reason in node.diagnostics.message
    assert "~/reset_fault" in node.diagnostics.message  # how to clear it
    assert node.diagnostics.values["fault"] == reason


@fault(SERVICES, "e-stop, then deactivate, cleanup, configure, activate (a fresh supervisor)")
def test_an_estop_survives_a_lifecycle_cycle(rig):
    """Was: the cycle built a fresh supervisor, the drive came back with fault none and enabled
    (enable_on_start),
    and the tendons slewed to the commander's command."""
    assert rig.call(Trigger, "estop", Trigger.Request()).success
    _cycle(rig.node, "deactivate", "cleanup", "configure", "activate")
    _stays_latched(rig)
    response = rig.call(SetBool, "enable", SetBool.Request(data=True))
    assert not response.success and "estop" in response.message and not rig.node.backend.enabled
    # only ~/reset_fault clears it; then ~/enable runs the drive again
    assert rig.call(Trigger, "reset_fault", Trigger.Request()).success
    assert rig.node.supervisor.mode.name == "DISABLED" and not rig.node.backend.enabled
    assert rig.call(SetBool, "enable", SetBool.Request(data=True)).success
    rig.send(NAMES, GOOD)
    assert rig.h.spin_until(lambda: np.array_equal(rig.node.supervisor.target, GOOD))


@fault(SERVICES, "tension fault latched, then deactivate, cleanup, configure, activate")
def test_a_tension_fault_survives_a_lifecycle_cycle(rig):
    _tension_fault(rig)
    assert rig.node.set_parameters([Parameter("tension_limit", value=20.0)])[0].successful
    _cycle(rig.node, "deactivate", "cleanup", "configure", "activate")
    _stays_latched(rig, "tension_limit")


@pytest.fixture
def idle():
    """An unconfigured drive and a probe (``rig``'s, without configure/activate)."""
    h = RosHarness()
    node = h.add(
        TendonDrive(
            context=h.context, parameter_overrides=[Parameter("torque_sensor_noise", value=0.0)]
        ),
        activate=False,
    )
    probe = h.node("drive_fault_probe")
    pub = probe.create_publisher(JointState, "tendon_command", COMMAND_QOS)
    states: list[JointState] = []
    probe.create_subscription(JointState, "tendon_states", states.append, SENSOR_QOS)
    assert h.spin_until(lambda: pub.get_subscription_count() > 0)
    yield Rig(h, node, probe, pub, states)
    h.close()


@pytest.mark.parametrize(
    "where",
    [
        pytest.param(
            (), id="unconfigured", marks=pytest.mark.fault(SERVICES, "e-stop while unconfigured")
        ),
        pytest.param(
            ("configure",),
            id="inactive",
            marks=pytest.mark.fault(SERVICES, "e-stop while inactive"),
        ),
    ],
)
def test_an_estop_while_not_active_latches(idle, where):
    """Was: the e-stop answered success and latched nothing; activate then enabled the motors."""
    _cycle(idle.node, *where)
    response = idle.call(Trigger, "estop", Trigger.Request())
    assert (
        response.success and "latched" in response.message and "~/reset_fault" in response.message
    )
    idle.h.spin_for(0.05)
    assert (
        idle.node.diagnostics.level == "ERROR"
        and "e-stop latched" in idle.node.diagnostics.message
    )
    assert idle.node.diagnostics.values["fault"] == "estop"
    _cycle(idle.node, *("configure", "activate")[len(where) :])
    assert idle.h.spin_until(lambda: len(idle.states) > 2)
    _stays_latched(idle)


@pytest.mark.parametrize(
    "where",
    [
        pytest.param(
            (),
            id="unconfigured",
            marks=pytest.mark.fault(SERVICES, "reset_fault of an e-stop while unconfigured"),
        ),
        pytest.param(
            ("configure",),
            id="inactive",
            marks=pytest.mark.fault(SERVICES, "reset_fault of an e-stop while inactive"),
        ),
    ],
)
def test_reset_fault_while_not_active_clears_the_latch(idle, where):
    _cycle(idle.node, *where)
    assert idle.call(Trigger, "estop", Trigger.Request()).success
    response = idle.call(Trigger, "reset_fault", Trigger.Request())
    assert response.success and "reset" in response.message, response.message
    idle.h.spin_for(0.05)
    assert (
        idle.node.diagnostics.level != "ERROR"
        and idle.node.diagnostics.values.get("fault", "none") == "none"
    )
    _cycle(idle.node, *("configure", "activate")[len(where) :])
    assert (
        idle.node.backend.enabled and idle.node.supervisor.mode.name == "ENABLED"
    )  # enable_on_start, as at start
    idle.send(NAMES, GOOD)
    assert idle.h.spin_until(lambda: np.array_equal(idle.node.supervisor.target, GOOD))


# ------------------------------------------------------------------------- one commander per drive
# (issue 16 §2)
@fault(
    TOPICS,
    "a second publisher of tendon_command (a second configuration_command in the namespace)",
)
@pytest.mark.parametrize(
    "rig", [{"loop_timeout": 10.0}], ids=["no-loop-stall-on-a-busy-machine"], indirect=True
)
def test_a_second_commander_is_refused_and_named(rig):
    """Was: the drive followed both streams (set-points alternating between the two commands) and
    reported ok."""
    assert rig.h.spin_until(
        lambda: "drive_fault_probe" in rig.node.commander.commander, timeout=15.0
    ), rig.node.commander.commander  # identified on the graph
    for _ in range(
        50
    ):  # the commander has been running a while (1 s at configuration_command's 50 Hz)
        rig.send(NAMES, GOOD)
    rig.h.spin_for(0.1)
    other = rig.h.node("second_commander")
    second = other.create_publisher(JointState, "tendon_command", COMMAND_QOS)
    assert rig.h.spin_until(lambda: second.get_subscription_count() > 0)
    elsewhere = [2e-3, 0.0, 0.0, 1e-3]
    for _ in range(20):  # both stream, interleaved (the first one's GOOD again and again)
        second.publish(JointState(name=NAMES, position=elsewhere))
        rig.send(NAMES, GOOD)
        rig.h.spin_for(0.02)
        rig.kept()  # never the second one's command
    assert rig.h.spin_until(
        lambda: rig.node.commander.refused_count > 0
    )  # (a loaded reader may drop some)
    rig.h.spin_for(0.2)
    rig.kept()
    rig.alive()
    values = rig.node.diagnostics.values
    assert "second_commander" in values["extra_commanders"], values
    assert "drive_fault_probe" in values["commander"], values
    assert (
        rig.node.diagnostics.level == "WARN" and "second_commander" in rig.node.diagnostics.message
    )
    rig.within_limits()
    # the first commander leaves the graph: the next one takes over
    rig.probe.destroy_publisher(rig.pub)
    assert rig.h.spin_until(
        lambda: not any(
            i.node_name == "drive_fault_probe"
            for i in rig.node.get_publishers_info_by_topic("/tendon_command")
        )
    )

    def taken_over():
        second.publish(JointState(name=NAMES, position=elsewhere))
        rig.h.spin_for(0.05)
        return np.array_equal(rig.node.supervisor.target, elsewhere)

    assert rig.h.spin_until(taken_over, timeout=10.0)
    assert rig.h.spin_until(lambda: "second_commander" in rig.node.diagnostics.values["commander"])


# ------------------------------------------------------------------------------- a stalled drive
# (issue 16 §3)
@fault(PROCESSES, "drive process stopped (SIGSTOP) for 12 x loop_timeout, then resumed (SIGCONT)")
def test_a_stopped_and_resumed_drive_reports_the_stall_and_latches_loop_timeout():
    """Was: the watchdog thread was stopped with the process, took its own late wake-up for a
    starved process,
    and the drive resumed commanding with no trace (no log, no fault, /diagnostics ok)."""
    from diagnostic_msgs.msg import DiagnosticArray

    h = RosHarness()
    proc = None
    try:
        probe = h.node("sigstop_probe")
        states: list = []
        statuses: list = []
        probe.create_subscription(JointState, "/t92/tendon_states", states.append, SENSOR_QOS)
        probe.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: statuses.extend(s for s in m.status if s.name == "t92/tendon_drive"),
            10,
        )
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "catheter_control.nodes.tendon_drive",
                "--ros-args",
                "-r",
                "__ns:=/t92",
                "-p",
                "loop_timeout:=0.25",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        with LifecycleClient(
            "/t92/tendon_drive", timeout=60.0
        ) as lifecycle:  # a node alone starts unconfigured
            assert lifecycle.bring_up() == "active"
        assert h.spin_until(lambda: len(states) > 20, timeout=60.0), "the drive never published"
        assert h.spin_until(
            lambda: statuses
            and {v.key: v.value for v in statuses[-1].values}.get("enabled") == "true",
            timeout=30.0,
        )
        proc.send_signal(signal.SIGSTOP)
        time.sleep(
            12 * 0.25
        )  # the stall itself (the process is stopped, its watchdog thread with it)
        statuses.clear()
        proc.send_signal(signal.SIGCONT)

        def reported():
            if not statuses:
                return False
            values = {v.key: v.value for v in statuses[-1].values}
            return (
                values.get("fault") == "loop_timeout"
                and values.get("enabled") == "false"
                and "stalled" in statuses[-1].message
                and values.get("stall_s", "n/a") != "n/a"
                and float(values["stall_s"]) >= 12 * 0.25
            )

        if not h.spin_until(reported, timeout=30.0):
            proc.send_signal(signal.SIGTERM)
            pytest.fail(
                f"not reported: {[s.message for s in statuses[-3:]]}; the drive's log: "
                f"{proc.communicate(timeout=20.0)[0][-3000:]}"
            )
        proc.send_signal(signal.SIGTERM)
        output, _ = proc.communicate(timeout=20.0)
        assert "drive loop stalled for" in output, output[-3000:]
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        h.close()
