"""``catheter_demo``: the paper's experiments (§V, Figs. 8–10) on the simulated node suite.

Starts the suite (``catheter_sim``'s nodes in ``/catheter``, recording a bag of
every topic), enables the drive and runs:

* **Fig. 8** — proximal articulating section straight, distal flexed 90° towards
  +z: the decoupled inverse kinematics (eq. 9) beside the purely geometric
  "coupled" command (``method: geometric``, ``y = D^T L_0 q``);
* **Fig. 9** — both sections bending in different planes with different curvatures;
* **Fig. 10** — pure roll: constant curvature magnitudes, both bend planes
  rotating at equal rates; the shaft's counter-rotation is a rotation of the
  catheter frame about its axis, so in the world frame the shape should hold still.

For each it waits until the spools have settled, then averages what the suite
measured: tendon displacements (encoders), tensions (torque sensors), the
slack estimator's configuration and the shape node's vision-measured one. It prints a table per scenario (commanded vs
estimated configuration per section, tip error in mm, tensions, slack), writes
PNG plots in the manner of Fig. 8(a)–(c) and a summary of the recorded bag.
It talks to the suite through :class:`catheter_control.ros.client.CatheterClient`;
the settle tolerance comes from the running drive's spool parameters.

Beyond the paper (issue 10), ``--feedback configuration|tip`` runs each figure's
goal again with ``method: constrained`` (every tendon taut): open loop for a
window, then the commander's ``feedback`` switched on live; the tables gain
open/closed-loop rows with the vision-measured and the TRUE (``sim/true_shape``)
tip error, settle times, tensions and slack. The **circle** (``--scenario
circle``, and part of the default run with ``--feedback``) streams tip goals at
30 Hz around a 10 mm circle about the Fig. 8 goal's tip, normal to its tangent,
one revolution in 5 s, open loop and with each feedback mode (``circle.png``).
``--robustness`` closes the loop with 100 ms of camera latency and holds it
through a 2 s camera pause. The issue's targets are printed beside the
measurements, met or NOT met.

For identification (issue 11), ``--scenario excite [--samples N] [--seed S]``
runs only a scripted excitation: N random tendon-space commands ``y``, each
with every tendon taut in the NOMINAL model (``C_m^-1 y >= 0.3 N``, at most
:data:`EXCITE_MAX_TENSION`) and within the displacement limits, the tension
directions drawn at random in each articulating section's reachable cone
(:func:`excitation_commands`). Each is sent as the configuration goal
``q = A y`` (eq. 5) with ``method: constrained``, whose least squares with
every tendon taut has ``y`` as its exact answer: the demo checks that the
commander commands ``y`` back. It waits for the spools to settle, holds
``--hold`` seconds (the camera sees the settled catheter) and goes on; it
prints a line per command and writes ``excite.csv`` (the commands with the
ROS times of their settled windows). The recorded bag is then the input of
``catheter_identify``. ``--plant-params FILE`` gives the simulated plant a
"true" catheter unlike the nominal one (``catheter_sim --plant-params``), and
``--record-topics`` keeps the bag to the topics named::

    catheter_demo --scenario excite --samples 40 --plant-params true.yaml \\
        --record-topics tendon_states,tip_measured,configuration_measured,tendon_command
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    backbone,
    bend_plane_angles,
    default_parameters_path,
    default_weights,
    load_parameters,
)
from catheter_control.identify.excitation import (
    EXCITE_DISPLACEMENTS,
    EXCITE_MAX_TENSION,
    EXCITE_MIN_TENSION,
    Excitation,
    excitation_commands,
)
from catheter_control.model.scenarios import (
    FIG9_TENSIONS,
    FIG10_ROLL_DEG,
    FIG10_TENSIONS,
    curvature_goal,
    fig8_goal,
    roll_matrix,
    rolled,
)

from catheter_control.tools.demo_plots import plot_case, plot_circle, plot_excitation, plot_roll

if TYPE_CHECKING:  # rclpy is imported when the demo runs, not for --help
    from catheter_control.ros.client import CatheterClient, TipRecord

#: configuration_command's bounds of constrained and tip goals, printed and checked against.
LIMIT_PARAMETERS = ("min_tension", "tension_limit", "min_displacement", "max_displacement", "curvature_limit",
                    "axial_strain_limit")
#: configuration_command's closed-loop parameters, printed with the run.
FEEDBACK_PARAMETERS = ("feedback_gain", "feedback_max_correction", "feedback_max_rate", "feedback_timeout",
                       "feedback_outlier_distance", "feedback_outlier_curvature")

@dataclass
class Outcome:
    """What the suite did for one goal (averages over the settled window)."""

    label: str
    goal: np.ndarray
    command: np.ndarray  # tendon_command position [m]
    command_tensions: np.ndarray  # tendon_command effort: slack-aware model tensions [N]
    unbounded_tensions: np.ndarray  # C_m^-1 y of the command: negative = would push [N]
    predicted: np.ndarray  # predicted_configuration
    measured: np.ndarray  # tendon_states position [m]
    measured_tensions: np.ndarray  # tendon_states effort [N]
    estimate: np.ndarray  # configuration_estimate
    measured_configuration: np.ndarray  # configuration_measured: the vision system's (NaN: not observable)
    vision_tip: np.ndarray | None  # the last pose of shape/path: the tip the vision system saw [m]
    slack: np.ndarray  # slack position [m]
    settle_time: float  # [s] from goal to settled


# ------------------------------------------------------------------ one goal
def run_goal(client: CatheterClient, model: BeamConfigurationModel, label: str, goal: np.ndarray, tolerance: float,
             window: float = 0.3, timeout: float = 15.0) -> Outcome:
    """Send ``goal``, wait until the spools settle on its command (within ``tolerance`` [m]), average the measurements.

    Raises
    ------
    ClientError
        Naming ``label``: the goal got no command, the drive did not settle within ``timeout`` [s], or a stream
        gave no sample in the averaging ``window`` [s].
    """
    from catheter_control.ros.client import ClientError
    from catheter_control.ros.interface import CONFIGURATION_MEASURED

    start = time.monotonic()
    try:
        client.send_goal(goal)
        command = client.wait_for_command()
        if not client.wait_until_settled(timeout, tolerance):
            raise ClientError(f"the drive did not settle on the command within {timeout} s")
        settle_time = time.monotonic() - start
        # vision arrives a while after its capture (camera latency, the fit on a loaded machine): average only
        # what was captured after the spools settled
        settled = client.now()
        if not client.wait_for_capture(settled, timeout=3.0):
            client.wait_for_messages(CONFIGURATION_MEASURED, 2, timeout=2.0)  # a shape node without tip_measured
        mean = client.average(window)
    except ClientError as exc:
        raise ClientError(f"{label}: {exc}") from None
    predicted = client.predicted_configuration()
    return Outcome(
        label=label, goal=goal, command=command.position, command_tensions=command.effort,
        unbounded_tensions=model.tensions(command.position), predicted=predicted,
        measured=mean.positions, measured_tensions=mean.tensions, estimate=mean.estimate,
        # NaN: the shape node saw no fittable cloud
        measured_configuration=(np.full(model.configuration_size, np.nan) if mean.measured_configuration is None
                                else mean.measured_configuration),
        vision_tip=mean.vision_tip, slack=mean.slack, settle_time=settle_time,
    )


# -------------------------------------------------------------------- reporting
def tip(model: BeamConfigurationModel, q: np.ndarray) -> np.ndarray:
    return backbone(model, q).tip_position


def section_table(model: BeamConfigurationModel, rows: list[tuple[str, np.ndarray]]) -> str:
    """Per section: kappa_x, kappa_z, strain, bend angle and bend plane of each labelled configuration."""
    lines = [f"  {'section':<8}{'':<22}{'kappa_x 1/m':>12}{'kappa_z 1/m':>12}{'strain':>9}{'angle deg':>11}"
             f"{'plane deg':>11}"]
    lengths = [s.length for s in model.parameters.sections]
    for i in range(1, model.n_sections):  # section 0 is the stiff shaft
        for label, q in rows:
            kx, kz, eps = q[3 * i: 3 * i + 3]
            angle = np.degrees(np.hypot(kx, kz) * lengths[i] * (1 - np.nan_to_num(eps)))
            beta = bend_plane_angles(kx, kz)
            plane = "-" if angle < 0.05 or np.isnan(beta) else f"{np.degrees(beta):.1f}"
            lines.append(f"  {i:<8}{label:<22}{kx:12.3f}{kz:12.3f}{eps:9.4f}{angle:11.2f}{plane:>11}")
    return "\n".join(lines)


def tendon_table(model: BeamConfigurationModel, outcomes: list[Outcome]) -> str:
    lines = [f"  {'tendon':<10}{'case':<12}{'command mm':>11}{'measured mm':>12}{'C^-1 y N':>10}"
             f"{'model N':>9}{'sensor N':>10}{'slack mm':>10}"]
    for j, name in enumerate(model.tendon_names):
        for o in outcomes:
            lines.append(f"  {name:<10}{o.label:<12}{o.command[j] * 1e3:11.3f}{o.measured[j] * 1e3:12.3f}"
                         f"{o.unbounded_tensions[j]:10.3f}{o.command_tensions[j]:9.3f}{o.measured_tensions[j]:10.3f}"
                         f"{o.slack[j] * 1e3:10.3f}")
    return "\n".join(lines)


def tip_lines(model: BeamConfigurationModel, outcomes: list[Outcome]) -> str:
    """Tip error to the goal; also with the goal's axial strains (not weighted by W, so not commanded)
    taken from the estimate, which leaves the error of the bending the command was asked for."""
    lines = []
    for o in outcomes:
        goal_tip, est_tip, pred_tip = tip(model, o.goal), tip(model, o.estimate), tip(model, o.predicted)
        bending_goal = o.goal.reshape(-1, 3).copy()
        bending_goal[:, 2] = o.estimate.reshape(-1, 3)[:, 2]
        bending = np.linalg.norm(est_tip - tip(model, bending_goal.ravel())) * 1e3
        seen = "n/a" if o.vision_tip is None else f"{np.linalg.norm(o.vision_tip - goal_tip) * 1e3:6.2f} mm"
        lines.append(f"  {o.label:<12} tip error to the goal: estimated {np.linalg.norm(est_tip - goal_tip) * 1e3:6.2f} mm "
                     f"({bending:5.2f} mm of it bending), vision-measured {seen}, model-predicted "
                     f"{np.linalg.norm(pred_tip - goal_tip) * 1e3:6.2f} mm; settled in {o.settle_time:.2f} s")
    return "\n".join(lines)


def bag_summary(path: Path) -> str:
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        lines = [f"  bag {path}: {reader.message_count} messages, {reader.duration * 1e-9:.1f} s, "
                 f"{len(reader.connections)} topics"]
        for c in sorted(reader.connections, key=lambda c: c.topic):
            lines.append(f"    {c.topic:<40}{c.msgtype:<40}{c.msgcount:>8}")
    return "\n".join(lines)


# ------------------------------------------------------------- closed loop (issue 10)
#: The issue's targets (§4): steady-state vision tip error on Figs. 8 and 9 [m] (also the settle threshold),
#: settle time [s], circle tracking RMS [m].
TIP_TARGET = 0.5e-3
SETTLE_TARGET = 2.0
CIRCLE_RMS_TARGET = 1e-3
#: A tendon whose estimated slack displacement exceeds this [m] is slack (configuration_command's threshold).
SLACK_THRESHOLD = 1e-6
#: The circle: radius [m], one revolution [s], goal stream rate [Hz].
CIRCLE_RADIUS = 0.01
CIRCLE_PERIOD = 5.0
CIRCLE_RATE = 30.0
#: The simulated camera's node (launcher.NODES), whose live ``latency`` [s] and ``paused`` the robustness runs set.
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

    Tip errors [m] are means of ``|tip - goal tip|`` over the open-loop window and over the hold's final
    window; settle times [s] after the switch, until the error stays below :data:`TIP_TARGET` to the end of
    the hold (inf: it did not). Tensions [N] are the torque sensors' over the whole run, slack the estimator's.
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
    open_configuration: float = float("nan")  # [1/m] vision-measured configuration error, open loop
    closed_configuration: float = float("nan")  # [1/m] ... over the hold's final window

    def max_true_after_switch(self) -> float:
        """The largest true tip error [m] with the loop closed (NaN without a sample)."""
        times, errors = self.record.true_error()
        keep = times >= self.switch
        return float(errors[keep].max()) if keep.any() else float("nan")


def mean_between(series: tuple[np.ndarray, np.ndarray], begin: float, end: float = np.inf) -> float:
    """Mean of the values of ``(times, values)`` with ``begin <= time < end`` (NaN without one)."""
    times, values = series
    keep = (times >= begin) & (times < end)
    return float(values[keep].mean()) if keep.any() else float("nan")


def settle_time(series: tuple[np.ndarray, np.ndarray], start: float, threshold: float = TIP_TARGET) -> float:
    """Time [s] after ``start`` from which every sample of ``(times, errors)`` stays below ``threshold``.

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
        raise ClientError(f"the drive did not settle on the command within {timeout} s (a drive fault, e.g. its loop "
                          f"watchdog on an overloaded machine? see logs/tendon_drive.log)")


