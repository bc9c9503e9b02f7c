"""``catheter_demo``: the paper's experiments (§V, Figs. 8–10) on the simulated node suite.

Starts the suite (``catheter_sim``'s nodes in ``/catheter``, recording a bag of
every topic), enables the drive and runs:

* **Fig. 8** — proximal articulating section straight, distal flexed 90° towards
  +z: the decoupled inverse kinematics (eq. 9) beside the purely geometric
  "coupled" command (``method: geometric``, ``y = D^T L_0 q``) and the taut one
  (``method: constrained``, every tendon taut);
* **Fig. 9** — both sections bending in different planes with different curvatures;
* **Fig. 10** — pure roll: constant curvature magnitudes, both bend planes
  rotating at equal rates; the shaft's counter-rotation is a rotation of the
  catheter frame about its axis, so in the world frame the shape should hold still.

For each it waits until the spools have settled, then averages what the suite
measured: tendon displacements (encoders), tensions (torque sensors), the
slack estimator's configuration and the shape node's vision-measured one. It
prints a table per scenario (commanded vs estimated configuration per section,
tip error in mm, tensions, slack), writes PNG plots in the manner of Fig. 8(a)–(c)
(commanded, estimated, vision-measured and, in simulation, true shapes) and a
summary of the recorded bag. Each scenario is an object (:class:`Fig8`,
:class:`Fig9`, :class:`Fig10`, :class:`CircleScenario`, :class:`Excite`,
:class:`Robustness`) run on one :class:`Demo`; each sets the commander's method
and feedback with :meth:`~catheter_control.ros.client.CatheterClient.using`,
which restores the previous ones after it.
It talks to the suite through :class:`catheter_control.ros.client.CatheterClient`;
the settle tolerance comes from the running drive's spool parameters.

Beyond the paper, ``--feedback configuration|tip`` runs each figure's
goal again with ``method: constrained`` (every tendon taut): open loop for a
window, then the commander's ``feedback`` switched on live; the tables gain
open/closed-loop rows with the vision-measured and the TRUE (``sim/true_shape``)
tip error, settle times, tensions and slack. The **circle** (``--scenario
circle``, and part of the default run with ``--feedback``) streams tip goals at
30 Hz around a 10 mm circle about the Fig. 8 goal's tip, normal to its tangent,
one revolution in 5 s, open loop and with each feedback mode (``circle.png``).
``--robustness`` closes the loop with 100 ms of camera latency and holds it
through a 2 s camera pause. The closed loop's targets are printed beside the
measurements, met or NOT met (:mod:`catheter_control.tools.demo_closed_loop`).

For identification, ``--scenario excite [--samples N] [--seed S]``
runs only a scripted excitation: N random tendon-space commands ``y``, each
with every tendon taut in the NOMINAL model (``C_m^-1 y >= 0.3 N``, at most
:data:`EXCITE_MAX_TENSION`) and within the displacement limits, the tension
directions drawn at random in each articulating section's reachable cone
(:func:`excitation_commands`; :mod:`catheter_control.tools.demo_excite`). Each is sent as the
configuration goal ``q = A y`` (eq. 5) with ``method: constrained``, whose least squares with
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from catheter_control.control.commander import CommandMethod
from catheter_control.control.feedback import FeedbackMode
from catheter_control.identify.excitation import (
    EXCITE_DISPLACEMENTS,
    EXCITE_MAX_TENSION,
    EXCITE_MIN_TENSION,
    excitation_commands,
)
from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    default_parameters_path,
    load_parameters,
)
from catheter_control.model.scenarios import (
    FIG9_TENSIONS,
    FIG10_ROLL_DEG,
    FIG10_TENSIONS,
    curvature_goal,
    fig8_goal,
    rolled,
)
from catheter_control.tools.demo_closed_loop import (
    CIRCLE_RATE,
    FULL,
    QUICK,
    ROBUST_LATENCY,
    ROBUST_PAUSE,
    SIM_CAMERA,
    CircleRun,
    ClosedLoop,
    Timing,
    circle_reachability,
    closed_loop_table,
    fig8_circle,
    mm_text,
    run_circle,
    run_closed_loop,
    run_pause,
    target_summary,
)
from catheter_control.tools.demo_excite import (
    EXCITE_HOLD,
    excitation_summary,
    run_excitation,
    write_excitation_csv,
)
from catheter_control.tools.demo_plots import plot_case, plot_circle, plot_excitation, plot_roll
from catheter_control.tools.demo_tables import (  # noqa: F401 - re-exported
    Outcome,
    bag_summary,
    roll_table,
    run_goal,
    section_table,
    tendon_table,
    tip_lines,
)

if TYPE_CHECKING:  # rclpy is imported when the demo runs, not for --help
    from catheter_control.ros.client import CatheterClient

#: configuration_command's bounds of constrained and tip goals, printed and checked against.
LIMIT_PARAMETERS = (
    "min_tension",
    "tension_limit",
    "min_displacement",
    "max_displacement",
    "curvature_limit",
    "axial_strain_limit",
)
#: configuration_command's closed-loop parameters, printed with the run.
FEEDBACK_PARAMETERS = (
    "feedback_gain",
    "feedback_max_correction",
    "feedback_max_rate",
    "feedback_timeout",
    "feedback_outlier_distance",
    "feedback_outlier_curvature",
)


def recorder_topics(names: str) -> list[str]:
    """``bag_recorder``'s ``topics`` of a comma-separated list of interface topic names, with their
    types.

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
        raise ValueError(
            f"--record-topics: expected a comma-separated list of {', '.join(known)}; got "
            f"{', '.join(unknown) or 'none'}"
        )
    return [f"{n}:{known[n].type_name}" for n in chosen]


