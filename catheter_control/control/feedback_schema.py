"""The closed-loop parameters of ``configuration_command``: feedback modes, schema, defaults.

:class:`FeedbackMode` names the modes of :mod:`.feedback`'s controllers (the ``feedback``
parameter, :data:`FEEDBACK_MODES` its values); :data:`FEEDBACK_SCHEMA` declares every live
``feedback*`` parameter with its unit and range, :data:`FEEDBACK_DEFAULTS` their defaults.
No rclpy.
"""

from __future__ import annotations

import enum

from ..model.schema import ParameterSpec, Schema
from .outlier_gate import MIN_GATE_SAMPLES

#: The ``feedback`` parameter's values: those of :class:`FeedbackMode` (checked below).
FEEDBACK_MODES = ("none", "configuration", "tip")


class FeedbackMode(str, enum.Enum):
    """The closed-loop modes (the ``feedback`` parameter); members compare equal to their
    strings."""

    NONE = "none"  # open loop
    CONFIGURATION = "configuration"  # on configuration_measured
    TIP = "tip"  # on tip_measured, through the tip Jacobian

    def __str__(self) -> str:
        return self.value


# one vocabulary: the tuple is the enum's
if FEEDBACK_MODES != tuple(m.value for m in FeedbackMode):
    raise ImportError("FEEDBACK_MODES: expected the values of FeedbackMode")

#: ``configuration_command``'s closed-loop parameters (all live).
FEEDBACK_SCHEMA: Schema = (
    ParameterSpec(
        "feedback",
        "string",
        "closed-loop tracking from measurements: none (open loop), configuration "
        "(configuration_measured), tip (tip_measured, through the tip Jacobian)",
        read_only=False,
        choices=FEEDBACK_MODES,
    ),
    ParameterSpec(
        "feedback_gain",
        "double",
        "integral gain of the correction (error decays as exp(-gain t))",
        "1/s",
        0.0,
        50.0,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_max_correction",
        "double",
        "largest |correction| of a curvature component",
        "1/m",
        0.0,
        1e3,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_max_strain_correction",
        "double",
        "largest |correction| of an axial strain component",
        "",
        0.0,
        0.5,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_max_rate",
        "double",
        "largest |d correction / dt| of a curvature component (strains: "
        "scaled by max_strain_correction / max_correction)",
        "1/(m s)",
        0.0,
        1e4,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_timeout",
        "double",
        "measurements older than this (stamp vs now) are not used; the "
        "correction is held and the node WARNs",
        "s",
        1e-3,
        60.0,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_max_step",
        "double",
        "largest time step integrated between two accepted measurements",
        "s",
        1e-4,
        10.0,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_outlier_distance",
        "double",
        "tip error distance from the median of the recent errors "
        "beyond which a tip measurement is rejected as an outlier (widened to the recent noise)",
        "m",
        1e-6,
        1.0,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_outlier_curvature",
        "double",
        "curvature error distance (per section) from the median of "
        "the recent errors beyond which a configuration measurement is rejected as an outlier "
        "(widened to "
        "the recent noise)",
        "1/m",
        1e-6,
        1e4,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_outlier_count",
        "integer",
        "consecutive, mutually consistent jumps accepted as real "
        "(a disturbance, not an outlier)",
        "",
        1,
        1000,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_outlier_window",
        "integer",
        "recent measurements (rejected ones included) whose median "
        "and MAD the outlier gate compares a measurement with",
        "",
        MIN_GATE_SAMPLES,
        1000,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_tangent_weight",
        "double",
        "weight of the tip tangent error against the tip position "
        "error in tip feedback (0 = position only; 0.01 m: 1 rad counts as 10 mm)",
        "m",
        0.0,
        10.0,
        read_only=False,
    ),
    ParameterSpec(
        "feedback_damping",
        "double",
        "damping of the least-squares step of tip feedback, relative to the "
        "largest singular value of J_p A",
        "",
        1e-6,
        10.0,
        read_only=False,
    ),
)

#: Defaults of :data:`FEEDBACK_SCHEMA` (see :mod:`.feedback`'s module docstring for the gain).
FEEDBACK_DEFAULTS: dict = {
    "feedback": "none",
    "feedback_gain": 3.0,
    "feedback_max_correction": 10.0,
    "feedback_max_strain_correction": 0.01,
    "feedback_max_rate": 30.0,
    "feedback_timeout": 0.5,
    "feedback_max_step": 0.1,
    "feedback_outlier_distance": 2e-3,
    "feedback_outlier_curvature": 5.0,
    "feedback_outlier_count": 3,
    "feedback_outlier_window": 15,
    "feedback_tangent_weight": 0.0,
    "feedback_damping": 0.01,
}
