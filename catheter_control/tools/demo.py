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
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    backbone,
    bend_plane_angles,
    default_parameters_path,
    load_parameters,
)

#: Tensions [N] whose constitutive configuration (eq. 2) is the Fig. 9 goal: two planes, two curvatures.
FIG9_TENSIONS = (4.0, 0.5, 3.0, 2.0)
#: Tensions [N] of the Fig. 10 base configuration, and the roll angles [deg] inside its workspace.
FIG10_TENSIONS = (2.0, 2.0, 3.0, 3.0)
FIG10_ROLL_DEG = tuple(range(-30, 31, 10))


# ------------------------------------------------------------------ scenarios
def fig8_goal(model: BeamConfigurationModel, bend_angle: float = np.pi / 2) -> np.ndarray:
    """Fig. 8 goal: every section straight except the most distal, bent ``bend_angle`` [rad] towards +z."""
    goal = np.zeros(model.configuration_size)
    goal[-3] = bend_angle / model.parameters.sections[-1].length
    return goal


def curvature_goal(model: BeamConfigurationModel, tensions: Sequence[float]) -> np.ndarray:
    """The curvatures that ``tensions`` produce (eq. 2), axial strains zero (not weighted by W): a reachable goal."""
    goal = model.configuration_from_tensions(tensions).reshape(-1, 3)
    goal[:, 2] = 0.0
    return goal.ravel()


def rolled(configuration: np.ndarray, angle: float) -> np.ndarray:
    """Every section's curvature vector ``(kappa_x, 0, kappa_z)`` rotated by ``angle`` [rad] about the axis y.

    The whole constant-curvature shape then turns by ``angle`` about the
    catheter axis (each section's frame turns with its proximal neighbour).
    """
    c, s = np.cos(angle), np.sin(angle)
    q = configuration.reshape(-1, 3).copy()
    kx, kz = q[:, 0].copy(), q[:, 1].copy()
    q[:, 0], q[:, 1] = c * kx + s * kz, -s * kx + c * kz
    return q.ravel()


