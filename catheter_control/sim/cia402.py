"""Simulated CiA 402 servo drives: one ``canopen.LocalNode`` per tendon on python-can's ``virtual``
bus.

What the CANopen drive backend (:mod:`catheter_control.drive.canopen`) talks
to when no hardware is attached: each tendon's drive is a CiA 402 slave with
the object dictionary of ``config/cia402.eds`` (SDO server, NMT slave,
heartbeat producer, EMCY producer, one RPDO and one TPDO), and all of them
move the spools of one simulated plant. The plant is **given**, not built
here: any object with the spool-plant methods of :class:`SpoolPlant` (the
``sim`` drive backend, :class:`~catheter_control.drive.sim.SimDriveBackend`,
is one: its PD spool servos of :mod:`catheter_control.sim.spool` pulling its
simulated catheter), so the physics is the ``sim`` backend's, not a copy.

Behaviour of each slave (CiA 402 / CiA 301)
-------------------------------------------
* NMT: boots to PRE-OPERATIONAL (boot-up message, heartbeat every ``0x1017``
  ms); the PDOs run only in OPERATIONAL. On the NMT start command the slave
  (re)reads its PDO communication and mapping objects (the master writes them
  by SDO in PRE-OPERATIONAL), like a drive applying its mapping.
* Device control: the controlword ``0x6040`` (by SDO or the RPDO, applied on
  reception) drives the state machine switch on disabled -> ready to switch
  on -> switched on -> operation enabled; quick stop, disable voltage and
  shutdown lead back; a fault goes to FAULT (statusword bit 3, ``0x603F``
  error code, an EMCY with that code) until a fault reset (controlword bit 7,
  rising edge). Quick stop in operation enabled follows the quick stop option
  code ``0x605A`` (0..8, default :data:`QUICK_STOP_DEFAULT` = 2; others are refused with SDO abort
  0x06090030): 0..4 stop (at once: the simulated stop takes no time) and end
  in switch on disabled (no torque); 5..8 stay in QUICK STOP ACTIVE holding
  the position where the quick stop came, torque on, new targets ignored,
  until disable voltage (transition 12: switch on disabled) or enable
  operation (transition 16: back to operation enabled).
* Modes: only cyclic synchronous position (``0x6060`` = 8) is supported;
  another mode is refused (SDO abort 0x06090030), and operation enabled is
  reached only in mode 8.
* SYNC: at each SYNC the plant advances by the **monotonic** time since the
  previous SYNC (at most :data:`MAX_SYNC_GAP`: after a pause the physics does
  not race), with the latest target positions (``0x607A``) and torque offsets
  (``0x60B2``) as set-points and feed-forward, then every slave in OPERATIONAL
  sends its TPDO (statusword, position actual ``0x6064``, torque actual
  ``0x6077``). So the loop runs on real time, like hardware.
* Power: the plant's spool servos have one enable for all (the ``sim``
  backend's amplifiers): torque flows while **every** slave is in operation
  enabled or quick stop active, none otherwise (like a multi-axis drive with a common safe torque
  off). A real master disables all axes on any one's fault anyway.

Fault injection (for the backend's tests): :meth:`SimulatedCia402Slaves.inject_fault`
(error code + fault bit + EMCY), :meth:`~SimulatedCia402Slaves.stop_heartbeat`,
:meth:`~SimulatedCia402Slaves.refuse_operation` (a node that never reaches
operation enabled), :meth:`~SimulatedCia402Slaves.stop_pdo` (its TPDO stream
stops), :meth:`~SimulatedCia402Slaves.restore`.

Scaling (:class:`~catheter_control.drive.cia402.Cia402Scaling`, the protocol of
:mod:`catheter_control.drive.cia402`) is shared with the backend: tendon
displacement ``y = sign * 2 pi r * counts / (counts_per_rev * gear_ratio)``;
spool torque ``= sign * gear_ratio * rated_torque * per_mille / 1000``,
tension ``= spool torque / r``.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from pathlib import Path
from typing import Callable, Protocol, Sequence

import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

# The protocol is the hardware's (drive/cia402.py); these names are also re-exported from here.
from ..drive.cia402 import (  # noqa: F401 - re-exported for the simulated drives' users
    MODE_CSP,
    POWERED_STATES,
    QUICK_STOP_HOLDING,
    QUICK_STOP_OPTIONS,
    STATUSWORDS,
    SW_FAULT,
    Cia402Scaling,
    check_signs,
    default_eds_path,
    state_of,
)

logger = logging.getLogger(__name__)

#: Longest stretch of physics one SYNC integrates [s] (after a pause the plant does not race to
#: catch up).
MAX_SYNC_GAP = 0.05
#: Time constant of the simulated drives' torque actual filter [s]: the PD servo's torque chatters
#: by ~kd x one count per servo period (sim/spool.py: ~4 mN m, 0.8 N of tension at r = 5 mm);
#: drives filter 0x6077 too.
TORQUE_FILTER_TIME = 0.01
#: The simulated drives' quick stop option code at power-up: quick stop ramp, then switch on
#: disabled.
QUICK_STOP_DEFAULT = 2
#: A generic drive error code for injected faults (CiA 402: 0x7500 communication; 0x2310 is
#: continuous over-current).
DEFAULT_FAULT_CODE = 0x2310


class SpoolPlant(Protocol):
    """The spool-plant methods the simulated slaves use (``SimDriveBackend`` has them)."""

    def enable(self) -> None: ...
    def disable(self) -> None: ...
    def write_setpoints(self, positions_m: np.ndarray) -> None: ...
    def write_feedforward(self, tensions_n: np.ndarray | None) -> None: ...
    def advance(self, duration_s: float) -> None: ...
    def read(self): ...  # a DriveState: positions [m], motor_torques [N m]


class Cia402Slave:
    """One simulated CiA 402 drive: the state machine and the process data of one ``LocalNode``.

    Made by :class:`SimulatedCia402Slaves`; its methods run on the slaves' network thread.
    """

    def __init__(self, group: "SimulatedCia402Slaves", axis: int, node: canopen.LocalNode) -> None:
        self.group = group
        self.axis = axis
        self.node = node
        self.state = "SWITCH ON DISABLED"
        self.controlword = 0
        self.mode = 0
        self.error_code = 0
        self.target = 0  # counts
        self.torque_offset = 0  # per mille
        self.refuse_operation = False
        self.pdo_stopped = False
        self.quick_stop_option = (
            QUICK_STOP_DEFAULT  # 0x605A (the drive's own, whatever an EDS's DefaultValue says)
        )
        self._nmt_state = node.nmt.state
        node.add_read_callback(self._on_read)
        node.add_write_callback(self._on_write)

    @property
    def statusword(self) -> int:
        return STATUSWORDS[self.state]

    # -------------------------------------------------------- object dictionary
    def _on_read(self, index: int, subindex: int, od) -> int | None:
        group = self.group
        if index == 0x6041:
            return self.statusword
        if index == 0x603F:
            return self.error_code
        if index == 0x6061:
            return self.mode
        if index == 0x6064:
            return int(group.position_counts[self.axis])
        if index == 0x6077:
            return int(group.torque_per_mille[self.axis])
        if index == 0x6060:
            return self.mode
        if index == 0x605A:
            return self.quick_stop_option
        return None

    def _on_write(self, index: int, subindex: int, od, data: bytes) -> None:
        if index == 0x6060:
            mode = struct.unpack("<b", data)[0]
            if mode != MODE_CSP:
                raise SdoAbortedError(0x06090030)  # value range of parameter exceeded
            self.mode = mode
        elif index == 0x605A:
            code = struct.unpack("<h", data)[0]
            if code not in QUICK_STOP_OPTIONS:
                raise SdoAbortedError(0x06090030)
            self.quick_stop_option = code
        elif index == 0x6040:
            self.on_controlword(struct.unpack("<H", data)[0])
        elif index == 0x607A and self.state != "QUICK STOP ACTIVE":
            self.target = struct.unpack("<i", data)[0]

    # ------------------------------------------------------------ device control
    def on_controlword(self, cw: int) -> None:
        """Apply a controlword (CiA 402 device control commands, fault reset on bit 7's rising
        edge)."""
        previous, self.controlword = self.controlword, cw
        state = self.state
        if state == "FAULT":
            if (
                cw & 0x80
                and not previous & 0x80
                and not self.group.persistent_faults.get(self.axis, False)
            ):
                self.state, self.error_code = "SWITCH ON DISABLED", 0
                self.node.emcy.reset()
            return
        if cw & 0x0082 == 0x0000:  # disable voltage (transitions 7, 9, 10, 12)
            self.state = "SWITCH ON DISABLED"
        elif cw & 0x0086 == 0x0002:  # quick stop
            if state == "OPERATION ENABLED" and self.quick_stop_option in QUICK_STOP_HOLDING:
                self.state = (
                    "QUICK STOP ACTIVE"  # transition 11; stays (torque on, holding) until 12 or 16
                )
                self.target = int(self.group.position_counts[self.axis])
            elif state != "QUICK STOP ACTIVE":
                # 7, 10, or 11 then 12 once stopped (the sim stops at once)
                self.state = "SWITCH ON DISABLED"
        elif state == "QUICK STOP ACTIVE":
            if cw & 0x008F == 0x000F:  # enable operation: transition 16
                self.state = "OPERATION ENABLED"
            # shutdown, switch on: no transition out of quick stop active
        elif cw & 0x0087 == 0x0006:  # shutdown
            if state in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
                self.state = "READY TO SWITCH ON"
        elif cw & 0x008F == 0x0007:  # switch on / disable operation
            if state in ("READY TO SWITCH ON", "OPERATION ENABLED"):
                self.state = "SWITCHED ON"
        elif cw & 0x008F == 0x000F:  # enable operation
            if state == "SWITCHED ON" and self.mode == MODE_CSP and not self.refuse_operation:
                self.state = "OPERATION ENABLED"
        self.group.on_power_change()

    def fault(self, code: int, register: int = 0x01) -> None:
        """Enter FAULT with ``code`` in ``0x603F`` and send the EMCY."""
        self.state, self.error_code = "FAULT", code
        self.group.on_power_change()
        self.node.emcy.send(code, register)

    # ------------------------------------------------------------------- PDOs
    def on_rpdo(self, pdo_map) -> None:
        try:
            with self.group.lock:
                self._apply_rpdo(pdo_map)
        except Exception:  # noqa: BLE001
            # on the network thread: an exception would stop the notifier
            logger.exception("simulated CiA 402 slave %d: RPDO failed", self.node.id)

    def _apply_rpdo(self, pdo_map) -> None:
        if self.node.nmt.state != "OPERATIONAL":
            return
        values = {var.index: var.raw for var in pdo_map.map}
        if (
            0x607A in values and self.state != "QUICK STOP ACTIVE"
        ):  # quick stop active holds its position
            self.target = int(values[0x607A])
        if 0x60B2 in values:
            self.torque_offset = int(values[0x60B2])
        if 0x6040 in values and int(values[0x6040]) != self.controlword:
            self.on_controlword(int(values[0x6040]))

    def check_nmt(self) -> None:
        """On entering OPERATIONAL, (re)read the PDO configuration the master wrote by SDO."""
        state = self.node.nmt.state
        if state != self._nmt_state:
            self._nmt_state = state
            if state == "OPERATIONAL":
                self.node.tpdo.read(from_od=False)
                self.node.rpdo.read(from_od=False)
                for pdo_map in self.node.rpdo.map.values():
                    if self.on_rpdo not in pdo_map.callbacks:
                        pdo_map.add_callback(self.on_rpdo)

    def send_tpdo(self) -> None:
        if self.node.nmt.state != "OPERATIONAL" or self.pdo_stopped:
            return
        group = self.group
        values = {
            0x6041: self.statusword,
            0x6064: int(group.position_counts[self.axis]),
            0x6077: int(group.torque_per_mille[self.axis]),
            0x6061: self.mode,
            0x603F: self.error_code,
        }
        for pdo_map in self.node.tpdo.map.values():
            if not pdo_map.enabled or not pdo_map.map:
                continue
            for var in pdo_map.map:
                if var.index in values:
                    var.raw = values[var.index]
            pdo_map.transmit()


class SimulatedCia402Slaves:
    """Simulated CiA 402 drives, one per tendon, on a python-can ``virtual`` channel of this
    process.

    Parameters
    ----------
    plant : SpoolPlant
        The spools and catheter they move (e.g. a ``SimDriveBackend`` whose spool encoder has
        ``scaling.spool_counts_per_rev`` counts per revolution and whose spool radius is
        ``scaling.spool_radius``).
    node_ids : sequence of int
        One CANopen node id (1..127) per tendon, in the plant's tendon order.
    scaling : Cia402Scaling
        Drive units of each axis (``signs``: how each drive is mounted).
    channel : str
        The ``virtual`` channel (python-can's virtual bus is per process; nothing leaves it).
    eds : str or Path, optional
        Object dictionary (default :func:`default_eds_path`).
    clock : callable
        Monotonic clock [s] the physics advances on (default :func:`time.monotonic`).

    The slaves boot (PRE-OPERATIONAL, heartbeat) in the constructor; :meth:`close` stops them.
    """

    def __init__(
        self,
        plant: SpoolPlant,
        node_ids: Sequence[int],
        scaling: Cia402Scaling,
        channel: str,
        eds: str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        ids = [int(i) for i in node_ids]
        if (
            len(ids) != scaling.n
            or len(set(ids)) != len(ids)
            or any(not 1 <= i <= 127 for i in ids)
        ):
            raise ValueError(
                f"node_ids: expected {scaling.n} distinct node ids in 1..127, got {list(node_ids)}"
            )
        self.plant = plant
        self.scaling = scaling
        self.node_ids = tuple(ids)
        self.channel = channel
        self._clock = clock
        self.lock = threading.Lock()
        self.persistent_faults: dict[int, bool] = {}
        self.sync_times: list[
            float
        ] = []  # monotonic receive time of each SYNC (for timing measurements)
        self.record_sync_times = False
        self._last_sync: float | None = None
        self._powered = False
        self._close_callbacks: list[Callable[[], None]] = []
        state = plant.read()
        self.position_counts = scaling.counts(state.positions)
        self._torque = np.array(state.motor_torques, dtype=float)  # filtered spool torque [N m]
        self.torque_per_mille = scaling.per_mille(self._torque)
        self.slaves: list[Cia402Slave] = []
        eds = str(default_eds_path() if eds is None else eds)
        self.network = canopen.Network()
        self.network.connect(interface="virtual", channel=channel, receive_own_messages=False)
        try:  # from here on the bus (and its Notifier thread) is open: closed again on any failure
            for axis, node_id in enumerate(ids):
                try:
                    node = canopen.LocalNode(node_id, eds)
                except Exception as exc:  # noqa: BLE001
                    # configparser, canopen's format errors, OSError ...
                    raise ValueError(
                        f"eds (canopen.eds): {eds!r} cannot be read as an object dictionary: "
                        f"{exc}"
                    ) from None
                self.network.add_node(node)
                self.slaves.append(Cia402Slave(self, axis, node))
            self.network.subscribe(0x80, self._on_sync)
            self.network.subscribe(
                0, self._on_nmt
            )  # after the LocalNodes' own NMT handlers: their state is new
            for slave in self.slaves:
                self.network.send_message(0x700 + slave.node.id, [0])  # boot-up
                slave.node.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat of 0x1017
                slave._nmt_state = slave.node.nmt.state
        except BaseException:
            self.close()
            raise

    def slave(self, node_id: int) -> Cia402Slave:
        """The slave of ``node_id``."""
        return self.slaves[self.node_ids.index(node_id)]

    # ---------------------------------------------------------- fault injection
    def inject_fault(
        self, node_id: int, code: int = DEFAULT_FAULT_CODE, persistent: bool = False
    ) -> None:
        """Drive fault on ``node_id``: FAULT state, ``0x603F = code``, statusword bit 3, EMCY
        ``code``.

        ``persistent``: a fault reset does not clear it (the cause is still there).
        """
        slave = self.slave(node_id)
        with self.lock:
            self.persistent_faults[slave.axis] = persistent
            slave.fault(code)

    def stop_heartbeat(self, node_id: int) -> None:
        """``node_id`` stops producing heartbeats (its PDOs go on)."""
        self.slave(node_id).node.nmt.stop_heartbeat()

    def refuse_operation(self, node_id: int, refuse: bool = True) -> None:
        """``node_id`` never reaches operation enabled (enable operation is ignored; it stays
        switched on)."""
        self.slave(node_id).refuse_operation = refuse

    def stop_pdo(self, node_id: int, stop: bool = True) -> None:
        """``node_id``'s TPDO stream stops (heartbeat and SDO go on)."""
        self.slave(node_id).pdo_stopped = stop

    def restore(self, node_id: int) -> None:
        """Undo every injection on ``node_id`` (the fault itself is cleared by a fault reset)."""
        slave = self.slave(node_id)
        self.persistent_faults[slave.axis] = False
        slave.refuse_operation = False
        slave.pdo_stopped = False
        slave.node.nmt.start_heartbeat(slave.node.sdo[0x1017].raw)

    # ------------------------------------------------------------------- cycle
    def on_power_change(self) -> None:
        """Torque flows while every slave's power stage is on (operation enabled or quick stop
        active; the plant's
        one enable)."""
        powered = all(s.state in POWERED_STATES for s in self.slaves)
        if powered != self._powered:
            self._powered = powered
            if powered:
                self.plant.enable()
            else:
                self.plant.disable()

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        try:
            with self.lock:
                for slave in self.slaves:
                    slave.check_nmt()
        except Exception:  # noqa: BLE001
            # on the network thread: an exception would stop the notifier
            logger.exception("simulated CiA 402 slaves: NMT command failed")

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        # On the network's receive thread: an exception here would stop the notifier, so log and go
        # on.
        try:
            now = self._clock()
            if self.record_sync_times:
                self.sync_times.append(now)
            with self.lock:
                for slave in self.slaves:
                    slave.check_nmt()
                self._cycle(now)
            for slave in self.slaves:
                slave.send_tpdo()
        except Exception:  # noqa: BLE001
            # a simulated drive must keep running whatever one cycle met
            logger.exception("simulated CiA 402 slaves: SYNC cycle failed")

    def _cycle(self, now: float) -> None:
        scaling = self.scaling
        plant = self.plant
        if self._powered:
            plant.write_setpoints(scaling.displacements([s.target for s in self.slaves]))
            # a torque offset that pushes is not a tendon tension: the plant's feed-forward only
            # pulls
            plant.write_feedforward(
                np.maximum(scaling.tensions([s.torque_offset for s in self.slaves]), 0.0)
            )
        if self._last_sync is not None:
            plant.advance(min(max(now - self._last_sync, 0.0), MAX_SYNC_GAP))
        state = plant.read()
        self.position_counts = scaling.counts(state.positions)
        # first-order filter of the motor torque, discretized for the interval since the last SYNC
        alpha = (
            1.0 - math.exp(-max(now - self._last_sync, 0.0) / TORQUE_FILTER_TIME)
            if self._last_sync
            else 1.0
        )
        self._torque += alpha * (state.motor_torques - self._torque)
        self._last_sync = now
        self.torque_per_mille = scaling.per_mille(self._torque)

    def add_close_callback(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` once, when :meth:`close` has left the bus (e.g. to release the
        channel)."""
        self._close_callbacks.append(callback)

    def close(self) -> None:
        """Stop the heartbeats and leave the bus (idempotent)."""
        for slave in self.slaves:
            slave.node.nmt.stop_heartbeat()
        try:
            self.network.disconnect()
        except Exception:  # noqa: BLE001 - already disconnected
            pass
        self.slaves = []
        callbacks, self._close_callbacks = self._close_callbacks, []
        for callback in callbacks:
            callback()
