"""The CANopen CiA 402 backend (drive/canopen.py) and backend auto (drive/auto.py) on simulated
slaves."""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import pytest
from canopen.sdo import SdoAbortedError

from catheter_control.drive import SafetyLimits, SimDriveBackend
from catheter_control.drive.auto import NO_HARDWARE_NOTICE, AutoDriveBackend, probe_nodes
from catheter_control.drive.canopen import DEFAULTS, PREFIX, CanopenDriveBackend
from catheter_control.drive.cia402 import Cia402Scaling, default_eds_path
from catheter_control.drive.sim import start_simulated_slaves

_channels = itertools.count()


def values(**overrides):
    v = {
        **DEFAULTS,
        "interface": "virtual",
        "channel": f"test_canopen_{next(_channels)}",
        "simulate_slaves": True,
    }
    v.update(overrides)
    return {PREFIX: v}


@pytest.fixture
def backend(default_model):
    b = CanopenDriveBackend.from_parameters(default_model, values())
    yield b
    b.close()


def run(b, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        b.advance(0.004)
        time.sleep(0.004)


def test_starts_disabled_enables_without_moving_and_tracks_setpoints(backend):
    assert not backend.enabled and backend.fault is None
    backend.enable()
    assert backend.enabled, backend.fault
    assert np.abs(backend.read().positions).max() < 1e-5
    target = np.array([1e-3, 0.0, 0.0, 0.5e-3])
    backend.write_setpoints(target)
    run(backend, 0.4)
    state = backend.read()
    plant = backend.simulated.plant
    # PD droop r^2 T / kp plus one count (sim/spool.py); no feed-forward written
    tolerance = (
        float(plant.spool_parameters.steady_state_error(plant.catheter_state().tensions.max()))
        + 4e-6
    )
    assert state.positions == pytest.approx(target, abs=tolerance)
    assert state.positions == pytest.approx(
        plant.read().positions, abs=4e-6
    )  # counts -> m agrees with the plant
    assert backend.status_values()["node_1_state"] == "operation enabled"


def test_disable_quick_stops_every_drive(backend):
    backend.enable()
    backend.disable()
    time.sleep(0.05)
    assert not backend.enabled
    assert all(s.state == "SWITCH ON DISABLED" for s in backend.simulated.slaves)
    assert not backend.simulated.plant.enabled


def test_drive_fault_code_reaches_the_supervisors_fault(backend):
    supervisor = SafetyLimits().supervisor(backend)
    supervisor.enable()
    backend.simulated.inject_fault(3, 0x2310)
    time.sleep(0.05)
    backend.advance(0.004)
    status = supervisor.update(time.monotonic())
    assert status.mode.name == "FAULT" and status.fault_reason == "drive_disabled"
    assert "node 3 (tendon_2)" in backend.fault and "0x2310" in backend.fault
    assert all(s.state in ("SWITCH ON DISABLED", "FAULT") for s in backend.simulated.slaves)


def test_lost_heartbeat_is_a_fault(backend):
    backend.enable()
    backend.simulated.stop_heartbeat(2)
    run(backend, 0.4)  # > heartbeat_timeout 0.25 s
    assert not backend.enabled
    assert "node 2 (tendon_1): heartbeat lost" in backend.fault


def test_stopped_tpdo_stream_is_a_fault(backend):
    backend.enable()
    backend.simulated.stop_pdo(4)
    run(backend, 0.25)  # > pdo_timeout 0.1 s
    assert not backend.enabled
    assert "node 4 (tendon_3): TPDO stream stopped" in backend.fault


def test_node_that_never_reaches_operation_enabled_fails_the_enable(default_model):
    b = CanopenDriveBackend.from_parameters(default_model, values(state_timeout=0.05))
    try:
        b.simulated.refuse_operation(1)
        b.enable()
        assert not b.enabled
        assert (
            "not operation enabled" in b.fault and "node 1 (tendon_0) is in switched on" in b.fault
        )
        b.simulated.refuse_operation(1, False)
        b.enable()  # the cause is gone: enabling works again
        assert b.enabled and b.fault is None
    finally:
        b.close()


def test_fault_reset_on_enable_after_a_drive_fault(backend):
    backend.enable()
    backend.simulated.inject_fault(1, 0x7500)
    time.sleep(0.05)
    backend.advance(0.004)
    assert not backend.enabled
    backend.enable()
    assert backend.enabled, backend.fault


def test_sync_from_advance(default_model):
    b = CanopenDriveBackend.from_parameters(default_model, values(sync_source="advance"))
    try:
        b.enable()
        b.write_setpoints([0.0, 1e-3, 0.0, 0.0])
        run(b, 0.3)
        assert b.enabled and b.read().positions[1] == pytest.approx(1e-3, abs=3e-5)
    finally:
        b.close()


def test_bad_parameters_are_refused_naming_them(default_model):
    with pytest.raises(ValueError, match="canopen.simulate_slaves"):
        CanopenDriveBackend.from_parameters(default_model, values(interface="socketcan"))
    with pytest.raises(ValueError, match="canopen.interface"):
        CanopenDriveBackend.from_parameters(default_model, values(interface="udp_multicast"))
    with pytest.raises(ValueError, match="canopen.node_ids"):
        CanopenDriveBackend.from_parameters(default_model, values(node_ids=[1, 2, 3]))
    with pytest.raises(ValueError, match="canopen.eds"):
        CanopenDriveBackend.from_parameters(default_model, values(eds="/nonexistent.eds"))


def test_missing_nodes_are_named(default_model):
    v = values(simulate_slaves=False, sdo_timeout=0.05)
    with pytest.raises(ValueError, match="node\\(s\\) 1, 2, 3, 4 did not answer"):
        CanopenDriveBackend.from_parameters(default_model, v)


def test_closed_backend_refuses_calls(default_model):
    b = CanopenDriveBackend.from_parameters(default_model, values())
    b.close()
    b.close()
    with pytest.raises(RuntimeError):
        b.read()


# ----------------------------------------------------------------- backend auto
def auto_values(default_model, **overrides):
    v = values(simulate_slaves=False, **overrides)
    v[PREFIX]["auto_probe_timeout"] = 0.05
    for ps in SimDriveBackend.parameter_sets(default_model):
        v[ps.prefix] = dict(ps.defaults)
    return v


def test_auto_without_any_answer_runs_the_simulation_and_says_so(default_model):
    b = AutoDriveBackend.from_parameters(default_model, auto_values(default_model))
    try:
        assert b.chosen == "sim" and isinstance(b.inner, SimDriveBackend)
        assert b.notice == NO_HARDWARE_NOTICE == "simulated: no hardware attached"
        assert b.status_values()["notice"] == NO_HARDWARE_NOTICE
    finally:
        b.close()


def test_auto_refuses_a_half_real_drive(default_model):
    v = auto_values(default_model)
    channel = v[PREFIX]["channel"]
    scaling = Cia402Scaling(5e-3, 4096, 4.0, 0.125, (1, 1))
    # two of the four configured drives answer
    two = type(default_model)(default_model.parameters)
    slaves = None
    try:
        from catheter_control.sim.cia402 import SimulatedCia402Slaves
        from catheter_control.drive.spool import SpoolParameters
        from catheter_control.sim import LinearCatheter

        plant = SimDriveBackend(
            LinearCatheter(default_model), SpoolParameters(encoder_counts_per_rev=16384)
        )
        plant_two = _TwoOf(plant)
        slaves = SimulatedCia402Slaves(plant_two, [1, 2], scaling, channel, default_eds_path())
        with pytest.raises(ValueError, match=r"node\(s\) 1, 2 answered .* node\(s\) 3, 4 did not"):
            AutoDriveBackend.from_parameters(two, v)
    finally:
        if slaves is not None:
            slaves.close()


def test_auto_with_all_answering_runs_canopen(default_model):
    v = auto_values(default_model)
    v[PREFIX]["simulate_slaves"] = True
    b = AutoDriveBackend.from_parameters(default_model, v)
    try:
        assert b.chosen == "canopen" and b.notice is None
    finally:
        b.close()


class _TwoOf:
    """The first two spools of a four-tendon plant (a drive with only two of its four axes
    attached)."""

    def __init__(self, plant):
        self.plant = plant

    def enable(self):
        self.plant.enable()

    def disable(self):
        self.plant.disable()

    def write_setpoints(self, y):
        self.plant.write_setpoints(np.r_[y, 0.0, 0.0])

    def write_feedforward(self, t):
        self.plant.write_feedforward(np.r_[t, 0.0, 0.0])

    def advance(self, dt):
        self.plant.advance(dt)

    def read(self):
        s = self.plant.read()
        return type(s)(
            s.stamp, s.positions[:2], s.velocities[:2], s.tensions[:2], s.motor_torques[:2]
        )


# ------------------------------------------------------------ review fixes
def wait_for(predicate, timeout: float = 2.0) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` [s] passes (a bound for a thread's work,
    not a timing test)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def test_enable_with_sync_from_advance_after_an_idle_while(default_model):
    # configure, then activate later: no tick (so no SYNC) meanwhile, the last TPDOs are older than
    # pdo_timeout
    b = CanopenDriveBackend.from_parameters(default_model, values(sync_source="advance"))
    try:
        time.sleep(2 * b.pdo_timeout)
        b.enable()
        assert b.enabled, b.fault
    finally:
        b.close()


def test_enable_with_sync_from_advance_still_sees_a_silent_node(default_model):
    b = CanopenDriveBackend.from_parameters(default_model, values(sync_source="advance"))
    try:
        b.simulated.stop_pdo(2)
        time.sleep(2 * b.pdo_timeout)
        b.enable()
        assert not b.enabled and "node 2 (tendon_1): TPDO stream stopped" in b.fault
    finally:
        b.close()


def _notifiers(channel: str) -> list[str]:
    return [
        t.name for t in threading.enumerate() if t.is_alive() and f"channel {channel}\"" in t.name
    ]


def test_auto_with_an_unreadable_eds_refuses_instead_of_simulating(default_model, tmp_path):
    bad = tmp_path / "drive.eds"
    bad.write_text("not an object dictionary\n")
    v = auto_values(default_model, eds=str(bad))
    channel = v[PREFIX]["channel"]
    drives = start_simulated_slaves(
        default_model,
        [1, 2, 3, 4],
        Cia402Scaling(5e-3, 4096, 4.0, 0.125, (1,) * 4),
        "virtual",
        channel,
        default_eds_path(),
    )  # the attached hardware
    try:
        with pytest.raises(ValueError, match=r"canopen\.eds: .*drive\.eds.* cannot be read"):
            AutoDriveBackend.from_parameters(default_model, v)
    finally:
        drives.close()


def test_unreadable_eds_with_simulated_slaves_is_named_and_leaves_no_bus_open(
    default_model, tmp_path
):
    bad = tmp_path / "drive.eds"
    bad.write_text("not an object dictionary\n")
    v = values(eds=str(bad))
    with pytest.raises(ValueError, match=r"canopen\.eds"):
        CanopenDriveBackend.from_parameters(default_model, v)
    assert _notifiers(v[PREFIX]["channel"]) == []


def test_a_node_that_aborts_the_probe_has_answered(default_model):
    v = auto_values(default_model)
    channel = v[PREFIX]["channel"]
    drives = start_simulated_slaves(
        default_model,
        [1, 2, 3, 4],
        Cia402Scaling(5e-3, 4096, 4.0, 0.125, (1,) * 4),
        "virtual",
        channel,
        default_eds_path(),
    )

    def abort_device_type(index, subindex, od):
        if index == 0x1000:
            raise SdoAbortedError(0x06020000)  # object does not exist
        return None

    drives.slave(3).node.add_read_callback(abort_device_type)
    try:
        answered, silent = probe_nodes("virtual", channel, 1_000_000, [1, 2, 3, 4], "", 0.05)
        assert (answered, silent) == ([1, 2, 3, 4], [])
    finally:
        drives.close()


def test_advance_never_reads_sdo_on_the_calling_thread(backend):
    backend.enable()
    run(backend, 0.05)
    sdo_threads = []
    for node in backend.nodes:
        upload = node.sdo.upload

        def recording(index, subindex, upload=upload):
            sdo_threads.append(threading.get_ident())
            return upload(index, subindex)

        node.sdo.upload = recording
    slave = backend.simulated.slave(3)
    with (
        backend.simulated.lock
    ):  # a drive fault seen only in the statusword (no EMCY): the code is in 0x603F
        slave.state, slave.error_code = "FAULT", 0x3210
        backend.simulated.on_power_change()
    assert wait_for(lambda: not backend.enabled)
    backend.advance(0.004)
    assert "node 3 (tendon_2): drive fault" in backend.fault
    assert (
        threading.get_ident() not in sdo_threads
    )  # advance() (the node's tick) never waits on an SDO
    assert wait_for(lambda: backend.status_values()["node_3_error_code"] == "0x3210")
    assert wait_for(lambda: "0x3210" in backend.fault)


def _holding_quick_stop(b, code: int = 6) -> None:
    for node in b.nodes:
        node.sdo[0x605A].raw = code  # quick stop ramp, then stay in quick stop active (torque on)


def test_disable_ends_in_switch_on_disabled_whatever_the_quick_stop_option(backend):
    _holding_quick_stop(backend)
    backend.enable()
    assert backend.enabled, backend.fault
    backend.disable()
    assert wait_for(
        lambda: all(s.state == "SWITCH ON DISABLED" for s in backend.simulated.slaves)
    ), [s.state for s in backend.simulated.slaves]
    assert not backend.simulated.plant.enabled


def test_enable_leaves_quick_stop_active(backend):
    _holding_quick_stop(backend)
    backend.enable()
    with backend.simulated.lock:  # e.g. the drives' own quick-stop input
        for slave in backend.simulated.slaves:
            slave.on_controlword(0x0002)
    assert all(s.state == "QUICK STOP ACTIVE" for s in backend.simulated.slaves)
    # the next TPDOs say so (a few SYNCs; longer on a loaded machine)
    assert wait_for(lambda: (backend.advance(0.004), backend.fault)[1] is not None)
    assert not backend.enabled and "left operation enabled" in backend.fault
    backend.enable()
    assert backend.enabled, backend.fault


def test_quick_stop_option_code_is_read_at_configure(default_model):
    v = values()[PREFIX]
    scaling = Cia402Scaling(5e-3, 4096, 4.0, 0.125, (1,) * 4)
    slaves = start_simulated_slaves(
        default_model, [1, 2, 3, 4], scaling, "virtual", v["channel"], default_eds_path()
    )
    slaves.slave(2).node.sdo[0x605A].raw = 6
    b = CanopenDriveBackend(
        default_model.tendon_names,
        [1, 2, 3, 4],
        scaling,
        interface="virtual",
        channel=v["channel"],
        simulated=slaves,
    )
    try:
        status = b.status_values()
        assert (status["node_1_quick_stop_option"], status["node_2_quick_stop_option"]) == (
            "2",
            "6",
        )
    finally:
        b.close()


def test_master_heartbeat_comes_from_advance(default_model):
    b = CanopenDriveBackend.from_parameters(
        default_model, values(master_node_id=100, heartbeat_period=0.02)
    )
    heard = []  # on the drives' side of the bus
    b.simulated.network.subscribe(
        0x700 + 100, lambda can_id, data, stamp: heard.append(bytes(data))
    )
    try:
        time.sleep(
            0.1
        )  # no tick: no master heartbeat (a stopped node is seen by the drives' consumers)
        assert heard == []
        run(b, 0.1)  # five heartbeat periods of ticks
        assert heard and set(heard) == {b"\x05"}  # NMT state operational
    finally:
        b.close()


def test_master_node_id_must_not_be_a_drives(default_model):
    with pytest.raises(ValueError, match="canopen.master_node_id"):
        CanopenDriveBackend.from_parameters(default_model, values(master_node_id=2))
