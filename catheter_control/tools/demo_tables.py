"""What the demo measures for one goal on the suite, and the tables it prints of it.

:class:`Outcome` is one goal's settled averages (:func:`run_goal` sends the goal and waits for
the spools to settle on its command); the table functions turn outcomes into the demo's printed
rows: per section (configuration), per tendon (displacements, tensions, slack), tip errors, the
Fig. 10 roll angles and the recorded bag.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from catheter_control.model import BeamConfigurationModel, bend_plane_angles
from catheter_control.model.scenarios import roll_matrix
from catheter_control.tools.demo_closed_loop import tip

if TYPE_CHECKING:  # rclpy is imported when the demo runs, not for --help
    from catheter_control.ros.client import CatheterClient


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
    measured_configuration: (
        np.ndarray
    )  # configuration_measured: the vision system's (NaN: not observable)
    vision_tip: np.ndarray | None  # the last pose of shape/path: the tip the vision system saw [m]
    slack: np.ndarray  # slack position [m]
    settle_time: float  # [s] from goal to settled
    vision_shape: np.ndarray | None = (
        None  # shape/path points (N, 3) [m]: the backbone the camera saw
    )
    true_shape: np.ndarray | None = (
        None  # sim/true_shape points (N, 3) [m]: the simulated plant's backbone
    )


# ------------------------------------------------------------------ one goal
def run_goal(
    client: CatheterClient,
    model: BeamConfigurationModel,
    label: str,
    goal: np.ndarray,
    tolerance: float,
    window: float = 0.3,
    timeout: float = 15.0,
) -> Outcome:
    """Send ``goal``, wait until the spools settle on its command (within ``tolerance`` [m]),
    average the measurements.

    Raises
    ------
    ClientError
        Naming ``label``: the goal got no command, the drive did not settle within ``timeout`` [s],
        or a stream gave no sample in the averaging ``window`` [s].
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
        # vision arrives a while after its capture (camera latency, the fit on a loaded machine):
        # average only what was captured after the spools settled
        settled = client.now()
        if not client.wait_for_capture(settled, timeout=3.0):
            client.wait_for_messages(
                CONFIGURATION_MEASURED, 2, timeout=2.0
            )  # a shape node without tip_measured
        mean = client.average(window)
    except ClientError as exc:
        raise ClientError(f"{label}: {exc}") from None
    predicted = client.predicted_configuration()
    vision_shape, true_shape = client.shape_path(), client.true_shape()
    return Outcome(
        label=label,
        goal=goal,
        command=command.position,
        command_tensions=command.effort,
        unbounded_tensions=model.tensions(command.position),
        predicted=predicted,
        measured=mean.positions,
        measured_tensions=mean.tensions,
        estimate=mean.estimate,
        # NaN: the shape node saw no fittable cloud
        measured_configuration=(
            np.full(model.configuration_size, np.nan)
            if mean.measured_configuration is None
            else mean.measured_configuration
        ),
        vision_tip=mean.vision_tip,
        slack=mean.slack,
        settle_time=settle_time,
        vision_shape=None if vision_shape is None else vision_shape[0],
        true_shape=None if true_shape is None else true_shape[0],
    )


# -------------------------------------------------------------------- reporting
def section_table(model: BeamConfigurationModel, rows: list[tuple[str, np.ndarray]]) -> str:
    """Per section: kappa_x, kappa_z, strain, bend angle and bend plane of each labelled
    configuration."""
    lines = [
        "  "
        f"{'section':<8}{'':<22}{'kappa_x 1/m':>12}{'kappa_z 1/m':>12}{'strain':>9}"
        f"{'angle deg':>11}"
        f"{'plane deg':>11}"
    ]
    lengths = [s.length for s in model.parameters.sections]
    for i in range(1, model.n_sections):  # section 0 is the stiff shaft
        for label, q in rows:
            kx, kz, eps = q[3 * i : 3 * i + 3]
            angle = np.degrees(np.hypot(kx, kz) * lengths[i] * (1 - np.nan_to_num(eps)))
            # NaN: the vision system could not observe the section (no plane to name)
            beta = bend_plane_angles(kx, kz) if np.isfinite([kx, kz]).all() else np.nan
            plane = "-" if angle < 0.05 or np.isnan(beta) else f"{np.degrees(beta):.1f}"
            lines.append(
                f"  {i:<8}{label:<22}{kx:12.3f}{kz:12.3f}{eps:9.4f}{angle:11.2f}{plane:>11}"
            )
    return "\n".join(lines)


