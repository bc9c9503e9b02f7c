"""tendon_drive (and sim_camera) in-process: the simulated closed loop, limits, faults, services,
the simulated camera."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from catheter_control.model import InverseKinematics
from catheter_control.nodes.sim_camera import SimCamera
from catheter_control.nodes.tendon_drive import TendonDrive

from ros_helpers import DriveProbe


NAMES = ["tendon_0", "tendon_1", "tendon_2", "tendon_3"]


def test_closed_loop_reaches_the_command_within_the_servo_tolerance(
    harness, default_model, fig8_goal
):
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[Parameter("torque_sensor_noise", value=0.0)],
        )
    )
    probe = DriveProbe(harness)
    target = InverseKinematics(default_model).solve(fig8_goal).displacements
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    probe.send(target)
    spool = node.backend.spool_parameters
    # PD without integrator: y_d - y = r^2 T / kp, plus one encoder count (sim/spool.py).
    tensions = node.backend.catheter.state(target).tensions
    tolerance = float(spool.steady_state_error(tensions.max())) + 1.5 * spool.count_displacement
    assert _settle_fed(probe, target, tolerance)
    last = probe.states[-1]
    assert list(last.name) == NAMES
    assert np.array(last.effort) == pytest.approx(
        node.backend.catheter_state().tensions, abs=1e-9 + 0.05
    )
    assert (
        dict(node.status.values)["slack_tendons"] == "tendon_2"
    )  # the drive sees tendon 2 carry no load


def test_commands_beyond_limits_are_clipped_and_bad_ones_refused(harness):
    node = harness.add(TendonDrive(context=harness.context))
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    probe.send([0.0, 0.0, 0.0, 0.5])  # 0.5 m: far beyond the 0.02 m upper limit
    assert harness.spin_until(lambda: node.supervisor.target[3] > 0)
    assert node.supervisor.target[3] == pytest.approx(0.02)
    assert node.supervisor.setpoints.max() <= 0.02
    probe.send([0.0, 0.0, 0.0], names=NAMES[:3])
    assert harness.spin_until(lambda: node.rejected == 1)
    assert "missing tendons tendon_3" in node.diagnostics.message
    probe.send([0.0, float("inf"), 0.0, 0.0])
    assert harness.spin_until(lambda: node.rejected == 2)
    assert node.supervisor.target[3] == pytest.approx(0.02)  # last good kept
    assert harness.spin_until(lambda: len(probe.states) > 5)  # still running


def test_estop_and_reset_services(harness):
    node = harness.add(TendonDrive(context=harness.context))
    probe = DriveProbe(harness)
    response = probe.call(Trigger, "estop", Trigger.Request())
    assert response.success
    assert harness.spin_until(lambda: node.status.level == 2)  # the next tick reports it
    assert node.supervisor.fault_reason == "estop"
    assert node.diagnostics.level == "ERROR"
    assert probe.call(Trigger, "reset_fault", Trigger.Request()).success
    assert probe.call(SetBool, "enable", SetBool.Request(data=True)).success
    assert harness.spin_until(lambda: node.supervisor.mode.name == "ENABLED")


def test_tension_beyond_the_hard_limit_faults_and_holds(harness, default_model):
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("tension_limit", value=2.0),
                Parameter("torque_sensor_noise", value=0.0),
            ],
        )
    )
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    probe.send([0.0, 0.0, 0.0, 0.006])  # about 3.5 N on tendon 3
    assert harness.spin_until(lambda: node.supervisor.mode.name == "FAULT", timeout=5.0)
    assert node.supervisor.fault_reason == "tension_limit" and node.diagnostics.level == "ERROR"
    held = node.supervisor.setpoints.copy()
    probe.send([0.0, 0.0, 0.0, 0.01])
    harness.spin_for(0.2)
    assert node.supervisor.setpoints == pytest.approx(held)  # commands do not move a faulted drive
    # reset is refused while a tendon is over the limit (lowered, so the held tension, ~2 N, is
    # clearly over); disabling lets it relax, then reset works
    assert node.set_parameters([Parameter("tension_limit", value=1.0)])[0].successful
    response = probe.call(Trigger, "reset_fault", Trigger.Request())
    assert not response.success and "reset refused" in response.message
    assert probe.call(SetBool, "enable", SetBool.Request(data=False)).success
    assert harness.spin_until(lambda: node.status.drive.tensions.max() < 1.0, timeout=5.0)
    assert probe.call(Trigger, "reset_fault", Trigger.Request()).success
    assert node.supervisor.mode.name == "DISABLED"


def test_watchdog_holds_after_command_timeout(harness):
    node = harness.add(
        TendonDrive(
            context=harness.context, parameter_overrides=[Parameter("command_timeout", value=0.2)]
        )
    )
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    probe.send([1e-3] * 4)
    assert harness.spin_until(
        lambda: node.status is not None and node.status.stale_command, timeout=3.0
    )
    assert node.diagnostics.level == "WARN" and "stale tendon_command" in node.diagnostics.message
    # bumpless hold: the slew stops at the set-points (the command, reached at 0.05 m/s long before
    # the timeout)
    assert node.supervisor.target == pytest.approx(node.supervisor.setpoints, abs=0)
    assert node.supervisor.setpoints == pytest.approx([1e-3] * 4, abs=1e-15)


def test_live_parameters_are_validated(harness):
    node = harness.add(TendonDrive(context=harness.context))
    assert node.set_parameters([Parameter("kp", value=2.0)])[0].successful
    assert node.backend.spool_parameters.kp == 2.0
    result = node.set_parameters([Parameter("displacement_lower_limit", value=0.05)])[0]
    assert not result.successful and "lower < upper" in result.reason
    assert node.set_parameters([Parameter("tension_limit", value=10.0)])[0].successful
    assert node.supervisor.tension_limit == 10.0
    assert not node.set_parameters([Parameter("servo_rate", value=500.0)])[
        0
    ].successful  # read-only
    # an unstable discrete servo is refused, and a refused set changes nothing at all
    result = node.set_parameters([Parameter("kp", value=100.0)])[0]
    assert not result.successful and "stable discrete servo" in result.reason
    result = node.set_parameters_atomically(
        [Parameter("kp", value=3.0), Parameter("displacement_lower_limit", value=0.05)]
    )
    assert not result.successful and node.backend.spool_parameters.kp == 2.0
    # tightening a limit applies to where the drive is going at once
    assert node.set_parameters([Parameter("displacement_upper_limit", value=0.002)])[0].successful
    assert node.supervisor.target.max() <= 0.002
    assert node.set_parameters([Parameter("publish_rate", value=100.0)])[0].successful
    assert node.tick_timer.timer_period_ns == 10_000_000


def test_simulated_camera_publishes_marked_points(harness):
    """tendon_drive publishes sim/true_shape, sim_camera turns it into the labelled cloud."""
    harness.add(TendonDrive(context=harness.context))
    harness.add(SimCamera(context=harness.context))
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.clouds, timeout=3.0)
    cloud = probe.clouds[-1]
    assert [f.name for f in cloud.fields] == [
        "x",
        "y",
        "z",
        "marker",
    ] and cloud.header.frame_id == "catheter_base"
    points = np.frombuffer(bytes(cloud.data), dtype=np.float32).reshape(-1, 4)
    assert len(points) == cloud.width > 100
    assert set(np.unique(points[:, 3]).tolist()) == {0.0, 1.0, 2.0, 3.0}
    # straight catheter: the tip band around y = 0.825 m at the outer radius
    tip = points[points[:, 3] == 3.0]
    assert tip[:, 1] == pytest.approx(0.8235, abs=3e-3)
    assert np.hypot(tip[:, 0], tip[:, 2]) == pytest.approx(2e-3, abs=1.5e-3)


def test_unknown_backend_stops_the_node(harness):
    from catheter_control.ros.parameters import ParameterError

    with pytest.raises(ParameterError, match="backend: expected one of auto, canopen, sim"):
        TendonDrive(
            context=harness.context, parameter_overrides=[Parameter("backend", value="ethercat")]
        )


def test_setpoints_slew_after_enable(harness):
    """A commander's current command after (re-)enable is reached at max_setpoint_speed, not in one
    step."""
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[Parameter("max_setpoint_speed", value=0.01)],
        )
    )
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    start = node.supervisor.setpoints.copy()
    t0 = node.get_clock().now().nanoseconds * 1e-9
    probe.send([0.008] * 4)
    assert harness.spin_until(
        lambda: np.abs(node.supervisor.setpoints - start).max() > 0
    )  # ticks came
    harness.spin_for(0.1)  # more of the ramp
    moved = np.abs(node.supervisor.setpoints - start).max()
    elapsed = node.get_clock().now().nanoseconds * 1e-9 - t0
    assert 0 < moved <= 0.01 * elapsed + 1e-9


def test_cosserat_plant_closes_the_loop_and_the_camera_sees_the_rod(
    harness, default_model, fig8_goal
):
    """plant:=cosserat: the drive settles on the command against the rod under gravity; the cloud
    is the rod's."""
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("plant", value="cosserat"),
                Parameter("torque_sensor_noise", value=0.0),
            ],
        )
    )
    harness.add(SimCamera(context=harness.context))
    probe = DriveProbe(harness)
    target = InverseKinematics(default_model).solve(fig8_goal).displacements
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    probe.send(target)
    spool = node.backend.spool_parameters
    tolerance = float(spool.steady_state_error(10.0)) + 1.5 * spool.count_displacement
    assert _settle_fed(probe, target, tolerance)
    truth = node.backend.catheter.solution
    assert (
        truth.converged and truth.tip_position[2] > 0.03
    )  # flexed towards +z, though sagging under gravity
    assert np.array(probe.states[-1].effort) == pytest.approx(
        node.backend.catheter_state().tensions, abs=0.1
    )

    # one executor serves the drive's rod and the camera here (the camera gets its turn seldom, and
    # on a loaded machine renders true shapes queued from before the rod settled): wait for a cloud
    # of the settled rod
    def tip_error() -> float:
        if not probe.clouds:
            return math.inf
        points = np.frombuffer(bytes(probe.clouds[-1].data), dtype=np.float32).reshape(-1, 4)
        return float(
            np.linalg.norm(points[points[:, 3] == 3.0, :3].mean(axis=0) - truth.tip_position)
        )

    harness.spin_until(lambda: tip_error() < 4e-3, timeout=30.0)
    assert tip_error() < 4e-3  # the tip band (3 mm wide, on the surface)


