"""``catheter_demo``: the paper's Fig. 8 experiment (§V) on the default catheter, with the model.

Goal: the proximal articulating section straight and the distal section
flexed 90° towards +z. Two commands are compared, as in Fig. 8:

* "decoupled": the inverse kinematics of eq. 9 with ``W = diag(0,0,0,1,1,0,1,1,0)``;
* "coupled": the purely geometric command, only the distal tendon on the +z
  side pulled by the path length of the distal bend.

Each is run through the slack-aware forward kinematics (eq. 8) to give the
configuration the catheter reaches, its tensions and slack, and the tip error
against the commanded shape.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np

from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    SlackSolver,
    backbone,
    default_parameters_path,
    load_parameters,
)


def fig8_goal(model: BeamConfigurationModel, bend_angle: float = np.pi / 2) -> np.ndarray:
    """Fig. 8 goal: every section straight except the most distal, bent ``bend_angle`` [rad] towards +z."""
    goal = np.zeros(model.configuration_size)
    goal[-3] = bend_angle / model.parameters.sections[-1].length
    return goal


def geometric_command(model: BeamConfigurationModel, goal: np.ndarray) -> np.ndarray:
    """The purely geometric "coupled" command of §V: only the distal tendon best aligned with the bend is pulled.

    Its displacement is the tendon's path-length change over the distal bend,
    ``l0 (d_z kappa_x - d_x kappa_z)``; every other tendon stays at zero.
    """
    distal = model.n_sections - 1
    kappa = goal[-3:-1]
    best, best_path = None, -np.inf
    for j, tendon in enumerate(model.parameters.tendons):
        if tendon.section != distal:
            continue
        d_x, d_z = tendon.location[distal]
        path = model.parameters.sections[distal].length * (d_z * kappa[0] - d_x * kappa[1])
        if path > best_path:
            best, best_path = j, path
    if best is None:
        raise ValueError("geometric command: no tendon terminates on the distal section")
    command = np.zeros(model.n_tendons)
    command[best] = best_path
    return command


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="catheter_demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)")
    args = parser.parse_args(argv)
    try:
        model = BeamConfigurationModel(load_parameters(args.params or default_parameters_path()))
        goal = fig8_goal(model)
        solver = SlackSolver(model)
        decoupled = InverseKinematics(model, slack_solver=solver).solve(goal)
        decoupled_reached = decoupled.predicted
        coupled_command = geometric_command(model, goal)
        coupled_reached = solver.solve(coupled_command)
    except (ValueError, FileNotFoundError) as exc:
        print(f"catheter_demo: error: {exc}", file=sys.stderr)
        return 2

    names = model.tendon_names
    print("Fig. 8 (Camarillo et al. 2009, section V): proximal section straight, distal section flexed 90 deg towards +z")
    print("model: beam configuration model with slack (eqs. 5, 8), default catheter (Table I)\n")
    print("tendons            decoupled (eq. 9)                                coupled (geometric)")
    print(f"{'':<10}{'y [mm]':>9}{'unbounded tau [N]':>19}{'slack [mm]':>12}{'tau [N]':>10}"
          f"{'y [mm]':>11}{'slack [mm]':>12}{'tau [N]':>10}")
    for j, name in enumerate(names):
        print(f"{name:<10}{decoupled.displacements[j] * 1e3:9.3f}{decoupled.tensions[j]:19.3f}"
              f"{decoupled_reached.slack[j] * 1e3:12.3f}{decoupled_reached.tensions[j]:10.3f}"
              f"{coupled_command[j] * 1e3:11.3f}{coupled_reached.slack[j] * 1e3:12.3f}{coupled_reached.tensions[j]:10.3f}")
    print(f"\nthe unbounded inverse asks to push: {', '.join(decoupled.pushing_tendons) or 'none'}; "
          f"slack estimated on: {', '.join(decoupled_reached.slack_tendons) or 'none'} (decoupled), "
          f"{', '.join(coupled_reached.slack_tendons) or 'none'} (coupled)\n")

    shapes = {
        "command": backbone(model, goal),
        "decoupled": backbone(model, decoupled_reached.configuration),
        "coupled": backbone(model, coupled_reached.configuration),
    }
    configs = {"command": goal, "decoupled": decoupled_reached.configuration, "coupled": coupled_reached.configuration}
    print(f"{'section':<9}{'':<11}{'kappa_x [1/m]':>14}{'kappa_z [1/m]':>14}{'strain':>10}"
          f"{'bend angle [deg]':>18}{'bend plane [deg]':>18}")
    for i in range(model.n_sections):
        for label, q in configs.items():
            kx, kz, eps = q[3 * i : 3 * i + 3]
            angle = np.degrees(np.hypot(kx, kz) * model.parameters.sections[i].length * (1 - eps))
            beta = model.bend_planes(q)[i]
            # a bend plane is only meaningful where the section actually bends
            shown = "-" if np.isnan(beta) or angle < 0.05 else f"{np.degrees(beta):.1f}"
            print(f"{i:<9}{label:<11}{kx:14.3f}{kz:14.3f}{eps:10.5f}{angle:18.2f}{shown:>18}")
    print()
    target = shapes["command"].tip_position
    for label in ("decoupled", "coupled"):
        tip = shapes[label].tip_position
        print(f"tip {label:<10} x {tip[0] * 1e3:8.2f}  y {tip[1] * 1e3:8.2f}  z {tip[2] * 1e3:8.2f} mm   "
              f"error to command {np.linalg.norm(tip - target) * 1e3:6.2f} mm")
    print(f"tip {'command':<10} x {target[0] * 1e3:8.2f}  y {target[1] * 1e3:8.2f}  z {target[2] * 1e3:8.2f} mm")
    return 0 if decoupled_reached.converged and coupled_reached.converged else 1


if __name__ == "__main__":
    sys.exit(main())