def roll_matrix(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about y, consistent with :func:`rolled`."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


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


# ------------------------------------------------------------------- the client
class DemoClient:
    """An in-process node in ``/catheter`` that sends goals and reads everything the suite publishes."""

    def __init__(self, namespace: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient
        from nav_msgs.msg import Path
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import SetBool

        from catheter_control.nodes.common import COMMAND_QOS, SENSOR_QOS

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("catheter_demo", namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.goal_pub = self.node.create_publisher(Float64MultiArray, "configuration_goal", COMMAND_QOS)
        self.latest: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        for topic, kind, qos in (("tendon_command", JointState, COMMAND_QOS),
                                 ("predicted_configuration", Float64MultiArray, COMMAND_QOS),
                                 ("tendon_states", JointState, SENSOR_QOS), ("slack", JointState, SENSOR_QOS),
                                 ("configuration_estimate", Float64MultiArray, SENSOR_QOS),
                                 ("configuration_measured", Float64MultiArray, SENSOR_QOS),
                                 ("shape/path", Path, SENSOR_QOS)):
            self.node.create_subscription(kind, topic, lambda msg, t=topic: self._store(t, msg), qos)
        self.parameters = AsyncParameterClient(self.node, f"{namespace}/configuration_command")
        self.enable_client = self.node.create_client(SetBool, f"{namespace}/tendon_drive/enable")
        self._SetBool = SetBool

    def _store(self, topic: str, msg) -> None:
        self.latest[topic] = msg
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(condition())

    def wait_for_suite(self, timeout: float = 60.0) -> None:
        # The recorder must be subscribed too before the first goal: nothing of the run may miss the bag.
        node = self.node
        ready = self.spin_until(lambda: self.goal_pub.get_subscription_count() >= 2 and "tendon_states" in self.latest
                                and node.count_subscribers("predicted_configuration") >= 2
                                and node.count_subscribers("tendon_command") >= 3
                                and node.count_subscribers("slack") >= 2
                                and self.enable_client.service_is_ready() and self.parameters.services_are_ready(),
                                timeout)
        if not ready:
            raise RuntimeError("the suite did not come up (no configuration_command / tendon_drive seen)")
        # Seen in the graph is not yet matched in DDS: give the endpoints time to match before the first goal.
        self.spin_until(lambda: False, 1.0)
        future = self.enable_client.call_async(self._SetBool.Request(data=True))
        if not self.spin_until(future.done, 10.0) or not future.result().success:
            raise RuntimeError("tendon_drive refused to enable")

    def set_method(self, method: str) -> None:
        from rclpy.parameter import Parameter

        future = self.parameters.set_parameters([Parameter("method", value=method)])
        if not self.spin_until(future.done, 10.0) or not future.result().results[0].successful:
            raise RuntimeError(f"configuration_command refused method {method!r}")

    def run_goal(self, model: BeamConfigurationModel, label: str, goal: np.ndarray, tolerance: float,
                 window: float = 0.3, timeout: float = 15.0) -> Outcome:
        """Send ``goal``, wait until the spools settle on the command, average the measurements."""
        from catheter_control.nodes.common import configuration_from_message, configuration_message

        names = list(model.tendon_names)
        before = self.counts.get("predicted_configuration", 0)
        # the command of this goal, not the one before it, which the node re-publishes at command_rate
        previous = self.latest.get("tendon_command")
        previous = None if previous is None else _by_name(previous, names, "position")
        start = time.monotonic()
        self.goal_pub.publish(configuration_message(goal))
        if not self.spin_until(lambda: self.counts.get("predicted_configuration", 0) > before, 10.0):
            raise RuntimeError(f"{label}: no command for the goal (refused? see logs/configuration_command.log)")
        def fresh() -> bool:
            latest = self.latest.get("tendon_command")
            return latest is not None and (previous is None or np.abs(
                _by_name(latest, names, "position") - previous).max() > 1e-12)

        self.spin_until(fresh, 2.0)  # (a goal whose command equals the previous one times out here, harmlessly)
        command_msg = self.latest["tendon_command"]
        command = _by_name(command_msg, names, "position")

        def settled() -> bool:
            state = self.latest["tendon_states"]
            # at rest the encoder dithers by one count per servo period: ~2 mm/s of velocity readout
            return (np.abs(_by_name(state, names, "position") - command).max() <= tolerance
                    and np.abs(_by_name(state, names, "velocity")).max() < 5e-3)

        if not self.spin_until(settled, timeout):
            raise RuntimeError(f"{label}: the drive did not settle on the command within {timeout} s")
        settle_time = time.monotonic() - start
        samples: dict[str, list[np.ndarray]] = {k: [] for k in ("y", "tau", "q", "slack", "vision", "tip")}
        # the camera runs at 30 Hz: wait for two clouds taken after the spools settled
        seen_vision = self.counts.get("configuration_measured", 0)
        self.spin_until(lambda: self.counts.get("configuration_measured", 0) >= seen_vision + 2, 2.0)
        end = time.monotonic() + window
        seen = {k: self.counts.get(k, 0) for k in ("tendon_states", "configuration_estimate", "slack",
                                                    "configuration_measured", "shape/path")}
        needed = ("y", "tau", "q", "slack")
        # a loaded machine can starve a node for a while: up to 2 s more until every stream gave a sample
        while time.monotonic() < end or (not all(samples[k] for k in needed) and time.monotonic() < end + 2.0):
            self.executor.spin_once(timeout_sec=0.01)
            if self.counts.get("tendon_states", 0) > seen["tendon_states"]:
                seen["tendon_states"] = self.counts["tendon_states"]
                state = self.latest["tendon_states"]
                samples["y"].append(_by_name(state, names, "position"))
                samples["tau"].append(_by_name(state, names, "effort"))
            if self.counts.get("configuration_estimate", 0) > seen["configuration_estimate"]:
                seen["configuration_estimate"] = self.counts["configuration_estimate"]
                samples["q"].append(configuration_from_message(self.latest["configuration_estimate"],
                                                               model.n_sections))
            if self.counts.get("slack", 0) > seen["slack"]:
                seen["slack"] = self.counts["slack"]
                samples["slack"].append(_by_name(self.latest["slack"], names, "position"))
            if self.counts.get("configuration_measured", 0) > seen["configuration_measured"]:
                seen["configuration_measured"] = self.counts["configuration_measured"]
                samples["vision"].append(np.asarray(self.latest["configuration_measured"].data, dtype=float))
            if self.counts.get("shape/path", 0) > seen["shape/path"]:
                seen["shape/path"] = self.counts["shape/path"]
                end_pose = self.latest["shape/path"].poses[-1].pose.position
                samples["tip"].append(np.array([end_pose.x, end_pose.y, end_pose.z]))
        missing = [k for k in needed if not samples[k]]
        if missing:
            topics = {"y": "tendon_states", "tau": "tendon_states", "q": "configuration_estimate", "slack": "slack"}
            raise RuntimeError(f"{label}: no {', '.join(sorted({topics[k] for k in missing}))} in the averaging "
                               f"window ({window} s + 2 s)")
        mean = {k: np.mean(v, axis=0) if v else None for k, v in samples.items()}
        if mean["vision"] is None:
            mean["vision"] = np.full(model.configuration_size, np.nan)  # the shape node saw no fittable cloud
        return Outcome(
            label=label, goal=goal, command=command,
            command_tensions=_by_name(command_msg, names, "effort") if len(command_msg.effort) else np.full(len(names), np.nan),
            unbounded_tensions=model.tensions(command),
            predicted=configuration_from_message(self.latest["predicted_configuration"], model.n_sections),
            measured=mean["y"], measured_tensions=mean["tau"], estimate=mean["q"],
            measured_configuration=mean["vision"], vision_tip=mean["tip"], slack=mean["slack"],
            settle_time=settle_time,
        )

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        self._rclpy.shutdown(context=self.context)


def _by_name(msg, names: list[str], field: str) -> np.ndarray:
    index = {n: i for i, n in enumerate(msg.name)}
    values = getattr(msg, field)
    return np.array([values[index[n]] for n in names], dtype=float)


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
    from catheter_control.sim.spool import SpoolParameters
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
    spool = SpoolParameters()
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
        client = DemoClient(NAMESPACE)
        client.wait_for_suite()
        ik = InverseKinematics(model)

        def tolerance(goal: np.ndarray) -> float:
            # PD without integrator: y_d - y = r^2 T / kp, plus encoder counts (sim/spool.py)
            tau = ik.solve(goal).predicted.tensions
            # 20 % margin on T; a rod under gravity needs up to ~1 N more than the model predicts
            extra = 1.0 if args.plant == "cosserat" else 0.0
            return float(spool.steady_state_error(1.2 * np.nanmax(tau) + extra)) + 5 * spool.count_displacement

        # Fig. 8 -----------------------------------------------------------
        goal = fig8_goal(model)
        decoupled = client.run_goal(model, "decoupled", goal, tolerance(goal))
        client.set_method("geometric")
        coupled = client.run_goal(model, "coupled", goal, tolerance(goal) + 2e-4)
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
        fig9 = client.run_goal(model, "fig9", goal, tolerance(goal))
        say("\n== Fig. 9: both sections bending in different planes with different curvatures ==")
        say(section_table(model, [("goal", goal), ("estimated", fig9.estimate),
                                  ("vision", fig9.measured_configuration)]))
        say(tendon_table(model, [fig9]))
        say(tip_lines(model, [fig9]))
        plot_case(model, [fig9], "Fig. 9: two planes, two curvatures", run_dir / "fig9.png")

        # Fig. 10 ----------------------------------------------------------
        base = curvature_goal(model, FIG10_TENSIONS)
        angles = np.radians(FIG10_ROLL_DEG)
        rolls = [client.run_goal(model, f"roll {np.degrees(a):+.0f}", rolled(base, a), tolerance(rolled(base, a)))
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
