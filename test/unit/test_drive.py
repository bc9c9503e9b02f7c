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
from catheter_control.drive.spool import SpoolParameters
from catheter_control.sim import CatheterState, LinearCatheter
from catheter_control.model import BeamConfigurationModel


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
    return DriveSupervisor(
        backend, np.full(n, -limits), np.full(n, limits), tension_limit, timeout
    )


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
    np.testing.assert_allclose(
        state.positions, backend.true_displacements(), atol=0.5 * count + 1e-12
    )
    np.testing.assert_allclose(
        state.positions / count, np.round(state.positions / count), atol=1e-6
    )  # quantized
    # at rest but for the quantization dither: the encoder velocity is within one count per period
    np.testing.assert_allclose(
        state.velocities, 0.0, atol=count * backend.spool_parameters.servo_rate
    )
    # holding ~1 N: on average the torque is r T; each sample carries the derivative term's
    # quantization chatter (kd x one count per period = 4 mN m)
    p = backend.spool_parameters
    chatter = p.kd * p.count_angle * p.servo_rate
    assert np.abs(state.motor_torques - p.spool_radius * truth.tensions).max() <= 1.5 * chatter
    torques = []
    for _ in range(200):
        backend.advance(p.dt)
        torques.append(backend.read().motor_torques)
    np.testing.assert_allclose(
        np.mean(torques, axis=0), p.spool_radius * truth.tensions, atol=0.1 * chatter
    )


def test_simulated_time_is_exact_over_a_long_run(default_model):
    rate = 997.0  # a period that is not a round fraction of the tick
    drive = SimDriveBackend(
        LinearCatheter(default_model), SpoolParameters(servo_rate=rate), torque_sensor_noise=0.0
    )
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
    print(
        f"\nreal-time factor, 4 tendons at {rate:g} Hz: {30.0 / wall:.1f} simulated s per wall s"
    )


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
    drive = SimDriveBackend(
        LinearCatheter(default_model), torque_sensor_noise=sigma, torque_sensor_bias=bias, seed=42
    )
    drive.enable()
    drive.write_setpoints(np.full(4, 1e-3))
    drive.advance(0.08)
    truth = drive.catheter_state().tensions
    n = 4000
    readings = np.array(
        [drive.read().tensions for _ in range(n)]
    )  # the plant is still between reads
    error = readings - truth
    # 5 standard errors: of the mean sigma/sqrt(n), of the standard deviation ~sigma/sqrt(2n)
    np.testing.assert_allclose(error.mean(axis=0), bias, atol=5 * sigma / math.sqrt(n))
    np.testing.assert_allclose(error.std(axis=0, ddof=1), sigma, atol=5 * sigma / math.sqrt(2 * n))
    assert abs(np.corrcoef(error.T)[0, 1]) < 5 / math.sqrt(n)  # independent channels
    same = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=sigma, seed=42)
    other = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=sigma, seed=42)
    np.testing.assert_array_equal(same.read().tensions, other.read().tensions)
    scalar = SimDriveBackend(
        LinearCatheter(default_model), torque_sensor_noise=0.0, torque_sensor_bias=0.3
    )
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


#: Encoder zero errors of the issue-11 test bag [m].
ZERO_OFFSETS = np.array([0.5e-3, -0.5e-3, 0.3e-3, 0.0])


@pytest.mark.parametrize("plant", ["linear", "cosserat"])
def test_a_plant_with_tendon_zero_offsets_is_a_drive_whose_encoder_zeros_are_off(
    default_parameters, plant
):
    """The plant's catheter.tendon_zero_offsets (catheter_sim --plant-params): the encoders read
    the set-point,
    the tendons sit at set-point - offset -- where the plant without offsets sits when commanded
    there."""
    import dataclasses

    from catheter_control.sim.rod.plant import CosseratCatheter

    def make(params):
        model = BeamConfigurationModel(params)
        catheter = (
            LinearCatheter(model) if plant == "linear" else CosseratCatheter(model, solve_every=1)
        )
        return SimDriveBackend(catheter, torque_sensor_noise=0.0, max_advance_wall_time=None)

    off = make(dataclasses.replace(default_parameters, tendon_zero_offsets=ZERO_OFFSETS))
    exact = make(default_parameters)
    y = np.array([2e-3, 1e-3, 3e-3, 1.5e-3])
    for backend, setpoints in ((off, y), (exact, y - ZERO_OFFSETS)):
        backend.enable()
        backend.write_setpoints(setpoints)
        backend.advance(0.3)
    # the same tendons, the same tensions and shape; the readings differ by the offsets
    np.testing.assert_allclose(
        off.catheter_state().tensions, exact.catheter_state().tensions, rtol=0, atol=0.02
    )
    np.testing.assert_allclose(
        off.catheter_state().configuration, exact.catheter_state().configuration, rtol=0, atol=0.02
    )
    p = off.spool_parameters
    droop = p.steady_state_error(off.catheter_state().tensions) + 1.5 * p.count_displacement
    assert (np.abs(off.read().positions - y) <= droop).all()