# -------------------------------------------------------------------- the run
@dataclass
class Demo:
    """One run of the demo: the client on the started suite, the nominal model, and what the
    scenarios measured.

    The scenarios (:data:`SCENARIOS`) read it and append to it: the closed-loop runs, circles and
    robustness runs feed the target summary at the end.
    """

    args: argparse.Namespace
    client: CatheterClient
    model: BeamConfigurationModel
    params_file: Path
    run_dir: Path
    say: Callable[[str], None]
    timing: Timing
    extra_tension: float  # [N] a rod under gravity needs up to ~1 N more than the model predicts
    limits: dict = field(
        default_factory=dict
    )  # configuration_command's LIMIT_PARAMETERS, once read
    closed: dict[str, list[ClosedLoop]] = field(default_factory=dict)
    circles: list[CircleRun] = field(default_factory=list)
    robust: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.ik = InverseKinematics(self.model)

    @property
    def feedback(self) -> bool:
        """Whether each figure's goal runs closed loop too (``--feedback`` other than none)."""
        return self.args.feedback != FeedbackMode.NONE

    def tolerance(self, goal: np.ndarray) -> float:
        """Settle tolerance [m] on the command of ``goal``."""
        # PD without integrator: y_d - y = r^2 T / kp, plus encoder counts (sim/spool.py), with the
        # running drive's r and kp; 20 % margin on T
        tau = self.ik.solve(goal).predicted.tensions
        return self.client.settle_tolerance(
            tau, margin=1.2, extra_tension=self.extra_tension, counts=5
        )

    def goal(self, label: str, goal: np.ndarray, extra_tolerance: float = 0.0) -> Outcome:
        """:func:`run_goal` of ``goal`` on the commander's current method."""
        return run_goal(
            self.client, self.model, label, goal, self.tolerance(goal) + extra_tolerance
        )

    def closed_loop(self, label: str, goal: np.ndarray) -> ClosedLoop:
        """``goal`` open loop, then with ``--feedback`` switched on live (method constrained;
        restored after)."""
        with self.client.using(method=CommandMethod.CONSTRAINED, feedback=FeedbackMode.NONE):
            return run_closed_loop(
                self.client,
                self.model,
                label,
                goal,
                self.args.feedback,
                self.timing,
                self.extra_tension,
            )


