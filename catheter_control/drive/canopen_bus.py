"""The CANopen bus of the CiA 402 drive backend: its parameters, opening it, probing the nodes,
their SDO set-up, and the master's clocks of running time.

Used by :class:`~catheter_control.drive.canopen.CanopenDriveBackend` (its ``configure()``) and by
``backend: auto``'s start-up probe (:mod:`catheter_control.drive.auto`). No simulation here: the
bus is python-can's, whatever drives are on it.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any, Callable, Sequence

import can
import canopen
import numpy as np
from canopen.sdo import SdoAbortedError

from ..model.schema import ParameterSpec, Schema

from .cia402 import (
    DEVICE_PROFILE,
    MODE_CSP,
    RPDO1_OBJECTS,
    RPDO1_TRANSMISSION,
    TPDO1_OBJECTS,
    TPDO1_TRANSMISSION,
    default_eds_path,
)

#: Prefix of the CANopen backend's parameters (``canopen.channel`` ...).
PREFIX = "canopen"
#: Interfaces that would put the bus (and motion commands) on a network: refused.
REFUSED_INTERFACES = ("udp_multicast",)
#: How the SYNC is produced.
SYNC_SOURCES = ("periodic", "advance")
TENSION_SOURCES = ("actual_torque",)

#: The CANopen backend's parameters (``canopen.*``): the bus, the drives' set-up and units, the
#: master's timing.
SCHEMA: Schema = (
    ParameterSpec(
        "interface",
        "string",
        "python-can interface: socketcan on Linux hardware, virtual for the "
        "simulated slaves (udp_multicast is refused: it leaves the machine)",
    ),
    ParameterSpec(
        "channel",
        "string",
        "CAN channel (socketcan: the interface name, e.g. can0; virtual: any name, "
        "one per drive in a process)",
    ),
    ParameterSpec(
        "bitrate",
        "integer",
        "CAN bitrate (socketcan takes it from `ip link`; checked by other " "interfaces)",
        "bit/s",
        10_000,
        8_000_000,
    ),
    ParameterSpec(
        "node_ids",
        "integer_array",
        "CANopen node id of each tendon's drive, in the catheter's tendon " "order",
        "",
        1,
        127,
    ),
    ParameterSpec(
        "eds",
        "string",
        "EDS/DCF object dictionary of the drives (empty: the shipped config/cia402.eds)",
    ),
    ParameterSpec("spool_radius", "double", "spool radius", "m", 1e-5, 1.0),
    ParameterSpec(
        "encoder_counts_per_rev",
        "integer",
        "position counts (0x6064) per motor revolution",
        "counts/rev",
        1,
        1 << 30,
    ),
    ParameterSpec("gear_ratio", "double", "motor revolutions per spool revolution", "", 1e-3, 1e4),
    ParameterSpec(
        "rated_torque",
        "double",
        "motor rated torque (the unit of 0x6077/0x60B2 is 1/1000 of it; "
        "checked against 0x6076)",
        "N m",
        1e-6,
        1e3,
    ),
    ParameterSpec(
        "signs",
        "integer_array",
        "per tendon: +1 if positive counts pull the tendon, -1 if the drive is "
        "mounted the other way",
        "",
        -1,
        1,
    ),
    ParameterSpec(
        "tension_source",
        "string",
        "tension reading: the drive's torque actual value 0x6077 at the " "spool / spool radius",
        choices=TENSION_SOURCES,
    ),
    ParameterSpec("sync_rate", "double", "SYNC rate: the CSP cycle", "Hz", 1.0, 10_000.0),
    ParameterSpec(
        "sync_source",
        "string",
        "SYNC producer: periodic (python-can's periodic sender) or advance "
        "(one per drive tick)",
        choices=SYNC_SOURCES,
    ),
    ParameterSpec("state_timeout", "double", "longest CiA 402 state transition", "s", 1e-3, 30.0),
    ParameterSpec(
        "sdo_timeout",
        "double",
        "SDO response timeout (also of the start-up probe)",
        "s",
        1e-3,
        10.0,
    ),
    ParameterSpec(
        "heartbeat_period", "double", "producer heartbeat time written to 0x1017", "s", 1e-3, 60.0
    ),
    ParameterSpec(
        "heartbeat_timeout",
        "double",
        "no heartbeat of a node for this long -> fault (> heartbeat_period)",
        "s",
        1e-3,
        60.0,
    ),
    ParameterSpec(
        "pdo_timeout", "double", "no TPDO of a node for this long -> fault", "s", 1e-3, 60.0
    ),
    ParameterSpec(
        "home_at_start",
        "bool",
        "the positions at start are zero (tendons just taut, catheter straight); "
        "false: the drives' position actual value is already homed",
    ),
    ParameterSpec(
        "master_node_id",
        "integer",
        "node id of the master's own heartbeat (COB-ID 0x700 + id, state "
        "operational, every heartbeat_period from the drive tick) for the drives' "
        "heartbeat consumers "
        "0x1016; not one of node_ids",
        "",
        1,
        127,
    ),
    ParameterSpec(
        "simulate_slaves",
        "bool",
        "start simulated CiA 402 drives on the same virtual channel in this "
        "process (CI; needs interface virtual)",
    ),
)
DEFAULTS: dict[str, Any] = {
    "interface": "socketcan",
    "channel": "can0",
    "bitrate": 1_000_000,
    "node_ids": [1, 2, 3, 4],
    "eds": "",
    "spool_radius": 5e-3,
    "encoder_counts_per_rev": 4096,
    "gear_ratio": 4.0,
    "rated_torque": 0.125,
    "signs": [1, 1, 1, 1],
    "tension_source": "actual_torque",
    "sync_rate": 250.0,
    "sync_source": "periodic",
    "state_timeout": 0.5,
    "sdo_timeout": 0.3,
    "heartbeat_period": 0.05,
    "heartbeat_timeout": 0.25,
    "pdo_timeout": 0.1,
    "home_at_start": True,
    "master_node_id": 127,
    "simulate_slaves": False,
}


def eds_path(value: str) -> Path:
    """The EDS/DCF file of ``eds`` ("" = the shipped default); ValueError naming ``canopen.eds`` if
    absent."""
    path = default_eds_path() if value == "" else Path(value)
    if not path.is_file():
        raise ValueError(f"{PREFIX}.eds: expected an EDS/DCF file, {str(path)!r} does not exist")
    return path


def check_interface(interface: str) -> str:
    """``interface`` if python-can knows it and it stays on this machine; ValueError naming
    ``canopen.interface``."""
    if interface in REFUSED_INTERFACES:
        raise ValueError(
            f"{PREFIX}.interface: {interface!r} is refused (it puts the bus on a "
            "network); expected "
            "socketcan (hardware) or virtual (simulation)"
        )
    if interface not in can.VALID_INTERFACES:
        raise ValueError(
            f"{PREFIX}.interface: expected one of python-can's interfaces "
            f"({', '.join(sorted(can.VALID_INTERFACES - set(REFUSED_INTERFACES)))}), got "
            f"{interface!r}"
        )
    return interface


def connect(interface: str, channel: str, bitrate: int) -> canopen.Network:
    """A connected ``canopen.Network``; ValueError naming the bus when it cannot be opened."""
    network = canopen.Network()
    kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
    if interface == "virtual":
        kwargs["receive_own_messages"] = False
    elif (
        interface != "socketcan"
    ):  # socketcan's bitrate is the kernel's (`ip link set can0 type can bitrate ...`)
        kwargs["bitrate"] = bitrate
    try:
        network.connect(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ValueError(
            f"{PREFIX}.interface, {PREFIX}.channel: cannot open CAN bus {interface}:{channel}: "
            f"{exc}"
        ) from None
    return network


def probe(
    network: canopen.Network, node_ids: Sequence[int], eds: Path, timeout: float
) -> dict[int, int | None]:
    """Device type ``0x1000`` of every node by SDO, in parallel; None for a node that did not
    answer in ``timeout`` [s].

    Adds the nodes to ``network`` (``RemoteNode`` of ``eds``) if they are not there yet, in the
    calling thread, so an unreadable ``eds`` is an error of its own and never taken for silent
    drives. A node that answers with an SDO abort has answered (device type :data:`PROBE_ABORTED`).

    Raises
    ------
    ValueError
        Naming ``canopen.eds`` and the file when it cannot be read as an object dictionary.
    """
    nodes = {}
    for node_id in node_ids:
        if node_id in network.nodes:
            nodes[node_id] = network.nodes[node_id]
            continue
        try:
            nodes[node_id] = network.add_node(node_id, str(eds))
        except Exception as exc:  # noqa: BLE001
            # configparser, canopen's format errors, OSError ...
            raise ValueError(
                f"{PREFIX}.eds: {str(eds)!r} cannot be read as an EDS/DCF object dictionary: "
                f"{exc}"
            ) from None
    answers: dict[int, int | None] = {}

    def ask(node_id: int) -> None:
        node = nodes[node_id]
        node.sdo.RESPONSE_TIMEOUT = timeout
        node.sdo.MAX_RETRIES = 0
        try:
            answers[node_id] = int.from_bytes(node.sdo.upload(0x1000, 0), "little")
        except SdoAbortedError:  # it is there and talks CANopen (its 0x1000 is another matter)
            answers[node_id] = PROBE_ABORTED
        except Exception:  # noqa: BLE001 - timeout or bus error: this node did not answer
            answers[node_id] = None

    threads = [threading.Thread(target=ask, args=(i,), daemon=True) for i in node_ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout + 1.0)
    return {i: answers.get(i) for i in node_ids}


#: The device type :func:`probe` gives a node that answered its SDO read of 0x1000 with an abort.
PROBE_ABORTED = 0


def describe(node_id: int, name: str) -> str:
    return f"node {node_id} ({name})"


class RunningTime:
    """Time [s] on ``clock`` that passed while the caller ran: each step between two readings
    counts at most ``cap``.

    The master's deadlines (start-up, state transitions) are judged on it: a process descheduled by
    a busy host sees one long step in which none of its threads ran and no answer could be read;
    counting it in full would take the host's stall for the drives'. With ``cap`` half the deadline
    a deadline passes only over at least two runs of the caller, each of which gave the receive
    thread its turn.
    """

    def __init__(self, clock: Callable[[], float], cap: float) -> None:
        self._clock, self.cap = clock, float(cap)
        self._last = clock()
        self.elapsed = 0.0

    def read(self) -> float:
        """The running time [s] since construction, after this reading's step."""
        now = self._clock()
        self.elapsed += min(max(now - self._last, 0.0), self.cap)
        self._last = now
        return self.elapsed


