"""Issue 16 §1: the commander's bounds keep a margin below the drive's (control/limits.py), checked
at start."""

from __future__ import annotations

import pytest

from catheter_control.control import COMMANDER_DEFAULTS
from catheter_control.control.limits import TENSION_MARGIN, check_drive_margin, drive_margin
from catheter_control.drive import SafetyLimits

DRIVE = vars(SafetyLimits())


def test_the_defaults_keep_the_margin():
    """Both at 20 N, an unreachable tip goal put a tendon on the commander's bound and the drive
    latched a fault."""
    check_drive_margin(COMMANDER_DEFAULTS, DRIVE)
    assert COMMANDER_DEFAULTS["tension_limit"] <= (1 - TENSION_MARGIN) * DRIVE["tension_limit"]


def test_equal_tension_limits_are_refused_naming_both_and_the_margin():
    with pytest.raises(ValueError) as info:
        check_drive_margin(
            {**COMMANDER_DEFAULTS, "tension_limit": 20.0}, {**DRIVE, "tension_limit": 20.0}
        )
    text = str(info.value)
    assert (
        "configuration_command tension_limit 20 N" in text
        and "tendon_drive tension_limit 20 N" in text
    )
    assert "20% below" in text and "at most 16 N" in text


def test_the_safe_values_are_the_drives_less_the_margin():
    result = drive_margin(
        {**COMMANDER_DEFAULTS, "max_displacement": 0.03}, {**DRIVE, "tension_limit": 10.0}
    )
    assert not result.ok and result.usable and len(result.problems) == 2
    assert result.tension_limit == pytest.approx(8.0)
    assert result.max_displacement == DRIVE["displacement_upper_limit"]
    assert result.min_displacement == COMMANDER_DEFAULTS["min_displacement"]
    assert (
        "max_displacement 0.03 m is beyond tendon_drive displacement_upper_limit 0.02 m"
        in result.message
    )


def test_no_safe_bound_means_goals_must_be_refused():
    assert not drive_margin(
        COMMANDER_DEFAULTS, {"tension_limit": 0.2}
    ).usable  # 0.16 N < min_tension 0.2 N
    disjoint = {**DRIVE, "displacement_lower_limit": 0.03, "displacement_upper_limit": 0.04}
    assert not drive_margin(COMMANDER_DEFAULTS, disjoint).usable


def test_a_drive_without_displacement_limits_is_checked_on_its_tension_alone():
    assert drive_margin(COMMANDER_DEFAULTS, {"tension_limit": 20.0}).ok
    with pytest.raises(ValueError, match="tendon_drive tension_limit: expected a finite number"):
        drive_margin(COMMANDER_DEFAULTS, {"tension_limit": float("nan")})