class Fig8:
    """Fig. 8: proximal section straight, distal flexed 90 deg: eq. 9 beside the geometric command
    and taut."""

    def run(self, demo: Demo) -> None:
        model, say, client = demo.model, demo.say, demo.client
        goal = fig8_goal(model)
        decoupled = demo.goal("decoupled", goal)
        with client.using(method=CommandMethod.GEOMETRIC):
            coupled = demo.goal("coupled", goal, extra_tolerance=2e-4)
        with client.using(method=CommandMethod.CONSTRAINED):
            taut = demo.goal("taut", goal)
        say("\n== Fig. 8: proximal section straight, distal flexed 90 deg towards +z ==")
        say(
            "decoupled = inverse kinematics eq. 9, W = diag(0,0,0,1,1,0,1,1,0); coupled = "
            "geometric y = D^T L0 q; "
            "taut = method constrained (eq. 9's least squares, every tendon >= 0.2 N)"
        )
        say(
            section_table(
                model,
                [
                    ("goal", goal),
                    ("decoupled estimated", decoupled.estimate),
                    ("decoupled vision", decoupled.measured_configuration),
                    ("coupled estimated", coupled.estimate),
                    ("coupled vision", coupled.measured_configuration),
                    ("taut estimated", taut.estimate),
                    ("taut vision", taut.measured_configuration),
                ],
            )
        )
        say(tendon_table(model, [decoupled, coupled, taut]))
        say(tip_lines(model, [decoupled, coupled, taut]))
        if demo.feedback:
            demo.closed["fig8"] = [demo.closed_loop("fig8", goal)]
            say(closed_loop_table(demo.closed["fig8"], demo.timing))
        plot_case(
            model,
            [decoupled, coupled, taut],
            "Fig. 8: decoupled vs coupled vs taut",
            demo.run_dir / "fig8.png",
        )


class Fig9:
    """Fig. 9: both sections bending in different planes with different curvatures."""

    def run(self, demo: Demo) -> None:
        model, say = demo.model, demo.say
        goal = curvature_goal(model, FIG9_TENSIONS)
        fig9 = demo.goal("fig9", goal)
        say("\n== Fig. 9: both sections bending in different planes with different curvatures ==")
        say(
            section_table(
                model,
                [
                    ("goal", goal),
                    ("estimated", fig9.estimate),
                    ("vision", fig9.measured_configuration),
                ],
            )
        )
        say(tendon_table(model, [fig9]))
        say(tip_lines(model, [fig9]))
        if demo.feedback:
            demo.closed["fig9"] = [demo.closed_loop("fig9", goal)]
            say(closed_loop_table(demo.closed["fig9"], demo.timing))
        plot_case(model, [fig9], "Fig. 9: two planes, two curvatures", demo.run_dir / "fig9.png")


class Fig10:
    """Fig. 10: pure roll, constant curvatures, both bend planes rotating at equal rates."""

    def run(self, demo: Demo) -> None:
        model, say = demo.model, demo.say
        base = curvature_goal(model, FIG10_TENSIONS)
        angles = np.radians(FIG10_ROLL_DEG)
        rolls = [demo.goal(f"roll {np.degrees(a):+.0f}", rolled(base, a)) for a in angles]
        say(
            "\n== Fig. 10: pure roll, constant curvatures, bend planes rotating together "
            f"({FIG10_ROLL_DEG[0]}..{FIG10_ROLL_DEG[-1]} deg, the 4-tendon workspace) =="
        )
        say(roll_table(model, angles, rolls))
        if demo.feedback:
            rolls_run = demo.timing.rolls
            chosen = [
                a
                for a in angles
                if rolls_run is None or any(abs(np.degrees(a) - r) < 1e-9 for r in rolls_run)
            ]
            demo.closed["fig10"] = [
                demo.closed_loop(f"roll {np.degrees(a):+.0f}", rolled(base, a)) for a in chosen
            ]
            say(closed_loop_table(demo.closed["fig10"], demo.timing))
        plot_roll(model, angles, rolls, demo.run_dir / "fig10.png")