def test_a_plant_slower_than_real_time_is_reported_not_a_stalled_loop(
    harness, default_model, fig8_goal
):
    """A wall-clock budget of 1 ms per tick cannot hold the rod's solves: simulated time is
    dropped, the drive
    says so (WARN), and its loop keeps running (no loop_timeout fault)."""
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("plant", value="cosserat"),
                Parameter("max_advance_wall_time", value=1e-3),
            ],
        )
    )
    probe = DriveProbe(harness)
    assert probe.connected()
    probe.send(InverseKinematics(default_model).solve(fig8_goal).displacements)
    assert harness.spin_until(
        lambda: "simulation slower than real time" in node.diagnostics.message, timeout=10.0
    )
    assert (
        node.diagnostics.level == "WARN"
        and float(node.diagnostics.values["sim_time_dropped_s"]) > 0
    )
    assert node.supervisor.mode.name == "ENABLED"  # the loop never stalled: no fault
    count = len(probe.states)
    assert harness.spin_until(lambda: len(probe.states) > count + 20, timeout=5.0)


def test_unknown_plant_stops_the_node(harness):
    from catheter_control.ros.parameters import ParameterError

    with pytest.raises(
        ParameterError, match="plant: expected one of .linear., .cosserat., got .rigid."
    ):
        TendonDrive(
            context=harness.context, parameter_overrides=[Parameter("plant", value="rigid")]
        )


