"""Benchmark of the closed loop (issue 10 §4): the controller step per measurement, beside the
inverses it calls.

Run as ``python benchmarks/control.py`` (``make bench-control``). Per
measurement at 30 Hz the commander runs the controller's update (a tip
Jacobian, a damped least-squares step, the back-calculation through the
bounded inverse), the Smith predictor (the slack-aware model of the encoder
reading of the capture instant and two tip evaluations) and the inverse of
the new reference; each part is timed beside eq. 9 and the tension-constrained
inverse measured in the same run. The measurements are those of a plant
whose sections are 30 % stiffer than the model, so every update integrates.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from common import per_call_us

from catheter_control.control import ConfigurationCommander
from catheter_control.control.feedback import make_feedback
from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    SlackSolver,
    TensionConstrainedInverse,
    default_parameters,
    default_weights,
)
from catheter_control.model.scenarios import fig9_goal
from catheter_control.model.tip import tip_kinematics

MS = 1_000_000  # ns


def stiffer_plant(model: BeamConfigurationModel) -> SlackSolver:
    """The linear plant with its articulating sections 30 % stiffer than the model (a model error
    to correct)."""
    p = model.parameters
    sections = tuple(
        s if i == 0 else dataclasses.replace(s, bending_stiffness=1.3 * s.bending_stiffness)
        for i, s in enumerate(p.sections)
    )
    return SlackSolver(BeamConfigurationModel(dataclasses.replace(p, sections=sections)))


def figures(model: BeamConfigurationModel, calls: int, repeats: int) -> dict:
    goal = fig9_goal(model)
    weights = default_weights(model)
    ik, constrained = InverseKinematics(model), TensionConstrainedInverse(model)
    plant = stiffer_plant(model)
    command = constrained.solve(goal).displacements
    f = {
        "eq9": per_call_us(lambda i: ik.solve(goal), calls, repeats),
        "constrained": per_call_us(lambda i: constrained.solve(goal), calls, repeats),
        "tip": per_call_us(lambda i: tip_kinematics(model, goal), calls, repeats),
        "slack": per_call_us(lambda i: plant.solve(command), calls, repeats),
    }

    def realize(reference):
        solution = constrained.solve(reference)
        return solution.configuration, bool(solution.displacement_bounds_active)

    reached = plant.solve(constrained.solve(goal).displacements).configuration
    measured_p = tip_kinematics(model, reached, jacobian=False).position
    measured_q = reached.copy()
    measured_q[2] = np.nan  # not observable
    goal_p = tip_kinematics(model, goal, jacobian=False).position

    def controller(mode: str):
        fb = make_feedback(
            mode,
            model,
            weights,
            {"feedback_outlier_distance": 1.0, "feedback_outlier_curvature": 1e3},
        )
        if mode == "tip":
            return lambda i: fb.update(goal, goal_p, measured_p, i / 30.0, i / 30.0, realize)
        return lambda i: fb.update(goal, measured_q, i / 30.0, i / 30.0, realize)

    f["tip_update"] = per_call_us(None, calls, repeats, fresh=lambda: controller("tip"))
    f["configuration_update"] = per_call_us(
        None, calls, repeats, fresh=lambda: controller("configuration")
    )

    def commander(mode: str):
        c = ConfigurationCommander(
            model,
            {
                "method": "constrained",
                "feedback": mode,
                "feedback_outlier_distance": 1.0,
                "feedback_outlier_curvature": 1e3,
            },
        )
        c.goal(goal, 0)

        def step(i: int):
            now = (i + 1) * 33 * MS
            y = c.command
            c.spools(now - 50 * MS, y)
            q = plant.solve(y).configuration
            if mode == "tip":
                c.measurement(
                    now, now - 50 * MS, tip=tip_kinematics(model, q, jacobian=False).position
                )
            else:
                q[2] = np.nan
                c.measurement(now, now - 50 * MS, configuration=q)

        return step

    # the plant's own solve and tip are in these loops: they are subtracted below
    f["commander_tip"] = per_call_us(None, calls, repeats, fresh=lambda: commander("tip"))
    f["commander_configuration"] = per_call_us(
        None, calls, repeats, fresh=lambda: commander("configuration")
    )
    return f


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/control.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--calls",
        type=int,
        default=300,
        help="measurements per repeat (default 300: 10 s at 30 Hz)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (default 5)")
    args = parser.parse_args(argv)
    model = BeamConfigurationModel(default_parameters())
    f = figures(model, args.calls, args.repeats)
    plant_cost = f["slack"] + f["tip"]
    rows = [
        ("inverse kinematics (eq. 9), Fig. 9 goal", f["eq9"], "baseline"),
        (
            "tension-constrained inverse, same goal (warm)",
            f["constrained"],
            f"{f['constrained'] / f['eq9']:.1f} x eq. 9",
        ),
        ("tip kinematics with the analytic Jacobian", f["tip"], ""),
        (
            "slack-aware forward kinematics (eq. 8)",
            f["slack"],
            "the Smith predictor's model of the encoders",
        ),
        (
            "tip feedback: controller update (incl. realize)",
            f["tip_update"],
            f"{f['tip_update'] / f['constrained']:.1f} x the constrained inverse",
        ),
        (
            "configuration feedback: controller update",
            f["configuration_update"],
            f"{f['configuration_update'] / f['constrained']:.1f} x the constrained inverse",
        ),
        (
            "commander.measurement, tip (predictor + update + command)",
            f["commander_tip"] - plant_cost,
            f"{(f['commander_tip'] - plant_cost) / 33333 * 100:.2f} % of a 30 Hz frame",
        ),
        (
            "commander.measurement, configuration",
            f["commander_configuration"] - f["slack"],
            f"{(f['commander_configuration'] - f['slack']) / 33333 * 100:.2f} % of a 30 Hz frame",
        ),
    ]
    print("== closed loop, default catheter: per measurement ==")
    print(f"  {'call':<58}{'µs/call':>9}   beside")
    for name, value, beside in rows:
        print(f"  {name:<58}{value:9.1f}   {beside}")
    print("  (the commander rows exclude the simulated plant's own solve in the loop)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
