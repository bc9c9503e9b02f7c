"""Identification of the beam configuration model from recorded data.

Pure numpy/scipy (and ``rosbags`` to read a bag); no ROS import. Typical use::

    from catheter_control.identify import read_csv, identify, FitOptions
    from catheter_control.model import load_parameters

    start = load_parameters("catheter.yaml")
    samples = read_csv("tracker.csv", start.tendon_names, units="mm")
    result = identify(start, samples, FitOptions(groups=("zero_offsets", "tip_offset",
    "registration"))) result.parameters, result.registration, result.errors["after"]["test"]
"""

from .data import SettleThresholds, Samples, read_bag, read_csv, split_commands
from .fit import (
    GROUPS,
    PRESETS,
    FitOptions,
    FixedParameter,
    IdentificationResult,
    Registration,
    error_statistics,
    identify,
    parse_groups,
    predict_tips,
)

__all__ = [
    "SettleThresholds",
    "Samples",
    "read_bag",
    "read_csv",
    "split_commands",
    "GROUPS",
    "PRESETS",
    "FitOptions",
    "FixedParameter",
    "IdentificationResult",
    "Registration",
    "error_statistics",
    "identify",
    "parse_groups",
    "predict_tips",
]