# ------------------------------------------------- issue 10: tension feed-forward from
# tendon_command.effort
def _command(probe, positions, effort=()):
    from sensor_msgs.msg import JointState

    probe.command.publish(
        JointState(
            name=NAMES, position=[float(p) for p in positions], effort=[float(e) for e in effort]
        )
    )


def test_effort_is_the_feedforward_that_removes_the_servo_droop(harness, default_model, fig8_goal):
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("torque_sensor_noise", value=0.0),
                Parameter("command_timeout", value=0.0),
            ],
        )
    )
    probe = DriveProbe(harness)
    target = InverseKinematics(default_model).solve(fig8_goal).displacements
    tensions = node.backend.catheter.state(
        target
    ).tensions  # the linear plant is the model: 6.6 N on two
    spool = node.backend.spool_parameters
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    _command(probe, target, tensions)
    assert harness.spin_until(lambda: np.array_equal(node.supervisor.feedforward, tensions))
    assert probe.settle(target, 1.5 * spool.count_displacement)  # not r^2 T / kp = 92 um behind
    assert harness.spin_until(
        lambda: dict(node.status.values)["feedforward_max_N"] == f"{tensions.max():.4g}"
    )
    assert dict(node.status.values)["feedforward_supported"] == "true"
    # the live switch: off, the PD droop is back
    assert node.set_parameters([Parameter("tension_feedforward", value=False)])[0].successful
    droop = float(spool.steady_state_error(tensions.max()))
    assert harness.spin_until(
        lambda: np.max(target - np.array(probe.states[-1].position)) > 0.8 * droop
    )
    assert node.diagnostics.values["tension_feedforward"] == "off"