class CircleScenario:
    """A 10 mm circle of tip goals streamed around the Fig. 8 goal's tip: open loop, then each
    feedback mode."""

    def run(self, demo: Demo) -> None:
        model, say, client = demo.model, demo.say, demo.client
        circle = fig8_circle(model)
        say(
            f"\n== circle: {circle.radius * 1e3:g} mm around the Fig. 8 goal's tip "
            f"({', '.join(f'{v * 1e3:.1f}' for v in circle.centre)}) mm, in the plane normal to "
            "its tip tangent; "
            f"tip goals at {CIRCLE_RATE:g} Hz, one revolution in {circle.period:g} s =="
        )
        say(circle_reachability(model, circle, demo.limits))
        with client.using(method=CommandMethod.CONSTRAINED, feedback=FeedbackMode.NONE):
            for mode in FeedbackMode:
                demo.circles.append(
                    run_circle(client, circle, mode, demo.timing, demo.extra_tension)
                )
        say(
            "  "
            f"{'feedback':<15}{'RMS vision mm':>14}{'max vision mm':>14}{'RMS true mm':>12}"
            f"{'max true mm':>12}"
            f"{'max N':>8}{'min N':>8}  slack tendons"
        )
        for c in demo.circles:
            say(
                "  "
                f"{c.mode:<15}{mm_text(c.rms_vision):>14}{mm_text(c.max_vision):>14}"
                f"{mm_text(c.rms_true):>12}"
                f"{mm_text(c.max_true):>12}{c.max_tension:8.2f}{c.min_tension:8.2f}  "
                f"{', '.join(c.slack) or 'none'}"
            )
        plot_circle(
            [(c.mode, c.record) for c in demo.circles],
            circle.centre,
            circle.axes,
            circle.radius,
            circle.period,
            demo.run_dir / "circle.png",
        )


class Excite:
    """Random taut tendon-space commands, each settled and held: the identification's bag."""

    def run(self, demo: Demo) -> None:
        from catheter_control.ros.interface import CONFIGURATION_COMMAND

        args, model, say, client, run_dir = (
            demo.args,
            demo.model,
            demo.say,
            demo.client,
            demo.run_dir,
        )
        limits = demo.limits = client.get_parameters(CONFIGURATION_COMMAND, LIMIT_PARAMETERS)
        bounds = dict(
            min_tension=max(EXCITE_MIN_TENSION, limits["min_tension"]),
            max_tension=min(EXCITE_MAX_TENSION, limits["tension_limit"]),
            min_displacement=max(EXCITE_DISPLACEMENTS[0], limits["min_displacement"]),
            max_displacement=min(EXCITE_DISPLACEMENTS[1], limits["max_displacement"]),
            curvature_limit=limits["curvature_limit"],
            axial_strain_limit=limits["axial_strain_limit"],
        )
        excitations = excitation_commands(model, args.samples, args.seed, **bounds)
        say(
            f"\n== excite: {args.samples} random tendon-space commands (seed {args.seed}), every "
            "tendon taut in "
            f"the nominal model: tensions in [{bounds['min_tension']:g}, "
            f"{bounds['max_tension']:g}] N, "
            f"displacements in [{bounds['min_displacement']:g}, "
            f"{bounds['max_displacement']:g}] m; sent as "
            f"q = A y with method constrained; settle, hold {args.hold:g} s =="
        )
        with client.using(method=CommandMethod.CONSTRAINED):
            runs = run_excitation(client, model, excitations, args.hold, say)
        say(excitation_summary(model, runs))
        write_excitation_csv(model, runs, run_dir / "excite.csv")
        plot_excitation(model, runs, run_dir / "excite.png")
        say(
            f"  commands and their settled windows: {run_dir / 'excite.csv'}; identify with: "
            "catheter_identify "
            f"{run_dir / 'bag'} --params {demo.params_file} --out fitted.yaml"
        )


