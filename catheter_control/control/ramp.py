"""Set-point ramps: a step in tendon displacements made a straight-line trajectory under a speed
bound."""

from __future__ import annotations

import numpy as np

from ..model.checks import as_vector, positive_number


class DisplacementRamp:
    """From ``start`` to ``target`` [m] along a straight line in displacement space.

    Every tendon arrives at the same time; the fastest moves at ``max_speed``
    [m/s], so the configuration passes through the linear interpolation of the
    two commands (the beam model is linear in ``y``). Time is in integer
    nanoseconds, as a ROS clock gives it: float seconds since the epoch
    resolve only ~0.4 µs.
    """

    def __init__(self, start: object, target: object, start_ns: int, max_speed: float) -> None:
        self.start = as_vector("start", start, np.size(start), unit="m")
        self.target = as_vector("target", target, len(self.start), unit="m")
        self.start_ns = int(start_ns)
        speed = positive_number("max_speed", max_speed, "m/s")
        self.duration = float(np.abs(self.target - self.start).max()) / speed  # [s]

    def at(self, now_ns: int) -> tuple[np.ndarray, bool]:
        """Set-points at ``now_ns`` and whether the ramp has arrived."""
        if self.duration <= 0:
            return self.target.copy(), True
        fraction = min(1.0, max(0.0, (int(now_ns) - self.start_ns) * 1e-9 / self.duration))
        return self.start + fraction * (self.target - self.start), fraction >= 1.0
