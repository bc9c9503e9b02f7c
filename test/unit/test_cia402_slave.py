"""The simulated CiA 402 drives (sim/cia402.py) and the drive-unit scaling they share with the
CANopen backend."""

from __future__ import annotations

import itertools
import math
import threading
import time

import canopen
import numpy as np
import pytest
from canopen.sdo import SdoAbortedError

from catheter_control.drive import SimDriveBackend
from catheter_control.drive.cia402 import STATUSWORDS, Cia402Scaling, default_eds_path, state_of
from catheter_control.drive.spool import SpoolParameters
from catheter_control.sim import LinearCatheter
from catheter_control.sim.cia402 import MAX_SYNC_GAP, SimulatedCia402Slaves

_channels = itertools.count()


def scaling(signs=(1, 1, 1, 1)) -> Cia402Scaling:
    return Cia402Scaling(
        spool_radius=5e-3,
        encoder_counts_per_rev=4096,
        gear_ratio=4.0,
        rated_torque=0.125,
        signs=tuple(signs),
    )


def test_counts_and_metres_by_hand():
    s = scaling((1, -1, 1, 1))
    per_count = 2 * math.pi * 5e-3 / (4096 * 4)  # 1.9175e-6 m
    assert s.metres_per_count == pytest.approx(per_count, rel=1e-12)
    assert s.counts([1e-3, 1e-3, 0.0, -1e-3]).tolist() == [
        522,
        -522,
        0,
        -522,
    ]  # 1e-3 / 1.9175e-6 = 521.5
    assert s.displacements([16384, 16384, 0, 1]) == pytest.approx(
        [2 * math.pi * 5e-3, -2 * math.pi * 5e-3, 0, per_count]
    )
    with pytest.raises(ValueError, match="INTEGER32"):
        s.counts([1e4, 0, 0, 0])


def test_per_mille_torque_and_newtons_by_hand():
    s = scaling((1, -1, 1, 1))
    # 1 per mille of 0.125 N m at the motor = 0.5 mN m at the spool (gear 4) = 0.1 N at r = 5 mm
    assert s.newtons_per_mille == pytest.approx(0.1)
    assert s.tensions([100, 100, -5, 0]) == pytest.approx([10.0, -10.0, -0.5, 0.0])
    assert s.spool_torques([1000, 0, 0, 0])[0] == pytest.approx(0.5)
    assert s.per_mille([0.05, 0.05, 0.0, 1e3]).tolist() == [
        100,
        -100,
        0,
        32767,
    ]  # clipped to INTEGER16


def test_scaling_refuses_bad_values():
    with pytest.raises(ValueError, match="signs"):
        Cia402Scaling(5e-3, 4096, 4.0, 0.125, (1, 0))
    with pytest.raises(ValueError, match="encoder_counts_per_rev"):
        Cia402Scaling(5e-3, 0, 4.0, 0.125, (1,))
    with pytest.raises(ValueError, match="spool_radius"):
        Cia402Scaling(-1.0, 4096, 4.0, 0.125, (1,))


@pytest.mark.parametrize("state", sorted(STATUSWORDS))
def test_statuswords_decode_to_their_state(state):
    assert state_of(STATUSWORDS[state]) == state


@pytest.fixture
def bench(default_model):
    """Four simulated slaves and a master network with RemoteNodes on a fresh virtual channel."""
    channel = f"test_cia402_slave_{next(_channels)}"
    s = scaling()
    plant = SimDriveBackend(
        LinearCatheter(default_model),
        SpoolParameters(encoder_counts_per_rev=16384, torque_limit=0.5),
        torque_sensor_noise=0.0,
    )
    slaves = SimulatedCia402Slaves(plant, [1, 2, 3, 4], s, channel)
    master = canopen.Network()
    master.connect(interface="virtual", channel=channel, receive_own_messages=False)
    nodes = [master.add_node(i, str(default_eds_path())) for i in (1, 2, 3, 4)]
    yield slaves, master, nodes
    master.disconnect()
    slaves.close()


def _state(node) -> str:
    return state_of(node.sdo[0x6041].raw)