class Robustness:
    """The Fig. 8 goal closed loop with added camera latency, then through a camera pause."""

    def run(self, demo: Demo) -> None:
        client, say, timing = demo.client, demo.say, demo.timing
        goal = fig8_goal(demo.model)
        say(f"\n== robustness: Fig. 8 goal, feedback {demo.args.feedback} ==")
        with client.using(method=CommandMethod.CONSTRAINED, feedback=FeedbackMode.NONE):
            client.set_parameters(SIM_CAMERA, {"latency": ROBUST_LATENCY})
            try:
                latency = run_closed_loop(
                    client,
                    demo.model,
                    f"latency {ROBUST_LATENCY * 1e3:g} ms",
                    goal,
                    demo.args.feedback,
                    timing,
                    demo.extra_tension,
                )
            finally:
                client.set_parameters(SIM_CAMERA, {"latency": 0.0})
            demo.robust["latency"] = latency
            say(closed_loop_table([latency], timing))
            pause = run_pause(
                client, demo.model, goal, timing
            )  # the loop is still closed and settled
            demo.robust["pause"] = pause
        say(
            f"  camera paused {ROBUST_PAUSE:g} s during a closed-loop hold: true tip error "
            f"{mm_text(pause.before_true)} mm before, at most {mm_text(pause.max_true_paused)} mm "
            "paused, at most "
            f"{mm_text(pause.max_true_after)} mm in the 2 s after; vision "
            f"{mm_text(pause.final_vision)} mm at the end; "
            f"tensions {pause.min_tension:.2f}..{pause.max_tension:.2f} N; "
            f"slack: {', '.join(pause.slack) or 'none'}"
        )


def scenarios(args: argparse.Namespace) -> list:
    """The scenarios ``args`` ask for, in the order they run."""
    chosen: list = []
    if args.scenario in ("all", "paper"):  # (excite: nothing but the excitation)
        chosen += [Fig8(), Fig9(), Fig10()]
    if args.scenario == "circle" or (
        args.scenario == "all" and args.feedback != FeedbackMode.NONE
    ):
        chosen.append(CircleScenario())
    if args.scenario == "excite":
        chosen.append(Excite())
    if args.robustness:
        chosen.append(Robustness())
    return chosen


# ------------------------------------------------------------------------ main
def build_parser() -> argparse.ArgumentParser:
    """``catheter_demo``'s command line."""
    parser = argparse.ArgumentParser(prog="catheter_demo", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)"
    )
    parser.add_argument(
        "--plant",
        choices=("linear", "cosserat"),
        default="linear",
        help="simulated catheter: the paper's beam model (default) or a Cosserat rod "
        "under gravity,"
        " which the linear inverse does not model: the vision columns then show what it leaves",
    )
    parser.add_argument(
        "--feedback",
        choices=[m.value for m in FeedbackMode],
        default=FeedbackMode.NONE.value,
        help="also run each figure's goal closed loop (method constrained, this feedback "
        "switched on "
        "live after an open-loop window) and the circle; default none: the paper's open loop only",
    )
    parser.add_argument(
        "--scenario",
        choices=("all", "paper", "circle", "excite"),
        default="all",
        help="paper: Figs. 8-10; circle: a 10 mm circle of tip goals streamed at 30 "
        "Hz, open loop, "
        "configuration and tip feedback; excite: random taut tendon-space commands, each "
        "settled and held (an identification bag); all (default): the paper, and the circle "
        "with --feedback",
    )
    parser.add_argument(
        "--samples", type=int, default=40, help="excite: number of commands (default 40)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="excite: seed of the random commands (default 0)"
    )
    parser.add_argument(
        "--hold",
        type=float,
        default=EXCITE_HOLD,
        help=f"excite: hold on each settled command [s] (default {EXCITE_HOLD:g})",
    )
    parser.add_argument(
        "--plant-params",
        metavar="FILE",
        help="a parameter file for tendon_drive only (after --params): the simulated plant's "
        "'true' catheter (catheter.*, its tendon_zero_offsets = the encoder zero errors); "
        "the other nodes and the "
        "demo keep the nominal model of --params",
    )
    parser.add_argument(
        "--record-topics",
        metavar="T1,T2,...",
        help="record only these topics (names in the namespace, e.g. tendon_states,tip_measured); "
        "default every topic",
    )
    parser.add_argument(
        "--robustness",
        action="store_true",
        help="with --feedback: the loop with 100 ms of camera latency and with the "
        "camera paused 2 s",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="short closed-loop holds and Fig. 10 closed loop at 0 deg only (a check, not "
        "the targets)",
    )
    parser.add_argument(
        "--output",
        metavar="DIR",
        default="demo_output",
        help="folder for the run's bag, logs, plots and report (default demo_output/)",
    )
    return parser


