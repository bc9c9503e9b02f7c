"""``catheter_demo --scenario excite``: random taut tendon-space commands, each settled and held.

The recorded bag is the input of ``catheter_identify``; :func:`run_excitation` sends the
commands (:func:`~catheter_control.identify.excitation.excitation_commands`) and the rest
reports them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from catheter_control.identify.excitation import Excitation
from catheter_control.model import BeamConfigurationModel, bend_plane_angles
from catheter_control.tools.demo_closed_loop import seconds_text, tip

if TYPE_CHECKING:  # rclpy is imported when the demo runs, not for --help
    from catheter_control.ros.client import CatheterClient

#: Hold on each settled command [s] (the camera, at 30 Hz, sees it ~15 times).
EXCITE_HOLD = 0.5
#: The commander answers a feasible constrained goal ``q = A y`` with ``y`` itself; a larger
#: difference [m] is reported (the QP's tolerance is far below this; an encoder count is 1.9e-6 m).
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


def run_excitation(
    client: CatheterClient,
    model: BeamConfigurationModel,
    excitations: Sequence[Excitation],
    hold: float,
    say,
    timeout: float = 10.0,
) -> list[ExcitationRun]:
    """Send every excitation as ``q = A y`` (commander on ``method: constrained``), settle, hold
    ``hold`` [s].

    A command that does not settle within ``timeout`` [s] is reported and skipped (the next one is
    sent): on a "true" catheter unlike the model the servo's droop can exceed the model's
    tolerance; the identification's own settle detector decides what is settled in the bag.
    """
    from catheter_control.ros.client import ClientError

    say(
        f"  {'#':>3}  "
        f"{'command y mm':<34}{'|cmd-y| um':>11}{'model N min/max':>17}{'settled s':>11}"
        f"{'vision tip mm':>28}{'model tip err mm':>18}"
    )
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
        client.wait_for_capture(
            begin, timeout=3.0
        )  # a frame of the settled catheter, not of its motion
        try:
            mean = client.average(window=hold)
        except ClientError as exc:
            say(f"  {i:3d}  no averages over the hold: {exc}")
            mean = None
        end = client.now()
        run = ExcitationRun(
            i,
            ex,
            command,
            settled,
            settle,
            (begin, end),
            None if mean is None else mean.positions,
            None if mean is None else mean.tensions,
            None if mean is None else mean.vision_tip,
        )
        runs.append(run)
        ys = " ".join(f"{v * 1e3:7.3f}" for v in ex.displacements)
        vision = (
            "n/a"
            if run.vision_tip is None
            else " ".join(f"{v * 1e3:8.2f}" for v in run.vision_tip)
        )
        err = (
            "n/a"
            if run.vision_tip is None or run.measured is None
            else f"{np.linalg.norm(nominal_tip(model, run.measured) - run.vision_tip) * 1e3:.2f}"
        )
        say(
            f"  {i:3d}  {ys:<34}{np.abs(command - ex.displacements).max() * 1e6:11.2f}"
            f"{ex.tensions.min():8.2f}/{ex.tensions.max():<8.2f}{seconds_text(settle):>11}"
            f"{vision:>28}{err:>18}"
        )
    return runs


def nominal_tip(model: BeamConfigurationModel, encoder_displacements: np.ndarray) -> np.ndarray:
    """The distal tip [m] ``model`` gives for encoder readings: ``q = A (y_enc - offset)`` (eq. 5,
    slack ignored)."""
    return tip(model, model.forward_kinematics(model.model_displacements(encoder_displacements)))


def excitation_summary(model: BeamConfigurationModel, runs: Sequence[ExcitationRun]) -> str:
    """Settled count, whether the commander commanded y back, bend-direction coverage,
    nominal-model tip error."""
    settled = [r for r in runs if r.settled]
    worst = max(float(np.abs(r.command - r.excitation.displacements).max()) for r in runs)
    lines = [
        f"  {len(settled)} of {len(runs)} commands settled; the commander commanded y back to "
        f"{worst * 1e6:.3f} um "
        f"({'ok' if worst <= EXCITE_COMMAND_TOLERANCE else 'NOT: method constrained?'}, "
        f"tolerance {EXCITE_COMMAND_TOLERANCE * 1e6:g} um)"
    ]
    for i in range(1, model.n_sections):
        planes = [
            np.degrees(bend_plane_angles(*r.excitation.configuration[3 * i : 3 * i + 2]))
            for r in runs
        ]
        kappa = [np.hypot(*r.excitation.configuration[3 * i : 3 * i + 2]) for r in runs]
        lines.append(
            f"  section {i}: bend planes {np.nanmin(planes):.1f}..{np.nanmax(planes):.1f} deg, "
            f"|kappa| {min(kappa):.2f}..{max(kappa):.2f} 1/m"
        )
    errors = [
        np.linalg.norm(nominal_tip(model, r.measured) - r.vision_tip)
        for r in settled
        if r.vision_tip is not None and r.measured is not None
    ]
    if errors:
        lines.append(
            f"  nominal model (q = A y of the encoder readings) vs the vision tip: mean "
            f"{np.mean(errors) * 1e3:.2f} mm, max {np.max(errors) * 1e3:.2f} mm over "
            f"{len(errors)} settled "
            f"commands (vision noise included; slack ignored)"
        )
    return "\n".join(lines)


def write_excitation_csv(
    model: BeamConfigurationModel, runs: Sequence[ExcitationRun], path: Path
) -> None:
    """One row per command: index, settled, the hold's ROS times [s], y [m], nominal tensions [N],
    q."""
    names = list(model.tendon_names)
    header = (
        ["index", "settled", "hold_start", "hold_end"]
        + [f"y_{n}" for n in names]
        + [f"tension_{n}" for n in names]
        + [f"q_{k}" for k in range(model.configuration_size)]
    )
    rows = [",".join(header)]
    for r in runs:
        values = (
            [r.index, int(r.settled), f"{r.window[0]:.9f}", f"{r.window[1]:.9f}"]
            + [f"{v:.9g}" for v in r.excitation.displacements]
            + [f"{v:.9g}" for v in r.excitation.tensions]
            + [f"{v:.9g}" for v in r.excitation.configuration]
        )
        rows.append(",".join(str(v) for v in values))
    path.write_text("\n".join(rows) + "\n")
