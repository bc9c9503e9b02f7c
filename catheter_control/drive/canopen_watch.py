"""The CANopen master's watch on its drives: what the network thread receives and what it means.

The callbacks of each node's heartbeat, EMCY and TPDO1 (run on python-can's receive thread: they
cache the process data and queue the causes of a drop-out for the next ``advance()`` to latch),
the achieved SYNC rate, and the health checks taken at every tick and at enable: heartbeat lost,
an NMT state other than operational, a TPDO stream stopped, silences counted in the master's
running time (:class:`~catheter_control.drive.canopen_bus.StreamSilence`). A mixin of
:class:`~catheter_control.drive.canopen.CanopenDriveBackend`, whose state (locks, caches, clock,
timeouts) it works on.
"""

from __future__ import annotations

import struct
import time

import canopen

from .cia402 import SW_FAULT, state_of

#: Window of the velocity estimate [s] (backward difference of the TPDO positions).
VELOCITY_WINDOW = 0.02


class CanopenWatch:
    """The network-thread callbacks and the health checks of
    :class:`~catheter_control.drive.canopen.CanopenDriveBackend` (module docstring)."""

    # -------------------------------------------------------- network thread
    def _heartbeat_callback(self, axis: int):
        def on_heartbeat(state: int) -> None:
            self._heartbeat_time[axis] = self._clock()
            self._heartbeat_state[axis] = canopen.nmt.NMT_STATES.get(state, f"0x{state:02X}")

        return on_heartbeat

    def _emcy_callback(self, axis: int):
        def on_emcy(error) -> None:
            if error.code == 0:  # error reset / no error
                return
            with self._lock:
                self._error_codes[axis] = error.code
                desc = error.get_desc() or "no description"
                self._pending.append(f"{self._who(axis)}: EMCY 0x{error.code:04X} ({desc})")
            self._drop_out()

        return on_emcy

    def _tpdo_callback(self, axis: int):
        def on_tpdo(pdo_map) -> None:
            try:
                statusword, counts, torque = struct.unpack_from(
                    "<Hih", bytes(pdo_map.data)
                )  # our own mapping
            except struct.error:
                return
            now = self._clock()
            with self._lock:
                self._statusword[axis], self._counts[axis], self._torque[axis] = (
                    statusword,
                    counts,
                    torque,
                )
                self._tpdo_time[axis] = now
                if axis == len(self._names) - 1:  # the last of a SYNC's TPDOs: a complete sample
                    self._stamp = now
                    self._history.append((now, self._counts.copy()))
                    while len(self._history) > 2 and now - self._history[1][0] >= VELOCITY_WINDOW:
                        self._history.popleft()
                    self._count_sync(now)
                fault = bool(statusword & SW_FAULT) and self._enabled
                left = self._enabled and state_of(statusword) != "OPERATION ENABLED" and not fault
                if fault:
                    self._pending.append(
                        f"{self._who(axis)}: drive fault (statusword 0x{statusword:04X})"
                    )
                elif left:
                    self._pending.append(
                        f"{self._who(axis)}: left operation enabled by itself (statusword "
                        f"0x{statusword:04X}: {state_of(statusword).lower()})"
                    )
            if fault or left:
                self._drop_out()

        return on_tpdo

    def _count_sync(self, now: float) -> None:
        if self._rate is None:
            self._rate = (now, 0)
            return
        start, count = self._rate
        count += 1
        if now - start >= 1.0:
            self.sync_rate_achieved = count / (now - start)
            self._rate = (now, 0)
        else:
            self._rate = (start, count)

    # ---------------------------------------------------------------- health
    def _fresh_sync_reference(self) -> float:
        """The time [s] the TPDO ages of :meth:`_health` are taken at in :meth:`enable`.

        ``periodic``: now. ``advance``: no SYNC goes out while the node does not tick (inactive),
        so one is sent here and the TPDOs it triggers are waited for (up to ``pdo_timeout``); the
        reference is that SYNC's time, as in :meth:`advance`.
        """
        if self.sync_source != "advance":
            return self._clock()
        self._send_sync()
        sent = self._last_sync_sent
        deadline = sent + self.pdo_timeout
        while (self._tpdo_time < sent).any() and self._clock() < deadline:
            time.sleep(min(0.5 / self.sync_rate, 0.002))
        return sent

    def _health(self, reference: float) -> str | None:
        """The first problem of the bus at ``reference`` [s] (heartbeat, NMT state, TPDO silence),
        or None.

        Silences are counted in the master's running time (:class:`StreamSilence`): a stall of this
        process on a busy host is not a drive's silence.
        """
        now = self._clock()
        heartbeat_silent = self._heartbeat_silence.update(self._heartbeat_time, now)
        tpdo_silent = self._tpdo_silence.update(self._tpdo_time, reference)
        for axis in range(len(self.nodes)):
            if heartbeat_silent[axis] > self.heartbeat_timeout:
                return (
                    f"{self._who(axis)}: heartbeat lost (none for "
                    f"{heartbeat_silent[axis]:.3f} s > "
                    f"heartbeat_timeout {self.heartbeat_timeout:g} s)"
                )
            if self._heartbeat_state[axis] not in ("OPERATIONAL", "UNKNOWN"):
                return (
                    f"{self._who(axis)}: NMT state {self._heartbeat_state[axis].lower()} "
                    "(heartbeat), not operational"
                )
            if tpdo_silent[axis] > self.pdo_timeout:
                return (
                    f"{self._who(axis)}: TPDO stream stopped (none for {tpdo_silent[axis]:.3f} s "
                    "> pdo_timeout "
                    f"{self.pdo_timeout:g} s)"
                )
        return None

    def _enable_health(self) -> str | None:
        """The bus checked at enable: :meth:`_health` until every node has sent a TPDO and a
        heartbeat since the enable began, or one of them is silent beyond its timeout (a stall of
        this process just before the enable is not the drives' silence; a silent drive still fails
        the enable)."""
        start = self._clock()
        while True:
            reference = self._fresh_sync_reference()
            problem = self._health(reference)
            if problem or (
                (self._tpdo_time >= min(start, reference)).all()
                and (self._heartbeat_time >= start).all()
            ):
                return problem
            time.sleep(min(0.5 / self.sync_rate, 0.002))
