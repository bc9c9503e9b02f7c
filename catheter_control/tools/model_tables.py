"""The tables ``catheter_model`` prints of a report instead of its JSON.

:func:`print_tables` prints one report of ``catheter_model inverse`` or ``solve`` (the dict
:mod:`catheter_control.tools.model_cli` also prints as JSON): the status, a row per tendon (the
command or the given displacements, tensions, slack and, for a taut command, the bounds it is
on), the configuration per section, the tip position and the backbone points.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from catheter_control.control.commander import CommandMethod
from catheter_control.model import BeamConfigurationModel


def _fixed(value: float, scale: float, width: int) -> str:
    """``value * scale`` right-aligned in ``width`` with 4 decimals, ``n/a`` for NaN (no
    answer)."""
    return f"{value * scale:{width}.4f}" if np.isfinite(value) else f"{'n/a':>{width}}"


def print_tables(model: BeamConfigurationModel, report: dict) -> None:
    """Print ``report`` (of ``inverse`` or ``solve``) as ``catheter_model``'s tables: status,
    per tendon, the configuration per section, tip and backbone."""
    names = report["tendon_names"]
    print(f"status: {report['status']}  (converged: {report['converged']})")
    print()
    if report["command"] == "inverse" and report["method"] in ("constrained", "tip"):
        _print_bounded_command(report, names)
    elif report["command"] == "inverse":
        _print_inverse_command(report, names)
    else:
        _print_measured(report, names)
    print(f"slack tendons: {', '.join(report['slack_tendons']) or 'none'}")
    print()
    _print_configuration(report)
    if report["tip_position"] is not None:
        tip = np.asarray(report["tip_position"]) * 1e3
        print(f"\ntip position [mm]: x {tip[0]:.3f}  y {tip[1]:.3f}  z {tip[2]:.3f}")
        print("\nbackbone points [mm], base to tip:")
        for point in np.asarray(report["backbone"]) * 1e3:
            print(f"  {point[0]:10.3f} {point[1]:10.3f} {point[2]:10.3f}")


def _print_bounded_command(report: dict, names: Sequence[str]) -> None:
    """The taut command of ``--method constrained`` or a ``--tip`` goal: per tendon with the
    bounds it is on, the bounds, and how near the goal it came."""
    active: dict[str, list[str]] = {}
    for entry in report["tension_bounds_active"] + report["displacement_bounds_active"]:
        name, bound = entry.rsplit(" ", 1)
        active.setdefault(name, []).append(bound)
    print(f"{'tendon':<12}{'command y [mm]':>16}{'tension [N]':>13}{'slack [mm]':>12}  on bound")
    for j, name in enumerate(names):
        y, tau, slack = report["displacements"][j], report["tensions"][j], report["slack"][j]
        print(
            f"{name:<12}{_fixed(y, 1e3, 16)}{_fixed(tau, 1, 13)}{_fixed(slack, 1e3, 12)}  "
            f"{', '.join(active.get(name, [])) or '-'}"
        )
    print(
        f"\ntension bounds [N]: {report['min_tension']:g} .. {report['tension_limit']:g};  "
        "displacement "
        f"limits [mm]: {report['displacement_limits'][0] * 1e3:g} .. "
        f"{report['displacement_limits'][1] * 1e3:g}"
    )
    print(f"tension bounds active: {', '.join(report['tension_bounds_active']) or 'none'}")
    print(
        "displacement bounds active: "
        f"{', '.join(report['displacement_bounds_active']) or 'none'}"
    )
    if report["method"] == "tip":
        _print_tip_goal(report)
    else:
        _print_constrained_goal(report)


def _print_tip_goal(report: dict) -> None:
    """A ``--tip`` goal: active curvature limits, the goal, whether and how near it was reached."""
    goal = np.asarray(report["goal_position"]) * 1e3
    print(f"curvature limits active: {', '.join(report['curvature_limits_active']) or 'none'}")
    print(
        f"tip goal [mm]: x {goal[0]:.3f}  y {goal[1]:.3f}  z {goal[2]:.3f};  reached: "
        f"{'yes' if report['reachable'] else 'no'}, position error "
        f"{report['position_error'] * 1e3:.4g} mm"
        + (
            ""
            if report["goal_tangent"] is None
            else f", tangent error {np.degrees(report['tangent_error']):.3g} deg"
        )
        + f"  ({report['iterations']} iterations)"
    )
    if report["reason"]:
        print(f"why not: {report['reason']}")


def _print_constrained_goal(report: dict) -> None:
    """A constrained configuration goal: the weighted error and the unreachable components."""
    error = report["weighted_error"]
    print(
        f"weighted configuration error |W^1/2 (A y - q*)|: "
        f"{'n/a' if not np.isfinite(error) else f'{error:.4g}'}  (solver: "
        f"{report['solver_method']})"
    )
    print(
        "goal components the command cannot reach: "
        f"{', '.join(report['unreachable']) or 'none'}"
    )


def _print_inverse_command(report: dict, names: Sequence[str]) -> None:
    """The command of eq. 9, minimum-norm or geometric: per tendon with the tension it would
    need, the tendons that would have to push, eq. 9's rank."""
    print(
        f"{'tendon':<12}{'command y [mm]':>16}{'needed tension [N]':>20}{'slack [mm]':>12}"
        f"{'tension [N]':>13}"
    )
    for j, name in enumerate(names):
        print(
            f"{name:<12}{report['displacements'][j] * 1e3:16.4f}{report['tensions'][j]:20.4f}"
            f"{report['slack'][j] * 1e3:12.4f}{report['effective_tensions'][j]:13.4f}"
        )
    print(f"\ntendons that would have to push: {', '.join(report['pushing_tendons']) or 'none'}")
    if report["method"] == CommandMethod.WEIGHTED_PINV:
        print(
            "rank of W A (eq. 9): "
            f"{report['rank']}{' (rank deficient)' if report['rank_deficient'] else ''}"
        )
        print(
            "goal components the command cannot reach: "
            f"{', '.join(report['unreachable']) or 'none'}"
        )


