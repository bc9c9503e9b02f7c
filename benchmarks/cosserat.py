"""Benchmark of the Cosserat-rod plant beside the linear model, and the linear inverse's error on the rod.

``python benchmarks/cosserat.py [--quick]`` on the default catheter
(Table I, rod defaults of ``config/catheter.yaml``):

1. solve times (median of repeated calls, the numba kernel compiled beforehand):
   a cold solve (no initial guess) and a warm-started one after a small change
   (0.5 % of the displacements), for tension control with a tip force and
   gravity and for displacement control with gravity (and, for information,
   a 1 N lateral tip force that needs load steps from rest); beside the linear
   model's forward kinematics (``q = A y``) and its slack-aware solve (eq. 8),
   measured in the same run. Targets: cold <= 20 ms, warm <= 3 ms.
2. the tip error the linear inverse (eq. 9) leaves on the rod, against the
   distal bend angle 0..180 deg (proximal straight, distal towards +z as in
   Fig. 8): the rod driven by the linear command, without and with gravity
   (-9.81 m/s^2 along -z of ``catheter_base``), against the goal's tip.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Callable, Sequence

import numpy as np

from catheter_control.model import (BeamConfigurationModel, InverseKinematics, SlackSolver, backbone,
                                    default_parameters, default_parameters_path)
from catheter_control.model.scenarios import fig8_goal
from catheter_control.sim.rod import CosseratRod, load_rod_parameters

TARGETS_MS = {"cold": 20.0, "warm": 3.0}
GRAVITY = np.array([0.0, 0.0, -9.81])


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls [ms]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/cosserat.py", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and angles (smoke test)")
    args = parser.parse_args(argv)
    params = default_parameters()
    model = BeamConfigurationModel(params)
    t0 = time.perf_counter()
    rod = CosseratRod(params, load_rod_parameters(default_parameters_path(), params))
    print(f"Cosserat rod on the default catheter: {model.n_sections} sections, {model.n_tendons} tendons, "
          f"{rod.rod.steps_per_section.tolist()} RK4 steps per section; kernel ready in {time.perf_counter() - t0:.2f} s"
          " (numba, cached)")
    repeats = 5 if args.quick else 50
    ik = InverseKinematics(model)
    y = ik.solve(fig8_goal(model)).displacements  # Fig. 8: distal section 90 deg towards +z
    tau = model.tensions(np.maximum(y, 0))
    tau = np.maximum(tau, 0.0)
    force = np.array([0.0, 0.0, 0.02])

    rows = []
    cold_t = rod.solve_tensions(tau, tip_force=force, gravity=GRAVITY)
    rows.append(("tension control, tip force + gravity, cold",
                 _median_ms(lambda: rod.solve_tensions(tau, tip_force=force, gravity=GRAVITY), repeats),
                 cold_t.iterations, "cold"))
    rows.append(("tension control, tip force + gravity, warm",
                 _median_ms(lambda: rod.solve_tensions(tau * 1.005, tip_force=force, gravity=GRAVITY,
                                                       initial_guess=cold_t), repeats),
                 rod.solve_tensions(tau * 1.005, tip_force=force, gravity=GRAVITY, initial_guess=cold_t).iterations,
                 "warm"))
    cold_d = rod.solve_displacements(y, gravity=GRAVITY)
    rows.append(("displacement control + slack, gravity, cold",
                 _median_ms(lambda: rod.solve_displacements(y, gravity=GRAVITY), repeats), cold_d.iterations, "cold"))
    rows.append(("displacement control + slack, gravity, warm",
                 _median_ms(lambda: rod.solve_displacements(y * 1.005, gravity=GRAVITY, initial_guess=cold_d), repeats),
                 rod.solve_displacements(y * 1.005, gravity=GRAVITY, initial_guess=cold_d).iterations, "warm"))
    big = np.array([1.0, 0.0, 0.0])  # F L^2 / EI = 29 on the distal sections: load steps from rest
    cold_big = rod.solve_tensions(np.zeros(model.n_tendons), tip_force=big)
    rows.append(("tension control, 1 N lateral tip force, cold (info)",
                 _median_ms(lambda: rod.solve_tensions(np.zeros(model.n_tendons), tip_force=big), max(3, repeats // 10)),
                 cold_big.iterations, "info"))
    for sol in (cold_t, cold_d, cold_big):
        if not sol.converged:
            print(f"  a benchmark solve did not converge: {sol.status}")
    solver = SlackSolver(model)
    fk = _median_ms(lambda: model.forward_kinematics(y), repeats * 20)
    slack = _median_ms(lambda: solver.solve(y), repeats * 20)
    print(f"\n== solve times (median of {repeats}) beside the linear model in this run")
    print(f"   {'case':48} {'ms':>8} {'integrations':>13} {'x linear FK':>12} {'x linear eq. 8':>15}")
    for label, ms, iterations, kind in rows:
        print(f"   {label:48} {ms:8.3f} {iterations:13d} {ms / fk:12.0f} {ms / slack:15.0f}")
    print(f"   {'linear FK q = A y':48} {fk:8.4f}")
    print(f"   {'linear slack-aware FK (eq. 8, OSQP)':48} {slack:8.4f}")

    print("\n== tip error of the linear inverse (eq. 9) on the rod: proximal straight, distal bent towards +z")
    print("   goal tip vs: the linear model's own slack-aware prediction of the command, the rod driven by it"
          " (no load), the rod under gravity; and the rod (no load) vs the linear prediction")
    print(f"   {'distal bend deg':>16} {'linear pred mm':>15} {'rod mm':>8} {'rod+gravity mm':>15} {'rod-linear mm':>14}"
          f" {'rod tensions N (gravity)':>28}")
    angles = (0, 90, 180) if args.quick else (0, 15, 30, 45, 60, 90, 120, 150, 180)
    previous = None
    for angle in angles:
        q = fig8_goal(model, math.radians(angle))
        command = ik.solve(q)
        target = backbone(model, q).tip_position
        predicted = backbone(model, command.predicted.configuration).tip_position
        free = rod.solve_displacements(command.displacements)
        heavy = rod.solve_displacements(command.displacements, gravity=GRAVITY, initial_guess=previous)
        previous = heavy if heavy.converged else None
        cells = [f"{1e3 * np.linalg.norm(predicted - target):.3f}"]
        for sol, ref in ((free, target), (heavy, target), (free, predicted)):
            cells.append(f"{1e3 * np.linalg.norm(sol.tip_position - ref):.3f}" if sol.converged else "no conv.")
        tensions = ", ".join(f"{t:.2f}" for t in heavy.tensions) if heavy.converged else "-"
        print(f"   {angle:16d} {cells[0]:>15} {cells[1]:>8} {cells[2]:>15} {cells[3]:>14} {tensions:>28}")

    print("\n== targets")
    for label, ms, _, kind in rows:
        if kind not in TARGETS_MS:
            continue
        ok = ms <= TARGETS_MS[kind]
        print(f"   {'met ' if ok else 'MISS'}  {kind} <= {TARGETS_MS[kind]:g} ms: {label}: {ms:.3f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