def run_closed_loop(client: CatheterClient, model: BeamConfigurationModel, label: str, goal: np.ndarray, mode: str,
                    timing: Timing, extra_tension: float) -> ClosedLoop:
    """Command ``goal`` open loop, measure, switch ``feedback`` to ``mode`` live, measure again.

    The commander is expected on ``method: constrained`` (every tendon taut): its open-loop command is the
    starting point the loop corrects. The loop stays closed on return.

    Raises
    ------
    ClientError
        Naming ``label``: no command, no settle, a refused parameter.
    """
    from catheter_control.ros.client import ClientError

    try:
        client.set_feedback("none")  # a fresh start: no correction of an earlier goal
        client.send_goal(goal)
        settle_on_command(client, extra_tension)
        client.start_recording(goal_tip=tip(model, goal))
        opened = client.average(window=timing.open_window)
        switch = client.now()
        client.set_feedback(mode)
        client.spin_for(max(timing.hold - timing.final_window, 0.0))
        closed = client.average(window=timing.final_window)
        stop = client.now()
        client.wait_for_capture(stop)  # the frames of the hold's end are still in the vision pipeline
        record = client.stop_recording()
    except ClientError as exc:
        raise ClientError(f"{label} closed loop: {exc}") from None
    switch, stop = switch - record.start, stop - record.start
    vision, true = record.vision_error(), record.true_error()
    return ClosedLoop(
        label=label, mode=mode, open_vision=mean_between(vision, 0.0, switch),
        open_true=mean_between(true, 0.0, switch),
        closed_vision=mean_between(vision, stop - timing.final_window),
        closed_true=mean_between(true, stop - timing.final_window),
        settle_vision=settle_time(vision, switch), settle_true=settle_time(true, switch),
        max_tension=record.max_tension(), min_tension=record.min_tension(),
        slack=record.slack_tendons(SLACK_THRESHOLD), record=record, switch=switch, stop=stop,
        open_configuration=configuration_error(model, goal, opened.measured_configuration),
        closed_configuration=configuration_error(model, goal, closed.measured_configuration))


