"""``tendon_drive`` as a managed (lifecycle) node (issue 12 §2), in-process through the lifecycle
services.

unconfigured -> configure (backend opened, motors off) -> activate (enabled, publishing) ->
deactivate (motors off) -> cleanup (backend closed); a failing transition returns FAILURE with its
reason; a tick that fails while active goes through ErrorProcessing (motors disabled) to
unconfigured.
"""

from __future__ import annotations

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.lifecycle import TransitionCallbackReturn
from std_srvs.srv import SetBool, Trigger

from catheter_control.nodes.tendon_drive import TendonDrive

from ros_helpers import DriveProbe

pytestmark = pytest.mark.ros


class Lifecycle:
    """The drive's ``change_state``/``get_state`` services, called from a probe node."""

    def __init__(self, harness, node) -> None:
        self.h = harness
        self.change = node.create_client(ChangeState, "/tendon_drive/change_state")
        self.get = node.create_client(GetState, "/tendon_drive/get_state")
        assert harness.spin_until(
            lambda: self.change.service_is_ready() and self.get.service_is_ready()
        )

    def _call(self, client, request):
        future = client.call_async(request)
        assert self.h.spin_until(future.done)
        return future.result()

    def state(self) -> int:
        return self._call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self._call(self.change, request).success


def test_transitions_through_the_services(harness):
    drive = harness.add(TendonDrive(context=harness.context), activate=False)
    probe = DriveProbe(harness)
    lifecycle = Lifecycle(harness, probe.node)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert drive.backend is None  # nothing opened before configure
    assert not probe.call(
        SetBool, "enable", SetBool.Request(data=True)
    ).success  # not while unconfigured
    harness.spin_for(0.3)
    assert not probe.states and "unconfigured" in drive.diagnostics.message

    assert lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
    assert drive.backend is not None and not drive.backend.enabled  # opened, motors off
    harness.spin_for(0.3)
    assert not probe.states  # inactive: not publishing
    assert not probe.call(SetBool, "enable", SetBool.Request(data=True)).success
    assert not drive.backend.enabled
    assert (
        probe.call(Trigger, "reset_fault", Trigger.Request()) is not None
    )  # answered, nothing to reset
    assert not drive.backend.enabled

    assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE
    assert harness.spin_until(lambda: len(probe.states) > 5)
    assert drive.backend.enabled  # enable_on_start
    # ~/enable keeps working inside the active state
    assert (
        probe.call(SetBool, "enable", SetBool.Request(data=False)).success
        and not drive.backend.enabled
    )
    assert (
        probe.call(SetBool, "enable", SetBool.Request(data=True)).success and drive.backend.enabled
    )
    probe.send([2e-3, 0.0, 0.0, 0.0])
    assert harness.spin_until(
        lambda: probe.states and probe.states[-1].position[0] > 1.5e-3, timeout=5.0
    )

    assert lifecycle.transition(Transition.TRANSITION_DEACTIVATE)
    assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
    assert not drive.backend.enabled  # motors off, holding nothing
    harness.spin_for(0.2)
    count = len(probe.states)
    probe.send([4e-3, 0.0, 0.0, 0.0])  # ignored while inactive
    harness.spin_for(0.3)
    assert len(probe.states) == count and not drive.backend.enabled

    backend = drive.backend
    assert lifecycle.transition(Transition.TRANSITION_CLEANUP)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert drive.backend is None and not backend.enabled
    # and round again: configure reads the parameters anew
    assert lifecycle.transition(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    assert harness.spin_until(lambda: len(probe.states) > count + 5)
    assert lifecycle.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert lifecycle.state() == State.PRIMARY_STATE_FINALIZED
    assert drive.backend is None


def test_a_transition_the_state_does_not_have_is_refused_not_fatal(harness):
    """Was: ~/change_state 'activate' to an unconfigured drive raised RCLError out of the executor
    (rclpy's own
    handler) and ended the process."""
    drive = harness.add(TendonDrive(context=harness.context), activate=False)
    probe = DriveProbe(harness)
    lifecycle = Lifecycle(harness, probe.node)
    assert not lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    assert not lifecycle.transition(Transition.TRANSITION_DEACTIVATE)
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert lifecycle.transition(
        Transition.TRANSITION_CONFIGURE
    )  # the node is still there and answers
    assert drive.backend is not None


def test_a_failing_configure_returns_failure_with_its_reason(harness, monkeypatch):
    drive = harness.add(TendonDrive(context=harness.context), activate=False)

    def refuse(model, values):
        raise ValueError("port /dev/ttyCAN9: no such device")

    monkeypatch.setattr(
        drive, "backend_class", type("Unplugged", (), {"from_parameters": staticmethod(refuse)})
    )
    assert drive.trigger_configure() == TransitionCallbackReturn.FAILURE
    assert drive.backend is None
    assert drive.diagnostics.level == "ERROR"
    assert "configure failed: port /dev/ttyCAN9: no such device" in drive.diagnostics.message
    monkeypatch.undo()
    assert (
        drive.trigger_configure() == TransitionCallbackReturn.SUCCESS
    )  # the node stayed unconfigured


def test_an_error_while_active_goes_through_error_processing_with_motors_disabled(harness):
    drive = harness.add(TendonDrive(context=harness.context))
    probe = DriveProbe(harness)
    lifecycle = Lifecycle(harness, probe.node)
    assert harness.spin_until(lambda: len(probe.states) > 3)
    backend = drive.backend
    assert backend.enabled

    def broken(duration_s):
        raise OSError("CAN bus-off")

    backend.advance = broken
    assert harness.spin_until(lambda: drive.backend is None, timeout=3.0)
    assert not backend.enabled  # motors disabled
    assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED  # ErrorProcessing -> unconfigured
    assert drive.diagnostics.level == "ERROR" and "CAN bus-off" in drive.diagnostics.message
    count = len(probe.states)
    harness.spin_for(0.3)
    assert len(probe.states) <= count + 1  # no more states from a closed backend
    assert lifecycle.transition(
        Transition.TRANSITION_CONFIGURE
    )  # a fresh backend can be configured again
    assert lifecycle.transition(Transition.TRANSITION_ACTIVATE)
    assert harness.spin_until(lambda: len(probe.states) > count + 3)


def test_an_enable_slower_than_the_loop_timeout_is_not_cut_by_the_watchdog(harness):
    """Was: a backend's enable that took longer than loop_timeout (CiA 402 drives walked through
    their state
    machine by SDO, ~0.4-1.5 s) was cancelled by the loop watchdog half way, the drives
    quick-stopped."""
    import time as _time

    from std_srvs.srv import SetBool as _SetBool

    drive = harness.add(TendonDrive(context=harness.context))
    probe = DriveProbe(harness)
    assert harness.spin_until(lambda: len(probe.states) > 3)
    assert probe.call(_SetBool, "enable", _SetBool.Request(data=False)).success
    backend = drive.backend
    fast_enable, disable = backend.enable, backend.disable
    disables = []

    def counted_disable():
        disables.append(_time.monotonic())
        disable()

    def slow_enable():
        before = len(disables)
        _time.sleep(3 * drive.loop_watchdog.timeout)  # on the executor: no tick meanwhile
        if (
            len(disables) == before
        ):  # as the CANopen backend: a disable meanwhile (quick stop) wins
            fast_enable()

    backend.disable, backend.enable = counted_disable, slow_enable
    assert probe.call(_SetBool, "enable", _SetBool.Request(data=True)).success
    assert harness.spin_until(
        lambda: backend.enabled and drive.supervisor.mode.name == "ENABLED"
    ), drive.supervisor.message


def test_an_estop_stays_latched_through_the_transition_services_until_reset_fault(harness):
    """Issue 16 §1 through ``~/change_state``: an e-stop given while unconfigured survives
    configure and activate
    (motors off, the status ERROR saying how to clear it), and a cycle after a reset starts the
    drive as at start."""
    drive = harness.add(TendonDrive(context=harness.context), activate=False)
    probe = DriveProbe(harness)
    lifecycle = Lifecycle(harness, probe.node)
    assert probe.call(Trigger, "estop", Trigger.Request()).success
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        assert lifecycle.transition(transition)
    assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE
    assert harness.spin_until(lambda: len(probe.states) > 5)
    assert not drive.backend.enabled and drive.supervisor.fault_reason == "estop"
    assert drive.diagnostics.level == "ERROR" and "~/reset_fault" in drive.diagnostics.message
    for transition in (Transition.TRANSITION_DEACTIVATE, Transition.TRANSITION_CLEANUP):
        assert lifecycle.transition(transition)
    assert (
        drive.diagnostics.level == "ERROR" and drive.diagnostics.values["fault"] == "estop"
    )  # still latched
    response = probe.call(Trigger, "reset_fault", Trigger.Request())
    assert response.success and "reset" in response.message
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        assert lifecycle.transition(transition)
    assert (
        drive.backend.enabled and drive.supervisor.mode.name == "ENABLED"
    )  # enable_on_start, as at start