class StreamSilence:
    """How long [s] each of ``n`` frame streams has been silent, counting only time in which the
    master ran.

    :meth:`update` is called at each check with the time of every stream's newest frame (the
    receive thread's reading of ``clock``) and the check's reference time. A stream with a new
    frame since the previous check is silent for its age; one without grows by the time since the
    previous check. Every step counts at most ``cap`` = ``timeout / 2``: after a stall of the whole
    process (its tick, SYNC and receive threads descheduled together, the drives' frames queued
    unread) the first check sees every stream as old as the stall, which is the host's silence, not
    the drives'. A stream is so judged silent only over at least two checks, and by then the
    receive thread has had its turn; a silent drive is still caught after ``timeout`` of regular
    checks.
    """

    def __init__(self, n: int, timeout: float) -> None:
        self.timeout, self.cap = float(timeout), 0.5 * float(timeout)
        self.silent = np.zeros(n)
        self._seen = np.full(
            n, math.nan
        )  # newest frame time at the previous check (NaN: none seen)
        self._reference: float | None = None

    def update(self, newest: np.ndarray, reference: float) -> np.ndarray:
        """The silent time [s] of each stream at ``reference`` [s], given its ``newest`` frame
        times [s]."""
        step = (
            self.cap
            if self._reference is None
            else min(max(reference - self._reference, 0.0), self.cap)
        )
        self._reference = reference
        fresh = (
            newest != self._seen
        )  # NaN != anything: the first check takes every stream as fresh
        age = np.clip(reference - newest, 0.0, self.cap)
        self.silent = np.where(fresh, age, self.silent + step)
        self._seen = newest.copy()
        return self.silent


