"""The CANopen CiA 402 drive backend (``backend: canopen``): one servo drive per tendon on a CAN
bus.

Built on the ``canopen`` library over ``python-can``. Each tendon's spool is
driven by a CiA 402 servo drive (e.g. a Maxon EPOS4) in cyclic synchronous
position mode; the backend is the CANopen master.

Start-up (``configure()``: steps 1-3, ``activate()``: step 4; motors stay **disabled**)
---------------------------------------------------------------------------------------
The constructor does no I/O. :meth:`from_parameters` builds, configures and
activates (so a bad bus or a silent node is a ValueError there); a backend
built by hand and used without the lifecycle calls is configured and
activated by its first call.

1. Connect to ``interface``/``channel`` (``bitrate``). With ``simulate_slaves``
   the simulated drives (:mod:`catheter_control.sim.cia402`, moving the ``sim``
   backend's spools and plant) were started beforehand on the same ``virtual``
   channel by :func:`catheter_control.drive.registry.simulated_cia402_slaves`
   and handed in: this module drives whatever answers on the bus.
2. The EDS is read (ValueError naming ``canopen.eds`` if it cannot be); every
   node must answer an SDO read of its device type ``0x1000`` within
   ``sdo_timeout`` and be a CiA 402 device: otherwise ValueError naming the
   node ids that did not answer (an SDO abort is an answer: not CiA 402).
3. NMT pre-operational; by SDO: producer heartbeat ``0x1017`` =
   ``heartbeat_period``, communication cycle ``0x1006`` = 1/``sync_rate``,
   ``0x6060`` = 8 (checked on ``0x6061``), the quick stop option code
   ``0x605A`` read (reported), the rated torque ``0x6076`` checked
   against ``rated_torque``, RPDO1 = controlword ``0x6040`` + target position
   ``0x607A`` + torque offset ``0x60B2`` (asynchronous, applied on reception),
   TPDO1 = statusword ``0x6041`` + position actual ``0x6064`` + torque actual
   ``0x6077`` (synchronous: sent on every SYNC); other PDOs of the EDS are
   switched off.
4. NMT start; SYNC at ``sync_rate`` (``sync_source``: ``periodic``, python-can's
   periodic sender thread or, on socketcan, the kernel's broadcast manager;
   ``advance``, one SYNC per :meth:`advance`, i.e. at the node's publish rate);
   the first TPDO of every node within ``pdo_timeout``; the positions then are
   the home (zero) with ``home_at_start``.

Master heartbeat: :meth:`advance` sends the master's own heartbeat (COB-ID
``0x700 + master_node_id``, state operational 0x05) every ``heartbeat_period``.
It comes from the tick on purpose, not from a thread: a node that hangs or
stops ticking stops it, and the drives' heartbeat consumers ``0x1016`` (to be
configured on the drives, README safety checklist) see a lost master.

Enable (with ``sync_source: advance`` first one SYNC and up to ``pdo_timeout``
for its TPDOs, the health check then taken at that SYNC) runs the CiA 402
state machine on all nodes together (disable voltage if in QUICK STOP ACTIVE,
fault reset if in FAULT, then shutdown -> ready to switch on, switch on -> switched on,
target := position actual, enable operation -> operation enabled), each step
within ``state_timeout``, the statusword polled by SDO. A node that does not
get there makes the enable fail: the motors are stopped and
:attr:`fault` says which node stopped where (the supervisor then latches
``drive_disabled``). A :meth:`disable` during an enable always wins.

Faults (any of them while running: every drive is stopped, ``enabled``
turns False, :attr:`fault` names the node and the cause):
statusword fault bit, an EMCY, a node leaving operation enabled by itself, no
heartbeat for ``heartbeat_timeout`` or a heartbeat state other than
OPERATIONAL, no TPDO for ``pdo_timeout``, a CAN error on send. Silences and
deadlines count only time in which the master ran (:class:`StreamSilence`,
:class:`RunningTime`): a busy host that deschedules the whole process
(tick, SYNC and receive threads together; 100-300 ms at load 5 on 2 cores)
is not taken for silent drives, while a drive that stops is still caught
after ``pdo_timeout``/``heartbeat_timeout`` of regular ticks. The error
code is the EMCY's; ``0x603F`` is read by SDO on a helper thread (never in
:meth:`advance`, which a silent node would block for 2 x ``sdo_timeout``) and
added to :attr:`fault` and ``node_<id>_error_code`` when it answers.
``disable()`` (also the supervisor's e-stop, the node's failed-tick path and
every fault) sends quick stop (controlword 0x0002) and then disable voltage
(0x0000) to every drive from the calling thread, so each ends in switch on
disabled (torque off; CiA 402 transition 12 out of quick stop active)
whatever its quick stop option code ``0x605A``.

Units (:class:`~catheter_control.drive.cia402.Cia402Scaling`): displacement
``y = sign 2 pi r counts / (counts_per_rev gear_ratio)``; tension (source
``actual_torque``) ``T = sign gear_ratio rated_torque per_mille / 1000 / r``,
i.e. the motor's torque, which is the tendon's tension plus friction and
inertia while moving. Velocities are the backward difference of the TPDO
positions over :data:`VELOCITY_WINDOW`. Time is :func:`time.monotonic`.

The network thread's callbacks and health checks (:mod:`.canopen_watch`), the fault record
(:mod:`.canopen_faults`) and the CiA 402 steps and stop (:mod:`.canopen_states`) are mixins of
their own.
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import can
import canopen
import numpy as np

from ..model import BeamConfigurationModel
from ..model.checks import as_vector
from ..model.schema import ParameterSet
from .backend import DriveState, TendonDriveBackend, check_duration, check_feedforward

# The bus helpers and the protocol's names are also this module's public names (re-exported).
from .canopen_bus import (  # noqa: F401
    DEFAULTS,
    PREFIX,
    PROBE_ABORTED,
    REFUSED_INTERFACES,
    SCHEMA,
    SYNC_SOURCES,
    TENSION_SOURCES,
    RunningTime,
    StreamSilence,
    check_answers,
    check_interface,
    configure_node,
    connect,
    describe,
    eds_path,
    probe,
)
from .cia402 import (  # noqa: F401
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    RPDO1_OBJECTS,
    RPDO1_TRANSMISSION,
    SW_FAULT,
    TPDO1_OBJECTS,
    TPDO1_TRANSMISSION,
    Cia402Scaling,
    check_signs,
    default_eds_path,
    state_of,
)
from .canopen_faults import CanopenFaultRecord
from .canopen_states import Cia402Steps

# The network thread's callbacks and health checks are a mixin of their own (canopen_watch).
from .canopen_watch import VELOCITY_WINDOW, CanopenWatch  # noqa: F401

#: NMT state byte of the master's heartbeat (operational).
MASTER_HEARTBEAT_STATE = 0x05


def _check_network(
    names: tuple[str, ...],
    ids: tuple[int, ...],
    node_ids: Sequence[int],
    scaling: Cia402Scaling,
    sync_source: str,
    master_node_id: int,
    heartbeat_period: float,
    heartbeat_timeout: float,
) -> None:
    """ValueError naming the ``canopen.*`` parameter of the constructor that makes no network."""
    n = len(names)
    if len(ids) != n or len(set(ids)) != n:
        raise ValueError(
            f"{PREFIX}.node_ids: expected {n} distinct node ids, one per tendon "
            f"({', '.join(names)}), got {list(node_ids)}"
        )
    if scaling.n != n:
        raise ValueError(
            f"{PREFIX}.signs: expected {n} signs, one per tendon, got {list(scaling.signs)}"
        )
    if sync_source not in SYNC_SOURCES:
        raise ValueError(
            f"{PREFIX}.sync_source: expected one of {SYNC_SOURCES}, got {sync_source!r}"
        )
    if not 1 <= int(master_node_id) <= 127 or int(master_node_id) in ids:
        raise ValueError(
            f"{PREFIX}.master_node_id: expected a node id in 1..127 that no drive has "
            f"(node_ids {list(ids)}), got {master_node_id}"
        )
    if heartbeat_timeout <= heartbeat_period:
        raise ValueError(
            f"{PREFIX}.heartbeat_timeout: expected more than heartbeat_period "
            f"({heartbeat_period:g} s), got {heartbeat_timeout:g} s"
        )


class CanopenDriveBackend(CanopenWatch, CanopenFaultRecord, Cia402Steps, TendonDriveBackend):
    """A :class:`TendonDriveBackend` on CiA 402 servo drives over CANopen (module docstring:
    behaviour, faults).

    Parameters
    ----------
    tendon_names : sequence of str
        Tendon names, the catheter's order.
    node_ids : sequence of int
        One node id per tendon.
    scaling : Cia402Scaling
        Drive units of each axis.
    interface, channel : str
        python-can bus.
    bitrate : int
        [bit/s].
    eds : Path
        Object dictionary of the drives.
    sync_rate : float
        [Hz].
    sync_source : {"periodic", "advance"}
    state_timeout, sdo_timeout, heartbeat_period, heartbeat_timeout, pdo_timeout : float
        [s], see :data:`SCHEMA`.
    home_at_start : bool
    master_node_id : int
        Node id of the master heartbeat (COB-ID ``0x700 + master_node_id``), not one of
        ``node_ids``.
    simulated : object, optional
        Simulated drives started on the bus for this backend (``simulate_slaves``; anything with
        ``close()`` and a ``plant`` that knows its ``true_backbone()``), closed with it. The
        backend never starts them.
    """

    supports_feedforward = True

    def __init__(
        self,
        tendon_names: Sequence[str],
        node_ids: Sequence[int],
        scaling: Cia402Scaling,
        *,
        interface: str = "socketcan",
        channel: str = "can0",
        bitrate: int = 1_000_000,
        eds: Path | None = None,
        sync_rate: float = 250.0,
        sync_source: str = "periodic",
        state_timeout: float = 0.5,
        sdo_timeout: float = 0.3,
        heartbeat_period: float = 0.05,
        heartbeat_timeout: float = 0.25,
        pdo_timeout: float = 0.1,
        home_at_start: bool = True,
        master_node_id: int = 127,
        simulated: Any = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._names = tuple(tendon_names)
        n = len(self._names)
        self.node_ids = tuple(int(i) for i in node_ids)
        _check_network(
            self._names,
            self.node_ids,
            node_ids,
            scaling,
            sync_source,
            master_node_id,
            heartbeat_period,
            heartbeat_timeout,
        )
        self.master_node_id = int(master_node_id)
        self.scaling = scaling
        self.interface, self.channel, self.bitrate = check_interface(interface), channel, bitrate
        self.eds = default_eds_path() if eds is None else Path(eds)
        self.sync_rate, self.sync_source = float(sync_rate), sync_source
        self.state_timeout, self.sdo_timeout = float(state_timeout), float(sdo_timeout)
        self.heartbeat_period, self.heartbeat_timeout = (
            float(heartbeat_period),
            float(heartbeat_timeout),
        )
        self.pdo_timeout = float(pdo_timeout)
        self.simulated = simulated
        self._clock = clock
        self._lock = (
            threading.Lock()
        )  # the cached process data and fault record (held only briefly)
        self._tx_lock = threading.Lock()  # one RPDO composed and sent at a time (any thread)
        # enabled / disable count / controlword change together: a disable() (watchdog thread)
        # during enable() wins
        self._state_lock = threading.Lock()
        self._sdo_lock = (
            threading.Lock()
        )  # canopen's SdoClient is not thread-safe: one SDO transfer at a time
        self._code_reader: threading.Thread | None = (
            None  # reads 0x603F after a fault, off the drive tick
        )
        self._init_process_data(n)
        self.network: canopen.Network | None = None
        self._home_at_start = bool(home_at_start)
        self._configured = self._active = False  # no I/O here: configure() and activate() do it

    # ------------------------------------------------------------- start-up
    def _init_process_data(self, n: int) -> None:
        """The state of the ``n`` drives before any I/O: nothing received, motors off, no fault."""
        self._last_master_heartbeat = -math.inf
        self._quick_stop_options: list[int | None] = [None] * n
        self._enabled = False
        self._closed = False
        self._disable_count = 0  # bumped by every disable(): an enable() that raced one gives up
        self._fault: str | None = None
        self._pending: list[
            str
        ] = []  # causes found on the network thread, latched by the next advance()
        self._controlword = CW_DISABLE_VOLTAGE
        self._targets = np.zeros(n, dtype=np.int64)
        self._offsets = np.zeros(n, dtype=np.int64)
        self._statusword = np.zeros(n, dtype=np.int64)
        self._counts = np.zeros(n, dtype=np.int64)
        self._torque = np.zeros(n, dtype=np.int64)
        self._tpdo_time = np.full(n, -math.inf)
        self._heartbeat_time = np.full(n, -math.inf)
        self._heartbeat_state = ["UNKNOWN"] * n
        # silence of each node's TPDO and heartbeat streams in the master's running time
        # (StreamSilence)
        self._tpdo_silence = StreamSilence(n, self.pdo_timeout)
        self._heartbeat_silence = StreamSilence(n, self.heartbeat_timeout)
        self._error_codes = np.zeros(n, dtype=np.int64)
        self._history: deque[tuple[float, np.ndarray]] = deque()
        self._stamp = 0.0
        self._home = np.zeros(n, dtype=np.int64)
        self._last_sync_sent = -math.inf
        self._rpdo_since_advance = False
        self._sync_count = 0
        self._rate: tuple[float, int] | None = None
        self.sync_rate_achieved = math.nan

    def configure(self) -> None:
        """Open the bus, probe every node (CiA 402 device type) and set each up by SDO,
        PRE-OPERATIONAL.

        Idempotent. On failure the backend is closed.

        Raises
        ------
        ValueError
            Naming the parameter: the bus cannot be opened, a node is silent or not CiA 402, its
            set-up failed.
        """
        self._check_closed()
        if self._configured:
            return
        try:
            self.network = network = connect(self.interface, self.channel, self.bitrate)
            answers = probe(network, self.node_ids, self.eds, self.sdo_timeout)
            check_answers(answers, self.sdo_timeout, f"{self.interface}:{self.channel}")
            self.nodes = [network.nodes[i] for i in self.node_ids]
            for axis, node in enumerate(self.nodes):
                node.sdo.RESPONSE_TIMEOUT = self.sdo_timeout
                node.sdo.MAX_RETRIES = 1
                self._quick_stop_options[axis] = configure_node(
                    node,
                    self._who(axis),
                    self.heartbeat_period,
                    self.sync_rate,
                    self.scaling.rated_torque,
                )
            for axis, node in enumerate(self.nodes):
                node.nmt.add_heartbeat_callback(self._heartbeat_callback(axis))
                node.emcy.add_callback(self._emcy_callback(axis))
                node.tpdo.map[1].add_callback(self._tpdo_callback(axis))
        except BaseException:
            self.close()
            raise
        self._configured = True

    def activate(self) -> None:
        """NMT start, the SYNC, the first TPDO of every node, the home (module docstring, step 4);
        motors off.

        Configures first if that has not been done. Idempotent: the bus stays operational through
        :meth:`deactivate` (which disables the motors), so activating again only returns. On
        failure the backend is closed.

        Raises
        ------
        ValueError
            Naming ``canopen.node_ids``: a node sent no TPDO after NMT start.
        """
        self.configure()
        if self._active:
            return
        try:
            self._start_process_data(self._home_at_start)
        except BaseException:
            self.close()
            raise
        self._active = True

    def cleanup(self) -> None:
        """Release the bus (:meth:`close`)."""
        self.close()

    def _start_process_data(self, home_at_start: bool) -> None:
        network = self.network
        self._heartbeat_time[:] = (
            self._clock()
        )  # the first heartbeat is due within heartbeat_timeout
        for node in self.nodes:
            node.nmt.state = "OPERATIONAL"
        self._send_rpdos()
        if self.sync_source == "periodic":
            network.sync.start(1.0 / self.sync_rate)
        wait = max(self.pdo_timeout, 5.0 / self.sync_rate)
        running = RunningTime(
            self._clock, 0.5 * wait
        )  # a stall of this process is not the drives' silence
        while (self._tpdo_time == -math.inf).any():
            if running.read() > wait:
                silent = [
                    self._who(a) for a in range(len(self.nodes)) if self._tpdo_time[a] == -math.inf
                ]
                raise ValueError(
                    f"{PREFIX}.node_ids: no TPDO after NMT start from {', '.join(silent)} within "
                    f"{wait:.3g} s"
                )
            if self.sync_source == "advance":
                self._send_sync()
            time.sleep(min(0.5 / self.sync_rate, 0.005))
        with self._lock:
            if home_at_start:
                self._home = self._counts.copy()
            self._targets = (
                self._counts.copy()
            )  # never command a jump: targets := actual positions
        self._send_rpdos()
        with self._lock:
            # start-up states (a drive in FAULT) are for enable() to deal with
            self._pending.clear()
        self._read_error_codes()

    # -------------------------------------------------------------- interface
    @property
    def tendon_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def fault(self) -> str | None:
        """Why the drives dropped out by themselves (node, cause, error code), None when nothing
        did."""
        return self._fault

    def enable(self) -> None:
        """Run every drive to operation enabled holding its current position (module docstring); on
        failure the
        drives are stopped, ``enabled`` stays False and :attr:`fault` says why."""
        self._check_open()
        if self._enabled:
            return
        ticket = self._disable_count
        self._latch_pending()
        self._fault = None  # a new attempt: what stops it now is the cause to report
        try:
            problem = self._enable_health()
        except can.CanError as exc:
            problem = f"CAN send failed on {self.interface}:{self.channel}: {exc}"
        if problem:
            self._record(problem)
            return
        try:
            states = self._poll_states()
            if (
                "QUICK STOP ACTIVE" in states
            ):  # no shutdown out of it: disable voltage first (transition 12)
                if not self._command(ticket, CW_DISABLE_VOLTAGE):
                    return
                self._wait(
                    "SWITCH ON DISABLED", ("SWITCH ON DISABLED", "FAULT"), "disable voltage"
                )
                states = self._poll_states()
            faulted = [a for a, s in enumerate(states) if s in ("FAULT", "FAULT REACTION ACTIVE")]
            if faulted:
                if not (
                    self._command(ticket, CW_DISABLE_VOLTAGE)
                    and self._command(ticket, CW_FAULT_RESET)
                ):  # rising edge of bit 7
                    return
                self._wait("SWITCH ON DISABLED", ("SWITCH ON DISABLED",), "fault reset")
                with self._lock:
                    self._error_codes[:] = 0
            with self._lock:
                self._targets = self._counts.copy()
                self._offsets[:] = 0
            for cw, state, step in (
                (CW_SHUTDOWN, "READY TO SWITCH ON", "shutdown"),
                (CW_SWITCH_ON, "SWITCHED ON", "switch on"),
                (CW_ENABLE_OPERATION, "OPERATION ENABLED", "enable operation"),
            ):
                if not self._command(ticket, cw):
                    return  # a disable() came in meanwhile: it wins
                self._wait(state, (state,), step)
        except RuntimeError as exc:
            self._stop_all()
            self._record(str(exc))
            return
        with self._lock:
            self._pending.clear()  # the transitions' own statuswords are not faults
        with (
            self._state_lock
        ):  # check and set at once: a disable() is either before (seen here) or after
            if self._disable_count == ticket:
                self._fault = None
                self._enabled = True
                return
        self._stop_all()

    def disable(self) -> None:
        # Thread-safe: a flag, a counter and two RPDOs per drive sent from the calling thread
        # (quick stop, then disable voltage: switch on disabled whatever 0x605A says).
        try:
            self._stop_all()
        except Exception:  # noqa: BLE001
            # disable must succeed in any state; the bus loss is a fault of its own
            with self._state_lock:
                self._enabled = False
                self._disable_count += 1

    def write_setpoints(self, positions_m: np.ndarray) -> None:
        self._check_open()
        y = as_vector("positions_m", positions_m, len(self._names), unit="m")
        counts = self.scaling.counts(y) + self._home
        with self._lock:
            self._targets = counts
        if self._enabled:
            self._send_rpdos()

    def write_feedforward(self, tensions_n: np.ndarray | None) -> None:
        """Tension feed-forward [N] as the drives' torque offset ``0x60B2`` (per mille of rated
        torque)."""
        self._check_open()
        tensions = check_feedforward(tensions_n, len(self._names))
        with self._lock:
            self._offsets = (
                self.scaling.per_mille(tensions * self.scaling.spool_radius)
                if self._enabled
                else np.zeros(len(self._names), dtype=np.int64)
            )
        if self._enabled:
            self._send_rpdos()

    def read(self) -> DriveState:
        self._check_open()
        scaling = self.scaling
        with self._lock:
            counts, torque, stamp = self._counts.copy(), self._torque.copy(), self._stamp
            history = list(self._history)
        velocities = np.zeros(len(self._names))
        if len(history) >= 2 and history[-1][0] > history[0][0]:
            velocities = scaling.displacements(history[-1][1] - history[0][1]) / (
                history[-1][0] - history[0][0]
            )
        return DriveState(
            stamp=stamp,
            positions=scaling.displacements(counts - self._home),
            velocities=velocities,
            tensions=scaling.tensions(torque),
            motor_torques=scaling.spool_torques(torque),
        )

    def advance(self, duration_s: float) -> None:
        """Hardware time passes by itself: send the process data (and the SYNC with ``sync_source:
        advance``; the master heartbeat every ``heartbeat_period``), then check heartbeats, TPDOs
        and statuswords; a problem stops all drives and sets :attr:`fault`. Never waits on the bus:
        no SDO here (a drive's ``0x603F`` after a fault is read by a helper thread)."""
        self._check_open()
        check_duration(duration_s)
        now = self._clock()
        reference = self._last_sync_sent if self.sync_source == "advance" else now
        try:
            if not self._rpdo_since_advance:
                # a stream at the tick rate at least, for drives that watch their RPDOs
                self._send_rpdos()
            self._rpdo_since_advance = False
            if self.sync_source == "advance":
                self._send_sync()
            if now - self._last_master_heartbeat >= self.heartbeat_period:
                # from the tick, not a thread of its own: a hung or stopped node is a lost master
                # to the drives
                self.network.send_message(
                    0x700 + self.master_node_id, bytes([MASTER_HEARTBEAT_STATE])
                )
                self._last_master_heartbeat = now
        except can.CanError as exc:
            self._drop_out()
            self._record(f"CAN send failed on {self.interface}:{self.channel}: {exc}")
            return
        self._latch_pending()
        if self._enabled:
            problem = self._health(reference)
            if problem:
                self._drop_out()
                self._record(problem)

    def close(self) -> None:
        if self._closed:
            return
        self.disable()
        self._closed = True
        reader = self._code_reader
        if reader is not None:  # it stops between nodes; one SDO read at most is in flight
            reader.join(2 * self.sdo_timeout + 0.5)
        network = self.network
        if network is not None:
            try:
                network.sync.stop()
                for node in getattr(self, "nodes", []):
                    node.nmt.state = "PRE-OPERATIONAL"  # no PDO is taken from anyone after us
            except Exception:  # noqa: BLE001 - a bus already gone
                pass
            try:
                network.disconnect()
            except Exception:  # noqa: BLE001
                pass
        if self.simulated is not None:
            self.simulated.close()

    # ------------------------------------------------ construction from parameters
    @classmethod
    def parameter_sets(cls, model: BeamConfigurationModel) -> tuple[ParameterSet, ...]:
        """The ``canopen.*`` parameters (:data:`SCHEMA`), one node id and sign per tendon by
        default."""
        n = len(model.tendon_names)
        defaults = {**DEFAULTS, "node_ids": list(range(1, n + 1)), "signs": [1] * n}
        return (ParameterSet(PREFIX, SCHEMA, defaults),)

    @classmethod
    def from_parameters(
        cls,
        model: BeamConfigurationModel,
        values: Mapping[str, Mapping[str, Any]],
        clock: Callable[[], float] = time.monotonic,
    ) -> "CanopenDriveBackend":
        """A started backend: built, configured and activated (:meth:`configure`, :meth:`activate`;
        motors off).

        Its I/O is there, not in the constructor: a bus that cannot be opened or a silent node is a
        ValueError here, with whatever was opened closed again.

        With ``simulate_slaves`` the simulated drives are started first
        (:func:`~catheter_control.drive.registry.simulated_cia402_slaves`) and handed in.

        Raises
        ------
        ValueError
            Naming the parameter that does not make a drive (or the node that does not answer).
        """
        v = values[PREFIX]
        names = tuple(model.tendon_names)
        n = len(names)
        if len(v["node_ids"]) != n:
            raise ValueError(
                f"{PREFIX}.node_ids: expected {n} node ids, one per tendon "
                f"({', '.join(names)}), got "
                f"{list(v['node_ids'])}"
            )
        scaling = Cia402Scaling(
            v["spool_radius"],
            int(v["encoder_counts_per_rev"]),
            float(v["gear_ratio"]),
            v["rated_torque"],
            check_signs(v["signs"], n),
        )
        eds = eds_path(v["eds"])
        check_interface(v["interface"])
        simulated = None
        if v[
            "simulate_slaves"
        ]:  # the simulated path: drives started by the registry, the bus handed in
            from .registry import simulated_cia402_slaves

            simulated = simulated_cia402_slaves(
                model, v["node_ids"], scaling, v["interface"], v["channel"], eds
            )
        try:
            backend = cls(
                names,
                v["node_ids"],
                scaling,
                interface=v["interface"],
                channel=v["channel"],
                bitrate=v["bitrate"],
                eds=eds,
                sync_rate=v["sync_rate"],
                sync_source=v["sync_source"],
                state_timeout=v["state_timeout"],
                sdo_timeout=v["sdo_timeout"],
                heartbeat_period=v["heartbeat_period"],
                heartbeat_timeout=v["heartbeat_timeout"],
                pdo_timeout=v["pdo_timeout"],
                home_at_start=v["home_at_start"],
                master_node_id=v["master_node_id"],
                simulated=simulated,
                clock=clock,
            )
        except BaseException:
            if simulated is not None:
                simulated.close()
            raise
        # configure, then activate: ready, as the callers of from_parameters expect
        backend.activate()
        return backend

    def status_values(self) -> dict[str, object]:
        """Bus, SYNC (rate asked for and achieved, from node 1's TPDOs), master heartbeat id, and
        per node: CiA 402 state, NMT state from its heartbeat, last error code (EMCY, or ``0x603F``
        read after a fault), quick stop option code ``0x605A`` read at configure; ``drive_fault``
        (the cause, or none)."""
        if not self._closed:
            self._check_open()  # the old contract: a backend built by hand reports once started
        values: dict[str, object] = {
            "bus": f"{self.interface}:{self.channel}",
            "sync_source": self.sync_source,
            "sync_rate_hz": self.sync_rate,
            "sync_rate_achieved_hz": self.sync_rate_achieved,
            "simulated_slaves": str(self.simulated is not None).lower(),
            "drive_fault": self._fault or "none",
            "master_heartbeat_cob_id": f"0x{0x700 + self.master_node_id:03X}",
        }
        with self._lock:
            for axis, node_id in enumerate(self.node_ids):
                key = f"node_{node_id}"
                values[f"{key}_state"] = state_of(int(self._statusword[axis])).lower()
                values[f"{key}_nmt"] = self._heartbeat_state[axis].lower()
                values[f"{key}_error_code"] = f"0x{int(self._error_codes[axis]):04X}"
                option = self._quick_stop_options[axis]
                values[f"{key}_quick_stop_option"] = "unknown" if option is None else str(option)
        return values

    def true_backbone(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The simulated plant's backbone with ``simulate_slaves`` (hardware: None)."""
        return None if self.simulated is None else self.simulated.plant.true_backbone()

    # ---------------------------------------------------------------- helpers
    def _who(self, axis: int) -> str:
        return describe(self.node_ids[axis], self._names[axis])

    def _check_closed(self) -> None:
        if self._closed:
            raise RuntimeError("the CANopen drive backend is closed")

    def _check_open(self) -> None:
        """RuntimeError once closed; a backend used without configure()/activate() (the contract
        before the
        lifecycle calls: ready once built) activates itself here."""
        self._check_closed()
        if not self._active:
            self.activate()

    def _send_rpdos(self) -> None:
        network = self.network
        if network is None or not hasattr(self, "nodes"):
            return
        with self._tx_lock:
            with self._lock:
                targets, offsets = self._targets.copy(), self._offsets.copy()
            cw = self._controlword
            for axis, node in enumerate(self.nodes):
                # our own RPDO1 mapping: controlword, target position, torque offset
                network.send_message(
                    0x200 + node.id,
                    struct.pack("<Hih", cw, int(targets[axis]), int(offsets[axis])),
                )
            self._rpdo_since_advance = True

    def _send_sync(self) -> None:
        self.network.sync.transmit()
        self._last_sync_sent = self._clock()
