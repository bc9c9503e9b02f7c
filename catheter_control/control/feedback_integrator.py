"""The integrator both closed-loop controllers share (:mod:`.feedback`'s module docstring).

:class:`IntegralFeedback` holds the correction ``c`` of the configuration reference and the
machinery around integrating it: the bounds and rate limit, stale-measurement rejection, the
outlier gate (:mod:`.outlier_gate`) and the anti-windup back-calculation through the commander's
bounded inverse (:data:`Realize`); :class:`FeedbackUpdate` is what one measurement did to the
loop. The error each mode integrates lives in :mod:`.feedback`. Plain numpy; no rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..model.beam import BeamConfigurationModel
from ..model.checks import as_vector, instance
from .outlier_gate import MIN_GATE_SAMPLES, OutlierGate

#: ``realize(reference) -> (reached configuration (3m,), saturated)``: the commander's bounded
#: inverse. It may return a third element, ``on_bound`` (2n,) bool: the rows of
#: ``[C_m^-1 y; y]`` (tensions, displacements) its command sits on a bound of; tip feedback then
#: holds only those rows (see :class:`~catheter_control.control.feedback.TipFeedback`).
Realize = Callable[[np.ndarray], "tuple[np.ndarray, bool] | tuple[np.ndarray, bool, np.ndarray]"]

#: Reasons a measurement was not used (``FeedbackUpdate.reason``).
STALE, FUTURE, NOT_NEWER, NOT_FINITE, UNOBSERVABLE = (
    "stale",
    "stamped in the future",
    "not newer than the last accepted",
    "not finite",
    "nothing observable",
)


@dataclass(frozen=True)
class FeedbackUpdate:
    """What one measurement did to the loop.

    Attributes
    ----------
    accepted : bool
        True if the measurement was integrated.
    reason : str
        ``""``, or why it was rejected (``"stale (age 0.8 s > timeout 0.5 s)"``,
        ``"outlier (jump 4.1 mm > 2 mm)"``, ...) or what limited the step
        (``"saturated: step back-calculated"``, ``"persistent jump accepted"``).
    error : ndarray
        The error vector: ``q* - q_measured`` (3m,, NaN where not observed or not
        weighted) or ``p* - p_measured`` (3,) [m] (goal minus measurement).
    correction : ndarray, shape (3m,)
        The correction ``c`` after the update (the reference is goal + c).
    saturated : bool
        True if the bounded inverse limited the reference (as ``realize`` reported).
    stale : bool
        True if no fresh measurement was accepted within the timeout.
    outliers : int
        Measurements rejected as outliers since the last :meth:`reset`.
    dt : float
        Time step integrated [s] (0 if not accepted or the first).
    """

    accepted: bool
    reason: str
    error: np.ndarray
    correction: np.ndarray
    saturated: bool
    stale: bool
    outliers: int = 0
    dt: float = 0.0


class IntegralFeedback:
    """The integrator, its bounds, rate limit, staleness, outlier gate and back-calculation (both
    modes)."""

    def __init__(
        self,
        model: BeamConfigurationModel,
        weights: object,
        gain: float,
        max_correction: float,
        max_rate: float,
        timeout: float,
        outlier_threshold: float,
        *,
        max_strain_correction: float,
        max_step: float,
        outlier_count: int,
        outlier_distance: Callable[[np.ndarray, np.ndarray], float],
        outlier_window: int = 15,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        size = model.configuration_size
        w = as_vector("weights", weights, size)
        if (w < 0).any() or not w.any():
            raise ValueError(
                f"weights: expected values >= 0, not all zero (W's diagonal, 3 per section), "
                f"got {w.tolist()}"
            )
        self.weights = w
        self.weighted = w > 0
        self.gain = finite_number("gain", gain, "1/s", 0.0)
        self.max_correction = finite_number("max_correction", max_correction, "1/m", 0.0)
        self.max_strain_correction = finite_number(
            "max_strain_correction", max_strain_correction, "", 0.0
        )
        self.max_rate = finite_number("max_rate", max_rate, "1/(m s)", 0.0)
        self.timeout = finite_number("timeout", timeout, "s", 0.0, strict=True)
        self.max_step = finite_number("max_step", max_step, "s", 0.0, strict=True)
        threshold = finite_number("outlier threshold", outlier_threshold, "", 0.0, strict=True)
        if (
            isinstance(outlier_count, bool)
            or not isinstance(outlier_count, (int, np.integer))
            or outlier_count < 1
        ):
            raise ValueError(f"outlier_count: expected an integer >= 1, got {outlier_count!r}")
        if (
            isinstance(outlier_window, bool)
            or not isinstance(outlier_window, (int, np.integer))
            or outlier_window < MIN_GATE_SAMPLES
        ):
            raise ValueError(
                f"outlier_window: expected an integer >= {MIN_GATE_SAMPLES}, got "
                f"{outlier_window!r}"
            )
        strain = np.zeros(size, dtype=bool)
        strain[2::3] = True
        self._strain = strain
        self._bound = np.where(strain, self.max_strain_correction, self.max_correction)
        ratio = (
            self.max_strain_correction / self.max_correction if self.max_correction > 0 else 0.0
        )
        self._rate = np.where(strain, self.max_rate * ratio, self.max_rate)
        self._gate = OutlierGate(
            threshold, int(outlier_count), outlier_distance, int(outlier_window)
        )
        self.correction = np.zeros(size)
        self._last_stamp: float | None = None  # stamp of the last accepted measurement [s]
        self._cache: tuple | None = (
            None  # the last realize(request): request, reached, saturated, on_bound
        )
        self._goal_key: np.ndarray | None = None
        self.saturated = False

    # ------------------------------------------------------------------ public
    @property
    def outliers(self) -> int:
        """Measurements rejected as outliers since the last :meth:`reset`."""
        return self._gate.rejected

    @property
    def outlier_threshold(self) -> float:
        """The outlier gate's radius before widening to the noise [m] (tip) or [1/m]
        (configuration)."""
        return self._gate.threshold

    @property
    def outlier_window(self) -> int:
        """Recent errors the outlier gate's median and MAD are taken over."""
        return self._gate.window

    @property
    def last_stamp(self) -> float | None:
        """Stamp [s] of the last accepted measurement (None before one)."""
        return self._last_stamp

    def reference(self, goal: object) -> np.ndarray:
        """``goal + correction``: the configuration the commander sends to its inverse (3 per
        section, SI)."""
        return self.model.check_configuration(goal, "goal") + self.correction

    def is_stale(self, now_s: float) -> bool:
        """True when no measurement was accepted within ``timeout`` [s] of ``now_s`` (or never)."""
        return self._last_stamp is None or float(now_s) - self._last_stamp > self.timeout

    def reset(self) -> None:
        """Back to open loop: zero correction, no measurement, outlier count zero."""
        self.correction = np.zeros(self.model.configuration_size)
        self._last_stamp, self._cache, self._goal_key, self.saturated = None, None, None, False
        self._gate.reset()
        self._gate.rejected = 0

    def goal_changed(self) -> None:
        """A new goal: the error may jump, so the outlier gate forgets its window (the correction
        is kept)."""
        self._gate.reset()

    # ---------------------------------------------------------------- internal
    def _note_goal(self, key: np.ndarray, distance: float) -> None:
        """Empty the outlier gate's window when the goal moved by more than the outlier
        threshold."""
        if self._goal_key is not None and distance > self._gate.threshold:
            self._gate.reset()
        self._goal_key = key

    def _gate_check(self, error: np.ndarray, stamp_s: float) -> tuple[bool, str]:
        """The outlier gate; after a gap longer than the timeout the error may have moved: the
        window is emptied."""
        if self._last_stamp is not None and stamp_s - self._last_stamp > self.timeout:
            self._gate.reset()
        return self._gate.check(error)

    def _freshness(self, stamp_s: float, now_s: float) -> str:
        """'' if a measurement stamped ``stamp_s`` may be used at ``now_s``, else why not."""
        age = now_s - stamp_s
        if age > self.timeout:
            return f"{STALE} (age {age:.3g} s > timeout {self.timeout:.3g} s)"
        if -age > self.timeout:
            return f"{FUTURE} (by {-age:.3g} s > timeout {self.timeout:.3g} s)"
        if self._last_stamp is not None and stamp_s <= self._last_stamp:
            return f"{NOT_NEWER} (stamp {stamp_s:.6f} s <= {self._last_stamp:.6f} s)"
        return ""

    def _realize(self, realize: Realize, request: np.ndarray) -> tuple[np.ndarray, bool]:
        if self._cache is not None and np.array_equal(self._cache[0], request):
            return self._cache[1], self._cache[2]
        answer = realize(request)
        reached, saturated = answer[0], answer[1]
        on_bound = (
            None
            if len(answer) < 3 or answer[2] is None
            else np.asarray(answer[2], dtype=bool).copy()
        )
        reached = np.asarray(reached, dtype=float)
        if reached.shape != request.shape or not np.isfinite(reached).all():
            raise ValueError(
                f"realize: expected a finite reached configuration of {request.size} values, "
                f"got {reached!r}"
            )
        self._cache = (request.copy(), reached.copy(), bool(saturated), on_bound)
        return reached, bool(saturated)

    def _on_bound(self) -> np.ndarray | None:
        """``on_bound`` of the last realized request, if ``realize`` reports it."""
        return None if self._cache is None else self._cache[3]

    def _rejected(self, reason: str, error: np.ndarray, now_s: float) -> FeedbackUpdate:
        return FeedbackUpdate(
            False,
            reason,
            error,
            self.correction.copy(),
            self.saturated,
            self.is_stale(now_s),
            self.outliers,
        )

    def _accept(self, key: np.ndarray, stamp_s: float) -> float:
        """Note an accepted measurement; the time step to integrate [s] (0 for the first, capped at
        max_step)."""
        dt = 0.0 if self._last_stamp is None else min(stamp_s - self._last_stamp, self.max_step)
        self._last_stamp = stamp_s
        self._gate.accept(key)
        return dt

    def _limited(self, old: np.ndarray, delta: np.ndarray, dt: float) -> np.ndarray:
        """``old + delta`` with the rate limit (the step scaled as a whole, so its direction -- in
        the range of A
        for tip feedback -- is kept) and the bounds (per component)."""
        limit = self._rate * dt
        over = (np.abs(delta) > limit) & (self._bound > 0)
        if over.any():
            delta = delta * float(np.min(limit[over] / np.abs(delta[over])))
        return np.clip(old + delta, -self._bound, self._bound)

    def _commit(
        self,
        goal: np.ndarray,
        old: np.ndarray,
        candidate: np.ndarray,
        reached_old: np.ndarray,
        reached_new: np.ndarray,
        saturated: bool,
        reason: str,
    ) -> str:
        """Back-calculation: keep on the weighted entries only what the inverse realised of
        ``candidate - old``."""
        realised = reached_new - reached_old
        requested = candidate - old
        w = self.weighted
        shortfall = float(np.abs(realised[w] - requested[w]).max())
        # the QP's own accuracy (~1e-6 of the goal) is not a shortfall
        if shortfall > 1e-3 * float(np.abs(requested[w]).max()) + 1e-6 * (
            1.0 + float(np.abs(goal[w]).max())
        ):
            new = old.copy()
            new[w] = old[w] + realised[w]
            if (
                not saturated
            ):  # realised differently without a limit: an unused tendon's floor, or W weighs more
                new[~w] = candidate[~w]  # entries than there are tendons
            new = np.clip(new, -self._bound, self._bound)
            reason = _join(
                reason,
                "saturated: step back-calculated"
                if saturated
                else "step limited to what the inverse realises",
            )
        else:
            new = candidate if not saturated else np.where(w, candidate, old)
            if saturated:
                reason = _join(reason, "saturated: unweighted entries frozen")
        self.saturated = saturated
        self.correction = new
        return reason

    def _update(self, error: np.ndarray, reason: str, now_s: float, dt: float) -> FeedbackUpdate:
        return FeedbackUpdate(
            True,
            reason,
            error,
            self.correction.copy(),
            self.saturated,
            self.is_stale(now_s),
            self.outliers,
            dt,
        )


# ---------------------------------------------------------------------- helpers
def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a else b


def finite_number(name: str, value: object, unit: str, low: float, strict: bool = False) -> float:
    """``value`` as a float, checked finite and ``>= low`` (``> low`` if ``strict``).

    Raises
    ------
    ValueError
        Naming ``name``, the bound (with ``unit``) and the value.
    """
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or (value <= low if strict else value < low)
    ):
        relation = ">" if strict else ">="
        suffix = f" [{unit}]" if unit else ""
        raise ValueError(
            f"{name}: expected a finite number {relation} {low:g}{suffix}, got {value!r}"
        )
    return float(value)