def _print_measured(report: dict, names: Sequence[str]) -> None:
    """``solve``: per tendon, the displacement given, its slack and tension."""
    print(f"{'tendon':<12}{'measured y [mm]':>16}{'slack [mm]':>12}{'tension [N]':>13}")
    for j, name in enumerate(names):
        print(
            f"{name:<12}{report['displacements'][j] * 1e3:16.4f}"
            f"{report['slack'][j] * 1e3:12.4f}"
            f"{report['effective_tensions'][j]:13.4f}"
        )


def _print_configuration(report: dict) -> None:
    """The configuration per section (predicted, slack-aware, beside the goal for ``inverse``)."""
    q = np.asarray(report["configuration"]).reshape(-1, 3)
    goal = np.asarray(report["goal"]).reshape(-1, 3) if "goal" in report else None
    header = (
        f"{'section':<9}{'kappa_x [1/m]':>15}{'kappa_z [1/m]':>15}{'axial strain':>14}"
        f"{'bend plane [deg]':>18}"
    )
    print(("predicted (slack-aware) configuration" if goal is not None else "configuration") + ":")
    print(header + (f"{'goal kappa_x':>14}{'goal kappa_z':>14}" if goal is not None else ""))
    for i, row in enumerate(q):
        beta = report.get("bend_planes", [None] * len(q))[i]
        line = (
            f"{i:<9}{row[0]:15.4f}{row[1]:15.4f}{row[2]:14.6f}"
            f"{'-' if beta is None else f'{np.degrees(beta):.1f}':>18}"
        )
        if goal is not None:
            line += f"{goal[i, 0]:14.4f}{goal[i, 1]:14.4f}"
        print(line)
