"""Time series of the tip, its errors, tensions and slack, recorded by
:class:`~catheter_control.ros.client.CatheterClient`.

:class:`TipRecord` is plain numpy (the demo and tests read it without ROS);
:class:`TipRecorder` appends the samples of the client's messages as they
arrive, each at its stamp (the time it describes), not at its arrival.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from catheter_control.ros.interface import (
    SIM_TRUE_SHAPE,
    SLACK,
    TENDON_STATES,
    TIP_MEASURED,
    TRACKING_ERROR,
)


def stamp_seconds(header, fallback: float) -> float:
    """A header's stamp [s]; ``fallback`` (the arrival time) for an unstamped (zero) header."""
    seconds = header.stamp.sec + header.stamp.nanosec * 1e-9
    return float(seconds) if seconds > 0.0 else fallback


@dataclass(frozen=True)
class TipRecord:
    """Time series recorded between :meth:`CatheterClient.start_recording` and
    :meth:`~CatheterClient.stop_recording`.

    Every time is [s] after :attr:`start`, taken from the messages' stamps
    (``tip_measured``: the camera's capture time; ``sim/true_shape``,
    ``tendon_states``, ``slack``: their publishers' clocks), so the errors
    are against the goal that was active when the tip was where it was seen,
    not when the message arrived.

    Attributes
    ----------
    start : float
        ROS time [s] the recording started.
    tendon_names : tuple of str
        Order of the tension and slack columns.
    goal_time, goal_tip : ndarray, shapes (k,), (k, 3)
        Goal tips [m] and the times they became active (tip goals the client sent,
        and goal tips given to :meth:`~CatheterClient.start_recording` /
        :meth:`~CatheterClient.record_goal_tip`).
    vision_time, vision_tip : ndarray, shapes (n,), (n, 3)
        ``tip_measured`` positions [m].
    error_time, tracking_error : ndarray, shapes (e,), (e, 3)
        ``configuration_command``'s ``tracking_error`` (measured tip minus goal tip [m]).
    true_time, true_tip : ndarray, shapes (t,), (t, 3)
        The simulated plant's true tip [m] (last pose of ``sim/true_shape``).
    tension_time, tensions : ndarray, shapes (s,), (s, n_tendons)
        Torque-sensor tensions [N] (``tendon_states`` effort).
    slack_time, slack : ndarray, shapes (r,), (r, n_tendons)
        Slack displacements [m] (``slack``, eq. 7).
    """

    start: float
    tendon_names: tuple[str, ...]
    goal_time: np.ndarray
    goal_tip: np.ndarray
    vision_time: np.ndarray
    vision_tip: np.ndarray
    error_time: np.ndarray
    tracking_error: np.ndarray
    true_time: np.ndarray
    true_tip: np.ndarray
    tension_time: np.ndarray
    tensions: np.ndarray
    slack_time: np.ndarray
    slack: np.ndarray

    def goal_at(self, times: Sequence[float] | np.ndarray) -> np.ndarray:
        """The goal tip [m] active at each of ``times`` [s] (the latest at or before it); NaN
        before the first goal."""
        times = np.asarray(times, dtype=float)
        index = np.searchsorted(self.goal_time, times, side="right") - 1
        out = np.full((times.size, 3), np.nan)
        known = index >= 0
        out[known] = self.goal_tip[index[known]]
        return out

    def vision_error(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times [s], |tip_measured - goal tip| [m])`` for every vision sample after the first
        goal."""
        return self._error(self.vision_time, self.vision_tip)

    def true_error(self) -> tuple[np.ndarray, np.ndarray]:
        """``(times [s], |true tip - goal tip| [m])`` for every ``sim/true_shape`` sample after the
        first goal."""
        return self._error(self.true_time, self.true_tip)

    def _error(self, times: np.ndarray, tips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        distance = (
            np.linalg.norm(tips - self.goal_at(times), axis=1) if times.size else np.empty(0)
        )
        keep = np.isfinite(distance)
        return times[keep], distance[keep]

    def max_tension(self) -> float:
        """The largest tension [N] any torque sensor read (NaN without a sample)."""
        return float(np.nanmax(self.tensions)) if self.tensions.size else float("nan")

    def min_tension(self) -> float:
        """The smallest tension [N] any torque sensor read (NaN without a sample)."""
        return float(np.nanmin(self.tensions)) if self.tensions.size else float("nan")

    def slack_tendons(self, threshold: float = 1e-6) -> tuple[str, ...]:
        """Tendons whose slack displacement exceeded ``threshold`` [m] at any sample."""
        if not self.slack.size:
            return ()
        return tuple(
            n for n, s in zip(self.tendon_names, np.nanmax(self.slack, axis=0)) if s > threshold
        )

    def between(self, begin: float, end: float = float("inf")) -> "TipRecord":
        """The samples with ``begin <= time < end`` [s]; goals are kept (the one active at
        ``begin`` included)."""

        def cut(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            keep = (times >= begin) & (times < end)
            return times[keep], values[keep]

        fields = {}
        for name in ("vision", "error", "true", "tension", "slack"):
            times = getattr(self, f"{name}_time")
            value_name = {
                "vision": "vision_tip",
                "error": "tracking_error",
                "true": "true_tip",
                "tension": "tensions",
                "slack": "slack",
            }[name]
            fields[f"{name}_time"], fields[value_name] = cut(times, getattr(self, value_name))
        return TipRecord(
            start=self.start,
            tendon_names=self.tendon_names,
            goal_time=self.goal_time,
            goal_tip=self.goal_tip,
            **fields,
        )


class TipRecorder:
    """The lists a recording appends to, per series; :meth:`record` makes them a
    :class:`TipRecord`.

    Parameters
    ----------
    start : float
        ROS time [s] the recording starts (its times are after it).
    tendon_names : tuple of str
        Order of the tension and slack columns.
    """

    def __init__(self, start: float, tendon_names: tuple[str, ...]) -> None:
        self.start = start
        self.tendon_names = tuple(tendon_names)
        self.n = len(self.tendon_names)
        self.series: dict[str, tuple[list[float], list[np.ndarray]]] = {
            k: ([], []) for k in ("goal", "vision", "error", "true", "tension", "slack")
        }

    def add(self, series: str, stamp: float, value: Sequence[float] | np.ndarray) -> None:
        """Append ``value`` to ``series`` at ROS time ``stamp`` [s]."""
        times, values = self.series[series]
        times.append(stamp - self.start)
        values.append(np.asarray(value, dtype=float))

    def add_message(self, topic: str, msg: Any, arrival: float) -> None:
        """Append what a message of ``topic`` holds of the recorded series (others are ignored).

        ``arrival`` [s] is its time when its header carries no stamp. A tendon message without
        every recorded tendon is skipped (the client's readers say why).
        """
        if topic == TIP_MEASURED.name:
            p = msg.pose.position
            self.add("vision", stamp_seconds(msg.header, arrival), (p.x, p.y, p.z))
        elif topic == TRACKING_ERROR.name:
            v = msg.vector
            self.add("error", stamp_seconds(msg.header, arrival), (v.x, v.y, v.z))
        elif topic == SIM_TRUE_SHAPE.name and msg.poses:
            p = msg.poses[-1].pose.position
            self.add("true", stamp_seconds(msg.header, arrival), (p.x, p.y, p.z))
        elif topic in (TENDON_STATES.name, SLACK.name):
            # tensions are the torque sensors' (effort), slack the estimator's displacements
            # (position)
            tensions = topic == TENDON_STATES.name
            values = self._tendon_values(msg, "effort" if tensions else "position")
            if values is not None:
                self.add(
                    "tension" if tensions else "slack", stamp_seconds(msg.header, arrival), values
                )

    def _tendon_values(self, msg: Any, field: str) -> np.ndarray | None:
        """``msg.<field>`` in :attr:`tendon_names`' order (NaN: a field of another length); None: a
        tendon missing."""
        index = {n: i for i, n in enumerate(msg.name)}
        if any(n not in index for n in self.tendon_names):
            return None
        values = getattr(msg, field)
        return np.array(
            [
                values[index[n]] if len(values) == len(msg.name) else np.nan
                for n in self.tendon_names
            ],
            dtype=float,
        )

    def record(self) -> TipRecord:
        """The series so far, each sorted by time."""

        def arrays(series: str, width: int) -> tuple[np.ndarray, np.ndarray]:
            times, values = self.series[series]
            order = np.argsort(
                times, kind="stable"
            )  # stamps, not arrival: sorted for the goal look-up
            return (
                np.asarray(times, dtype=float)[order],
                np.asarray(values, dtype=float).reshape(-1, width)[order],
            )

        goal_time, goal_tip = arrays("goal", 3)
        vision_time, vision_tip = arrays("vision", 3)
        error_time, tracking_error = arrays("error", 3)
        true_time, true_tip = arrays("true", 3)
        tension_time, tensions = arrays("tension", self.n)
        slack_time, slack = arrays("slack", self.n)
        return TipRecord(
            self.start,
            self.tendon_names,
            goal_time,
            goal_tip,
            vision_time,
            vision_tip,
            error_time,
            tracking_error,
            true_time,
            true_tip,
            tension_time,
            tensions,
            slack_time,
            slack,
        )