def parse_arguments(
    argv: Sequence[str] | None,
) -> tuple[argparse.Namespace, dict[str, dict[str, str]], set[str] | None]:
    """The arguments, the nodes' extra parameters and the recorded topics (None: every one); exits
    on an error."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.robustness and args.feedback == FeedbackMode.NONE:
        parser.error(
            "--robustness needs --feedback configuration or tip (it tests the closed loop)"
        )
    if args.scenario == "excite" and (args.feedback != FeedbackMode.NONE or args.robustness):
        parser.error(
            "--scenario excite runs open loop (the identification's data): no --feedback, "
            "--robustness"
        )
    if args.samples < 1 or not args.hold > 0:
        parser.error(
            f"--samples: expected >= 1, got {args.samples}; --hold: expected > 0 s, "
            f"got {args.hold}"
        )
    recorded: set[str] | None = None
    node_parameters: dict[str, dict[str, str]] = {"tendon_drive": {"plant": args.plant}}
    if args.record_topics is not None:
        try:
            topics = recorder_topics(args.record_topics)
        except ValueError as exc:
            parser.error(str(exc))
        recorded = {t.split(":")[0] for t in topics}
        node_parameters["bag_recorder"] = {
            "topics": "[" + ", ".join(f'"{t}"' for t in topics) + "]"
        }  # YAML
    return args, node_parameters, recorded


def connect(
    model: BeamConfigurationModel, recorded: set[str] | None, say: Callable[[str], None]
) -> CatheterClient:
    """The demo's client, once the suite is up (the recorder subscribed too) and the drive
    enabled."""
    from catheter_control.ros.client import CatheterClient
    from catheter_control.ros.interface import (
        CONFIGURATION_GOAL,
        PREDICTED_CONFIGURATION,
        SLACK,
        TENDON_COMMAND,
    )
    from catheter_control.tools.launcher import NAMESPACE

    client = CatheterClient(NAMESPACE, node_name="catheter_demo", tendon_names=model.tendon_names)
    try:
        # the recorder must be subscribed too before the first goal: nothing of the run may miss
        # the bag (goal: commander + recorder; command: drive, slack estimator, recorder; the
        # client's own included)
        def by(
            topic, count: int
        ):  # count with the recorder: one less where it does not record the topic
            return topic, count - (recorded is not None and topic.name not in recorded)

        client.wait_for_suite(
            subscribers=(
                by(CONFIGURATION_GOAL, 2),
                by(PREDICTED_CONFIGURATION, 2),
                by(TENDON_COMMAND, 3),
                by(SLACK, 2),
            )
        )
        answer = client.enable()
        if not answer.success:
            raise RuntimeError(f"tendon_drive refused to enable: {answer.message}")
        spool = client.spool_parameters()  # the running drive's, as the parameter file set them
        say(
            f"spools: r = {spool.spool_radius * 1e3:g} mm, kp = {spool.kp:g} N m/rad, "
            f"{spool.encoder_counts_per_rev} counts/rev (from "
            f"{NAMESPACE}/tendon_drive's parameters)"
        )
    except BaseException:
        client.close()
        raise
    return client


def run_scenarios(demo: Demo, chosen: Sequence) -> None:
    """Print the closed loop's settings (when it closes), run ``chosen``, print the targets."""
    from catheter_control.ros.interface import CONFIGURATION_COMMAND

    if demo.feedback or any(isinstance(s, CircleScenario) for s in chosen):
        demo.limits = demo.client.get_parameters(CONFIGURATION_COMMAND, LIMIT_PARAMETERS)
        gains = demo.client.get_parameters(CONFIGURATION_COMMAND, FEEDBACK_PARAMETERS)
        demo.say(
            "closed loop: method constrained, tensions in [{min_tension:g}, {tension_limit:g}] N, "
            "displacements in [{min_displacement:g}, {max_displacement:g}] m; ".format(
                **demo.limits
            )
            + ", ".join(f"{k} {v:g}" for k, v in gains.items() if isinstance(v, (int, float)))
        )
    for scenario in chosen:
        scenario.run(demo)
    if demo.closed or demo.circles or demo.robust:
        demo.say(
            target_summary(
                demo.args.plant,
                demo.args.feedback,
                demo.closed,
                demo.circles,
                demo.robust,
                demo.limits,
                demo.timing,
            )
        )