def configuration_error(model: BeamConfigurationModel, goal: np.ndarray, measured: np.ndarray | None) -> float:
    """Largest |measured - goal| [1/m] over the curvatures eq. 9 weighs (the articulating sections'), NaN without."""
    if measured is None:
        return float("nan")
    weighted = default_weights(model) > 0
    return float(np.nanmax(np.abs(np.asarray(measured) - goal)[weighted]))


def _mm(value: float) -> str:
    return "n/a" if not np.isfinite(value) else f"{value * 1e3:.2f}"


def _seconds(value: float, unit: str = "") -> str:
    return "n/a" if np.isnan(value) else ("never" if np.isinf(value) else f"{value:.2f}{unit}")


def closed_loop_table(runs: Sequence[ClosedLoop], timing: Timing) -> str:
    """Per case: open and closed loop tip error (vision and true), settle times, tensions, slack."""
    lines = [f"  closed loop: feedback '{runs[0].mode}' switched on live after {timing.open_window:g} s open loop on "
             f"the same constrained command; steady state = mean over the last {timing.final_window:g} s of "
             f"{timing.hold:g} s; settled = error below {TIP_TARGET * 1e3:g} mm from then on",
             f"  {'case':<16}{'loop':<8}{'vision tip mm':>14}{'true tip mm':>13}{'settled vision s':>18}"
             f"{'settled true s':>16}{'config 1/m':>12}{'max N':>8}{'min N':>8}  slack tendons"]
    for r in runs:
        slack = ", ".join(r.slack) or "none"
        lines.append(f"  {r.label:<16}{'open':<8}{_mm(r.open_vision):>14}{_mm(r.open_true):>13}{'-':>18}{'-':>16}"
                     f"{r.open_configuration:12.2f}{r.max_tension:8.2f}{r.min_tension:8.2f}  {slack}")
        lines.append(f"  {r.label:<16}{'closed':<8}{_mm(r.closed_vision):>14}{_mm(r.closed_true):>13}"
                     f"{_seconds(r.settle_vision):>18}{_seconds(r.settle_true):>16}{r.closed_configuration:12.2f}")
    lines.append("  config = largest |vision-measured - goal| of the articulating sections' curvatures (what "
                 "configuration feedback corrects; tip feedback trades it for the tip)")
    return "\n".join(lines)