def tendon_table(model: BeamConfigurationModel, outcomes: list[Outcome]) -> str:
    lines = [
        f"  {'tendon':<10}{'case':<12}{'command mm':>11}{'measured mm':>12}{'C^-1 y N':>10}"
        f"{'model N':>9}{'sensor N':>10}{'slack mm':>10}"
    ]
    for j, name in enumerate(model.tendon_names):
        for o in outcomes:
            lines.append(
                f"  {name:<10}{o.label:<12}{o.command[j] * 1e3:11.3f}{o.measured[j] * 1e3:12.3f}"
                f"{o.unbounded_tensions[j]:10.3f}{o.command_tensions[j]:9.3f}"
                f"{o.measured_tensions[j]:10.3f}"
                f"{o.slack[j] * 1e3:10.3f}"
            )
    return "\n".join(lines)


def tip_lines(model: BeamConfigurationModel, outcomes: list[Outcome]) -> str:
    """Tip error to the goal; also with the goal's axial strains (not weighted by W, so not
    commanded)
    taken from the estimate, which leaves the error of the bending the command was asked for."""
    lines = []
    for o in outcomes:
        goal_tip, est_tip, pred_tip = (
            tip(model, o.goal),
            tip(model, o.estimate),
            tip(model, o.predicted),
        )
        bending_goal = o.goal.reshape(-1, 3).copy()
        bending_goal[:, 2] = o.estimate.reshape(-1, 3)[:, 2]
        bending = np.linalg.norm(est_tip - tip(model, bending_goal.ravel())) * 1e3
        seen = (
            "n/a"
            if o.vision_tip is None
            else f"{np.linalg.norm(o.vision_tip - goal_tip) * 1e3:6.2f} mm"
        )
        lines.append(
            f"  {o.label:<12} tip error to the goal: estimated "
            f"{np.linalg.norm(est_tip - goal_tip) * 1e3:6.2f} mm "
            f"({bending:5.2f} mm of it bending), vision-measured {seen}, model-predicted "
            f"{np.linalg.norm(pred_tip - goal_tip) * 1e3:6.2f} mm; settled in "
            f"{o.settle_time:.2f} s"
        )
    return "\n".join(lines)


def bag_summary(path: Path) -> str:
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        lines = [
            f"  bag {path}: {reader.message_count} messages, {reader.duration * 1e-9:.1f} s, "
            f"{len(reader.connections)} topics"
        ]
        for c in sorted(reader.connections, key=lambda c: c.topic):
            lines.append(f"    {c.topic:<40}{c.msgtype:<40}{c.msgcount:>8}")
    return "\n".join(lines)


def roll_table(model: BeamConfigurationModel, angles: np.ndarray, rolls: Sequence[Outcome]) -> str:
    """Fig. 10 per roll angle: bend planes commanded/estimated, tip error, world-frame tip drift,
    slack."""
    lines = [
        f"  {'roll deg':>9}{'plane 1 goal/est':>20}{'plane 2 goal/est':>20}{'tip err mm':>12}"
        f"{'world drift mm':>16}{'slack tendons':>16}"
    ]
    start = None
    for a, o in zip(angles, rolls):
        world_tip = roll_matrix(-a) @ tip(model, o.estimate)
        start = world_tip if start is None else start
        planes = [
            (
                np.degrees(bend_plane_angles(*o.goal[3 * i : 3 * i + 2])),
                np.degrees(bend_plane_angles(*o.estimate[3 * i : 3 * i + 2])),
            )
            for i in (1, 2)
        ]
        slack = ", ".join(n for n, s in zip(model.tendon_names, o.slack) if s > 1e-6) or "none"
        lines.append(
            f"  {np.degrees(a):9.0f}{planes[0][0]:11.1f}/{planes[0][1]:<8.1f}{planes[1][0]:11.1f}/"
            f"{planes[1][1]:<8.1f}"
            f"{np.linalg.norm(tip(model, o.estimate) - tip(model, o.goal)) * 1e3:12.2f}"
            f"{np.linalg.norm(world_tip - start) * 1e3:16.2f}{slack:>16}"
        )
    return "\n".join(lines)