# ---------------------------------------------------------------- supervisor
def test_an_enable_the_backend_did_not_carry_out_is_refused_and_latched(backend):
    """Was: a CANopen drive that never reached operation enabled (its backend quick-stopped and
    said why in
    ``fault``) was reported enabled: ``~/enable`` answered success with the motors off."""
    supervisor = _supervisor(backend)

    class Refusing(type(backend)):
        fault = "CiA 402 enable operation: node 1 (tendon_0) is in switched on"

        def enable(self):
            pass  # what a backend does when its drives refuse: stays off, says why

    backend.__class__ = Refusing
    assert not supervisor.enable()
    assert not backend.enabled
    assert "node 1 (tendon_0) is in switched on" in supervisor.message
    status = supervisor.update(0.0)
    assert status.mode is DriveMode.FAULT and supervisor.fault_reason == "drive_disabled"
    assert "node 1 (tendon_0)" in status.message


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
    assert (
        values["clipped_tendons"] == "tendon_1,tendon_2"
        and values["limits_hit"] == "tendon_1,tendon_2"
    )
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
    assert (
        fault_at is not None
        and fault_at.level is Level.ERROR
        and fault_at.fault_reason == FAULT_TENSION
    )
    assert (
        set(fault_at.over_tension_tendons) <= {"tendon_0", "tendon_1"}
        and fault_at.over_tension_tendons
    )
    assert "tendon_" in fault_at.fault_detail and "> 0.7 N" in fault_at.fault_detail
    # bumpless: the set-points stay what they were (the command, written at once with no speed
    # bound), they are not re-servoed to the measured positions
    np.testing.assert_array_equal(backend.setpoints, np.full(4, 1e-3))
    assert backend.enabled  # holding, motors on
    assert not supervisor.command(np.full(4, 2e-3), 0.2).applied
    backend.advance(0.1)
    status = supervisor.update(0.3)
    assert status.mode is DriveMode.FAULT
    np.testing.assert_array_equal(backend.setpoints, np.full(4, 1e-3))
    # at rest on the held set-points: behind them by the PD's load error r^2 T / kp, within two
    # counts
    p = backend.spool_parameters
    expected = 1e-3 - p.steady_state_error(backend.catheter_state().tensions)
    assert np.abs(backend.true_displacements() - expected).max() < 2 * p.count_displacement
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
    assert (
        supervisor.reset_fault() and supervisor.mode is DriveMode.DISABLED and not backend.enabled
    )
    assert supervisor.enable() and backend.enabled


def test_a_fault_latched_before_the_supervisor_is_restored_until_reset(backend):
    """The node rebuilds its supervisor on configure; a fault it kept latches in the new one (issue
    16 §1)."""
    supervisor = _supervisor(backend)
    supervisor.restore_fault(FAULT_ESTOP, "emergency stop")
    assert (
        supervisor.mode is DriveMode.FAULT
        and supervisor.fault_detail == "emergency stop"
        and not backend.enabled
    )
    assert not supervisor.enable() and not supervisor.command(np.full(4, 1e-3), 0.0).applied
    assert supervisor.reset_fault() and supervisor.mode is DriveMode.DISABLED
    with pytest.raises(ValueError, match="reason"):
        supervisor.restore_fault("bogus", "")


