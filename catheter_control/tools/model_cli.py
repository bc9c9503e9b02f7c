"""``catheter_model``: the beam configuration model from the command line.

::

    catheter_model inverse --goal=0,0,0,0,0,0,25.75,0,0 # Fig. 8 goal, paper's weights
    catheter_model inverse --goal=... --method min_norm --json catheter_model inverse
    --goal=0,0,0,0,0,0,25.75,0,0 --method constrained --min-tension 0.2 --json catheter_model
    inverse --tip=0,0.8,0.03 --json # a tip goal [m] (task space) catheter_model inverse
    --tip=0,0.8,0.03 --tangent=0,0,1 --tangent-weight=0.01 catheter_model solve
    --displacements=0,0,0,0.003126 --json # the "coupled" command of §V catheter_model solve
    --tensions=0,5,0,5 catheter_model solve --plant cosserat --displacements=0,0,0,0.003126
    --gravity=0,0,-9.81

Values are SI and comma separated (write ``--goal=-1,...`` with ``=`` when the
first value is negative). ``--params`` defaults to the installed
``config/catheter.yaml`` (the paper's Table I catheter).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Sequence

import numpy as np

from catheter_control.control.commander import CommandMethod
from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    SlackSolution,
    SlackSolver,
    backbone,
    default_parameters_path,
    load_parameters,
)
from catheter_control.model.checks import MAX_STRAIN, parse_real, tendon_limits, within_limits
from catheter_control.model.constrained import TensionConstrainedInverse
from catheter_control.model.inverse import check_goal_plausible, component_name
from catheter_control.tools.model_tables import print_tables

PLANTS = ("linear", "cosserat")
#: Defaults of the constrained inverse's bounds (TensionConstrainedInverse): [N], [N], [m].
MIN_TENSION, TENSION_LIMIT, DISPLACEMENT_LIMITS = 0.2, 20.0, (-0.005, 0.02)
#: The constrained command misses a weighted goal entry when its weighted residual exceeds this of
#: ``|W^1/2 q|`` (its regularisation alone leaves ~1e-8).
CONSTRAINED_UNREACHABLE_TOLERANCE = 1e-6


def _numbers(text: str) -> list[float]:
    """Comma-separated finite numbers; an empty entry, text, NaN or inf is refused (never dropped:
    the
    values after it would shift to other components)."""
    values = []
    for k, entry in enumerate(text.split(","), start=1):
        if not entry.strip():
            raise argparse.ArgumentTypeError(
                f"entry {k} of {text!r} is empty: expected comma-separated numbers"
            )
        try:
            value = parse_real(entry, finite=False)  # strict: float() reads 1_5 as 15
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"entry {k} of {text!r} is not a number: {entry.strip()!r} "
                f"(expected decimal or scientific notation)"
            ) from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(
                f"entry {k} of {text!r} is not finite: {entry.strip()!r}"
            )
        values.append(value)
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="catheter_model",
        description="Beam configuration model of a tendon-driven catheter (Camarillo et al. "
        "2009). SI units.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--params",
        metavar="FILE",
        help="ROS 2 parameter file with the catheter (default: config/catheter.yaml)",
    )
    common.add_argument(
        "--json", action="store_true", help="print one JSON object instead of tables"
    )
    common.add_argument(
        "--points-per-section",
        type=int,
        default=20,
        help="backbone points per section (default 20)",
    )
    _add_inverse_parser(sub, common)
    _add_solve_parser(sub, common)
    return parser


def _add_inverse_parser(sub, common: argparse.ArgumentParser) -> None:
    """``catheter_model inverse``: a configuration or tip goal, the method and its bounds."""
    inverse = sub.add_parser(
        "inverse", parents=[common], help="configuration goal -> tendon displacements"
    )
    goals = inverse.add_mutually_exclusive_group(required=True)
    goals.add_argument(
        "--goal",
        type=_numbers,
        metavar="Q0,Q1,...",
        help="[kappa_x 1/m, kappa_z 1/m, axial_strain] per section, proximal to distal",
    )
    goals.add_argument(
        "--tip",
        type=_numbers,
        metavar="X,Y,Z",
        help="tip position goal [m] in catheter_base (task space: taut command, bounds as for "
        "--method constrained)",
    )
    inverse.add_argument(
        "--tangent",
        type=_numbers,
        metavar="TX,TY,TZ",
        help="with --tip: tip direction goal (any length), pursued with --tangent-weight > 0",
    )
    inverse.add_argument(
        "--tangent-weight",
        type=float,
        metavar="W",
        help="with --tip: weight of the tangent error against the position error [m/rad]",
    )
    inverse.add_argument(
        "--method",
        choices=[m.value for m in CommandMethod],
        default=CommandMethod.WEIGHTED_PINV.value,
        help="eq. 9 (default), minimum-norm tensions, the geometric baseline, or constrained: "
        "eq. 9's least squares with every tendon taut within the bounds below (OSQP)",
    )
    inverse.add_argument(
        "--weights",
        type=_numbers,
        metavar="W0,W1,...",
        help="diagonal of W for weighted_pinv and constrained (default: curvatures of "
        "articulating "
        "sections)",
    )
    inverse.add_argument(
        "--min-tension",
        type=float,
        metavar="N",
        help=f"constrained: pre-tension every tendon keeps [N] (default {MIN_TENSION})",
    )
    inverse.add_argument(
        "--tension-limit",
        type=float,
        metavar="N",
        help=f"constrained: largest tension [N] (default {TENSION_LIMIT}; inf for none)",
    )
    inverse.add_argument(
        "--displacement-limits",
        type=_numbers,
        metavar="LOWER,UPPER",
        help=f"constrained: tendon displacement limits [m] (default "
        f"{DISPLACEMENT_LIMITS[0]},{DISPLACEMENT_LIMITS[1]})",
    )


def _add_solve_parser(sub, common: argparse.ArgumentParser) -> None:
    """``catheter_model solve``: the displacements or tensions given, the plant and its loads."""
    solve = sub.add_parser(
        "solve",
        parents=[common],
        help="forward kinematics with slack (eq. 8), or the Cosserat rod",
    )
    solve.add_argument(
        "--plant",
        choices=PLANTS,
        default="linear",
        help="linear: the beam model (eq. 8, default); cosserat: the Cosserat rod "
        "(rod.* parameters)",
    )
    solve.add_argument(
        "--tip-force",
        type=_numbers,
        metavar="FX,FY,FZ",
        help="external force at the tip [N], catheter_base frame (cosserat plant)",
    )
    solve.add_argument(
        "--tip-moment",
        type=_numbers,
        metavar="MX,MY,MZ",
        help="external moment at the tip [N m], catheter_base frame (cosserat plant)",
    )
    solve.add_argument(
        "--gravity",
        type=_numbers,
        metavar="GX,GY,GZ",
        help="gravitational acceleration [m/s^2], catheter_base frame, on "
        "rod.section_linear_density"
        " (cosserat plant)",
    )
    given = solve.add_mutually_exclusive_group(required=True)
    given.add_argument(
        "--displacements",
        type=_numbers,
        metavar="Y0,Y1,...",
        help="measured tendon displacements [m]",
    )
    given.add_argument(
        "--tensions", type=_numbers, metavar="T0,T1,...", help="tendon tensions [N], >= 0"
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        path = args.params or default_parameters_path()
        model = BeamConfigurationModel(load_parameters(path))
        args.path = path
        if args.points_per_section < 1:
            raise ValueError(
                f"--points-per-section: expected an integer >= 1, got {args.points_per_section}"
            )
        report = _inverse(model, args) if args.command == "inverse" else _solve(model, args)
    except (ValueError, OSError) as exc:
        print(f"catheter_model: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(_json_safe(report), allow_nan=False))
    else:
        print_tables(model, report)
    return 0 if report["converged"] else 1


def _flag(exc: ValueError, name: str, flag: str) -> ValueError:
    """``exc`` with its leading ``name:`` said as the command-line ``flag``."""
    text = str(exc)
    return ValueError(flag + text[len(name) :] if text.startswith(name + ":") else text)


def _inverse(model: BeamConfigurationModel, args: argparse.Namespace) -> dict:
    bounds = {
        "--min-tension": args.min_tension,
        "--tension-limit": args.tension_limit,
        "--displacement-limits": args.displacement_limits,
    }
    if args.tip is not None:
        return _tip(model, args)
    given = [
        flag
        for flag, value in (("--tangent", args.tangent), ("--tangent-weight", args.tangent_weight))
        if value is not None
    ]
    if given:
        raise ValueError(f"{', '.join(given)}: apply to a tip goal (--tip X,Y,Z) only")
    if args.method == CommandMethod.CONSTRAINED:
        return _constrained(model, args)
    given = [flag for flag, value in bounds.items() if value is not None]
    if given:
        raise ValueError(
            f"{', '.join(given)}: apply to --method constrained only (the closed-form inverses "
            f"take no bounds), got --method {args.method}"
        )
    try:
        ik = InverseKinematics(model, args.method, args.weights)
    except ValueError as exc:
        raise _flag(exc, "weights", "--weights") from None
    _sized(args.goal, model.configuration_size, "--goal")
    command = ik.solve(check_goal_plausible(model, args.goal, "--goal"))
    predicted = command.predicted
    report = _report(model, predicted, args.points_per_section)
    report.update(
        command="inverse",
        method=args.method,
        goal=command.goal.tolist(),
        displacements=command.displacements.tolist(),
        tensions=command.tensions.tolist(),
        pushing_tendons=list(command.pushing_tendons),
        # rank of the inverted matrix (W A for eq. 9, D for min_norm; null for geometric) and the
        # weighted goal entries the command misses (InverseSolution.unreachable)
        rank=command.rank,
        rank_deficient=ik.rank_deficient,
        unreachable=list(command.unreachable),
    )
    return report


def _bounds(args: argparse.Namespace) -> dict:
    """``min_tension``, ``tension_limit``, ``displacement_limits`` from the flags, defaults where
    not given."""
    limits = DISPLACEMENT_LIMITS
    if args.displacement_limits is not None:
        _sized(args.displacement_limits, 2, "--displacement-limits")
        limits = tuple(args.displacement_limits)
    options = dict(
        min_tension=MIN_TENSION if args.min_tension is None else args.min_tension,
        tension_limit=TENSION_LIMIT if args.tension_limit is None else args.tension_limit,
        displacement_limits=limits,
    )
    for flag in ("--min-tension", "--tension-limit"):  # argparse's float() takes "nan"
        value = options[flag[2:].replace("-", "_")]
        if math.isnan(value):
            raise ValueError(f"{flag}: expected a number [N], got nan")
    return options


def _flags(exc: ValueError, names: Sequence[str]) -> ValueError:
    """``exc`` with a leading ``name:`` of ``names`` said as its command-line flag."""
    text = str(exc)
    for name in names:
        text = str(_flag(ValueError(text), name, "--" + name.replace("_", "-")))
    return ValueError(text)


def _tip(model: BeamConfigurationModel, args: argparse.Namespace) -> dict:
    """A tip goal (task space, TipInverse): the taut command that reaches it, or the closest
    reachable tip."""
    from catheter_control.control.task_space import TipInverse

    if args.method not in (CommandMethod.WEIGHTED_PINV, CommandMethod.CONSTRAINED):
        raise ValueError(
            f"--method {args.method}: a tip goal is solved on the taut (constrained) model only"
        )
    if args.weights is not None:
        raise ValueError(
            "--weights: apply to configuration goals (--goal) only; a tip goal weighs "
            "the position "
            "(and --tangent-weight the tangent)"
        )
    _sized(args.tip, 3, "--tip")
    if args.tangent is not None:
        _sized(args.tangent, 3, "--tangent")
    weight = 0.0 if args.tangent_weight is None else args.tangent_weight
    if args.tangent is not None and not weight > 0:
        raise ValueError(
            "--tangent: pursued only with --tangent-weight > 0 [m/rad] (the weight of the tangent "
            "error against the position error), got none"
        )
    if args.tangent is None and args.tangent_weight is not None:
        raise ValueError("--tangent-weight: needs a --tangent goal")
    try:
        solver = TipInverse(model, tangent_weight=weight, **_bounds(args))
        solution = solver.solve(args.tip, args.tangent)
    except ValueError as exc:
        raise _flags(
            exc,
            (
                "min_tension",
                "tension_limit",
                "displacement_limits",
                "tangent_weight",
                "position",
                "tangent",
            ),
        ) from None
    predicted = SlackSolver(model).solve(
        solution.displacements
    )  # taut: eq. 8 gives A y, shown, not assumed
    report = _report(model, predicted, args.points_per_section)
    converged = bool(solution.converged and predicted.converged)
    if not solution.reachable:
        print(
            f"catheter_model: warning: tip goal {args.tip} not reachable: {solution.reason}",
            file=sys.stderr,
        )
    report.update(
        converged=converged,
        status=("reached" if solution.reachable else "not reachable")
        if converged
        else f"did not converge in {solution.iterations} iterations",
        command="inverse",
        method="tip",
        solver_method="task_space",
        goal_position=solution.goal_position.tolist(),
        goal_tangent=None if solution.goal_tangent is None else solution.goal_tangent.tolist(),
        tangent_weight=weight,
        displacements=solution.displacements.tolist(),
        tensions=solution.tensions.tolist(),
        pushing_tendons=[],
        tip_tangent=solution.tip_tangent.tolist(),
        position_error=solution.position_error,
        tangent_error=solution.tangent_error,
        reachable=bool(solution.reachable),
        iterations=int(solution.iterations),
        tension_bounds_active=list(solution.tension_bounds_active),
        displacement_bounds_active=list(solution.displacement_bounds_active),
        curvature_limits_active=list(solution.curvature_limits_active),
        reason=solution.reason,
        min_tension=solver.min_tension,
        tension_limit=solver.tension_limit,
        displacement_limits=list(solver.displacement_limits),
    )
    return report


def _constrained(model: BeamConfigurationModel, args: argparse.Namespace) -> dict:
    """The tension-constrained inverse (TensionConstrainedInverse): today's inverse report plus its
    bounds."""
    options = _bounds(args)
    # the structure of W A (its rank) is eq. 9's, the same weights: refused or reported alike
    try:
        ik = InverseKinematics(model, CommandMethod.WEIGHTED_PINV, args.weights)
        solver = TensionConstrainedInverse(model, args.weights, **options)
    except ValueError as exc:
        raise _flags(
            exc, ("weights", "min_tension", "tension_limit", "displacement_limits")
        ) from None
    _sized(args.goal, model.configuration_size, "--goal")
    goal = check_goal_plausible(model, args.goal, "--goal")
    solution = solver.solve(goal)
    n = model.n_tendons
    if solution.converged:
        predicted = SlackSolver(model).solve(
            solution.displacements
        )  # taut: eq. 8 gives A y, shown, not assumed
        report = _report(model, predicted, args.points_per_section)
        report.update(converged=bool(predicted.converged), status=solution.status)
        w = solver.weights
        residual = np.sqrt(w) * (solution.configuration - goal)
        missed = np.flatnonzero(
            (w > 0)
            & (
                np.abs(residual)
                > CONSTRAINED_UNREACHABLE_TOLERANCE * float(np.linalg.norm(np.sqrt(w) * goal))
            )
        )
        unreachable = [component_name(int(i)) for i in missed]
    else:
        report = {
            "converged": False,
            "status": solution.status,
            "tendon_names": list(model.tendon_names),
            "slack": [math.nan] * n,
            "effective_displacements": [math.nan] * n,
            "effective_tensions": [math.nan] * n,
            "slack_tendons": [],
            "configuration": [math.nan] * model.configuration_size,
            "tip_position": None,
            "backbone": None,
        }
        unreachable = []
    report.update(
        command="inverse",
        method="constrained",
        goal=goal.tolist(),
        displacements=solution.displacements.tolist(),
        tensions=solution.tensions.tolist(),
        pushing_tendons=[],  # every tendon is held at or above --min-tension
        rank=ik.rank,
        rank_deficient=ik.rank_deficient,
        unreachable=unreachable,
        tension_bounds_active=list(solution.tension_bounds_active),
        displacement_bounds_active=list(solution.displacement_bounds_active),
        weighted_error=solution.weighted_error,
        solver_method=solution.method,
        min_tension=solver.min_tension,
        tension_limit=solver.tension_limit,
        displacement_limits=list(solver.displacement_limits),
    )
    return report


def _solve(model: BeamConfigurationModel, args: argparse.Namespace) -> dict:
    # inputs beyond what either plant can mean are refused before any arithmetic
    # (model.checks.tendon_limits)
    max_displacement, max_tension = tendon_limits(model.parameters)
    if args.tensions is not None:
        _sized(args.tensions, model.n_tendons, "--tensions")
        tau = model.check_tensions(args.tensions, "--tensions")
        if (tau < 0).any():
            raise ValueError(
                "--tensions: expected tensions >= 0 [N] (a tendon cannot push), got "
                f"{tau.tolist()}"
            )
        within_limits(
            "--tensions",
            tau,
            max_tension,
            model.tendon_names,
            "N",
            f"the tension that strains the tendon or a section it crosses by {MAX_STRAIN:g}",
        )
        y_hat = model.displacements(tau)
    else:
        _sized(args.displacements, model.n_tendons, "--displacements")
        y_hat = model.check_displacements(args.displacements, "--displacements")
        within_limits(
            "--displacements",
            y_hat,
            max_displacement,
            model.tendon_names,
            "m",
            f"{MAX_STRAIN:g} of the tendon's length",
        )
    loads = {"tip_force": args.tip_force, "tip_moment": args.tip_moment, "gravity": args.gravity}
    for flag, value in loads.items():
        if value is not None:
            _sized(value, 3, "--" + flag.replace("_", "-"))
    if args.plant == "cosserat":
        return _solve_cosserat(
            model, args, y_hat, tau if args.tensions is not None else None, loads
        )
    given = [f"--{k.replace('_', '-')}" for k, v in loads.items() if v is not None]
    if given:
        raise ValueError(
            f"{', '.join(given)}: external loads need --plant cosserat (the linear beam "
            "model of the "
            "paper has none)"
        )
    start = time.perf_counter()
    solution = SlackSolver(model).solve(y_hat)
    elapsed = time.perf_counter() - start
    report = _report(model, solution, args.points_per_section)
    why = _implausible(solution.tensions, solution.configuration, max_tension, model.tendon_names)
    if report["converged"] and why:
        report.update(
            converged=False, status=f"implausible answer: {why}", tip_position=None, backbone=None
        )
        report.pop("bend_planes", None)
    report.update(
        command="solve",
        plant=args.plant,
        displacements=y_hat.tolist(),
        tensions=solution.tensions.tolist(),
        solve_time_s=elapsed,
    )
    if report["converged"]:
        report["tip_rotation"] = backbone(model, solution.configuration).tip_rotation.tolist()
    return report


def _solve_cosserat(
    model: BeamConfigurationModel,
    args: argparse.Namespace,
    y_hat: np.ndarray,
    tau: np.ndarray | None,
    loads: dict,
) -> dict:
    from catheter_control.sim.rod import CosseratRod, load_rod_parameters

    rod = CosseratRod(model.parameters, load_rod_parameters(args.path, model.parameters))
    if tau is not None:
        solution = rod.solve_tensions(tau, **loads)
        displacements = (
            rod.rest_path_lengths
            - solution.path_lengths
            + rod.tendon_compliance * solution.tensions
        )
    else:
        solution = rod.solve_displacements(
            model.model_displacements(y_hat), **loads
        )  # encoder -> the rod's
        displacements = model.model_displacements(y_hat)
    names = model.tendon_names
    report = {
        "converged": solution.converged,
        "status": solution.status,
        "tendon_names": list(names),
        "slack": solution.slack.tolist(),
        "effective_displacements": (np.asarray(displacements) + solution.slack).tolist(),
        "effective_tensions": solution.tensions.tolist(),
        "slack_tendons": [names[j] for j in np.flatnonzero(solution.slack > 0)],
        "configuration": solution.configuration.tolist(),
        "tip_position": None,
        "backbone": None,
        "command": "solve",
        "plant": "cosserat",
        "displacements": np.asarray(displacements).tolist(),
        "tensions": solution.tensions.tolist(),
        "solve_time_s": solution.solve_time_s,
        "tip_rotation": None,
    }
    if solution.converged:
        every = max(
            1, (len(solution.positions) - 1) // (args.points_per_section * model.n_sections)
        )
        points = solution.positions[::every]
        if not np.array_equal(points[-1], solution.positions[-1]):
            points = np.vstack([points, solution.positions[-1]])
        report.update(
            tip_position=solution.tip_position.tolist(),
            backbone=points.tolist(),
            tip_rotation=solution.tip_rotation.tolist(),
            bend_planes=[
                None if np.isnan(b) else float(b)
                for b in model.bend_planes(solution.configuration)
            ],
        )
    return report


def _implausible(
    tensions: np.ndarray, configuration: np.ndarray, max_tension: np.ndarray, names
) -> str:
    """Why the linear model's answer is beyond what it can mean ('' if it is not)."""
    beyond = np.flatnonzero(tensions > max_tension)
    if beyond.size:
        j = int(beyond[0])
        return f"tension of {names[j]} {tensions[j]:.4g} N beyond {max_tension[j]:.4g} N"
    strain = np.abs(np.asarray(configuration)[2::3])
    if (strain > MAX_STRAIN).any():
        i = int(np.argmax(strain))
        return (
            f"axial strain of section {i} {configuration[3 * i + 2]:.4g} beyond +-{MAX_STRAIN:g}"
        )
    return ""


def _json_safe(value):
    """NaN (an answer that did not converge) as JSON null."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def _sized(values: list[float], expected: int, flag: str) -> None:
    if len(values) != expected:
        raise ValueError(f"{flag}: expected {expected} comma-separated values, got {len(values)}")


def _report(
    model: BeamConfigurationModel, solution: SlackSolution, points_per_section: int
) -> dict:
    report = {
        "converged": solution.converged,
        "status": solution.status,
        "tendon_names": list(model.tendon_names),
        "slack": solution.slack.tolist(),
        "effective_displacements": solution.effective_displacements.tolist(),
        "effective_tensions": solution.tensions.tolist(),
        "slack_tendons": list(solution.slack_tendons),
        "configuration": solution.configuration.tolist(),
        "tip_position": None,
        "backbone": None,
    }
    if solution.converged:
        shape = backbone(model, solution.configuration, points_per_section)
        report["tip_position"] = shape.tip_position.tolist()
        report["backbone"] = shape.points.tolist()
        report["bend_planes"] = [
            None if np.isnan(b) else float(b) for b in model.bend_planes(solution.configuration)
        ]
    return report


if __name__ == "__main__":
    sys.exit(main())
