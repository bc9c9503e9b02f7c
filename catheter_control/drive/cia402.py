"""The CiA 402 device profile as a master needs it: objects, state machine words, modes, units.

Shared by the CANopen drive backend (:mod:`catheter_control.drive.canopen`) and the simulated
drives it is tested on (:mod:`catheter_control.sim.cia402`, which import it from here: the protocol
is the hardware's, the simulation follows it). Pure Python on the ``canopen`` library's profile
tables; no bus I/O.

* Objects: controlword ``0x6040``, statusword ``0x6041``, modes of operation ``0x6060`` (display
  ``0x6061``), quick stop option code ``0x605A``, position actual ``0x6064``, target position
  ``0x607A``, torque actual ``0x6077``, torque offset ``0x60B2``, rated torque ``0x6076``, error
  code ``0x603F``; the PDO mapping the backend writes (:data:`RPDO1_OBJECTS`,
  :data:`TPDO1_OBJECTS`).
* State machine: :func:`state_of` names the state a statusword encodes, :data:`STATUSWORDS` is a
  statusword of each state, the ``CW_*`` controlwords are the device control commands.
* Units (:class:`Cia402Scaling`): tendon displacement
  ``y = sign * 2 pi r * counts / (counts_per_rev * gear_ratio)``; spool torque
  ``= sign * gear_ratio * rated_torque * per_mille / 1000``, tension ``= spool torque / r``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from canopen.profiles.p402 import State402

from ..model.checks import as_vector, positive_number
from ..model.loading import config_path

#: Cyclic synchronous position, the operation mode (``0x6060``) the backend runs in.
MODE_CSP = 8
#: Statusword bits (CiA 402).
SW_FAULT = 0x0008
SW_VOLTAGE_ENABLED = 0x0010
SW_QUICK_STOP = 0x0020  # 1 = quick stop NOT active
SW_REMOTE = 0x0200
SW_FOLLOWING = 0x1000  # CSP: the drive follows the target
#: Statusword of each state (bits 0-6 as :data:`State402.SW_MASK`, plus voltage/quick-stop/remote).
STATUSWORDS = {
    "NOT READY TO SWITCH ON": 0x0000,
    "SWITCH ON DISABLED": 0x0040 | SW_REMOTE,
    "READY TO SWITCH ON": 0x0021 | SW_QUICK_STOP | SW_VOLTAGE_ENABLED | SW_REMOTE,
    "SWITCHED ON": 0x0023 | SW_QUICK_STOP | SW_VOLTAGE_ENABLED | SW_REMOTE,
    "OPERATION ENABLED": 0x0027 | SW_QUICK_STOP | SW_VOLTAGE_ENABLED | SW_REMOTE | SW_FOLLOWING,
    "QUICK STOP ACTIVE": 0x0007 | SW_VOLTAGE_ENABLED | SW_REMOTE,
    "FAULT": 0x0008 | SW_REMOTE,
}
#: Controlwords (CiA 402 device control commands).
CW_QUICK_STOP = State402.CW_QUICK_STOP
CW_SHUTDOWN = State402.CW_SHUTDOWN
CW_SWITCH_ON = State402.CW_SWITCH_ON
CW_ENABLE_OPERATION = State402.CW_OPERATION_ENABLED
CW_FAULT_RESET = 0x0080
CW_DISABLE_VOLTAGE = 0x0000
#: Quick stop option codes (``0x605A``) after which the drive stays in QUICK STOP ACTIVE (torque
#: on), CiA 402.
QUICK_STOP_HOLDING = range(5, 9)
#: CiA 402's defined quick stop option codes (<0 is manufacturer-specific).
QUICK_STOP_OPTIONS = range(0, 9)
#: States in which a drive's power stage produces torque.
POWERED_STATES = ("OPERATION ENABLED", "QUICK STOP ACTIVE")
#: PDO mapping the backend writes: RPDO1 = controlword, target position, torque offset, applied on
#: reception (transmission type 255); TPDO1 = statusword, position actual, torque actual, sent on
#: every SYNC (type 1).
RPDO1_OBJECTS, RPDO1_TRANSMISSION = (0x6040, 0x607A, 0x60B2), 255
TPDO1_OBJECTS, TPDO1_TRANSMISSION = (0x6041, 0x6064, 0x6077), 1
#: Device type ``0x1000`` low word of a CiA 402 drive.
DEVICE_PROFILE = 402


def state_of(statusword: int) -> str:
    """The CiA 402 state name a statusword encodes (:data:`State402.SW_MASK`), or ``"UNKNOWN"``."""
    for name, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return name
    return "UNKNOWN"


def default_eds_path() -> Path:
    """The shipped CiA 402 object dictionary ``config/cia402.eds``, installed or in the source
    tree."""
    return config_path("cia402.eds")


@dataclass(frozen=True)
class Cia402Scaling:
    """Drive units <-> SI at the spool, one axis per tendon (the backend and the simulated slaves
    share it).

    Parameters
    ----------
    spool_radius : float
        Spool radius ``r`` [m].
    encoder_counts_per_rev : int
        Position counts (``0x6064``/``0x607A``) per **motor** revolution [counts/rev].
    gear_ratio : float
        Motor revolutions per spool revolution (>= 1 for a reduction; 1: direct drive).
    rated_torque : float
        Motor rated torque [N m], the unit of ``0x6077``/``0x60B2`` (per mille of it); ``0x6076``
        holds it in mN m.
    signs : sequence of +1/-1
        Per tendon: +1 when positive counts / torque pull the tendon, -1 when the drive is mounted
        the other way.
    """

    spool_radius: float
    encoder_counts_per_rev: int
    gear_ratio: float
    rated_torque: float
    signs: tuple[int, ...]

    def __post_init__(self) -> None:
        positive_number("spool_radius", self.spool_radius, "m")
        if (
            isinstance(self.encoder_counts_per_rev, bool)
            or not isinstance(self.encoder_counts_per_rev, int)
            or self.encoder_counts_per_rev < 1
        ):
            raise ValueError(
                f"encoder_counts_per_rev: expected an integer >= 1 [counts/rev], got "
                f"{self.encoder_counts_per_rev!r}"
            )
        positive_number("gear_ratio", self.gear_ratio, "")
        positive_number("rated_torque", self.rated_torque, "N m")
        if not self.signs or any(s not in (1, -1) for s in self.signs):
            raise ValueError(f"signs: expected +1 or -1 per tendon, got {list(self.signs)!r}")

    @property
    def n(self) -> int:
        """Number of axes."""
        return len(self.signs)

    @property
    def _sign(self) -> np.ndarray:
        return np.asarray(self.signs, dtype=float)

    @property
    def metres_per_count(self) -> float:
        """Tendon displacement of one position count [m]: ``2 pi r / (counts_per_rev *
        gear_ratio)``."""
        return 2.0 * math.pi * self.spool_radius / (self.encoder_counts_per_rev * self.gear_ratio)

    @property
    def spool_counts_per_rev(self) -> float:
        """Position counts per spool revolution: ``counts_per_rev * gear_ratio``."""
        return self.encoder_counts_per_rev * self.gear_ratio

    @property
    def newtons_per_mille(self) -> float:
        """Tension of one per mille of rated torque [N]: ``rated_torque * gear_ratio / 1000 /
        r``."""
        return self.rated_torque * self.gear_ratio / 1000.0 / self.spool_radius

    def displacements(self, counts: object) -> np.ndarray:
        """Tendon displacements [m] (positive = pulled) of position counts, per tendon."""
        return self._sign * np.asarray(counts, dtype=float) * self.metres_per_count

    def counts(self, displacements_m: object) -> np.ndarray:
        """Position counts (int64) of tendon displacements [m], rounded to the nearest count.

        Raises
        ------
        ValueError
            If a count is beyond the INTEGER32 range of ``0x607A``.
        """
        counts = np.rint(
            self._sign * np.asarray(displacements_m, dtype=float) / self.metres_per_count
        )
        if (np.abs(counts) > 2**31 - 1).any():
            raise ValueError(
                f"positions_m: {np.asarray(displacements_m).tolist()} m is beyond the "
                "drives' INTEGER32 "
                f"position range (+-{(2**31 - 1) * self.metres_per_count:.3g} m)"
            )
        return counts.astype(np.int64)

    def spool_torques(self, per_mille: object) -> np.ndarray:
        """Spool-shaft torques [N m] (positive = pulling) of torque values in per mille of rated
        torque."""
        return (
            self._sign
            * np.asarray(per_mille, dtype=float)
            * (self.rated_torque * self.gear_ratio / 1000.0)
        )

    def tensions(self, per_mille: object) -> np.ndarray:
        """Tendon tensions [N] (positive = pulling) of the drive's torque in per mille: torque at
        the spool / r."""
        return self.spool_torques(per_mille) / self.spool_radius

    def per_mille(self, spool_torques_nm: object) -> np.ndarray:
        """Torque values in per mille of rated torque (int, clipped to INTEGER16) of spool torques
        [N m]."""
        value = np.rint(
            self._sign
            * np.asarray(spool_torques_nm, dtype=float)
            / (self.rated_torque * self.gear_ratio / 1000.0)
        )
        return np.clip(value, -32768, 32767).astype(np.int64)


def check_signs(signs: object, n: int) -> tuple[int, ...]:
    """``signs`` as a tuple of ``n`` values +1/-1 (ValueError naming ``signs`` otherwise)."""
    vector = as_vector("signs", signs, n, unit="")
    if any(v not in (1.0, -1.0) for v in vector):
        raise ValueError(f"signs: expected +1 or -1 per tendon, got {vector.tolist()}")
    return tuple(int(v) for v in vector)