def test_supervisor_watchdog_holds_after_timeout(backend):
    n = backend.n_tendons
    supervisor = DriveSupervisor(
        backend,
        np.full(n, -3e-3),
        np.full(n, 3e-3),
        5.0,
        0.5,
        max_speed=0.004,
        command_name="tendon_command",
    )
    supervisor.enable()
    supervisor.update(0.0)
    supervisor.command(np.full(4, 2e-3), 0.0)
    for k in range(1, 41):  # slewing at 4 mm/s: 1.6 mm at 0.4 s
        backend.advance(0.01)
        assert not supervisor.update(0.01 * k).stale_command
    backend.advance(0.01)
    before = supervisor.setpoints
    status = supervisor.update(0.51)  # still slewing towards 2 mm when the watchdog fires
    assert status.stale_command and status.level is Level.WARN
    assert "stale tendon_command: last 0.510 s ago, timeout 0.5 s" in status.message
    assert dict(status.values)["watchdog"] == "stale"
    # bumpless: the set-points stay where the slew was (not re-servoed to the measured positions),
    # and the slew stops there, short of the stale target
    np.testing.assert_array_equal(backend.setpoints, before)
    np.testing.assert_array_equal(supervisor.target, before)
    assert (backend.setpoints < 2e-3 - 0.3e-3).all()
    backend.advance(0.1)
    assert supervisor.update(0.7).stale_command
    assert supervisor.command(np.full(4, 1e-3), 0.8).applied
    assert not supervisor.update(0.8).stale_command
    no_watchdog = _supervisor(
        SimDriveBackend(LinearCatheter(backend.catheter.model)), timeout=math.inf
    )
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
    assert sup.target == pytest.approx(
        np.full(n, 1e-3)
    )  # the target is clipped at once, the set-points slew there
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


# ------------------------------------------------- issue 9: bumpless hold, refusals, loop watchdog
def _settled_under_load(
    default_model, command, timeout=0.5, max_speed=math.inf, tension_limit=20.0, tensions=None
):
    backend = SimDriveBackend(LinearCatheter(default_model), torque_sensor_noise=0.0)
    n = backend.n_tendons
    sup = DriveSupervisor(
        backend, np.full(n, -5e-3), np.full(n, 0.02), tension_limit, timeout, max_speed=max_speed
    )
    sup.enable()
    sup.update(0.0)
    sup.command(command, 0.0, tensions)
    for k in range(1, 51):  # 0.25 s in 5 ms ticks: settled
        backend.advance(0.005)
        sup.update(0.005 * k)
    return backend, sup


LOADED = np.array(
    [0.0, 0.0, 0.0, 0.01]
)  # tendon_3 pulled 10 mm: ~6 N, i.e. ~85 um of PD load error


def test_watchdog_hold_does_not_move_a_loaded_tendon(default_model):
    """Was: the hold re-servoed to the measured positions, and the loaded tendon crept ~85 um
    towards slack."""
    backend, sup = _settled_under_load(default_model, LOADED, timeout=0.3)
    p = backend.spool_parameters
    tension = backend.catheter_state().tensions[3]
    assert (
        p.steady_state_error(tension) > 40 * p.count_displacement
    )  # the load error a bad hold would release
    before = backend.true_displacements()
    t = 0.25
    for _ in range(100):  # 0.5 s: the watchdog fires at 0.3 s, then holds
        t += 0.005
        backend.advance(0.005)
        status = sup.update(t)
    assert status.stale_command
    assert np.abs(backend.true_displacements() - before).max() < p.count_displacement


def test_tension_fault_hold_does_not_move_a_loaded_tendon(default_model):
    backend, sup = _settled_under_load(default_model, LOADED, timeout=10.0)
    p = backend.spool_parameters
    before = backend.true_displacements()
    sup.set_limits(
        sup.lower_limits, sup.upper_limits, 0.5 * backend.catheter_state().tensions[3], 10.0
    )
    t = 0.25
    for _ in range(60):
        t += 0.005
        backend.advance(0.005)
        status = sup.update(t)
    assert status.fault_reason == FAULT_TENSION and backend.enabled
    assert np.abs(backend.true_displacements() - before).max() < p.count_displacement


