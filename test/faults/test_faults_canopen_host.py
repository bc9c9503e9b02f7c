"""Fault kinds of the CANopen backend on a busy host: the master process descheduled (issue 16 §0).

On a loaded machine (load average 5 on 2 cores) the drive's process is not scheduled for 100-200 ms
at a time: its tick, its SYNC thread and its receive thread all stop, the drives' frames wait
unread, and the first check after the stall sees every stream as old as the stall. Was: ``TPDO
stream stopped (none for 0.105 s > pdo_timeout 0.1 s)`` and the drive disabled
(``test_fig8_end_to_end_on_the_canopen_backend``: the spools never moved). A stall is simulated
exactly: the backend's clock jumps (time passed, nothing ran); the simulated drives run on. Each
kind also checks that a node that really went silent is still caught.
"""

from __future__ import annotations

import itertools
import time

import pytest

from catheter_control.drive.canopen import DEFAULTS, PREFIX, CanopenDriveBackend

AREA = "drive: canopen host"
_channels = itertools.count()


class StallClock:
    """``time.monotonic`` plus the stalls simulated so far [s]."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset

    def stall(self, seconds: float) -> None:
        """The process was descheduled for ``seconds``: its clock moved on, none of its threads
        ran."""
        self.offset += seconds


@pytest.fixture
def stalled(default_model):
    clock = StallClock()
    v = {
        **DEFAULTS,
        "interface": "virtual",
        "channel": f"test_canopen_host_{next(_channels)}",
        "simulate_slaves": True,
    }
    backend = CanopenDriveBackend.from_parameters(default_model, {PREFIX: v}, clock=clock)
    yield backend, clock
    backend.close()


def run(backend, seconds: float) -> None:
    """Tick ``backend`` as the drive node does (every 4 ms) for ``seconds`` of real time."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        backend.advance(0.004)
        time.sleep(0.004)


def longest_timeout(backend) -> float:
    return max(backend.pdo_timeout, backend.heartbeat_timeout)


@pytest.mark.fault(
    AREA, "master descheduled for longer than pdo_timeout and heartbeat_timeout while enabled"
)
def test_a_stalled_master_does_not_take_its_own_stall_for_silent_drives(stalled):
    backend, clock = stalled
    backend.enable()
    assert backend.enabled, backend.fault
    run(backend, 0.1)
    clock.stall(1.2 * longest_timeout(backend))
    run(
        backend, 2 * longest_timeout(backend)
    )  # the drives' frames were there all along: nothing is lost
    assert backend.enabled and backend.fault is None, backend.fault
    backend.simulated.stop_pdo(4)  # a node that really stops is still caught
    run(backend, 3 * backend.pdo_timeout)
    assert not backend.enabled and "node 4 (tendon_3): TPDO stream stopped" in backend.fault


@pytest.mark.fault(
    AREA, "master descheduled for longer than pdo_timeout and heartbeat_timeout before an enable"
)
def test_an_enable_after_a_stall_judges_the_drives_not_the_stall(stalled):
    backend, clock = stalled
    clock.stall(1.2 * longest_timeout(backend))
    backend.enable()
    assert backend.enabled, backend.fault
    backend.disable()
    backend.simulated.stop_heartbeat(2)  # a node that really went silent still fails the enable
    clock.stall(1.2 * longest_timeout(backend))
    backend.enable()
    assert not backend.enabled and "node 2 (tendon_1): heartbeat lost" in backend.fault


@pytest.mark.fault(AREA, "master descheduled between ticks, twice in a row, with a node silent")
def test_two_stalls_in_a_row_still_catch_a_silent_node(stalled):
    backend, clock = stalled
    backend.enable()
    assert backend.enabled, backend.fault
    backend.simulated.stop_pdo(3)
    for _ in range(
        3
    ):  # a master that only ever runs between stalls still sees the node never answer
        clock.stall(1.2 * backend.pdo_timeout)
        # it runs a little: the other nodes answer the SYNCs and send a heartbeat meanwhile
        time.sleep(3 * backend.heartbeat_period)
        backend.advance(0.004)
    assert not backend.enabled and "node 3 (tendon_2): TPDO stream stopped" in backend.fault