def _drive(node, *controlwords) -> None:
    for cw in controlwords:
        node.sdo[0x6040].raw = cw


def test_state_machine_reaches_operation_enabled_in_csp_and_quick_stop_disables(bench):
    slaves, _, nodes = bench
    node = nodes[0]
    assert _state(node) == "SWITCH ON DISABLED"
    _drive(node, 0x06)
    assert _state(node) == "READY TO SWITCH ON"
    _drive(node, 0x07)
    assert _state(node) == "SWITCHED ON"
    _drive(node, 0x0F)
    assert _state(node) == "SWITCHED ON"  # not in mode 8 yet: no operation enabled
    node.sdo[0x6060].raw = 8
    assert node.sdo[0x6061].raw == 8
    _drive(node, 0x0F)
    assert _state(node) == "OPERATION ENABLED"
    _drive(node, 0x02)  # quick stop (option code 0): drive function off, switch on disabled
    assert _state(node) == "SWITCH ON DISABLED"


def test_other_modes_than_csp_are_refused(bench):
    with pytest.raises(SdoAbortedError):
        bench[2][1].sdo[0x6060].raw = 1  # profile position


def test_injected_fault_sets_bit_code_and_emcy_until_reset(bench):
    slaves, _, nodes = bench
    node = nodes[2]
    slaves.inject_fault(3, 0x2310)
    assert node.sdo[0x6041].raw & 0x0008
    assert _state(node) == "FAULT" and node.sdo[0x603F].raw == 0x2310
    deadline = time.monotonic() + 1.0
    while not node.emcy.log and time.monotonic() < deadline:
        time.sleep(0.005)
    assert node.emcy.log[-1].code == 0x2310
    _drive(node, 0x06)  # no way out but a fault reset
    assert _state(node) == "FAULT"
    _drive(node, 0x00, 0x80)
    assert _state(node) == "SWITCH ON DISABLED" and node.sdo[0x603F].raw == 0


def test_persistent_fault_survives_a_reset(bench):
    slaves, _, nodes = bench
    slaves.inject_fault(1, 0x4310, persistent=True)
    _drive(nodes[0], 0x00, 0x80)
    assert _state(nodes[0]) == "FAULT"


def test_refused_operation_stays_switched_on(bench):
    slaves, _, nodes = bench
    slaves.refuse_operation(2)
    node = nodes[1]
    node.sdo[0x6060].raw = 8
    _drive(node, 0x06, 0x07, 0x0F)
    assert _state(node) == "SWITCHED ON"


def test_heartbeat_runs_and_stops_on_injection(bench):
    slaves, _, nodes = bench
    nodes[3].nmt.wait_for_heartbeat(timeout=1.0)
    slaves.stop_heartbeat(4)
    time.sleep(0.1)  # a heartbeat in flight
    stamp = nodes[3].nmt.timestamp
    time.sleep(0.2)  # four heartbeat periods of 50 ms
    assert nodes[3].nmt.timestamp == stamp


