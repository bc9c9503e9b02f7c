"""Tendon drive: the simulated backend and the safety supervisor (no ROS)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from catheter_control.drive import (
    FAULT_DRIVE,
    FAULT_ESTOP,
    FAULT_TENSION,
    DriveMode,
    DriveState,
    DriveSupervisor,
    Level,
    SimDriveBackend,
    TendonDriveBackend,
)
from catheter_control.sim import CatheterState, LinearCatheter, SpoolParameters


class LoadedCatheter:
    """The beam model with an external load that scales every tension (e.g. tissue contact)."""

    def __init__(self, model):
        self._plant = LinearCatheter(model)
        self.model = model
        self.tendon_names = model.tendon_names
        self.load_factor = 1.0

    def state(self, displacements):
        s = self._plant.state(displacements)
        return CatheterState(s.tensions * self.load_factor, s.configuration, s.slack)


@pytest.fixture
def backend(default_model):
    return SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=0.0)


def _supervisor(backend, tension_limit=5.0, timeout=0.5, limits=3e-3):
    n = backend.n_tendons
    return DriveSupervisor(backend, np.full(n, -limits), np.full(n, limits), tension_limit, timeout)


# --------------------------------------------------------------- sim backend
def test_sim_backend_follows_a_setpoint_and_reads_the_catheter(backend, default_model):
    assert isinstance(backend, TendonDriveBackend)
    assert backend.tendon_names == default_model.tendon_names and not backend.enabled
    backend.enable()
    backend.write_setpoints(np.full(4, 1e-3))
    backend.advance(0.1)
    state = backend.read()
    assert isinstance(state, DriveState) and state.stamp == pytest.approx(0.1)
    truth = backend.catheter_state()
    np.testing.assert_array_equal(state.tensions, truth.tensions)  # no noise, no bias
    plant = LinearCatheter(default_model)
    np.testing.assert_allclose(truth.tensions, plant.state(backend.true_displacements()).tensions)
    count = backend.spool_parameters.count_displacement
    np.testing.assert_allclose(state.positions, backend.true_displacements(), atol=0.5 * count + 1e-12)
    np.testing.assert_allclose(state.positions / count, np.round(state.positions / count), atol=1e-6)  # quantized
    # at rest but for the quantization dither: the encoder velocity is within one count per period
    np.testing.assert_allclose(state.velocities, 0.0, atol=count * backend.spool_parameters.servo_rate)
    # holding ~1 N: on average the torque is r T; each sample carries the derivative term's
    # quantization chatter (kd x one count per period = 4 mN m)
    p = backend.spool_parameters
    chatter = p.kd * p.count_angle * p.servo_rate
    assert np.abs(state.motor_torques - p.spool_radius * truth.tensions).max() <= 1.5 * chatter
    torques = []
    for _ in range(200):
        backend.advance(p.dt)
        torques.append(backend.read().motor_torques)
    np.testing.assert_allclose(np.mean(torques, axis=0), p.spool_radius * truth.tensions, atol=0.1 * chatter)


def test_simulated_time_is_exact_over_a_long_run(default_model):
    rate = 997.0  # a period that is not a round fraction of the tick
    drive = SimDriveBackend(LinearCatheter(default_model), SpoolParameters(servo_rate=rate), torque_sensor_noise=0.0)
    drive.enable()
    drive.write_setpoints(np.array([1e-3, 0.5e-3, 0.0, 0.2e-3]))
    tick, asked = 1.0 / 30.0, 0.0
    start = time.perf_counter()
    for _ in range(900):  # 30 s of simulated time
        drive.advance(tick)
        asked += tick
        assert abs(drive.simulated_time - asked) <= 0.5 / rate + 1e-12
    wall = time.perf_counter() - start
    assert drive.servo_steps == round(30.0 * rate)
    assert drive.simulated_time == drive.servo_steps / rate
    assert drive.read().stamp == drive.simulated_time
    rng = np.random.default_rng(0)
    for duration in rng.uniform(0, 3e-3, 200):  # ticks shorter than a servo period
        drive.advance(float(duration))
        asked += duration
        assert abs(drive.simulated_time - asked) <= 0.5 / rate + 1e-9
    drive.advance(0.0)
    print(f"\nreal-time factor, 4 tendons at {rate:g} Hz: {30.0 / wall:.1f} simulated s per wall s")


def test_disabled_motors_give_no_torque_and_enable_does_not_jump(backend):
    backend.write_setpoints(np.full(4, 2e-3))  # stored but not servoed while disabled
    backend.advance(0.05)
    assert (backend.read().motor_torques == 0).all() and (backend.true_displacements() == 0).all()
    backend.enable()
    np.testing.assert_array_equal(backend.setpoints, 0.0)  # enable holds the measured position
    backend.write_setpoints(np.full(4, 2e-3))
    backend.advance(0.1)
    pulled = backend.true_displacements()
    assert (pulled > 1.9e-3).all()
    backend.disable()
    for _ in range(60):
        backend.advance(0.005)
        assert (backend.read().motor_torques == 0).all()
    # unpowered, the tensions back-drive the spools (against viscous friction) until they relax
    assert (backend.true_displacements() < pulled - 1.5e-3).all()
    assert backend.catheter_state().tensions.max() < 0.05
    backend.enable()
    np.testing.assert_array_equal(backend.setpoints, backend.read().positions)


def test_torque_sensor_noise_statistics(default_model):
    bias = np.array([0.1, -0.2, 0.0, 0.05])
    sigma = 0.02
    drive = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=sigma, torque_sensor_bias=bias, seed=42)
    drive.enable()
    drive.write_setpoints(np.full(4, 1e-3))
    drive.advance(0.08)
    truth = drive.catheter_state().tensions
    n = 4000
    readings = np.array([drive.read().tensions for _ in range(n)])  # the plant is still between reads
    error = readings - truth
    # 5 standard errors: of the mean sigma/sqrt(n), of the standard deviation ~sigma/sqrt(2n)
    np.testing.assert_allclose(error.mean(axis=0), bias, atol=5 * sigma / math.sqrt(n))
    np.testing.assert_allclose(error.std(axis=0, ddof=1), sigma, atol=5 * sigma / math.sqrt(2 * n))
    assert abs(np.corrcoef(error.T)[0, 1]) < 5 / math.sqrt(n)  # independent channels
    same = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=sigma, seed=42)
    other = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=sigma, seed=42)
    np.testing.assert_array_equal(same.read().tensions, other.read().tensions)
    scalar = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=0.0, torque_sensor_bias=0.3)
    np.testing.assert_array_equal(scalar.read().tensions, 0.3)


def test_sim_backend_rejects_bad_input(backend, default_model):
    with pytest.raises(ValueError, match="positions_m"):
        backend.write_setpoints([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="positions_m"):
        backend.write_setpoints([0.0, math.nan, 0.0, 0.0])
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match="duration_s"):
            backend.advance(bad)
    with pytest.raises(ValueError, match="torque_sensor_noise"):
        SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=-1.0)
    with pytest.raises(ValueError, match="torque_sensor_bias"):
        SimDriveBackend(LinearCatheter(default_model), torque_sensor_bias=[0.0, 0.1])
    with pytest.raises(ValueError, match="catheter"):
        SimDriveBackend(default_model)
    with backend:
        backend.enable()
    assert not backend.enabled
    with pytest.raises(RuntimeError, match="closed"):
        backend.read()


# ---------------------------------------------------------------- supervisor
def test_supervisor_starts_disabled_and_enables_in_place(backend):
    supervisor = _supervisor(backend)
    status = supervisor.update(0.0)
    assert status.mode is DriveMode.DISABLED and status.level is Level.WARN and not backend.enabled
    report = supervisor.command(np.full(4, 1e-3), 0.0)
    assert not report.applied and "disabled" in report.reason
    assert supervisor.enable() and backend.enabled
    np.testing.assert_array_equal(backend.setpoints, backend.read().positions)
    status = supervisor.update(0.0)
    assert status.level is Level.OK and status.mode is DriveMode.ENABLED
    assert dict(status.values)["command_age_s"] == "none since enable"
    assert status.drive.stamp == backend.simulated_time


def test_supervisor_clips_and_reports(backend):
    supervisor = _supervisor(backend, limits=2e-3)
    supervisor.enable()
    report = supervisor.command([1e-3, 2.5e-3, -4e-3, 0.0], 0.0)
    assert report.applied and report.clipped == ("tendon_1", "tendon_2")
    np.testing.assert_array_equal(report.setpoints, [1e-3, 2e-3, -2e-3, 0.0])
    np.testing.assert_array_equal(backend.setpoints, report.setpoints)
    backend.advance(0.05)
    status = supervisor.update(0.05)
    assert status.level is Level.WARN and status.clipped_tendons == ("tendon_1", "tendon_2")
    values = dict(status.values)
    assert values["clipped_tendons"] == "tendon_1,tendon_2" and values["limits_hit"] == "tendon_1,tendon_2"
    assert "tendon_2" in status.slack_tendons and values["slack_free"] == "false"  # pushed: slack
    assert supervisor.command([1e-3, 1e-3, 1e-3, 1e-3], 0.06).clipped == ()
    backend.advance(0.05)
    status = supervisor.update(0.11)
    assert status.level is Level.OK and status.slack_free and status.message == "ok"


def test_supervisor_rejects_bad_commands_and_keeps_the_last_good(backend):
    supervisor = _supervisor(backend)
    supervisor.enable()
    supervisor.command([1e-3, 0.0, 0.0, 0.0], 0.0)
    good = backend.setpoints
    for bad in ([1e-3, 0.0, 0.0], [math.nan, 0, 0, 0], [0, 0, math.inf, 0], "abcd"):
        with pytest.raises(ValueError, match="positions"):
            supervisor.command(bad, 0.1)
    with pytest.raises(ValueError, match="now"):
        supervisor.command([0, 0, 0, 0], math.nan)
    np.testing.assert_array_equal(backend.setpoints, good)
    np.testing.assert_array_equal(supervisor.setpoints, good)


def test_supervisor_tension_fault_holds_and_reset_is_refused_while_over(backend):
    supervisor = _supervisor(backend, tension_limit=0.7)
    supervisor.enable()
    supervisor.command(np.full(4, 1e-3), 0.0)  # proximal tendons end at ~1 N > 0.7 N
    fault_at = None
    for k in range(1, 60):
        backend.advance(0.002)
        status = supervisor.update(0.002 * k)
        if status.mode is DriveMode.FAULT:
            fault_at = status
            break
    assert fault_at is not None and fault_at.level is Level.ERROR and fault_at.fault_reason == FAULT_TENSION
    assert set(fault_at.over_tension_tendons) <= {"tendon_0", "tendon_1"} and fault_at.over_tension_tendons
    assert "tendon_" in fault_at.fault_detail and "> 0.7 N" in fault_at.fault_detail
    hold = fault_at.drive.positions
    np.testing.assert_array_equal(backend.setpoints, hold)  # holds what it measured at the fault
    assert backend.enabled  # holding, motors on
    assert not supervisor.command(np.full(4, 1e-3), 0.2).applied
    backend.advance(0.1)
    status = supervisor.update(0.3)
    assert status.mode is DriveMode.FAULT
    # stopped near the hold position (it was moving at the fault): its overshoot plus the PD's load error
    assert np.abs(backend.true_displacements() - hold).max() < 60e-6
    assert not supervisor.reset_fault() and "refused" in supervisor.message  # still over the limit
    assert not supervisor.enable()
    supervisor.disable()  # let the tendons relax
    assert not backend.enabled and supervisor.mode is DriveMode.FAULT
    backend.advance(0.1)
    supervisor.update(0.4)
    assert supervisor.reset_fault() and supervisor.mode is DriveMode.DISABLED
    assert supervisor.update(0.4).level is Level.WARN


def test_supervisor_tension_fault_from_an_external_load_resets_to_holding(default_model):
    catheter = LoadedCatheter(default_model)
    backend = SimDriveBackend(catheter, torque_sensor_noise=0.0)
    supervisor = _supervisor(backend, tension_limit=2.0)
    supervisor.enable()
    supervisor.command(np.full(4, 1e-3), 0.0)
    backend.advance(0.1)
    assert supervisor.update(0.1).mode is DriveMode.ENABLED
    catheter.load_factor = 3.0  # contact: tensions rise at the same displacements
    backend.advance(0.002)
    status = supervisor.update(0.102)
    assert status.fault_reason == FAULT_TENSION
    assert not supervisor.reset_fault()
    catheter.load_factor = 1.0  # contact released
    backend.advance(0.05)
    supervisor.update(0.15)
    assert supervisor.reset_fault() and supervisor.mode is DriveMode.ENABLED and backend.enabled
    np.testing.assert_array_equal(backend.setpoints, supervisor.setpoints)
    assert supervisor.command(np.full(4, 0.5e-3), 0.16).applied


def test_supervisor_estop_latches(backend):
    supervisor = _supervisor(backend)
    supervisor.enable()
    supervisor.command(np.full(4, 1e-3), 0.0)
    backend.advance(0.05)
    supervisor.estop()
    assert not backend.enabled and supervisor.mode is DriveMode.FAULT
    backend.advance(0.01)
    status = supervisor.update(0.06)
    assert status.level is Level.ERROR and status.fault_reason == FAULT_ESTOP
    assert (status.drive.motor_torques == 0).all()
    assert not supervisor.enable() and not backend.enabled
    assert not supervisor.command(np.full(4, 1e-3), 0.07).applied
    assert supervisor.update(10.0).fault_reason == FAULT_ESTOP  # latched, whatever the time
    backend.advance(0.1)
    assert supervisor.reset_fault() and supervisor.mode is DriveMode.DISABLED and not backend.enabled
    assert supervisor.enable() and backend.enabled


def test_supervisor_watchdog_holds_after_timeout(backend):
    supervisor = _supervisor(backend, timeout=0.5)
    supervisor.enable()
    supervisor.command(np.full(4, 2e-3), 0.0)
    backend.advance(0.01)
    assert not supervisor.update(0.4).stale_command
    backend.advance(0.005)  # still moving towards 2 mm when the watchdog fires
    status = supervisor.update(0.6)
    assert status.stale_command and status.level is Level.WARN and "stale" in status.message
    assert dict(status.values)["watchdog"] == "stale"
    np.testing.assert_array_equal(backend.setpoints, status.drive.positions)
    assert (backend.setpoints < 2e-3 - 0.1e-3).all()  # it holds where it was, not at the stale target
    backend.advance(0.1)
    assert supervisor.update(0.7).stale_command
    assert supervisor.command(np.full(4, 1e-3), 0.8).applied
    assert not supervisor.update(0.8).stale_command
    no_watchdog = _supervisor(SimDriveBackend(LinearCatheter(backend.catheter.model)), timeout=math.inf)
    no_watchdog.enable()
    no_watchdog.command(np.zeros(4), 0.0)
    assert not no_watchdog.update(1e9).stale_command


def test_supervisor_faults_when_the_drive_drops_out(backend):
    supervisor = _supervisor(backend)
    supervisor.enable()
    backend.disable()  # e.g. a drive fault, behind the supervisor's back
    status = supervisor.update(0.0)
    assert status.fault_reason == FAULT_DRIVE and status.level is Level.ERROR
    assert supervisor.reset_fault() and supervisor.mode is DriveMode.DISABLED


def test_supervisor_validates_its_parameters(backend):
    n = 4
    with pytest.raises(ValueError, match="lower < upper"):
        DriveSupervisor(backend, np.zeros(n), np.zeros(n), 5.0, 0.5)
    with pytest.raises(ValueError, match="upper_limits"):
        DriveSupervisor(backend, np.zeros(n), np.ones(3), 5.0, 0.5)
    with pytest.raises(ValueError, match="tension_limit"):
        DriveSupervisor(backend, -np.ones(n), np.ones(n), 0.0, 0.5)
    with pytest.raises(ValueError, match="command_timeout"):
        DriveSupervisor(backend, -np.ones(n), np.ones(n), 5.0, -1.0)
    with pytest.raises(ValueError, match="backend"):
        DriveSupervisor("backend", -np.ones(n), np.ones(n), 5.0, 0.5)


def test_setpoints_slew_at_max_speed_and_follow_tightened_limits(backend):
    n = backend.n_tendons
    sup = DriveSupervisor(backend, np.full(n, -3e-3), np.full(n, 3e-3), 5.0, 10.0, max_speed=0.01)
    assert sup.enable()
    start = sup.setpoints.copy()
    sup.update(0.0)
    sup.command(np.full(n, 2e-3), 0.0)
    assert sup.setpoints == pytest.approx(start)  # nothing moves before time passes
    for k in range(1, 11):  # 10 ms ticks: at most 0.1 mm per tick
        backend.advance(0.01)
        sup.update(0.01 * k)
        assert np.abs(sup.setpoints - start).max() <= 0.01 * 0.01 * k + 1e-15
    for k in range(11, 40):
        backend.advance(0.01)
        sup.update(0.01 * k)
    assert sup.setpoints == pytest.approx(np.full(n, 2e-3))
    sup.set_limits(np.full(n, -3e-3), np.full(n, 1e-3), 5.0, 10.0)
    assert sup.target == pytest.approx(np.full(n, 1e-3))  # the target is clipped at once, the set-points slew there
    with pytest.raises(ValueError, match="max_speed"):
        sup.set_max_speed(-1.0)


def test_displacement_ramp_is_a_straight_line_at_the_speed_bound():
    from catheter_control.control import DisplacementRamp

    ramp = DisplacementRamp([0.0, 1e-3, 0.0], [4e-3, 1e-3, -2e-3], 1_000_000_000, 0.02)
    assert ramp.duration == pytest.approx(0.2)
    y, done = ramp.at(1_000_000_000 + 50_000_000)  # 50 ms in: a quarter of the way
    assert not done and y == pytest.approx([1e-3, 1e-3, -0.5e-3])
    assert ramp.at(0)[0] == pytest.approx([0.0, 1e-3, 0.0])  # before the start: at the start
    y, done = ramp.at(2_000_000_000)
    assert done and y == pytest.approx([4e-3, 1e-3, -2e-3])
    with pytest.raises(ValueError, match="max_speed"):
        DisplacementRamp([0.0], [1.0], 0, 0.0)
    with pytest.raises(ValueError, match="target"):
        DisplacementRamp([0.0, 0.0], [1.0], 0, 1.0)
