"""Command policies on top of the model: goal ramps, task-space (tip) goals, closed-loop tracking.
No rclpy."""

from .commander import (
    COMMAND_METHODS,
    COMMANDER_DEFAULTS,
    COMMANDER_SCHEMA,
    Command,
    CommandMethod,
    ConfigurationCommander,
)
from .feedback import FeedbackMode
from .ramp import DisplacementRamp

__all__ = [
    "COMMAND_METHODS",
    "COMMANDER_DEFAULTS",
    "COMMANDER_SCHEMA",
    "Command",
    "CommandMethod",
    "ConfigurationCommander",
    "DisplacementRamp",
    "FeedbackMode",
]