@pytest.mark.parametrize(
    "effort, reason",
    [
        ([1.0, float("nan"), 0.0, 0.0], "feed-forward tensions (effort) of tendon_1"),
        ([1.0, 0.0, -0.5, 0.0], "feed-forward tensions (effort) of tendon_2"),
        ([1.0, 0.0, 0.0], "effort: 4 names but 3 efforts"),
    ],
)
def test_a_bad_effort_is_refused_and_keeps_setpoints_and_feedforward(harness, effort, reason):
    node = harness.add(TendonDrive(context=harness.context))
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    good = [1.0, 0.5, 0.0, 0.2]
    _command(probe, [1e-3, 5e-4, 0.0, 2e-4], good)
    assert harness.spin_until(lambda: np.array_equal(node.supervisor.feedforward, good))
    _command(probe, [2e-3, 5e-4, 0.0, 2e-4], effort)
    assert harness.spin_until(lambda: node.rejected == 1)
    assert reason in node.diagnostics.message and node.diagnostics.level == "WARN"
    np.testing.assert_array_equal(node.supervisor.target, [1e-3, 5e-4, 0.0, 2e-4])
    np.testing.assert_array_equal(node.supervisor.feedforward, good)
    _command(probe, [1e-3, 5e-4, 0.0, 2e-4])  # an empty effort: no feed-forward
    assert harness.spin_until(lambda: not node.supervisor.feedforward.any())
    np.testing.assert_array_equal(node.backend.feedforward_torques, 0.0)


def test_estop_and_disable_zero_the_feedforward(harness):
    node = harness.add(TendonDrive(context=harness.context))
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: probe.command.get_subscription_count() > 0)
    for service, request in ((Trigger, Trigger.Request()), (SetBool, SetBool.Request(data=False))):
        _command(probe, [1e-3, 5e-4, 0.0, 2e-4], [1.0, 0.5, 0.0, 0.2])
        assert harness.spin_until(lambda: node.backend.feedforward_torques.any())
        assert probe.call(service, "estop" if service is Trigger else "enable", request).success
        assert not node.supervisor.feedforward.any()
        _command(probe, [1e-3, 5e-4, 0.0, 2e-4], [1.0, 0.5, 0.0, 0.2])  # refused: off
        harness.spin_for(0.1)
        assert not node.supervisor.feedforward.any()
        assert probe.call(Trigger, "reset_fault", Trigger.Request()).success
        assert probe.call(SetBool, "enable", SetBool.Request(data=True)).success
        assert not node.supervisor.feedforward.any() and not node.backend.feedforward_torques.any()


# ------------------------------------------------- issue 10: the camera's latency and pause
class ShapeSource:
    """Publishes a true backbone on sim/true_shape (as the sim drive does) and collects the
    camera's clouds."""

    def __init__(self, harness, model):
        from nav_msgs.msg import Path
        from sensor_msgs.msg import PointCloud2

        from catheter_control.ros.interface import SENSOR_QOS, SIM_TRUE_SHAPE, VISION_POINTS

        self.h, self.model = harness, model
        self.node = harness.node("shape_source")
        self.pub = self.node.create_publisher(Path, SIM_TRUE_SHAPE.name, SIM_TRUE_SHAPE.qos)
        self.clouds = []  # (receive time [s], cloud)
        self.node.create_subscription(
            PointCloud2,
            VISION_POINTS.name,
            lambda msg: self.clouds.append((self.now(), msg)),
            SENSOR_QOS,
        )

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish(self, q) -> None:
        from catheter_control.ros.conversions import path_message
        from catheter_control.sim.camera import sampled_backbone

        curve = sampled_backbone(self.model, q)
        self.pub.publish(
            path_message(
                curve.positions,
                curve.rotations,
                "catheter_base",
                self.node.get_clock().now().to_msg(),
            )
        )

    def stream(self, q, duration: float) -> None:
        """Publish ``q`` at ~100 Hz for ``duration`` [s] while spinning."""
        self.stream_until(q, lambda: False, duration)

    def stream_until(self, q, condition, timeout: float = 30.0) -> bool:
        """Publish ``q`` at ~100 Hz while spinning until ``condition()`` holds or ``timeout`` [s]
        passes (a bound for
        a loaded machine, not a timing test); returns whether it held."""
        import time

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.publish(q)
            self.h.spin_for(0.01)
        return bool(condition())


