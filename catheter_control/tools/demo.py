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
    load_parameters,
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
        # the camera runs at 30 Hz: wait for two clouds taken after the spools settled
        client.wait_for_messages(CONFIGURATION_MEASURED, 2, timeout=2.0)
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


def plot_case(model: BeamConfigurationModel, outcomes: list[Outcome], title: str, path: Path) -> None:
    """Fig. 8(a)–(c) style: 3-D shapes, tensions per tendon, displacements per tendon."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 5))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    shapes = [("command", outcomes[0].goal, "k--")] + [(f"{o.label} (estimated)", o.estimate, c)
                                                       for o, c in zip(outcomes, ("C0-", "C3-", "C2-"))]
    for label, q, style in shapes:
        b = backbone(model, q)
        keep = b.points[:, 1] > model.parameters.sections[0].length - 0.03
        ax.plot(b.points[keep, 0] * 1e3, b.points[keep, 2] * 1e3, b.points[keep, 1] * 1e3, style, label=label)
        ax.scatter(*(b.transition_points[1:, [0, 2, 1]].T * 1e3), color=style[:2] if style[0] == "C" else "k", s=18)
    _equal_axes(ax)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]"), ax.set_zlabel("y [mm]")
    ax.set_title("(a) configuration")
    ax.legend(fontsize=7)
    names = list(model.tendon_names)
    x = np.arange(len(names))
    width = 0.8 / (2 * len(outcomes))
    ax = fig.add_subplot(1, 3, 2)
    k = 0
    for o in outcomes:
        ax.bar(x + (k - len(outcomes)) * width, o.unbounded_tensions, width, label=f"{o.label}: unbounded C^-1 y")
        k += 1
        ax.bar(x + (k - len(outcomes)) * width, o.measured_tensions, width, label=f"{o.label}: torque sensors")
        k += 1
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(x, names), ax.set_ylabel("tension [N]"), ax.set_title("(b) tensions")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 3)
    for i, o in enumerate(outcomes):
        ax.bar(x + (i - len(outcomes) / 2 + 0.5) * 0.8 / len(outcomes), o.command * 1e3, 0.8 / len(outcomes),
               label=f"{o.label} command")
    ax.set_xticks(x, names), ax.set_ylabel("displacement [mm]"), ax.set_title("(c) tendon displacements")
    ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _equal_axes(ax) -> None:
    """Same scale on the three axes: a bend must look like a bend."""
    limits = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
    centre, half = limits.mean(axis=1), (limits[:, 1] - limits[:, 0]).max() / 2
    ax.set_xlim3d(centre[0] - half, centre[0] + half)
    ax.set_ylim3d(centre[1] - half, centre[1] + half)
    ax.set_zlim3d(centre[2] - half, centre[2] + half)


def plot_roll(model: BeamConfigurationModel, angles: np.ndarray, outcomes: list[Outcome], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(15, 5))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    drift = []
    start = None
    for angle, o in zip(angles, outcomes):
        world = backbone(model, o.estimate).points @ roll_matrix(-angle).T  # shaft counter-rotated by -angle
        keep = world[:, 1] > model.parameters.sections[0].length - 0.03
        ax.plot(world[keep, 0] * 1e3, world[keep, 2] * 1e3, world[keep, 1] * 1e3, label=f"{np.degrees(angle):+.0f} deg")
        start = world[-1] if start is None else start
        drift.append(np.linalg.norm(world[-1] - start) * 1e3)
    _equal_axes(ax)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]"), ax.set_zlabel("y [mm]")
    ax.set_title("(a) estimated shape in the world frame")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 2)
    for i in (1, 2):
        goal = [np.degrees(bend_plane_angles(*o.goal[3 * i: 3 * i + 2])) for o in outcomes]
        est = [np.degrees(bend_plane_angles(*o.estimate[3 * i: 3 * i + 2])) for o in outcomes]
        ax.plot(np.degrees(angles), goal, "o--", label=f"section {i} commanded")
        ax.plot(np.degrees(angles), est, "x-", label=f"section {i} estimated")
    ax.set_xlabel("roll angle [deg]"), ax.set_ylabel("bend plane [deg]"), ax.set_title("(b) bend planes")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 3)
    ax.plot(np.degrees(angles), drift, "o-")
    ax.set_xlabel("roll angle [deg]"), ax.set_ylabel("world tip drift [mm]"), ax.set_title("(c) tip holds position")
    fig.suptitle("Fig. 10: pure roll")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bag_summary(path: Path) -> str:
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        lines = [f"  bag {path}: {reader.message_count} messages, {reader.duration * 1e-9:.1f} s, "
                 f"{len(reader.connections)} topics"]
        for c in sorted(reader.connections, key=lambda c: c.topic):
            lines.append(f"    {c.topic:<40}{c.msgtype:<40}{c.msgcount:>8}")
    return "\n".join(lines)


# ------------------------------------------------------------------------ main
def main(argv: Sequence[str] | None = None) -> int:
    from catheter_control.ros.client import CatheterClient
    from catheter_control.ros.interface import CONFIGURATION_GOAL, PREDICTED_CONFIGURATION, SLACK, TENDON_COMMAND
    from catheter_control.tools.launcher import NAMESPACE, Suite, suite_environment

    parser = argparse.ArgumentParser(prog="catheter_demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)")
    parser.add_argument("--plant", choices=("linear", "cosserat"), default="linear",
                        help="simulated catheter: the paper's beam model (default) or a Cosserat rod under gravity,"
                             " which the linear inverse does not model: the vision columns then show what it leaves")
    parser.add_argument("--output", metavar="DIR", default="demo_output",
                        help="folder for the run's bag, logs, plots and report (default demo_output/)")
    args = parser.parse_args(argv)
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

    def say(text: str = "") -> None:
        print(text, flush=True)
        report.append(text)

    say(f"catheter_demo: simulated suite in {NAMESPACE}, ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, "
        f"output {run_dir}")
    say(f"plant: {args.plant}" + (" (Cosserat rod, gravity -9.81 m/s^2 along -z of catheter_base, rod.* parameters;"
                                  " 'vision' is the rod's shape as the camera sees it)" if args.plant == "cosserat"
                                  else " (the slack-aware beam model of the paper)"))
    suite = Suite(params_file, record=run_dir / "bag", log_dir=run_dir / "logs",
                  node_parameters={"tendon_drive": {"plant": args.plant}}).start()
    client = None
    status = 0
    try:
        client = CatheterClient(NAMESPACE, node_name="catheter_demo", tendon_names=model.tendon_names)
        # the recorder must be subscribed too before the first goal: nothing of the run may miss the bag
        # (goal: commander + recorder; command: drive, slack estimator, recorder; the client's own included)
        client.wait_for_suite(subscribers=((CONFIGURATION_GOAL, 2), (PREDICTED_CONFIGURATION, 2), (TENDON_COMMAND, 3),
                                           (SLACK, 2)))
        if not client.enable().success:
            raise RuntimeError("tendon_drive refused to enable")
        spool = client.spool_parameters()  # the running drive's, as the parameter file set them
        say(f"spools: r = {spool.spool_radius * 1e3:g} mm, kp = {spool.kp:g} N m/rad, "
            f"{spool.encoder_counts_per_rev} counts/rev (from {NAMESPACE}/tendon_drive's parameters)")
        ik = InverseKinematics(model)

        def tolerance(goal: np.ndarray) -> float:
            # PD without integrator: y_d - y = r^2 T / kp, plus encoder counts (sim/spool.py), with the
            # running drive's r and kp; 20 % margin on T; a rod under gravity needs up to ~1 N more than
            # the model predicts
            tau = ik.solve(goal).predicted.tensions
            return client.settle_tolerance(tau, margin=1.2, extra_tension=1.0 if args.plant == "cosserat" else 0.0,
                                           counts=5)

        # Fig. 8 -----------------------------------------------------------
        goal = fig8_goal(model)
        decoupled = run_goal(client, model, "decoupled", goal, tolerance(goal))
        client.set_method("geometric")
        coupled = run_goal(client, model, "coupled", goal, tolerance(goal) + 2e-4)
        client.set_method("weighted_pinv")
        say("\n== Fig. 8: proximal section straight, distal flexed 90 deg towards +z ==")
        say("decoupled = inverse kinematics eq. 9, W = diag(0,0,0,1,1,0,1,1,0); coupled = geometric y = D^T L0 q")
        say(section_table(model, [("goal", goal), ("decoupled estimated", decoupled.estimate),
                                  ("decoupled vision", decoupled.measured_configuration),
                                  ("coupled estimated", coupled.estimate),
                                  ("coupled vision", coupled.measured_configuration)]))
        say(tendon_table(model, [decoupled, coupled]))
        say(tip_lines(model, [decoupled, coupled]))
        plot_case(model, [decoupled, coupled], "Fig. 8: decoupled vs coupled", run_dir / "fig8.png")

        # Fig. 9 -----------------------------------------------------------
        goal = curvature_goal(model, FIG9_TENSIONS)
        fig9 = run_goal(client, model, "fig9", goal, tolerance(goal))
        say("\n== Fig. 9: both sections bending in different planes with different curvatures ==")
        say(section_table(model, [("goal", goal), ("estimated", fig9.estimate),
                                  ("vision", fig9.measured_configuration)]))
        say(tendon_table(model, [fig9]))
        say(tip_lines(model, [fig9]))
        plot_case(model, [fig9], "Fig. 9: two planes, two curvatures", run_dir / "fig9.png")

        # Fig. 10 ----------------------------------------------------------
        base = curvature_goal(model, FIG10_TENSIONS)
        angles = np.radians(FIG10_ROLL_DEG)
        rolls = [run_goal(client, model, f"roll {np.degrees(a):+.0f}", rolled(base, a), tolerance(rolled(base, a)))
                 for a in angles]
        say("\n== Fig. 10: pure roll, constant curvatures, bend planes rotating together "
            f"({FIG10_ROLL_DEG[0]}..{FIG10_ROLL_DEG[-1]} deg, the 4-tendon workspace) ==")
        say(f"  {'roll deg':>9}{'plane 1 goal/est':>20}{'plane 2 goal/est':>20}{'tip err mm':>12}{'world drift mm':>16}"
            f"{'slack tendons':>16}")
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
        plot_roll(model, angles, rolls, run_dir / "fig10.png")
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
    say(bag_summary(run_dir / "bag"))
    say(f"  plots: {', '.join(str(p) for p in sorted(run_dir.glob('*.png')))}")
    (run_dir / "report.txt").write_text("\n".join(report) + "\n")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
