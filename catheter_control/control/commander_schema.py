"""The parameters of ``configuration_command``: inverse methods, schema and defaults.

:class:`CommandMethod` names the inverses of configuration goals (the ``method`` parameter,
:data:`COMMAND_METHODS` its values); :data:`COMMANDER_SCHEMA` declares every live parameter of
:class:`~catheter_control.control.commander.ConfigurationCommander` (its own, the task-space
inverse's and the closed loop's), :data:`COMMANDER_DEFAULTS` their defaults. No rclpy.
"""

from __future__ import annotations

import enum
from typing import Any

from ..model.inverse import InverseMethod
from ..model.schema import ParameterSpec, Schema
from .feedback_schema import FEEDBACK_DEFAULTS, FEEDBACK_SCHEMA
from .task_space import TASK_SPACE_DEFAULTS, TASK_SPACE_SCHEMA


class CommandMethod(str, enum.Enum):
    """Inverse methods of configuration goals (``method``): eq. 9's closed forms and the
    tension-constrained QP.

    Members compare equal to their strings, so the ROS ``method`` parameter's values work as they
    are.
    """

    WEIGHTED_PINV = InverseMethod.WEIGHTED_PINV.value
    MIN_NORM = InverseMethod.MIN_NORM.value
    GEOMETRIC = InverseMethod.GEOMETRIC.value
    CONSTRAINED = "constrained"  # eq. 9's least squares with every tendon taut

    def __str__(self) -> str:
        return self.value


#: The methods' names (the ``method`` parameter's choices).
COMMAND_METHODS = tuple(m.value for m in CommandMethod)

#: ``configuration_command``'s parameters (all live). ``weights`` defaults to the model's own
#: (:func:`catheter_control.model.default_weights`).
COMMANDER_SCHEMA: Schema = (
    (
        ParameterSpec(
            "method",
            "string",
            "inverse kinematics of configuration goals (weighted_pinv: eq. 9; constrained: "
            "eq. 9's least squares with every tendon taut within the tension and "
            "displacement limits; "
            "geometric: y = D^T L0 q, the paper's uncompensated baseline)",
            read_only=False,
            choices=COMMAND_METHODS,
        ),
        ParameterSpec(
            "weights",
            "double_array",
            "diagonal of W for weighted_pinv (eq. 9) and constrained, 3 per section; "
            "default: curvatures of articulating sections",
            read_only=False,
        ),
        ParameterSpec(
            "curvature_limit",
            "double",
            "largest |kappa| of a goal or reference section",
            "1/m",
            0.0,
            1e4,
            read_only=False,
        ),
        ParameterSpec(
            "axial_strain_limit",
            "double",
            "largest |axial strain| of a goal or reference section",
            "",
            0.0,
            0.99,
            read_only=False,
        ),
        ParameterSpec(
            "max_tendon_speed",
            "double",
            "largest tendon speed of a goal ramp; 0 = step to each goal",
            "m/s",
            0.0,
            10.0,
            read_only=False,
        ),
        ParameterSpec(
            "command_rate",
            "double",
            "rate of ramp steps and of re-publishing the current command",
            "Hz",
            1.0,
            1e4,
            read_only=False,
        ),
        ParameterSpec(
            "min_tension",
            "double",
            "constrained and tip goals: every tendon's tension at least this "
            "(pre-tension; keeps every tendon taut)",
            "N",
            0.0,
            1e3,
            read_only=False,
        ),
        ParameterSpec(
            "tension_limit",
            "double",
            "constrained and tip goals: largest tendon tension (> min_tension; at "
            "most 80 % of tendon_drive's tension_limit, control/limits.py: the drive faults "
            "on a measured "
            "tension above its own)",
            "N",
            0.0,
            1e4,
            read_only=False,
        ),
        ParameterSpec(
            "min_displacement",
            "double",
            "constrained and tip goals: smallest tendon displacement",
            "m",
            -1.0,
            1.0,
            read_only=False,
        ),
        ParameterSpec(
            "max_displacement",
            "double",
            "constrained and tip goals: largest tendon displacement " "(> min_displacement)",
            "m",
            -1.0,
            1.0,
            read_only=False,
        ),
    )
    + tuple(TASK_SPACE_SCHEMA)
    + tuple(FEEDBACK_SCHEMA)
)

#: Defaults of :data:`COMMANDER_SCHEMA` but ``weights``. ``tension_limit`` 16 N: 20 % below the
#: drive's 20 N (:data:`catheter_control.control.limits.TENSION_MARGIN`).
COMMANDER_DEFAULTS: dict[str, Any] = {
    "method": "weighted_pinv",
    "curvature_limit": 100.0,
    "axial_strain_limit": 0.2,
    "max_tendon_speed": 0.0,
    "command_rate": 100.0,
    "min_tension": 0.2,
    "tension_limit": 16.0,
    "min_displacement": -0.005,
    "max_displacement": 0.02,
    **TASK_SPACE_DEFAULTS,
    **FEEDBACK_DEFAULTS,
}