def _settle_fed(probe, target, tolerance: float, timeout: float = 30.0) -> bool:
    """Send ``target`` every 0.1 s (the command watchdog stays fed) until the encoders are within
    ``tolerance`` [m]
    of it or ``timeout`` [s] passes (a bound for a loaded machine, not a timing test)."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        probe.send(target)
        if probe.settle(target, tolerance, timeout=0.1):
            return True
    return False


def _stamp(cloud) -> float:
    return cloud.header.stamp.sec + 1e-9 * cloud.header.stamp.nanosec


def _tip_z(cloud) -> float:
    points = np.frombuffer(bytes(cloud.data), dtype=np.float32).reshape(-1, 4)
    return float(points[points[:, 3] == 3.0, 2].mean())


def test_camera_latency_stamps_the_capture_time_and_shows_the_old_shape(
    harness, default_model, fig8_goal
):
    camera = harness.add(
        SimCamera(
            context=harness.context,
            parameter_overrides=[
                Parameter("latency", value=0.1),
                Parameter("noise_std", value=0.0),
            ],
        )
    )
    source = ShapeSource(harness, default_model)
    straight = np.zeros(default_model.configuration_size)
    assert harness.spin_until(lambda: source.pub.get_subscription_count() > 0)
    assert source.stream_until(straight, lambda: len(source.clouds) >= 5)
    lags = [received - _stamp(cloud) for received, cloud in source.clouds]
    # never before its latency (a loaded executor adds to it, by no bound the code can give)
    assert min(lags) >= 0.1 - 1e-3
    assert source.stream_until(
        straight, lambda: len(camera.in_flight) > 0
    )  # a frame of the straight shape on its way
    switch = source.now()
    count = len(source.clouds)
    # the distal section bent towards +z: the tip band ~40 mm up, once a frame of it arrives
    assert source.stream_until(
        fig8_goal, lambda: any(_stamp(c) > switch + 0.05 for _, c in source.clouds[count:])
    )
    after = source.clouds[count:]
    for received, cloud in after:
        stamp = _stamp(cloud)
        if (
            stamp < switch
        ):  # captured before the switch: the straight catheter, though received after it
            assert abs(_tip_z(cloud)) < 3e-3
        elif stamp > switch + 0.05:  # captured after the bent shape reached the camera
            assert _tip_z(cloud) > 0.03
    assert any(
        stamp < switch for stamp in map(_stamp, (c for _, c in after))
    )  # the old shape, still in flight
    assert camera.diagnostics.values["latency_s"] == "0.1"


def test_a_resumed_camera_shows_no_shape_from_before_it_resumed(harness, default_model):
    """Was (CI, under load): after unpausing, the camera's first frames showed the last shape it
    had received
    while paused, stamped before the resume: a cloud of a scene the stopped camera never saw."""
    camera = harness.add(SimCamera(context=harness.context))
    source = ShapeSource(harness, default_model)
    straight = np.zeros(default_model.configuration_size)
    assert harness.spin_until(lambda: source.pub.get_subscription_count() > 0)
    assert camera.set_parameters([Parameter("paused", value=True)])[0].successful
    source.stream(straight, 0.3)  # shapes keep coming while paused
    count = len(source.clouds)
    assert camera.set_parameters([Parameter("paused", value=False)])[0].successful
    resumed = source.now()
    harness.spin_for(0.3)  # no new shape: nothing the resumed camera has seen
    assert len(source.clouds) == count
    assert source.stream_until(straight, lambda: len(source.clouds) > count + 3)
    assert all(_stamp(c) >= resumed - 1e-3 for _, c in source.clouds[count:])


def test_a_paused_camera_publishes_nothing_and_resumes(harness, default_model):
    camera = harness.add(
        SimCamera(context=harness.context, parameter_overrides=[Parameter("latency", value=0.05)])
    )
    source = ShapeSource(harness, default_model)
    straight = np.zeros(default_model.configuration_size)
    assert harness.spin_until(lambda: source.pub.get_subscription_count() > 0)
    assert source.stream_until(straight, lambda: source.clouds)
    assert camera.set_parameters([Parameter("paused", value=True)])[0].successful
    published = (
        camera.frames
    )  # the node's own count: a cloud published before the pause may still be on its way
    source.stream(straight, 0.4)  # the shape keeps coming: the camera is what stopped
    assert camera.frames == published  # nothing, not even the frames that were in flight
    count = len(source.clouds)
    assert camera.diagnostics.level == "WARN" and "paused" in camera.diagnostics.message
    assert camera.set_parameters([Parameter("paused", value=False)])[0].successful
    resumed = source.now()
    assert source.stream_until(straight, lambda: len(source.clouds) > count + 3)
    assert all(
        _stamp(c) >= resumed - 1e-3 for _, c in source.clouds[count:]
    )  # fresh captures only