def main(argv: Sequence[str] | None = None) -> int:
    from catheter_control.tools.launcher import NAMESPACE, NODES, Suite, suite_environment

    args, node_parameters, recorded = parse_arguments(argv)
    assert SIM_CAMERA in NODES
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

    say(
        f"catheter_demo: simulated suite in {NAMESPACE}, "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, "
        f"output {run_dir}"
    )
    say(
        f"plant: {args.plant}"
        + (
            " (Cosserat rod, gravity -9.81 m/s^2 along -z of catheter_base, rod.* parameters;"
            " 'vision' is the rod's shape as the camera sees it)"
            if args.plant == "cosserat"
            else " (the slack-aware beam model of the paper)"
        )
    )
    if args.plant_params:
        say(
            f"plant parameters: {args.plant_params} (tendon_drive only: its plant's true "
            "catheter; every other node "
            f"and the tables use the nominal {params_file})"
        )
    try:
        suite = Suite(
            params_file,
            record=run_dir / "bag",
            log_dir=run_dir / "logs",
            node_parameters=node_parameters,
            plant_params_file=args.plant_params,
        ).start()
    except ValueError as exc:
        print(f"catheter_demo: error: {exc}", file=sys.stderr)
        return 2
    status = run_suite(args, model, params_file, run_dir, recorded, say, suite)
    say("\n== recorded ==")
    say(
        bag_summary(run_dir / "bag")
        if (run_dir / "bag").exists()
        else f"  no bag: the recorder did not start (see {run_dir / 'logs' / 'bag_recorder.log'})"
    )
    say(f"  plots: {', '.join(str(p) for p in sorted(run_dir.glob('*.png')))}")
    say(f"  wall time: {time.monotonic() - began:.1f} s")
    (run_dir / "report.txt").write_text("\n".join(report) + "\n")
    return status


def run_suite(
    args: argparse.Namespace,
    model: BeamConfigurationModel,
    params_file: Path,
    run_dir: Path,
    recorded: set[str] | None,
    say: Callable[[str], None],
    suite,
) -> int:
    """Connect to the started ``suite``, run the scenarios, stop it; the exit status (1: an error,
    a node)."""
    client = None
    status = 0
    try:
        client = connect(model, recorded, say)
        demo = Demo(
            args,
            client,
            model,
            params_file,
            run_dir,
            say,
            QUICK if args.quick else FULL,
            extra_tension=1.0 if args.plant == "cosserat" else 0.0,
        )
        run_scenarios(demo, scenarios(args))
    except RuntimeError as exc:
        print(f"catheter_demo: error: {exc}", file=sys.stderr)
        status = 1
    finally:
        if client is not None:
            client.close()
        codes = suite.stop()
    if any(codes.values()):
        print(
            f"catheter_demo: a node did not stop cleanly: {codes} (see {run_dir / 'logs'})",
            file=sys.stderr,
        )
        status = status or 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