def test_stale_then_fresh_commands_do_not_move_a_loaded_tendon(default_model):
    """A commander slower than the watchdog: stale and fresh alternate; the tendon stays (was ~94
    um per cycle)."""
    backend, sup = _settled_under_load(default_model, LOADED, timeout=10.0, max_speed=0.05)
    sup.set_limits(
        sup.lower_limits, sup.upper_limits, sup.tension_limit, 0.1
    )  # settled at 0.05 m/s first
    p = backend.spool_parameters
    before = backend.true_displacements()
    t, stale_seen, track = 0.25, 0, []
    for k in range(1, 301):  # 1.5 s, a command every 0.15 s > the 0.1 s timeout
        t += 0.005
        if k % 30 == 0:
            sup.command(LOADED, t)
        backend.advance(0.005)
        stale_seen += sup.update(t).stale_command
        track.append(backend.true_displacements())
    assert stale_seen > 50  # it did go stale between commands
    assert np.abs(np.array(track) - before).max() < p.count_displacement


def test_a_refused_command_is_kept_in_the_status(backend):
    sup = _supervisor(backend)
    sup.enable()
    sup.update(0.0)
    sup.command(np.full(4, 5e-3), 0.0)  # clipped: already WARN
    sup.refused("tendon_command: missing tendons tendon_3", 0.01)
    for t in (0.02, 0.5, 1.5):
        status = sup.update(t)
        values = dict(status.values)
        assert values["last_refused_command"] == "tendon_command: missing tendons tendon_3"
        assert float(values["last_refused_command_age_s"]) == pytest.approx(t - 0.01, abs=1e-3)
        assert "command refused: tendon_command: missing tendons tendon_3" in status.message
    status = sup.update(10.0)  # long after: not WARN for it any more, but still in the key-values
    assert "refused" not in status.message and dict(status.values)["refused_commands"] == "1"
    assert dict(status.values)["last_refused_command"].endswith("tendon_3")
    sup.estop()
    assert not sup.command(np.zeros(4), 10.5).applied
    assert dict(sup.update(10.6).values)["last_refused_command"] == "fault estop latched"


def test_tightened_limit_applies_to_the_setpoints_without_a_speed_bound(backend):
    """With max_speed = inf, the set-points were left beyond a tightened limit until the next
    command."""
    sup = _supervisor(backend, limits=3e-3)
    sup.enable()
    sup.command(np.full(4, 2e-3), 0.0)
    sup.update(0.0)
    sup.set_limits(np.full(4, -3e-3), np.full(4, 1e-3), 5.0, 0.5)
    sup.update(0.01)
    assert backend.setpoints.max() <= 1e-3


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_loop_watchdog_disables_a_stalled_loop(backend):
    from catheter_control.drive.supervisor import FAULT_LOOP
    from catheter_control.drive.watchdog import LoopWatchdog

    clock = _Clock()
    dog = LoopWatchdog(backend, 0.1, clock=clock)
    backend.enable()
    clock.t += 1.0
    assert not dog.check() and backend.enabled  # not armed before the loop first ran
    dog.feed()
    clock.t += 0.09
    assert not dog.check() and backend.enabled
    clock.t += 0.02
    assert (
        dog.check(late=True) is False and backend.enabled
    )  # a late check gives one more timeout ...
    clock.t += 0.11
    assert dog.check(late=True) and not backend.enabled  # ... once per stall
    detail = dog.take_trip()
    assert "loop_timeout 0.1 s" in detail and dog.take_trip() is None
    sup = _supervisor(backend)
    sup.enable()
    sup.loop_stalled(detail)
    assert sup.mode is DriveMode.FAULT and sup.fault_reason == FAULT_LOOP and not backend.enabled
    assert sup.update(0.0).level is Level.ERROR and not sup.enable()
    assert sup.reset_fault() and sup.mode is DriveMode.DISABLED
    # a trip with the motors already off disables again but records nothing
    dog.feed()
    clock.t += 1.0
    assert not dog.check() and dog.take_trip() is None
    with pytest.raises(ValueError, match="loop_timeout"):
        LoopWatchdog(backend, 0.0)


