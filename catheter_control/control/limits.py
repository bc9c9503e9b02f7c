"""The commander's bounds against the drive's: a margin between them. No rclpy.

``configuration_command`` bounds the *model's* tension of every command it
sends (``tension_limit``, the tension-constrained and task-space inverses);
``tendon_drive`` faults (latched, until ``~/reset_fault``) on a *measured*
tension above its own ``tension_limit``. The measured tension is the model's
plus sensor noise, the spool servos' transients (up to 1.4 N over the settled
value on the default sim drive when a loaded tendon steps, 7 % of 20 N) and
whatever the model gets wrong about the catheter (gravity, identification).
With both at 20 N an ordinary unreachable tip goal put a tendon on the
commander's bound, the drive read 20.01 N and latched ``tension_limit``. So
the commander's bound must stay :data:`TENSION_MARGIN` of the drive's limit
below it: 16 N against the defaults' 20 N. The commander's displacement range
must lie inside the drive's (the drive clips beyond it: a clipped command is
not the one the commander solved for).

:func:`drive_margin` says what is wrong and the safe values;
:func:`check_drive_margin` raises (for a launcher, before anything starts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

#: The commander's ``tension_limit`` must be at most ``(1 - TENSION_MARGIN)`` times the drive's (a
#: fraction).
TENSION_MARGIN = 0.2


@dataclass(frozen=True)
class DriveMargin:
    """The commander's bounds checked against the drive's.

    Attributes
    ----------
    tension_limit : float
        The commander's tension limit to use [N]: its own, or the drive's less the margin if that
        is lower.
    min_displacement, max_displacement : float
        The commander's displacement range to use [m]: its own, within the drive's.
    problems : tuple of str
        What violates the margin (each naming both values and the margin); empty if nothing.
    usable : bool
        False if no safe bound exists (the drive's limit less the margin is not above
        ``min_tension``, or the two displacement ranges do not overlap): goals must be refused.
    """

    tension_limit: float
    min_displacement: float
    max_displacement: float
    problems: tuple[str, ...] = ()
    usable: bool = True

    @property
    def ok(self) -> bool:
        """True if the commander's own bounds keep the margin."""
        return not self.problems

    @property
    def message(self) -> str:
        """The problems in one line ("" if none)."""
        return "; ".join(self.problems)


def drive_margin(
    commander: Mapping[str, float],
    drive: Mapping[str, float | None],
    margin: float = TENSION_MARGIN,
) -> DriveMargin:
    """Check ``configuration_command``'s bounds against ``tendon_drive``'s.

    Parameters
    ----------
    commander : mapping
        ``configuration_command``'s parameters ``tension_limit``, ``min_tension`` [N],
        ``min_displacement``, ``max_displacement`` [m].
    drive : mapping
        ``tendon_drive``'s parameters ``tension_limit`` [N] and, if the drive has them,
        ``displacement_lower_limit``, ``displacement_upper_limit`` [m] (missing or None: not
        checked).
    margin : float
        The fraction of the drive's tension limit the commander's stays below (in [0, 1)).

    Returns
    -------
    DriveMargin
        The problems and the safe values.

    Raises
    ------
    ValueError
        If a value is missing or not a finite number (naming it).
    """
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"margin: expected a fraction in [0, 1), got {margin!r}")
    own = {
        k: _value("configuration_command", k, commander.get(k))
        for k in ("tension_limit", "min_tension", "min_displacement", "max_displacement")
    }
    limit = _value("tendon_drive", "tension_limit", drive.get("tension_limit"))
    problems = []
    allowed = (1.0 - margin) * limit
    tension = own["tension_limit"]
    if tension > allowed:
        problems.append(
            f"configuration_command tension_limit {tension:g} N must stay {margin:.0%} below "
            f"tendon_drive tension_limit {limit:g} N (at most {allowed:g} N): the drive "
            "faults on a "
            f"measured tension above its limit, and the measured tension exceeds the "
            f"model's by noise, "
            f"servo transients and model error"
        )
        tension = allowed
    low, high = own["min_displacement"], own["max_displacement"]
    for key, value, outside in (
        ("displacement_lower_limit", low, lambda d: low < d),
        ("displacement_upper_limit", high, lambda d: high > d),
    ):
        bound = drive.get(key)
        if bound is None:
            continue
        bound = _value("tendon_drive", key, bound)
        if outside(bound):
            own_key = "min_displacement" if key.endswith("lower_limit") else "max_displacement"
            problems.append(
                f"configuration_command {own_key} {value:g} m is beyond tendon_drive {key} "
                f"{bound:g} m "
                f"(the drive clips commands there: the commander's range must lie within "
                f"the drive's)"
            )
            if own_key == "min_displacement":
                low = bound
            else:
                high = bound
    usable = tension > own["min_tension"] and high > low
    return DriveMargin(tension, low, high, tuple(problems), usable)


def check_drive_margin(
    commander: Mapping[str, float],
    drive: Mapping[str, float | None],
    margin: float = TENSION_MARGIN,
) -> None:
    """:func:`drive_margin`, raising ValueError with its problems if the commander's bounds violate
    the margin."""
    result = drive_margin(commander, drive, margin)
    if result.problems:
        raise ValueError(result.message)


def _value(node: str, name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{node} {name}: expected a finite number, got {value!r}")
    return float(value)
