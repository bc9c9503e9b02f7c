"""Command policies on top of the model: goal ramps and the configuration commander. Plain objects, no rclpy."""

from .commander import COMMANDER_DEFAULTS, COMMANDER_SCHEMA, ConfigurationCommander
from .ramp import DisplacementRamp

__all__ = ["COMMANDER_DEFAULTS", "COMMANDER_SCHEMA", "ConfigurationCommander", "DisplacementRamp"]
