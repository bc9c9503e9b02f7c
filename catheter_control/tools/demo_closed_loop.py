"""``catheter_demo``'s closed loop: each figure's goal open, then closed live; the circle;
robustness.

Plain functions of a :class:`~catheter_control.ros.client.CatheterClient` and the nominal model;
:mod:`catheter_control.tools.demo` runs them and prints their tables.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from catheter_control.control.feedback import FeedbackMode
from catheter_control.model import BeamConfigurationModel, backbone, default_weights
from catheter_control.model.scenarios import fig8_goal

if TYPE_CHECKING:  # rclpy is imported when the demo runs, not for --help
    from catheter_control.ros.client import CatheterClient
    from catheter_control.ros.tip_record import TipRecord


def tip(model: BeamConfigurationModel, q: np.ndarray) -> np.ndarray:
    """The distal tip [m] of configuration ``q``."""
    return backbone(model, q).tip_position


#: The closed loop's targets: steady-state vision tip error on Figs. 8 and 9 [m] (also the settle
#: threshold), settle time [s], circle tracking RMS [m].
TIP_TARGET = 0.5e-3
SETTLE_TARGET = 2.0
CIRCLE_RMS_TARGET = 1e-3
#: A tendon whose estimated slack displacement exceeds this [m] is slack (configuration_command's
#: threshold).
SLACK_THRESHOLD = 1e-6
#: The circle: radius [m], one revolution [s], goal stream rate [Hz].
CIRCLE_RADIUS = 0.01
CIRCLE_PERIOD = 5.0
CIRCLE_RATE = 30.0
#: The simulated camera's node (launcher.NODES), whose live ``latency`` [s] and ``paused`` the
#: robustness runs set.
SIM_CAMERA = "sim_camera"
#: Robustness: added camera latency [s] and the length of the camera pause [s].
ROBUST_LATENCY = 0.1
ROBUST_PAUSE = 2.0


@dataclass(frozen=True)
class Timing:
    """Durations [s] of the closed-loop runs.

    Attributes
    ----------
    open_window : float
        Open loop measured this long (after the spools settled) before the loop closes.
    hold : float
        Closed loop run this long after the switch.
    final_window : float
        Steady state: the mean tip error over the last ``final_window`` of the hold.
    circle_lead : float
        Hold on the circle's first point (the loop converging there) before the revolution.
    rolls : tuple of float or None
        Fig. 10 roll angles [deg] run closed loop; None: all of them.
    """

    open_window: float
    hold: float
    final_window: float
    circle_lead: float
    rolls: tuple[float, ...] | None


FULL = Timing(open_window=1.0, hold=4.0, final_window=1.0, circle_lead=2.0, rolls=None)
#: ``--quick``: enough to see every number once (system tests), not to settle on every plant.
QUICK = Timing(open_window=0.5, hold=1.5, final_window=0.5, circle_lead=0.5, rolls=(0.0,))


@dataclass(frozen=True)
class ClosedLoop:
    """One goal open loop, then with the loop closed live (:func:`run_closed_loop`).

    Tip errors [m] are means of ``|tip - goal tip|`` over the open-loop window and over the hold's
    final window; settle times [s] after the switch, until the error stays below :data:`TIP_TARGET`
    to the end of the hold (inf: it did not). Tensions [N] are the torque sensors' over the whole
    run, slack the estimator's.
    """

    label: str
    mode: str
    open_vision: float
    open_true: float
    closed_vision: float
    closed_true: float
    settle_vision: float
    settle_true: float
    max_tension: float
    min_tension: float
    slack: tuple[str, ...]
    record: TipRecord
    switch: float  # [s] into the record: the loop closed
    stop: float  # [s] into the record: the hold ended
    open_configuration: float = float(
        "nan"
    )  # [1/m] vision-measured configuration error, open loop
    closed_configuration: float = float("nan")  # [1/m] ... over the hold's final window

    def max_true_after_switch(self) -> float:
        """The largest true tip error [m] with the loop closed (NaN without a sample)."""
        times, errors = self.record.true_error()
        keep = times >= self.switch
        return float(errors[keep].max()) if keep.any() else float("nan")


def mean_between(
    series: tuple[np.ndarray, np.ndarray], begin: float, end: float = np.inf
) -> float:
    """Mean of the values of ``(times, values)`` with ``begin <= time < end`` (NaN without one)."""
    times, values = series
    keep = (times >= begin) & (times < end)
    return float(values[keep].mean()) if keep.any() else float("nan")


def settle_time(
    series: tuple[np.ndarray, np.ndarray], start: float, threshold: float = TIP_TARGET
) -> float:
    """Time [s] after ``start`` from which every sample of ``(times, errors)`` stays below
    ``threshold``.

    NaN without samples after ``start``; inf when the last one is not below (not settled).
    """
    times, errors = series
    after = times >= start
    t, e = times[after], errors[after]
    if not t.size:
        return float("nan")
    above = np.flatnonzero(e >= threshold)
    if not above.size:
        return float(t[0] - start)
    if above[-1] == t.size - 1:
        return float("inf")
    return float(t[above[-1] + 1] - start)


def settle_on_command(client: CatheterClient, extra_tension: float, timeout: float = 15.0) -> None:
    """Wait for the commander's answer to the last goal and for the spools to settle on it.

    Raises
    ------
    ClientError
        No command, or the spools did not settle within ``timeout`` [s].
    """
    from catheter_control.ros.client import ClientError

    client.wait_for_command()
    tolerance = client.settle_tolerance(margin=1.2, extra_tension=extra_tension, counts=5)
    if not client.wait_until_settled(timeout, tolerance):
        raise ClientError(
            f"the drive did not settle on the command within {timeout} s (a drive fault, "
            "e.g. its loop "
            f"watchdog on an overloaded machine? see logs/tendon_drive.log)"
        )


def run_closed_loop(
    client: CatheterClient,
    model: BeamConfigurationModel,
    label: str,
    goal: np.ndarray,
    mode: str,
    timing: Timing,
    extra_tension: float,
) -> ClosedLoop:
    """Command ``goal`` open loop, measure, switch ``feedback`` to ``mode`` live, measure again.

    The commander is expected on ``method: constrained`` (every tendon taut): its open-loop command
    is the starting point the loop corrects. The loop stays closed on return.

    Raises
    ------
    ClientError
        Naming ``label``: no command, no settle, a refused parameter.
    """
    from catheter_control.ros.client import ClientError

    try:
        client.set_feedback(FeedbackMode.NONE)  # a fresh start: no correction of an earlier goal
        client.send_goal(goal)
        settle_on_command(client, extra_tension)
        client.start_recording(goal_tip=tip(model, goal))
        opened = client.average(window=timing.open_window)
        switch = client.now()
        client.set_feedback(mode)
        client.spin_for(max(timing.hold - timing.final_window, 0.0))
        closed = client.average(window=timing.final_window)
        stop = client.now()
        client.wait_for_capture(
            stop
        )  # the frames of the hold's end are still in the vision pipeline
        record = client.stop_recording()
    except ClientError as exc:
        raise ClientError(f"{label} closed loop: {exc}") from None
    switch, stop = switch - record.start, stop - record.start
    vision, true = record.vision_error(), record.true_error()
    return ClosedLoop(
        label=label,
        mode=mode,
        open_vision=mean_between(vision, 0.0, switch),
        open_true=mean_between(true, 0.0, switch),
        closed_vision=mean_between(vision, stop - timing.final_window),
        closed_true=mean_between(true, stop - timing.final_window),
        settle_vision=settle_time(vision, switch),
        settle_true=settle_time(true, switch),
        max_tension=record.max_tension(),
        min_tension=record.min_tension(),
        slack=record.slack_tendons(SLACK_THRESHOLD),
        record=record,
        switch=switch,
        stop=stop,
        open_configuration=configuration_error(model, goal, opened.measured_configuration),
        closed_configuration=configuration_error(model, goal, closed.measured_configuration),
    )


def configuration_error(
    model: BeamConfigurationModel, goal: np.ndarray, measured: np.ndarray | None
) -> float:
    """Largest |measured - goal| [1/m] over the curvatures eq. 9 weighs (the articulating
    sections'), NaN without."""
    if measured is None:
        return float("nan")
    weighted = default_weights(model) > 0
    return float(np.nanmax(np.abs(np.asarray(measured) - goal)[weighted]))


def mm_text(value: float) -> str:
    """``value`` [m] in mm for a table; n/a when not finite (no sample)."""
    return "n/a" if not np.isfinite(value) else f"{value * 1e3:.2f}"


def seconds_text(value: float, unit: str = "") -> str:
    """A time [s] for a table: n/a (NaN: no sample), never (inf: did not settle)."""
    return "n/a" if np.isnan(value) else ("never" if np.isinf(value) else f"{value:.2f}{unit}")


def closed_loop_table(runs: Sequence[ClosedLoop], timing: Timing) -> str:
    """Per case: open and closed loop tip error (vision and true), settle times, tensions,
    slack."""
    lines = [
        f"  closed loop: feedback '{runs[0].mode}' switched on live after {timing.open_window:g} "
        "s open loop on "
        "the same constrained command; steady state = mean over the last "
        f"{timing.final_window:g} s of "
        f"{timing.hold:g} s; settled = error below {TIP_TARGET * 1e3:g} mm from then on",
        "  "
        f"{'case':<16}{'loop':<8}{'vision tip mm':>14}{'true tip mm':>13}{'settled vision s':>18}"
        f"{'settled true s':>16}{'config 1/m':>12}{'max N':>8}{'min N':>8}  slack tendons",
    ]
    for r in runs:
        slack = ", ".join(r.slack) or "none"
        lines.append(
            "  "
            f"{r.label:<16}{'open':<8}{mm_text(r.open_vision):>14}{mm_text(r.open_true):>13}"
            f"{'-':>18}{'-':>16}"
            f"{r.open_configuration:12.2f}{r.max_tension:8.2f}{r.min_tension:8.2f}  {slack}"
        )
        lines.append(
            "  "
            f"{r.label:<16}{'closed':<8}{mm_text(r.closed_vision):>14}{mm_text(r.closed_true):>13}"
            f"{seconds_text(r.settle_vision):>18}{seconds_text(r.settle_true):>16}"
            f"{r.closed_configuration:12.2f}"
        )
    lines.append(
        "  config = largest |vision-measured - goal| of the articulating sections' "
        "curvatures (what "
        "configuration feedback corrects; tip feedback trades it for the tip)"
    )
    return "\n".join(lines)


# ----------------------------------------------------------------------- circle
@dataclass(frozen=True)
class Circle:
    """The circle scenario's goal: ``centre + radius (cos(2 pi t / period) u + sin(2 pi t / period)
    v)``.

    Attributes
    ----------
    centre : ndarray, shape (3,)
        [m] in ``catheter_base``: the Fig. 8 goal's tip.
    axes : ndarray, shape (2, 3)
        ``u, v``: unit vectors spanning the plane normal to that tip's tangent.
    radius, period : float
        [m], [s].
    """

    centre: np.ndarray
    axes: np.ndarray
    radius: float = CIRCLE_RADIUS
    period: float = CIRCLE_PERIOD

    def point(self, t: float) -> np.ndarray:
        """The goal tip [m] at ``t`` [s] after the revolution started."""
        phase = 2 * np.pi * t / self.period
        return self.centre + self.radius * (
            np.cos(phase) * self.axes[0] + np.sin(phase) * self.axes[1]
        )


def fig8_circle(model: BeamConfigurationModel) -> Circle:
    """The 10 mm circle around the Fig. 8 goal's tip, in the plane normal to its tip tangent."""
    from catheter_control.model.tip import tip_kinematics

    kinematics = tip_kinematics(model, fig8_goal(model), jacobian=False)
    t = kinematics.tangent
    u = np.cross(t, [1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.cross(t, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    return Circle(kinematics.position, np.array([u, np.cross(t, u)]))


def circle_reachability(
    model: BeamConfigurationModel, circle: Circle, bounds: dict, points: int = 72
) -> str:
    """Whether the model reaches every point of ``circle`` with every tendon taut (TipInverse, the
    commander's
    bounds), as one line: worst position error [mm] and the smallest and largest model tension on
    the way."""
    from catheter_control.control.task_space import TipInverse

    inverse = TipInverse(
        model,
        min_tension=bounds["min_tension"],
        tension_limit=bounds["tension_limit"],
        displacement_limits=(bounds["min_displacement"], bounds["max_displacement"]),
        curvature_limit=bounds["curvature_limit"],
        axial_strain_limit=bounds["axial_strain_limit"],
    )
    worst, low, high, unreachable = 0.0, np.inf, 0.0, 0
    for t in np.arange(points) * circle.period / points:
        solution = inverse.solve(circle.point(t))
        worst = max(worst, solution.position_error)
        low, high = (
            min(low, float(solution.tensions.min())),
            max(high, float(solution.tensions.max())),
        )
        unreachable += not solution.reachable
    verdict = (
        "every point reachable"
        if not unreachable
        else f"{unreachable} of {points} points NOT reachable"
    )
    return (
        f"  model (TipInverse, tensions in [{bounds['min_tension']:g}, "
        f"{bounds['tension_limit']:g}] N): {verdict}, "
        f"worst miss {worst * 1e3:.3f} mm, model tensions {low:.2f}..{high:.2f} N on the way"
    )


@dataclass(frozen=True)
class CircleRun:
    """One revolution with one feedback mode: tip error RMS and max [m] (vision, true), tensions
    [N], slack."""

    mode: str
    rms_vision: float
    max_vision: float
    rms_true: float
    max_true: float
    max_tension: float
    min_tension: float
    slack: tuple[str, ...]
    record: TipRecord


def run_circle(
    client: CatheterClient, circle: Circle, mode: str, timing: Timing, extra_tension: float
) -> CircleRun:
    """Stream the circle's tip goals at :data:`CIRCLE_RATE` for one revolution with ``feedback`` =
    ``mode``.

    The first point is held (``timing.circle_lead``) with the loop closed first, so each mode
    starts from its own steady state; the recording starts with the revolution (its times are from
    then).

    Raises
    ------
    ClientError
        No command for the first point, no settle, a refused parameter.
    """
    from catheter_control.ros.client import ClientError

    try:
        client.set_feedback(FeedbackMode.NONE)
        client.send_tip_goal(circle.point(0.0))
        settle_on_command(client, extra_tension)
        client.set_feedback(mode)
        client.spin_for(timing.circle_lead)
        client.start_recording()
        start = client.now()
        n = int(round(circle.period * CIRCLE_RATE))
        for k in range(n + 1):  # the last goal closes the circle
            due = start + k / CIRCLE_RATE
            client.spin_until(lambda: client.now() >= due, 1.0)
            client.send_tip_goal(circle.point(k / CIRCLE_RATE))
        client.wait_for_capture(start + circle.period)
        record = client.stop_recording()
    except ClientError as exc:
        raise ClientError(f"circle, feedback {mode}: {exc}") from None
    record = record.between(start - record.start, start - record.start + circle.period)
    (_, vision), (_, true) = record.vision_error(), record.true_error()

    def rms(e: np.ndarray) -> float:
        return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")

    def peak(e: np.ndarray) -> float:
        return float(e.max()) if e.size else float("nan")

    return CircleRun(
        mode,
        rms(vision),
        peak(vision),
        rms(true),
        peak(true),
        record.max_tension(),
        record.min_tension(),
        record.slack_tendons(SLACK_THRESHOLD),
        record,
    )


# ------------------------------------------------------------------- robustness
@dataclass(frozen=True)
class PauseRun:
    """A hold with the loop closed and the camera paused: true tip error [m] before, during and
    after."""

    before_true: float
    max_true_paused: float
    max_true_after: float
    final_vision: float
    max_tension: float
    min_tension: float
    slack: tuple[str, ...]


def run_pause(
    client: CatheterClient, model: BeamConfigurationModel, goal: np.ndarray, timing: Timing
) -> PauseRun:
    """With the loop closed and settled on ``goal``: 1 s, then the camera paused for
    :data:`ROBUST_PAUSE`, then 2 s."""
    client.start_recording(goal_tip=tip(model, goal))
    client.spin_for(1.0)
    paused = client.now()
    client.set_parameters(SIM_CAMERA, {"paused": True})
    try:
        client.spin_for(ROBUST_PAUSE)
    finally:
        resumed = client.now()
        client.set_parameters(SIM_CAMERA, {"paused": False})
    client.spin_for(2.0)
    stop = client.now()
    client.wait_for_capture(stop)
    record = client.stop_recording()
    paused, resumed, stop = paused - record.start, resumed - record.start, stop - record.start
    (tt, et), vision = record.true_error(), record.vision_error()

    def peak(begin: float, end: float) -> float:
        keep = (tt >= begin) & (tt < end)
        return float(et[keep].max()) if keep.any() else float("nan")

    return PauseRun(
        before_true=mean_between((tt, et), 0.0, paused),
        max_true_paused=peak(paused, resumed),
        max_true_after=peak(resumed, np.inf),
        final_vision=mean_between(vision, stop - timing.final_window),
        max_tension=record.max_tension(),
        min_tension=record.min_tension(),
        slack=record.slack_tendons(SLACK_THRESHOLD),
    )


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


#: One row of :func:`target_summary`: the target, what was measured, whether it is met.
TargetRow = Callable[[str, str, bool], None]


def target_summary(
    plant: str,
    feedback: str,
    closed: dict[str, list[ClosedLoop]],
    circles: Sequence[CircleRun],
    robust: dict[str, object],
    limits: dict,
    timing: Timing,
) -> str:
    """The closed loop's targets beside what this run measured, each marked met / NOT met."""
    tension_limit = float(limits.get("tension_limit") or np.nan)
    where = (
        "this run's plant"
        if plant == "cosserat"
        else "this run: the LINEAR plant, not the targets' plant"
    )
    lines = [
        f"\n== targets of the closed loop (set for the Cosserat plant under gravity; {where}) =="
    ]

    def row(target: str, measured: str, ok: bool) -> None:
        lines.append(f"  {target:<52}{measured:<52} {verdict(bool(ok))}")

    _tracking_rows(row, closed, circles)
    runs: list[tuple[str, float, float, tuple[str, ...]]] = [
        (r.label, r.max_tension, r.min_tension, r.slack) for rs in closed.values() for r in rs
    ]
    runs += [(f"circle {c.mode}", c.max_tension, c.min_tension, c.slack) for c in circles]
    latency, pause = robust.get("latency"), robust.get("pause")
    if latency is not None:
        runs.append((latency.label, latency.max_tension, latency.min_tension, latency.slack))
    if pause is not None:
        runs.append(("camera pause", pause.max_tension, pause.min_tension, pause.slack))
    if runs:
        _limit_rows(row, runs, tension_limit)
    if latency is not None:
        _latency_rows(row, lines, latency, tension_limit)
    if pause is not None:
        _pause_rows(row, lines, pause, tension_limit, timing)
    return "\n".join(lines)


def _tracking_rows(
    row: TargetRow, closed: dict[str, list[ClosedLoop]], circles: Sequence[CircleRun]
) -> None:
    """The tip targets: Figs. 8 and 9's steady-state vision error and settle time, each closed
    circle's RMS error."""
    for key in ("fig8", "fig9"):
        for r in closed.get(key, []):
            row(
                f"{key}: steady-state vision tip error <= {TIP_TARGET * 1e3:g} mm",
                f"{mm_text(r.closed_vision)} mm (true {mm_text(r.closed_true)} mm)",
                r.closed_vision <= TIP_TARGET,
            )
            row(
                f"{key}: settled within {SETTLE_TARGET:g} s",
                f"vision {seconds_text(r.settle_vision, ' s')}, true "
                f"{seconds_text(r.settle_true, ' s')}",
                r.settle_vision <= SETTLE_TARGET,
            )
    for c in circles:
        if c.mode != FeedbackMode.NONE:
            row(
                f"circle, feedback {c.mode}: RMS <= {CIRCLE_RMS_TARGET * 1e3:g} mm",
                f"vision {mm_text(c.rms_vision)} mm, true {mm_text(c.rms_true)} mm",
                c.rms_vision <= CIRCLE_RMS_TARGET,
            )


def _limit_rows(
    row: TargetRow, runs: list[tuple[str, float, float, tuple[str, ...]]], tension_limit: float
) -> None:
    """The tendon targets over every run (label, max and min tension [N], slack tendons): no
    tension beyond its limit, no slack tendon."""
    top = max(runs, key=lambda r: r[1])
    row(
        f"no tension beyond its limit ({tension_limit:g} N)",
        f"max {top[1]:.2f} N ({top[0]})",
        top[1] <= tension_limit,
    )
    slack = [f"{label}: {', '.join(s)}" for label, _, _, s in runs if s]
    row(
        "no slack tendon at any sample (slack estimator)",
        "; ".join(slack) if slack else f"none; lowest tension {min(r[2] for r in runs):.2f} N",
        not slack,
    )


def _latency_rows(
    row: TargetRow, lines: list[str], latency: ClosedLoop, tension_limit: float
) -> None:
    """The robustness target under :data:`ROBUST_LATENCY` camera latency, and what stable
    means."""
    bound = latency.open_true + TIP_TARGET
    row(
        f"stable with {ROBUST_LATENCY * 1e3:g} ms camera latency",
        f"settles {seconds_text(latency.settle_vision, ' s')} to "
        f"{mm_text(latency.closed_vision)} mm; max true "
        f"{mm_text(latency.max_true_after_switch())} mm",
        latency.closed_vision <= TIP_TARGET
        and latency.max_true_after_switch() <= bound
        and latency.max_tension <= tension_limit
        and not latency.slack,
    )
    lines.append(
        f"    (stable = converges below {TIP_TARGET * 1e3:g} mm and the true error never "
        "exceeds the "
        f"open-loop error {mm_text(latency.open_true)} mm + {TIP_TARGET * 1e3:g} mm, "
        "within the limits)"
    )


def _pause_rows(
    row: TargetRow, lines: list[str], pause: PauseRun, tension_limit: float, timing: Timing
) -> None:
    """The robustness target with the camera paused :data:`ROBUST_PAUSE`, and what stable
    means."""
    worst = max(pause.max_true_paused, pause.max_true_after)
    row(
        f"stable with the camera paused {ROBUST_PAUSE:g} s",
        f"true {mm_text(pause.before_true)} mm before, max {mm_text(worst)} mm; "
        f"{mm_text(pause.final_vision)} mm after",
        worst <= pause.before_true + TIP_TARGET
        and pause.final_vision <= TIP_TARGET
        and pause.max_tension <= tension_limit
        and not pause.slack,
    )
    lines.append(
        f"    (stable = the true error stays within {TIP_TARGET * 1e3:g} mm of its "
        "value before the "
        f"pause and the vision error is below {TIP_TARGET * 1e3:g} mm "
        f"{timing.final_window:g} s before "
        f"the end)"
    )