def test_sync_moves_the_spools_on_monotonic_time_and_tpdo_reports_them(bench):
    slaves, master, nodes = bench
    for node in nodes:
        node.tpdo.read(
            from_od=True
        )  # the EDS default mapping: statusword, position actual, torque actual
        node.sdo[0x6060].raw = 8
        node.nmt.state = "OPERATIONAL"
    target = slaves.scaling.counts([1e-3, 0.0, 0.0, 0.0])
    for i, node in enumerate(nodes):
        _drive(node, 0x06, 0x07, 0x0F)
        node.sdo[0x607A].raw = int(target[i])
    assert all(_state(n) == "OPERATION ENABLED" for n in nodes)
    slaves.record_sync_times = True
    plant = slaves.plant
    tolerance = (
        3e-5  # the PD servo's droop r^2 T / kp (14 um per newton, ~1.1 N here) plus a count
    )

    def reading():
        tpdo = nodes[0].tpdo.map[1]
        return (
            slaves.scaling.displacements([tpdo.map[1].raw, 0, 0, 0])[0],
            slaves.scaling.tensions([tpdo.map[2].raw, 0, 0, 0])[0],
        )

    def settled() -> bool:  # at rest: the filtered torque is r T, to 0.1 N steps
        position, tension = reading()
        return (
            abs(position - 1e-3) < tolerance
            and abs(tension - plant.catheter_state().tensions[0]) <= 0.25
        )

    master.sync.start(0.004)
    try:
        deadline = time.monotonic() + 20.0  # a bound for a loaded machine, not a timing test
        while not settled() and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        master.sync.stop()
    assert settled(), reading()
    with slaves.lock:  # no SYNC cycle in progress: the plant and the SYNC times agree
        simulated = plant.simulated_time + plant.simulated_time_dropped
        times = np.array(slaves.sync_times)
    # real time, not SYNC counts: each SYNC advances the plant by the monotonic time since the one
    # before (at most MAX_SYNC_GAP), in whole servo steps (within half a step of the total); a SYNC
    # recorded but not yet cycled (it takes the lock after recording its time) is the last one
    step = 1.0 / plant.spool_parameters.servo_rate
    expected = [float(np.minimum(np.diff(t), MAX_SYNC_GAP).sum()) for t in (times, times[:-1])]
    assert min(abs(simulated - e) for e in expected) <= 0.5 * step + 1e-9, (simulated, expected)
    assert len(times) > 2 and (np.diff(times) < MAX_SYNC_GAP).any()


def _operation_enabled(node) -> None:
    node.sdo[0x6060].raw = 8
    _drive(node, 0x06, 0x07, 0x0F)
    assert _state(node) == "OPERATION ENABLED"


def test_quick_stop_option_code_2_is_the_default_and_ends_in_switch_on_disabled(bench):
    slaves, _, nodes = bench
    assert all(
        n.sdo[0x605A].raw == 2 for n in nodes
    )  # CiA 402: quick stop ramp, then switch on disabled
    for node in nodes:
        _operation_enabled(node)
    assert slaves.plant.enabled
    _drive(nodes[0], 0x02)
    assert _state(nodes[0]) == "SWITCH ON DISABLED" and not slaves.plant.enabled


def test_quick_stop_with_option_code_6_holds_torque_until_disable_voltage(bench):
    slaves, _, nodes = bench
    for node in nodes:
        node.sdo[0x605A].raw = 6  # quick stop ramp, then stay in quick stop active
        _operation_enabled(node)
    _drive(nodes[1], 0x02)
    assert _state(nodes[1]) == "QUICK STOP ACTIVE"
    assert slaves.plant.enabled  # torque on: holding
    _drive(nodes[1], 0x06)  # shutdown is no way out of quick stop active
    assert _state(nodes[1]) == "QUICK STOP ACTIVE"
    _drive(nodes[1], 0x00)  # disable voltage: transition 12
    assert _state(nodes[1]) == "SWITCH ON DISABLED" and not slaves.plant.enabled


def test_quick_stop_option_codes_beyond_0_to_8_are_refused(bench):
    with pytest.raises(SdoAbortedError):
        bench[2][0].sdo[0x605A].raw = 9
    assert bench[2][0].sdo[0x605A].raw == 2


def _notifiers(channel: str) -> list[str]:
    return [
        t.name for t in threading.enumerate() if t.is_alive() and f"channel {channel}\"" in t.name
    ]


def test_unreadable_eds_is_named_and_leaves_no_bus_open(default_model, tmp_path):
    bad = tmp_path / "drive.eds"
    bad.write_text("this is not an object dictionary\n")
    channel = f"test_cia402_slave_{next(_channels)}"
    plant = SimDriveBackend(
        LinearCatheter(default_model), SpoolParameters(encoder_counts_per_rev=16384)
    )
    with pytest.raises(ValueError, match=r"canopen\.eds.*drive\.eds.*cannot be read"):
        SimulatedCia402Slaves(plant, [1, 2, 3, 4], scaling(), channel, bad)
    assert _notifiers(channel) == []  # the bus and its Notifier thread are closed again
