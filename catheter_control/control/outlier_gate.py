"""The outlier gate of the closed-loop controllers (:mod:`.feedback`'s module docstring).

A measurement whose error lies far from the median of the recent errors is rejected, the gate
widened to the recent noise (median and MAD per component), so that noise is integrated and the
gate cannot bias the loop. Plain numpy (and scipy's normal quantile); no rclpy.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.special import ndtri

#: The outlier gate widens to this many robust standard deviations (``1.4826 MAD``, per component,
#: combined by the gate's own distance) of the recent errors: a Gaussian sample lies beyond it with
#: a chance below 1e-4 even with the MAD of 15 samples underestimating sigma by a third, so noise
#: is integrated, never rejected as an outlier.
NOISE_WIDTH = 5.0
#: A Gaussian's standard deviation per median absolute deviation, ``1 / Phi^-1(3/4)`` (1.4826).
MAD_TO_SIGMA = float(1.0 / ndtri(0.75))
#: Fewest errors (the one tested included) whose median can tell an outlier from its neighbours:
#: with two, either may be the outlier, so both are accepted.
MIN_GATE_SAMPLES = 3
#: The reason of a rejected outlier (``FeedbackUpdate.reason`` starts with it).
OUTLIER = "outlier"


@dataclass
class OutlierGate:
    """Rejects errors far from the median of the recent ones; accepts ``count`` consistent jumps.

    ``threshold`` is the gate's radius in ``distance`` (the tip's Euclidean norm, or a section's
    curvature), widened to :data:`NOISE_WIDTH` robust standard deviations of the window. The window
    holds the last ``window`` errors checked, rejected ones included: comparing with the accepted
    ones only would let the gate follow its own choices (the bias this gate exists to avoid).
    """

    threshold: float
    count: int
    distance: Callable[[np.ndarray, np.ndarray], float]
    window: int = 15
    recent: collections.deque = field(default_factory=collections.deque)
    candidates: list = field(default_factory=list)
    rejected: int = 0

    def __post_init__(self) -> None:
        self.recent = collections.deque(maxlen=self.window)

    def check(self, error: np.ndarray) -> tuple[bool, str]:
        """(accept, reason); notes ``error`` in the window."""
        self.recent.append(np.array(error, dtype=float))
        if len(self.recent) < MIN_GATE_SAMPLES:
            return True, ""
        center, spread = median_and_spread(np.array(self.recent))
        limit = max(self.threshold, NOISE_WIDTH * self.distance(spread, np.zeros_like(spread)))
        jump = self.distance(error, center)
        if not jump > limit:
            return True, ""
        # a new cluster of jumps, or one consistent with the previous rejected one
        if self.candidates and self.distance(error, self.candidates[-1]) <= limit:
            self.candidates.append(error)
        else:
            self.candidates = [error]
        if len(self.candidates) >= self.count:
            self.recent = collections.deque(
                self.candidates, maxlen=self.window
            )  # the new level is the reference
            return True, "persistent jump accepted"
        self.rejected += 1
        return False, (
            f"{OUTLIER} (jump {jump:.4g} from the median of the last {len(self.recent)} > "
            f"{limit:.4g})"
        )

    def accept(self, error: np.ndarray) -> None:
        """``error`` was integrated: the jumps collected so far were not the start of a new
        level."""
        self.candidates = []

    def reset(self) -> None:
        """Empty the window (a new goal: the old errors say nothing about the new ones)."""
        self.recent.clear()
        self.candidates = []


def median_and_spread(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per component of ``samples`` (k, d): the median and the robust standard deviation ``1.4826
    MAD``, over the
    finite values (NaN where a component has none: not observed)."""
    center = np.full(samples.shape[1], np.nan)
    spread = np.full(samples.shape[1], np.nan)
    finite = np.isfinite(samples)
    full = finite.all(axis=0)  # the usual case; np.nanmedian's masked arrays cost ~1 ms
    if full.any():
        x = samples[:, full]
        center[full] = c = np.median(x, axis=0)
        spread[full] = MAD_TO_SIGMA * np.median(np.abs(x - c), axis=0)
    for j in np.flatnonzero(
        finite.any(axis=0) & ~full
    ):  # a component observed in some samples only
        column = samples[finite[:, j], j]
        center[j] = c = np.median(column)
        spread[j] = MAD_TO_SIGMA * np.median(np.abs(column - c))
    return center, spread