# ----------------------------------------------------------------------- circle
@dataclass(frozen=True)
class Circle:
    """The circle scenario's goal: ``centre + radius (cos(2 pi t / period) u + sin(2 pi t / period) v)``.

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
        return self.centre + self.radius * (np.cos(phase) * self.axes[0] + np.sin(phase) * self.axes[1])


def fig8_circle(model: BeamConfigurationModel) -> Circle:
    """The 10 mm circle around the Fig. 8 goal's tip, in the plane normal to its tip tangent."""
    from catheter_control.model.tip import tip_kinematics

    kinematics = tip_kinematics(model, fig8_goal(model), jacobian=False)
    t = kinematics.tangent
    u = np.cross(t, [1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.cross(t, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    return Circle(kinematics.position, np.array([u, np.cross(t, u)]))


def circle_reachability(model: BeamConfigurationModel, circle: Circle, bounds: dict, points: int = 72) -> str:
    """Whether the model reaches every point of ``circle`` with every tendon taut (TipInverse, the commander's
    bounds), as one line: worst position error [mm] and the smallest and largest model tension on the way."""
    from catheter_control.control.task_space import TipInverse

    inverse = TipInverse(model, min_tension=bounds["min_tension"], tension_limit=bounds["tension_limit"],
                         displacement_limits=(bounds["min_displacement"], bounds["max_displacement"]),
                         curvature_limit=bounds["curvature_limit"], axial_strain_limit=bounds["axial_strain_limit"])
    worst, low, high, unreachable = 0.0, np.inf, 0.0, 0
    for t in np.arange(points) * circle.period / points:
        solution = inverse.solve(circle.point(t))
        worst = max(worst, solution.position_error)
        low, high = min(low, float(solution.tensions.min())), max(high, float(solution.tensions.max()))
        unreachable += not solution.reachable
    verdict = "every point reachable" if not unreachable else f"{unreachable} of {points} points NOT reachable"
    return (f"  model (TipInverse, tensions in [{bounds['min_tension']:g}, {bounds['tension_limit']:g}] N): {verdict}, "
            f"worst miss {worst * 1e3:.3f} mm, model tensions {low:.2f}..{high:.2f} N on the way")


@dataclass(frozen=True)
class CircleRun:
    """One revolution with one feedback mode: tip error RMS and max [m] (vision, true), tensions [N], slack."""

    mode: str
    rms_vision: float
    max_vision: float
    rms_true: float
    max_true: float
    max_tension: float
    min_tension: float
    slack: tuple[str, ...]
    record: TipRecord


def run_circle(client: CatheterClient, circle: Circle, mode: str, timing: Timing, extra_tension: float) -> CircleRun:
    """Stream the circle's tip goals at :data:`CIRCLE_RATE` for one revolution with ``feedback`` = ``mode``.

    The first point is held (``timing.circle_lead``) with the loop closed first, so each mode starts from
    its own steady state; the recording starts with the revolution (its times are from then).

    Raises
    ------
    ClientError
        No command for the first point, no settle, a refused parameter.
    """
    from catheter_control.ros.client import ClientError

    try:
        client.set_feedback("none")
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
        return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")

    def peak(e: np.ndarray) -> float:
        return float(e.max()) if e.size else float("nan")

    return CircleRun(mode, rms(vision), peak(vision), rms(true), peak(true), record.max_tension(),
                     record.min_tension(), record.slack_tendons(SLACK_THRESHOLD), record)


# ------------------------------------------------------------------- robustness
@dataclass(frozen=True)
class PauseRun:
    """A hold with the loop closed and the camera paused: true tip error [m] before, during and after."""

    before_true: float
    max_true_paused: float
    max_true_after: float
    final_vision: float
    max_tension: float
    min_tension: float
    slack: tuple[str, ...]


def run_pause(client: CatheterClient, model: BeamConfigurationModel, goal: np.ndarray, timing: Timing) -> PauseRun:
    """With the loop closed and settled on ``goal``: 1 s, then the camera paused for :data:`ROBUST_PAUSE`, then 2 s."""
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

    return PauseRun(before_true=mean_between((tt, et), 0.0, paused), max_true_paused=peak(paused, resumed),
                    max_true_after=peak(resumed, np.inf),
                    final_vision=mean_between(vision, stop - timing.final_window),
                    max_tension=record.max_tension(), min_tension=record.min_tension(),
                    slack=record.slack_tendons(SLACK_THRESHOLD))


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def target_summary(plant: str, feedback: str, closed: dict[str, list[ClosedLoop]], circles: Sequence[CircleRun],
                   robust: dict[str, object], limits: dict, timing: Timing) -> str:
    """The issue's targets (§4) beside what this run measured, each marked met / NOT met."""
    tension_limit = float(limits.get("tension_limit") or np.nan)
    where = "this run's plant" if plant == "cosserat" else "this run: the LINEAR plant, not the targets' plant"
    lines = [f"\n== targets (issue 10 §4, set for the Cosserat plant under gravity; {where}) =="]

    def row(target: str, measured: str, ok: bool) -> None:
        lines.append(f"  {target:<52}{measured:<52} {verdict(bool(ok))}")

    for key in ("fig8", "fig9"):
        for r in closed.get(key, []):
            row(f"{key}: steady-state vision tip error <= {TIP_TARGET * 1e3:g} mm",
                f"{_mm(r.closed_vision)} mm (true {_mm(r.closed_true)} mm)", r.closed_vision <= TIP_TARGET)
            row(f"{key}: settled within {SETTLE_TARGET:g} s",
                f"vision {_seconds(r.settle_vision, ' s')}, true {_seconds(r.settle_true, ' s')}",
                r.settle_vision <= SETTLE_TARGET)
    for c in circles:
        if c.mode != "none":
            row(f"circle, feedback {c.mode}: RMS <= {CIRCLE_RMS_TARGET * 1e3:g} mm",
                f"vision {_mm(c.rms_vision)} mm, true {_mm(c.rms_true)} mm", c.rms_vision <= CIRCLE_RMS_TARGET)
    runs: list[tuple[str, float, float, tuple[str, ...]]] = \
        [(r.label, r.max_tension, r.min_tension, r.slack) for rs in closed.values() for r in rs]
    runs += [(f"circle {c.mode}", c.max_tension, c.min_tension, c.slack) for c in circles]
    latency, pause = robust.get("latency"), robust.get("pause")
    if latency is not None:
        runs.append((latency.label, latency.max_tension, latency.min_tension, latency.slack))
    if pause is not None:
        runs.append(("camera pause", pause.max_tension, pause.min_tension, pause.slack))
    if runs:
        top = max(runs, key=lambda r: r[1])
        row(f"no tension beyond its limit ({tension_limit:g} N)", f"max {top[1]:.2f} N ({top[0]})",
            top[1] <= tension_limit)
        slack = [f"{label}: {', '.join(s)}" for label, _, _, s in runs if s]
        row("no slack tendon at any sample (slack estimator)", "; ".join(slack) if slack else
            f"none; lowest tension {min(r[2] for r in runs):.2f} N", not slack)
    if latency is not None:
        bound = latency.open_true + TIP_TARGET
        row(f"stable with {ROBUST_LATENCY * 1e3:g} ms camera latency",
            f"settles {_seconds(latency.settle_vision, ' s')} to {_mm(latency.closed_vision)} mm; max true "
            f"{_mm(latency.max_true_after_switch())} mm", latency.closed_vision <= TIP_TARGET
            and latency.max_true_after_switch() <= bound and latency.max_tension <= tension_limit and not latency.slack)
        lines.append(f"    (stable = converges below {TIP_TARGET * 1e3:g} mm and the true error never exceeds the "
                     f"open-loop error {_mm(latency.open_true)} mm + {TIP_TARGET * 1e3:g} mm, within the limits)")
    if pause is not None:
        worst = max(pause.max_true_paused, pause.max_true_after)
        row(f"stable with the camera paused {ROBUST_PAUSE:g} s",
            f"true {_mm(pause.before_true)} mm before, max {_mm(worst)} mm; {_mm(pause.final_vision)} mm after",
            worst <= pause.before_true + TIP_TARGET and pause.final_vision <= TIP_TARGET
            and pause.max_tension <= tension_limit and not pause.slack)
        lines.append(f"    (stable = the true error stays within {TIP_TARGET * 1e3:g} mm of its value before the "
                     f"pause and the vision error is below {TIP_TARGET * 1e3:g} mm {timing.final_window:g} s before "
                     f"the end)")
    return "\n".join(lines)


# ------------------------------------------------------------------- excitation (issue 11)
#: Hold on each settled command [s] (the camera, at 30 Hz, sees it ~15 times).
EXCITE_HOLD = 0.5
#: The commander answers a feasible constrained goal ``q = A y`` with ``y`` itself; a larger difference [m]
#: is reported (the QP's tolerance is far below this; an encoder count is 1.9e-6 m).
EXCITE_COMMAND_TOLERANCE = 1e-6


@dataclass
class ExcitationRun:
    """What the suite did with one :class:`Excitation`."""

    index: int
    excitation: Excitation
    command: np.ndarray  # the commander's tendon_command [m] once settled
    settled: bool
    settle_time: float  # [s] from goal to settled (inf: not within the timeout)
    window: tuple[float, float]  # ROS times [s] of the hold (the settled window)
    measured: np.ndarray | None  # mean encoder displacements [m] over the hold
    measured_tensions: np.ndarray | None  # mean torque-sensor tensions [N]
    vision_tip: np.ndarray | None  # mean vision tip [m] over the hold


def run_excitation(client: CatheterClient, model: BeamConfigurationModel, excitations: Sequence[Excitation],
                   hold: float, say, timeout: float = 10.0) -> list[ExcitationRun]:
    """Send every excitation as ``q = A y`` (commander on ``method: constrained``), settle, hold ``hold`` [s].

    A command that does not settle within ``timeout`` [s] is reported and skipped (the next one is sent): on a
    "true" catheter unlike the model the servo's droop can exceed the model's tolerance; the identification's
    own settle detector decides what is settled in the bag.
    """
    from catheter_control.ros.client import ClientError

    say(f"  {'#':>3}  {'command y mm':<34}{'|cmd-y| um':>11}{'model N min/max':>17}{'settled s':>11}"
        f"{'vision tip mm':>28}{'model tip err mm':>18}")
    runs = []
    for i, ex in enumerate(excitations):
        start = time.monotonic()
        client.send_goal(ex.configuration)
        client.wait_for_command()
        tolerance = client.settle_tolerance(ex.tensions, margin=1.5, extra_tension=1.0, counts=5)
        settled = client.wait_until_settled(timeout, tolerance)
        settle = time.monotonic() - start if settled else float("inf")
        command = client.latest_command().position
        begin = client.now()
        client.wait_for_capture(begin, timeout=3.0)  # a frame of the settled catheter, not of its motion
        try:
            mean = client.average(window=hold)
        except ClientError as exc:
            say(f"  {i:3d}  no averages over the hold: {exc}")
            mean = None
        end = client.now()
        run = ExcitationRun(i, ex, command, settled, settle, (begin, end),
                            None if mean is None else mean.positions, None if mean is None else mean.tensions,
                            None if mean is None else mean.vision_tip)
        runs.append(run)
        ys = " ".join(f"{v * 1e3:7.3f}" for v in ex.displacements)
        vision = "n/a" if run.vision_tip is None else " ".join(f"{v * 1e3:8.2f}" for v in run.vision_tip)
        err = "n/a" if run.vision_tip is None or run.measured is None else \
            f"{np.linalg.norm(nominal_tip(model, run.measured) - run.vision_tip) * 1e3:.2f}"
        say(f"  {i:3d}  {ys:<34}{np.abs(command - ex.displacements).max() * 1e6:11.2f}"
            f"{ex.tensions.min():8.2f}/{ex.tensions.max():<8.2f}{_seconds(settle):>11}{vision:>28}{err:>18}")
    return runs


def nominal_tip(model: BeamConfigurationModel, encoder_displacements: np.ndarray) -> np.ndarray:
    """The distal tip [m] ``model`` gives for encoder readings: ``q = A (y_enc - offset)`` (eq. 5, slack ignored)."""
    return tip(model, model.forward_kinematics(model.model_displacements(encoder_displacements)))


def excitation_summary(model: BeamConfigurationModel, runs: Sequence[ExcitationRun]) -> str:
    """Settled count, whether the commander commanded y back, bend-direction coverage, nominal-model tip error."""
    settled = [r for r in runs if r.settled]
    worst = max(float(np.abs(r.command - r.excitation.displacements).max()) for r in runs)
    lines = [f"  {len(settled)} of {len(runs)} commands settled; the commander commanded y back to "
             f"{worst * 1e6:.3f} um ({'ok' if worst <= EXCITE_COMMAND_TOLERANCE else 'NOT: method constrained?'}, "
             f"tolerance {EXCITE_COMMAND_TOLERANCE * 1e6:g} um)"]
    for i in range(1, model.n_sections):
        planes = [np.degrees(bend_plane_angles(*r.excitation.configuration[3 * i: 3 * i + 2])) for r in runs]
        kappa = [np.hypot(*r.excitation.configuration[3 * i: 3 * i + 2]) for r in runs]
        lines.append(f"  section {i}: bend planes {np.nanmin(planes):.1f}..{np.nanmax(planes):.1f} deg, "
                     f"|kappa| {min(kappa):.2f}..{max(kappa):.2f} 1/m")
    errors = [np.linalg.norm(nominal_tip(model, r.measured) - r.vision_tip)
              for r in settled if r.vision_tip is not None and r.measured is not None]
    if errors:
        lines.append(f"  nominal model (q = A y of the encoder readings) vs the vision tip: mean "
                     f"{np.mean(errors) * 1e3:.2f} mm, max {np.max(errors) * 1e3:.2f} mm over {len(errors)} settled "
                     f"commands (vision noise included; slack ignored)")
    return "\n".join(lines)


def write_excitation_csv(model: BeamConfigurationModel, runs: Sequence[ExcitationRun], path: Path) -> None:
    """One row per command: index, settled, the hold's ROS times [s], y [m], nominal tensions [N], q."""
    names = list(model.tendon_names)
    header = (["index", "settled", "hold_start", "hold_end"] + [f"y_{n}" for n in names]
              + [f"tension_{n}" for n in names] + [f"q_{k}" for k in range(model.configuration_size)])
    rows = [",".join(header)]
    for r in runs:
        values = ([r.index, int(r.settled), f"{r.window[0]:.9f}", f"{r.window[1]:.9f}"]
                  + [f"{v:.9g}" for v in r.excitation.displacements] + [f"{v:.9g}" for v in r.excitation.tensions]
                  + [f"{v:.9g}" for v in r.excitation.configuration])
        rows.append(",".join(str(v) for v in values))
    path.write_text("\n".join(rows) + "\n")


def recorder_topics(names: str) -> list[str]:
    """``bag_recorder``'s ``topics`` of a comma-separated list of interface topic names, with their types.

    Raises
    ------
    ValueError
        Naming a topic that is not one of the interface's.
    """
    from catheter_control.ros.interface import TOPICS

    known = {t.name: t for t in TOPICS}
    chosen = [n.strip() for n in names.split(",") if n.strip()]
    unknown = [n for n in chosen if n not in known]
    if unknown or not chosen:
        raise ValueError(f"--record-topics: expected a comma-separated list of {', '.join(known)}; got "
                         f"{', '.join(unknown) or 'none'}")
    return [f"{n}:{known[n].type_name}" for n in chosen]


# ------------------------------------------------------------------------ main
def main(argv: Sequence[str] | None = None) -> int:
    from catheter_control.ros.client import FEEDBACK_MODES, CatheterClient
    from catheter_control.ros.interface import (
        CONFIGURATION_COMMAND,
        CONFIGURATION_GOAL,
        PREDICTED_CONFIGURATION,
        SLACK,
        TENDON_COMMAND,
    )
    from catheter_control.tools.launcher import NAMESPACE, NODES, Suite, suite_environment

    parser = argparse.ArgumentParser(prog="catheter_demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)")
    parser.add_argument("--plant", choices=("linear", "cosserat"), default="linear",
                        help="simulated catheter: the paper's beam model (default) or a Cosserat rod under gravity,"
                             " which the linear inverse does not model: the vision columns then show what it leaves")
    parser.add_argument("--feedback", choices=FEEDBACK_MODES, default="none",
                        help="also run each figure's goal closed loop (method constrained, this feedback switched on "
                             "live after an open-loop window) and the circle; default none: the paper's open loop only")
    parser.add_argument("--scenario", choices=("all", "paper", "circle", "excite"), default="all",
                        help="paper: Figs. 8-10; circle: a 10 mm circle of tip goals streamed at 30 Hz, open loop, "
                             "configuration and tip feedback; excite: random taut tendon-space commands, each "
                             "settled and held (an identification bag); all (default): the paper, and the circle "
                             "with --feedback")
    parser.add_argument("--samples", type=int, default=40, help="excite: number of commands (default 40)")
    parser.add_argument("--seed", type=int, default=0, help="excite: seed of the random commands (default 0)")
    parser.add_argument("--hold", type=float, default=EXCITE_HOLD,
                        help=f"excite: hold on each settled command [s] (default {EXCITE_HOLD:g})")
    parser.add_argument("--plant-params", metavar="FILE",
                        help="a parameter file for tendon_drive only (after --params): the simulated plant's "
                             "'true' catheter (catheter.*, its tendon_zero_offsets = the encoder zero errors); "
                             "the other nodes and the "
                             "demo keep the nominal model of --params")
    parser.add_argument("--record-topics", metavar="T1,T2,...",
                        help="record only these topics (names in the namespace, e.g. tendon_states,tip_measured); "
                             "default every topic")
    parser.add_argument("--robustness", action="store_true",
                        help="with --feedback: the loop with 100 ms of camera latency and with the camera paused 2 s")
    parser.add_argument("--quick", action="store_true",
                        help="short closed-loop holds and Fig. 10 closed loop at 0 deg only (a check, not the targets)")
    parser.add_argument("--output", metavar="DIR", default="demo_output",
                        help="folder for the run's bag, logs, plots and report (default demo_output/)")
    args = parser.parse_args(argv)
    if args.robustness and args.feedback == "none":
        parser.error("--robustness needs --feedback configuration or tip (it tests the closed loop)")
    if args.scenario == "excite" and (args.feedback != "none" or args.robustness):
        parser.error("--scenario excite runs open loop (the identification's data): no --feedback, --robustness")
    if args.samples < 1 or not args.hold > 0:
        parser.error(f"--samples: expected >= 1, got {args.samples}; --hold: expected > 0 s, got {args.hold}")
    recorded: set[str] | None = None
    node_parameters: dict[str, dict[str, str]] = {"tendon_drive": {"plant": args.plant}}
    if args.record_topics is not None:
        try:
            topics = recorder_topics(args.record_topics)
        except ValueError as exc:
            parser.error(str(exc))
        recorded = {t.split(":")[0] for t in topics}
        node_parameters["bag_recorder"] = {"topics": "[" + ", ".join(f'"{t}"' for t in topics) + "]"}  # YAML
    assert SIM_CAMERA in NODES
    timing = QUICK if args.quick else FULL
    paper = args.scenario in ("all", "paper")  # (excite: nothing but the excitation)
    circle_run = args.scenario == "circle" or (args.scenario == "all" and args.feedback != "none")
    excite = args.scenario == "excite"
    try:
        params_file = Path(args.params) if args.params else default_parameters_path()
        model = BeamConfigurationModel(load_parameters(params_file))
    except (ValueError, FileNotFoundError) as exc:
        print(f"catheter_demo: error: {exc}", file=sys.stderr)
        return 2
    run_dir = Path(args.output) / dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    run_dir.mkdir(parents=True, exist_ok=False)
    os.environ.update(suite_environment())  # this process joins the suite's loopback-only domain
    report: list[str] = []
    began = time.monotonic()

    def say(text: str = "") -> None:
        print(text, flush=True)
        report.append(text)

    say(f"catheter_demo: simulated suite in {NAMESPACE}, ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, "
        f"output {run_dir}")
    say(f"plant: {args.plant}" + (" (Cosserat rod, gravity -9.81 m/s^2 along -z of catheter_base, rod.* parameters;"
                                  " 'vision' is the rod's shape as the camera sees it)" if args.plant == "cosserat"
                                  else " (the slack-aware beam model of the paper)"))
    if args.plant_params:
        say(f"plant parameters: {args.plant_params} (tendon_drive only: its plant's true catheter; every other node "
            f"and the tables use the nominal {params_file})")
    try:
        suite = Suite(params_file, record=run_dir / "bag", log_dir=run_dir / "logs", node_parameters=node_parameters,
                      plant_params_file=args.plant_params).start()
    except ValueError as exc:
        print(f"catheter_demo: error: {exc}", file=sys.stderr)
        return 2
    client = None
    status = 0
    closed: dict[str, list[ClosedLoop]] = {}
    circles: list[CircleRun] = []
    robust: dict[str, object] = {}
    limits: dict = {}
    try:
        client = CatheterClient(NAMESPACE, node_name="catheter_demo", tendon_names=model.tendon_names)
        # the recorder must be subscribed too before the first goal: nothing of the run may miss the bag
        # (goal: commander + recorder; command: drive, slack estimator, recorder; the client's own included)
        def by(topic, count: int):  # count with the recorder: one less where it does not record the topic
            return topic, count - (recorded is not None and topic.name not in recorded)

        client.wait_for_suite(subscribers=(by(CONFIGURATION_GOAL, 2), by(PREDICTED_CONFIGURATION, 2),
                                           by(TENDON_COMMAND, 3), by(SLACK, 2)))
        answer = client.enable()
        if not answer.success:
            raise RuntimeError(f"tendon_drive refused to enable: {answer.message}")
        spool = client.spool_parameters()  # the running drive's, as the parameter file set them
        say(f"spools: r = {spool.spool_radius * 1e3:g} mm, kp = {spool.kp:g} N m/rad, "
            f"{spool.encoder_counts_per_rev} counts/rev (from {NAMESPACE}/tendon_drive's parameters)")
        ik = InverseKinematics(model)
        # a rod under gravity needs up to ~1 N more than the model predicts
        extra_tension = 1.0 if args.plant == "cosserat" else 0.0
        closing = args.feedback != "none" or circle_run
        if closing:
            limits = client.get_parameters(CONFIGURATION_COMMAND, LIMIT_PARAMETERS)
            gains = client.get_parameters(CONFIGURATION_COMMAND, FEEDBACK_PARAMETERS)
            say("closed loop: method constrained, tensions in [{min_tension:g}, {tension_limit:g}] N, displacements in "
                "[{min_displacement:g}, {max_displacement:g}] m; ".format(**limits)
                + ", ".join(f"{k} {v:g}" for k, v in gains.items() if isinstance(v, (int, float))))

        def tolerance(goal: np.ndarray) -> float:
            # PD without integrator: y_d - y = r^2 T / kp, plus encoder counts (sim/spool.py), with the
            # running drive's r and kp; 20 % margin on T
            tau = ik.solve(goal).predicted.tensions
            return client.settle_tolerance(tau, margin=1.2, extra_tension=extra_tension, counts=5)

        def closed_loop(label: str, goal: np.ndarray) -> ClosedLoop:
            client.set_method("constrained")
            try:
                return run_closed_loop(client, model, label, goal, args.feedback, timing, extra_tension)
            finally:
                client.set_feedback("none")
                client.set_method("weighted_pinv")

        if paper:
            # Fig. 8 -------------------------------------------------------
            goal = fig8_goal(model)
            decoupled = run_goal(client, model, "decoupled", goal, tolerance(goal))
            client.set_method("geometric")
            coupled = run_goal(client, model, "coupled", goal, tolerance(goal) + 2e-4)
            client.set_method("constrained")
            taut = run_goal(client, model, "taut", goal, tolerance(goal))
            client.set_method("weighted_pinv")
            say("\n== Fig. 8: proximal section straight, distal flexed 90 deg towards +z ==")
            say("decoupled = inverse kinematics eq. 9, W = diag(0,0,0,1,1,0,1,1,0); coupled = geometric y = D^T L0 q; "
                "taut = method constrained (eq. 9's least squares, every tendon >= 0.2 N)")
            say(section_table(model, [("goal", goal), ("decoupled estimated", decoupled.estimate),
                                      ("decoupled vision", decoupled.measured_configuration),
                                      ("coupled estimated", coupled.estimate),
                                      ("coupled vision", coupled.measured_configuration),
                                      ("taut estimated", taut.estimate),
                                      ("taut vision", taut.measured_configuration)]))
            say(tendon_table(model, [decoupled, coupled, taut]))
            say(tip_lines(model, [decoupled, coupled, taut]))
            if args.feedback != "none":
                closed["fig8"] = [closed_loop("fig8", goal)]
                say(closed_loop_table(closed["fig8"], timing))
            plot_case(model, [decoupled, coupled], "Fig. 8: decoupled vs coupled", run_dir / "fig8.png")

            # Fig. 9 -------------------------------------------------------
            goal = curvature_goal(model, FIG9_TENSIONS)
            fig9 = run_goal(client, model, "fig9", goal, tolerance(goal))
            say("\n== Fig. 9: both sections bending in different planes with different curvatures ==")
            say(section_table(model, [("goal", goal), ("estimated", fig9.estimate),
                                      ("vision", fig9.measured_configuration)]))
            say(tendon_table(model, [fig9]))
            say(tip_lines(model, [fig9]))
            if args.feedback != "none":
                closed["fig9"] = [closed_loop("fig9", goal)]
                say(closed_loop_table(closed["fig9"], timing))
            plot_case(model, [fig9], "Fig. 9: two planes, two curvatures", run_dir / "fig9.png")

            # Fig. 10 ------------------------------------------------------
            base = curvature_goal(model, FIG10_TENSIONS)
            angles = np.radians(FIG10_ROLL_DEG)
            rolls = [run_goal(client, model, f"roll {np.degrees(a):+.0f}", rolled(base, a),
                              tolerance(rolled(base, a))) for a in angles]
            say("\n== Fig. 10: pure roll, constant curvatures, bend planes rotating together "
                f"({FIG10_ROLL_DEG[0]}..{FIG10_ROLL_DEG[-1]} deg, the 4-tendon workspace) ==")
            say(f"  {'roll deg':>9}{'plane 1 goal/est':>20}{'plane 2 goal/est':>20}{'tip err mm':>12}"
                f"{'world drift mm':>16}{'slack tendons':>16}")
            start = None
            for a, o in zip(angles, rolls):
                world_tip = roll_matrix(-a) @ tip(model, o.estimate)
                start = world_tip if start is None else start
                planes = [(np.degrees(bend_plane_angles(*o.goal[3 * i: 3 * i + 2])),
                           np.degrees(bend_plane_angles(*o.estimate[3 * i: 3 * i + 2]))) for i in (1, 2)]
                slack = ", ".join(n for n, s in zip(model.tendon_names, o.slack) if s > 1e-6) or "none"
                say(f"  {np.degrees(a):9.0f}{planes[0][0]:11.1f}/{planes[0][1]:<8.1f}{planes[1][0]:11.1f}/"
                    f"{planes[1][1]:<8.1f}{np.linalg.norm(tip(model, o.estimate) - tip(model, o.goal)) * 1e3:12.2f}"
                    f"{np.linalg.norm(world_tip - start) * 1e3:16.2f}{slack:>16}")
            if args.feedback != "none":
                chosen = [a for a in angles if timing.rolls is None or
                          any(abs(np.degrees(a) - r) < 1e-9 for r in timing.rolls)]
                closed["fig10"] = [closed_loop(f"roll {np.degrees(a):+.0f}", rolled(base, a)) for a in chosen]
                say(closed_loop_table(closed["fig10"], timing))
            plot_roll(model, angles, rolls, run_dir / "fig10.png")

        # circle ---------------------------------------------------------------
        if circle_run:
            circle = fig8_circle(model)
            say(f"\n== circle: {circle.radius * 1e3:g} mm around the Fig. 8 goal's tip "
                f"({', '.join(f'{v * 1e3:.1f}' for v in circle.centre)}) mm, in the plane normal to its tip tangent; "
                f"tip goals at {CIRCLE_RATE:g} Hz, one revolution in {circle.period:g} s ==")
            say(circle_reachability(model, circle, limits))
            client.set_method("constrained")
            try:
                for mode in FEEDBACK_MODES:
                    circles.append(run_circle(client, circle, mode, timing, extra_tension))
            finally:
                client.set_feedback("none")
                client.set_method("weighted_pinv")
            say(f"  {'feedback':<15}{'RMS vision mm':>14}{'max vision mm':>14}{'RMS true mm':>12}{'max true mm':>12}"
                f"{'max N':>8}{'min N':>8}  slack tendons")
            for c in circles:
                say(f"  {c.mode:<15}{_mm(c.rms_vision):>14}{_mm(c.max_vision):>14}{_mm(c.rms_true):>12}"
                    f"{_mm(c.max_true):>12}{c.max_tension:8.2f}{c.min_tension:8.2f}  {', '.join(c.slack) or 'none'}")
            plot_circle([(c.mode, c.record) for c in circles], circle.centre, circle.axes, circle.radius,
                        circle.period, run_dir / "circle.png")

        # excitation (issue 11) --------------------------------------------------
        if excite:
            limits = client.get_parameters(CONFIGURATION_COMMAND, LIMIT_PARAMETERS)
            bounds = dict(min_tension=max(EXCITE_MIN_TENSION, limits["min_tension"]),
                          max_tension=min(EXCITE_MAX_TENSION, limits["tension_limit"]),
                          min_displacement=max(EXCITE_DISPLACEMENTS[0], limits["min_displacement"]),
                          max_displacement=min(EXCITE_DISPLACEMENTS[1], limits["max_displacement"]),
                          curvature_limit=limits["curvature_limit"], axial_strain_limit=limits["axial_strain_limit"])
            excitations = excitation_commands(model, args.samples, args.seed, **bounds)
            say(f"\n== excite: {args.samples} random tendon-space commands (seed {args.seed}), every tendon taut in "
                f"the nominal model: tensions in [{bounds['min_tension']:g}, {bounds['max_tension']:g}] N, "
                f"displacements in [{bounds['min_displacement']:g}, {bounds['max_displacement']:g}] m; sent as "
                f"q = A y with method constrained; settle, hold {args.hold:g} s ==")
            client.set_method("constrained")
            try:
                runs = run_excitation(client, model, excitations, args.hold, say)
            finally:
                client.set_method("weighted_pinv")
            say(excitation_summary(model, runs))
            write_excitation_csv(model, runs, run_dir / "excite.csv")
            plot_excitation(model, runs, run_dir / "excite.png")
            say(f"  commands and their settled windows: {run_dir / 'excite.csv'}; identify with: catheter_identify "
                f"{run_dir / 'bag'} --params {params_file} --out fitted.yaml")

        # robustness -----------------------------------------------------------
        if args.robustness:
            goal = fig8_goal(model)
            say(f"\n== robustness: Fig. 8 goal, feedback {args.feedback} ==")
            client.set_method("constrained")
            try:
                client.set_parameters(SIM_CAMERA, {"latency": ROBUST_LATENCY})
                try:
                    latency = run_closed_loop(client, model, f"latency {ROBUST_LATENCY * 1e3:g} ms", goal,
                                              args.feedback, timing, extra_tension)
                finally:
                    client.set_parameters(SIM_CAMERA, {"latency": 0.0})
                robust["latency"] = latency
                say(closed_loop_table([latency], timing))
                pause = run_pause(client, model, goal, timing)  # the loop is still closed and settled
                robust["pause"] = pause
            finally:
                client.set_feedback("none")
                client.set_method("weighted_pinv")
            say(f"  camera paused {ROBUST_PAUSE:g} s during a closed-loop hold: true tip error "
                f"{_mm(pause.before_true)} mm before, at most {_mm(pause.max_true_paused)} mm paused, at most "
                f"{_mm(pause.max_true_after)} mm in the 2 s after; vision {_mm(pause.final_vision)} mm at the end; "
                f"tensions {pause.min_tension:.2f}..{pause.max_tension:.2f} N; "
                f"slack: {', '.join(pause.slack) or 'none'}")

        if closed or circles or robust:
            say(target_summary(args.plant, args.feedback, closed, circles, robust, limits, timing))
    except RuntimeError as exc:
        print(f"catheter_demo: error: {exc}", file=sys.stderr)
        status = 1
    finally:
        if client is not None:
            client.close()
        codes = suite.stop()
    if any(codes.values()):
        print(f"catheter_demo: a node did not stop cleanly: {codes} (see {run_dir / 'logs'})", file=sys.stderr)
        status = status or 1
    say("\n== recorded ==")
    say(bag_summary(run_dir / "bag") if (run_dir / "bag").exists() else
        f"  no bag: the recorder did not start (see {run_dir / 'logs' / 'bag_recorder.log'})")
    say(f"  plots: {', '.join(str(p) for p in sorted(run_dir.glob('*.png')))}")
    say(f"  wall time: {time.monotonic() - began:.1f} s")
    (run_dir / "report.txt").write_text("\n".join(report) + "\n")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
