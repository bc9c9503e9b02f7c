"""The CiA 402 state machine steps of the CANopen master: a controlword sent, the statuswords
polled, every drive stopped.

A controlword goes out by RPDO unless a ``disable()`` came since the enable began (the disable
wins); the drives' statuswords ``0x6041`` are read by SDO (one transfer at a time) until each is in
the state asked for, within ``state_timeout`` of the master's running time. The stop (any
thread: a disable, a fault) sends quick stop, then disable voltage to every drive. A mixin of
:class:`~catheter_control.drive.canopen.CanopenDriveBackend`, whose state (locks, nodes, timeouts)
it works on.
"""

from __future__ import annotations

import time

from .canopen_bus import RunningTime
from .cia402 import CW_DISABLE_VOLTAGE, CW_QUICK_STOP, state_of


class Cia402Steps:
    """The CiA 402 steps of :meth:`~catheter_control.drive.canopen.CanopenDriveBackend.enable`
    (module docstring) and the stop of every drive."""

    def _command(self, ticket: int, cw: int) -> bool:
        """Send controlword ``cw`` unless a disable came since ``ticket`` (then False: the disable
        wins)."""
        with self._state_lock:
            if self._disable_count != ticket:
                return False
            self._controlword = cw
        self._send_rpdos()
        return True

    def _poll_states(self) -> list[str]:
        states = []
        for axis, node in enumerate(self.nodes):
            try:
                with self._sdo_lock:
                    states.append(state_of(node.sdo[0x6041].raw))
            except Exception as exc:  # noqa: BLE001
                raise RuntimeError(
                    f"{self._who(axis)}: statusword 0x6041 unreadable by SDO: {exc}"
                ) from None
        return states

    def _wait(self, state: str, accept: tuple[str, ...], step: str) -> None:
        """Poll every drive's statusword until each is in ``accept``, within ``state_timeout``;
        RuntimeError naming
        the nodes that are not (and where they are) otherwise."""
        running = RunningTime(
            self._clock, 0.5 * self.state_timeout
        )  # a stall of this process is not the drives'
        while True:
            states = self._poll_states()
            late = [a for a, s in enumerate(states) if s not in accept]
            if not late:
                return
            if running.read() > self.state_timeout:
                where = ", ".join(f"{self._who(a)} is in {states[a].lower()}" for a in late)
                raise RuntimeError(
                    f"CiA 402 {step}: not {state.lower()} within {self.state_timeout:g} s: {where}"
                )
            time.sleep(0.002)

    def _drop_out(self) -> None:
        """A drive left operation by itself: stop all (thread-safe; the cause is latched by
        advance())."""
        self._stop_all()

    def _stop_all(self) -> None:
        """``enabled`` False, then quick stop and disable voltage to every drive: each ends in
        switch on disabled
        (CiA 402 transition 12 from quick stop active) whatever its quick stop option code
        ``0x605A``."""
        with self._state_lock:
            self._enabled = False
            self._disable_count += 1
            self._controlword = CW_QUICK_STOP
        self._send_rpdos()
        with self._state_lock:  # no enable() can set a controlword now: its ticket is stale
            self._controlword = CW_DISABLE_VOLTAGE
        self._send_rpdos()