def test_loop_watchdog_thread_disables_within_its_timeout(backend):
    from catheter_control.drive.watchdog import LoopWatchdog

    dog = LoopWatchdog(backend, 0.05)
    backend.enable()
    dog.start()
    try:
        for _ in range(20):  # a loop that runs: fed every 10 ms, never tripped
            dog.feed()
            time.sleep(0.01)
        assert backend.enabled and not dog.tripped
        time.sleep(
            0.5
        )  # the loop stops: tripped within 0.05 s (+ one poll, + one late-check grace)
        assert not backend.enabled and dog.tripped
    finally:
        dog.stop()


def test_loop_watchdog_feed_returns_how_long_the_loop_did_not_run_across_a_graced_stall(backend):
    """A process stopped (SIGSTOP) stops the watchdog thread with the loop: its first check after
    the resume is
    late and gives one more timeout; the loop's feed then says how long it did not run, for the
    loop to act on."""
    from catheter_control.drive.watchdog import LoopWatchdog

    clock = _Clock()
    dog = LoopWatchdog(backend, 0.25, clock=clock)
    backend.enable()
    assert dog.feed() is None  # nothing before the first feed
    clock.t += 0.004
    assert dog.feed() == pytest.approx(0.004)
    clock.t += 3.0  # stopped
    assert not dog.check(late=True) and backend.enabled  # the late check's grace
    assert dog.feed() == pytest.approx(3.0)  # the whole gap, not the time since the grace
    clock.t += 1.0
    assert dog.check() and not backend.enabled  # tripped: the gap after the trip is still reported
    clock.t += 0.5
    assert dog.feed() == pytest.approx(1.5)


# ------------------------------------------------- issue 10: tension feed-forward
def _run(backend, sup, t, duration, tick=0.005):
    """Tick the drive for ``duration`` [s] from ``t``; the last status and the new time."""
    status = None
    for _ in range(int(round(duration / tick))):
        t += tick
        backend.advance(tick)
        status = sup.update(t)
    return status, t


def _model_tensions(default_model, command):
    return (
        LinearCatheter(default_model).state(command).tensions
    )  # the linear plant is the slack-aware model


def test_feedforward_removes_the_droop_and_tension_feedforward_switches_it_live(default_model):
    tensions = _model_tensions(default_model, LOADED)
    backend, sup = _settled_under_load(default_model, LOADED, timeout=10.0, tensions=tensions)
    p = backend.spool_parameters
    assert p.tension_feedforward and backend.supports_feedforward
    np.testing.assert_array_equal(sup.feedforward, tensions)
    np.testing.assert_allclose(backend.feedforward_torques, p.spool_radius * tensions)
    # with the model's own tension fed forward the servo sits on its set-point (within the
    # encoder's count)
    assert np.abs(backend.true_displacements() - LOADED).max() <= p.count_displacement
    assert p.steady_state_error(tensions[3]) > 40 * p.count_displacement  # the droop it removed
    backend.set_parameters({"tension_feedforward": False})  # live: the PD droop comes back
    _run(backend, sup, 0.25, 0.1)
    droop = LOADED - backend.true_displacements()
    expected = p.steady_state_error(backend.catheter_state().tensions)
    assert np.abs(droop - expected).max() <= p.count_displacement
    assert backend.status_values()["tension_feedforward"] == "off"
    np.testing.assert_array_equal(sup.feedforward, tensions)  # kept, just not applied


def test_sim_backend_feedforward_is_checked_bounded_and_cleared_by_enable(backend):
    p = backend.spool_parameters
    for bad, match in (
        ([1.0, 1.0, 1.0], "4 feed-forward tensions"),
        ([1.0, math.nan, 0.0, 0.0], "finite"),
        ([1.0, -0.5, 0.0, 0.0], ">= 0"),
        (["a", 1, 1, 1], "tensions_n"),
    ):
        with pytest.raises(ValueError, match=match):
            backend.write_feedforward(bad)
    backend.write_feedforward(
        [1e3, 1.0, 0.0, 0.0]
    )  # 1 kN: 5 N m at the spool, 10 x the motor's limit
    np.testing.assert_allclose(
        backend.feedforward_torques, [p.torque_limit, p.spool_radius, 0.0, 0.0]
    )
    backend.enable()  # the enable hold carries no model tension
    np.testing.assert_array_equal(backend.feedforward_torques, 0.0)
    backend.write_feedforward([0.0, 0.0, 0.0, 2.0])
    backend.write_feedforward(None)
    np.testing.assert_array_equal(backend.feedforward_torques, 0.0)
    with pytest.raises(ValueError, match="not live parameters"):
        backend.set_parameters({"spool_radius": 0.01})