def map_pdo(pdo, objects: Sequence[int], cob_id: int, transmission: int) -> None:
    """Map ``objects`` (indices, sub-index 0) into ``pdo`` with its COB-ID and transmission type,
    and write it."""
    pdo.clear()
    for index in objects:
        pdo.add_variable(index)
    pdo.cob_id, pdo.trans_type, pdo.enabled = cob_id, transmission, True
    pdo.save()


def configure_node(
    node, who: str, heartbeat_period: float, sync_rate: float, rated_torque: float
) -> int | None:
    """PRE-OPERATIONAL set-up of one drive by SDO; its quick stop option code ``0x605A`` (None if
    absent).

    Producer heartbeat ``0x1017`` = ``heartbeat_period`` [s], communication cycle ``0x1006`` =
    1/``sync_rate`` [Hz], cyclic synchronous position in ``0x6060`` (checked on ``0x6061``), the
    rated torque ``0x6076`` checked against ``rated_torque`` [N m], RPDO1/TPDO1 mapped as
    :mod:`~catheter_control.drive.cia402` says and every other PDO switched off.

    Raises
    ------
    ValueError
        Naming ``who`` (or ``canopen.rated_torque``) and what failed.
    """
    try:
        node.nmt.state = "PRE-OPERATIONAL"
        node.sdo[0x1017].raw = max(1, round(heartbeat_period * 1000))
        if 0x1006 in node.object_dictionary:
            node.sdo[0x1006].raw = round(1e6 / sync_rate)
        node.sdo[0x6060].raw = MODE_CSP
        mode = node.sdo[0x6061].raw
        if mode != MODE_CSP:
            raise ValueError(
                f"{who}: modes of operation display 0x6061 is {mode} after writing 8 (cyclic "
                "synchronous position) to 0x6060"
            )
        option = None
        if (
            0x605A in node.object_dictionary
        ):  # reported only: disable() ends in switch on disabled whatever it is
            option = int(node.sdo[0x605A].raw)
        if 0x6076 in node.object_dictionary:
            rated = node.sdo[0x6076].raw * 1e-3  # mN m
            if not math.isclose(rated, rated_torque, rel_tol=1e-3):
                raise ValueError(
                    f"{PREFIX}.rated_torque: {rated_torque:g} N m, but {who} has "
                    f"0x6076 = {rated:g} N m"
                )
        map_pdo(node.rpdo.map[1], RPDO1_OBJECTS, 0x200 + node.id, RPDO1_TRANSMISSION)
        map_pdo(node.tpdo.map[1], TPDO1_OBJECTS, 0x180 + node.id, TPDO1_TRANSMISSION)
        for maps in (node.rpdo.map, node.tpdo.map):
            for number, other in maps.maps.items():
                if number != 1:
                    other.clear()
                    other.cob_id = other.predefined_cob_id or other.cob_id
                    other.enabled = False
                    if other.cob_id:
                        other.save()
    except ValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - SDO abort/timeout, named with the node
        raise ValueError(f"{PREFIX}.node_ids: {who}: configuration by SDO failed: {exc}") from None
    return option


def check_answers(answers: dict[int, int | None], timeout: float, bus: str) -> None:
    """ValueError naming ``canopen.node_ids`` unless every node of a :func:`probe` answered as a
    CiA 402 drive."""
    silent = [i for i, a in answers.items() if a is None]
    if silent:
        raise ValueError(
            f"{PREFIX}.node_ids: node(s) {', '.join(map(str, silent))} did not answer an SDO read "
            f"of 0x1000 within {timeout:g} s on {bus}"
        )
    wrong = [
        f"{i}: 0x{a:08X}" if a != PROBE_ABORTED else f"{i}: SDO abort"
        for i, a in answers.items()
        if a is not None and a & 0xFFFF != DEVICE_PROFILE
    ]
    if wrong:
        raise ValueError(
            f"{PREFIX}.node_ids: not CiA 402 drives (device type 0x1000 low word != 402): "
            f"{', '.join(wrong)}"
        )