def test_a_backend_without_feedforward_ignores_it_after_checking(backend):
    class Minimal(
        TendonDriveBackend
    ):  # a third-party backend written before write_feedforward existed
        tendon_names = property(lambda self: ("a", "b"))
        enabled = property(lambda self: False)

        def enable(self):
            pass

        def disable(self):
            pass

        def write_setpoints(self, positions_m):
            pass

        def read(self):
            return DriveState(0.0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))

        def advance(self, duration_s):
            pass

        def close(self):
            pass

    drive = Minimal()
    assert not drive.supports_feedforward
    drive.write_feedforward([1.0, 2.0])
    drive.write_feedforward(None)
    with pytest.raises(ValueError, match="finite"):
        drive.write_feedforward([1.0, math.inf])
    sup = DriveSupervisor(drive, [-1.0, -1.0], [1.0, 1.0], 10.0, math.inf)
    assert dict(sup.update(0.0).values)["feedforward_supported"] == "false"


def test_bad_feedforward_is_refused_and_keeps_the_setpoints_and_feedforward(backend):
    sup = _supervisor(backend, tension_limit=5.0)
    sup.enable()
    sup.command([1e-3, 0.0, 0.0, 0.0], 0.0, [1.0, 0.0, 0.0, 0.0])
    for bad, match in (
        ([1.0, math.nan, 0.0, 0.0], "tendon_1"),
        ([0.0, 0.0, -0.1, 0.0], "tendon_2"),
        ([1.0, 1.0], "expected 4 values"),
        (["x"] * 4, "real numbers"),
    ):
        with pytest.raises(ValueError, match=match):
            sup.command([2e-3, 0.0, 0.0, 0.0], 0.1, bad)
        np.testing.assert_array_equal(sup.target, [1e-3, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(sup.feedforward, [1.0, 0.0, 0.0, 0.0])
    # round-off of the model's solver (eq. 8's complementarity tolerance) is no push: taken as zero
    sup.command([1e-3, 0.0, 0.0, 0.0], 0.2, [1.0, -1e-9, 0.0, 0.0])
    np.testing.assert_array_equal(sup.feedforward, [1.0, 0.0, 0.0, 0.0])
    # none = zero
    sup.command([1e-3, 0.0, 0.0, 0.0], 0.3)
    np.testing.assert_array_equal(sup.feedforward, 0.0)
    np.testing.assert_array_equal(backend.feedforward_torques, 0.0)
    # bounded by the hard tension limit (5 N), named in the report
    report = sup.command([1e-3, 0.0, 0.0, 0.0], 0.4, [8.0, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(sup.feedforward, [5.0, 1.0, 0.0, 0.0])
    assert "tension limit: tendon_0" in report.feedforward_note
    # a clipped command carries none: its tensions are not those of the clipped set-points
    report = sup.command([1e-3, 0.0, 0.0, 0.01], 0.5, [1.0, 0.0, 0.0, 4.0])
    assert report.clipped == ("tendon_3",) and "clipped" in report.feedforward_note
    np.testing.assert_array_equal(sup.feedforward, 0.0)
    assert "clipped" in dict(sup.update(0.5).values)["feedforward_note"]


def test_feedforward_never_outlives_its_command(backend):
    """Disable, e-stop, loop stall, drive drop-out: zero, and enable starts without; a refusal
    while off adds none."""
    sup = _supervisor(backend, tension_limit=20.0)
    ff = [0.5, 1.0, 0.0, 2.0]
    for stop in (sup.disable, sup.estop, lambda: sup.loop_stalled("test"), backend.disable):
        sup.enable()
        sup.command([1e-3, 1e-3, 0.0, 2e-3], 0.0, ff)
        sup.update(0.0)
        assert backend.feedforward_torques.max() > 0
        stop()
        sup.update(0.01)
        np.testing.assert_array_equal(sup.feedforward, 0.0)
        report = sup.command([1e-3, 1e-3, 0.0, 2e-3], 0.02, ff)  # refused: off or faulted
        assert not report.applied
        np.testing.assert_array_equal(sup.feedforward, 0.0)
        assert sup.reset_fault()
        assert sup.enable()
        np.testing.assert_array_equal(sup.feedforward, 0.0)
        np.testing.assert_array_equal(backend.feedforward_torques, 0.0)
        sup.disable()


def test_watchdog_hold_keeps_the_feedforward_and_does_not_move_a_loaded_tendon(default_model):
    tensions = _model_tensions(default_model, LOADED)
    backend, sup = _settled_under_load(default_model, LOADED, timeout=0.3, tensions=tensions)
    before = backend.true_displacements()
    status, _ = _run(backend, sup, 0.25, 0.5)
    assert status.stale_command
    np.testing.assert_array_equal(sup.feedforward, tensions)  # it goes with the held set-points
    assert (
        np.abs(backend.true_displacements() - before).max()
        < backend.spool_parameters.count_displacement
    )


def test_tension_fault_drops_the_feedforward_towards_less_tension(default_model):
    tensions = _model_tensions(default_model, LOADED)
    backend, sup = _settled_under_load(default_model, LOADED, timeout=10.0, tensions=tensions)
    p = backend.spool_parameters
    before, pulled = backend.true_displacements(), backend.catheter_state().tensions[3]
    sup.set_limits(sup.lower_limits, sup.upper_limits, 0.9 * pulled, 10.0)
    status, t = _run(backend, sup, 0.25, 0.2)
    assert status.fault_reason == FAULT_TENSION and backend.enabled
    np.testing.assert_array_equal(sup.feedforward, 0.0)
    np.testing.assert_array_equal(backend.feedforward_torques, 0.0)
    # the held tendon relaxes by the feed-forward's share r^2 T_ff / kp (to the PD droop), never
    # pulls further
    relaxed = before - backend.true_displacements()
    assert relaxed[3] == pytest.approx(
        p.steady_state_error(tensions[3]), abs=2 * p.count_displacement
    )
    assert backend.catheter_state().tensions[3] < pulled


def test_feedforward_follows_the_slew_from_the_smaller_side(default_model):
    """While the set-points slew, each tendon gets min(in force, new); the new command's in full on
    arrival."""
    first = np.array([0.0, 0.0, 0.0, 2e-3])
    backend, sup = _settled_under_load(
        default_model,
        first,
        timeout=10.0,
        max_speed=0.01,
        tensions=_model_tensions(default_model, first),
    )
    old = sup.feedforward
    second = np.array([2e-3, 0.0, 0.0, 1e-3])  # tendon_0 up, tendon_3 down: 0.2 s at 10 mm/s
    new = _model_tensions(default_model, second)
    sup.command(second, 0.25, new)
    status, t = _run(backend, sup, 0.25, 0.05)
    assert not np.array_equal(sup.setpoints, second)  # still slewing
    np.testing.assert_array_equal(sup.feedforward, np.minimum(old, new))
    status, t = _run(backend, sup, t, 0.3)
    np.testing.assert_array_equal(sup.setpoints, second)
    np.testing.assert_array_equal(sup.feedforward, new)
    # a tightened limit pulling the target in takes the feed-forward away
    sup.set_limits(sup.lower_limits, np.full(4, 1.5e-3), sup.tension_limit, 10.0)
    np.testing.assert_array_equal(sup.feedforward_target, 0.0)
    _run(backend, sup, t, 0.01)
    np.testing.assert_array_equal(sup.feedforward, 0.0)


def test_tick_gaps_keep_the_longest_gap_for_one_to_two_windows():
    from catheter_control.drive.watchdog import TickGaps

    gaps = TickGaps(10.0)
    assert gaps.longest(0.0) == 0.0
    gaps.add(0.004, 0.0)
    gaps.add(0.4, 3.0)
    gaps.add(0.004, 9.0)
    assert gaps.longest(9.0) == 0.4
    gaps.add(0.004, 12.0)  # a new window: the last complete one still has it
    assert gaps.longest(15.0) == 0.4
    gaps.add(0.05, 23.0)  # the window that had it is two windows back: gone
    assert gaps.longest(23.0) == 0.05
    assert gaps.longest(45.0) == 0.0  # no tick for two windows
    with pytest.raises(ValueError, match="period"):
        TickGaps(0.0)
