"""Benchmark of the Cosserat-rod plant beside the linear model, and the linear inverse's error on
the rod.

``python benchmarks/cosserat.py [--quick]`` on the default catheter
(Table I, rod defaults of ``config/catheter.yaml``):

1. solve times (median of repeated calls, the numba kernel compiled beforehand):
   a cold solve (no initial guess) and a warm-started one after a small change
   (0.5 % of the displacements), for tension control with a tip force and
   gravity and for displacement control with gravity (and, for information,
   a 1 N lateral tip force that needs load steps from rest); beside the linear
   model's forward kinematics (``q = A y``) and its slack-aware solve (eq. 8),
   measured in the same run. Targets: cold <= 20 ms, warm <= 3 ms.
2. warm displacement-control solves under gravity against the step from the
   previous solution (1 um to 0.5 mm, the most a 50 mm/s slew moves a spool
   in one 10 ms plant period), with the first-order predictor (Newton from
   ``x_prev + dx/dy dy``, the default) and without it (from ``x_prev``, the
   baseline), from two solutions with different slack tendons; and a 50 mm/s
   slew solved at the 100 Hz plant rate step by step, per-solve times (the
   simulated drive's tick must not starve: its loop_timeout is 0.25 s).
   Target: warm <= 3 ms for every step up to 0.5 mm, with the predictor.
3. the tip error the linear inverse (eq. 9) leaves on the rod, against the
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

from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    SlackSolver,
    backbone,
    default_parameters,
    default_parameters_path,
)
from catheter_control.model.scenarios import fig8_goal
from catheter_control.sim.rod import CosseratRod, load_rod_parameters

TARGETS_MS = {"cold": 20.0, "warm": 3.0}
GRAVITY = np.array([0.0, 0.0, -9.81])
#: Solutions the warm-step table starts from (tendon 2, then tendon 1 slack) [m], the step
#: direction.
STEP_BASES = (
    np.array([0.6e-3, 0.2e-3, 0.2e-3, 3.5e-3]),
    np.array([2.2e-3, 0.4e-3, 1.9e-3, 3.0e-3]),
)
STEP_DIRECTION = np.array([1.0, -1.0, 0.5, -0.5])
STEPS_M = (1e-6, 1e-5, 5e-5, 2e-4, 5e-4)
#: The slew of the plant-rate run: 50 mm/s (the drive's max_setpoint_speed) at 100 Hz, back and
#: forth over 2 mm of the fastest spool [m/s, Hz, m].
SLEW_SPEED, PLANT_RATE, SLEW_AMPLITUDE = 0.05, 100.0, 2e-3


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls [ms]."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/cosserat.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer repeats and angles (smoke test)"
    )
    args = parser.parse_args(argv)
    params = default_parameters()
    model = BeamConfigurationModel(params)
    t0 = time.perf_counter()
    rod = CosseratRod(params, load_rod_parameters(default_parameters_path(), params))
    print(
        f"Cosserat rod on the default catheter: {model.n_sections} sections, "
        f"{model.n_tendons} tendons, "
        f"{rod.rod.steps_per_section.tolist()} RK4 steps per section; kernel ready in "
        f"{time.perf_counter() - t0:.2f} s"
        " (numba, cached)"
    )
    repeats = 5 if args.quick else 50
    ik = InverseKinematics(model)
    y = ik.solve(fig8_goal(model)).displacements  # Fig. 8: distal section 90 deg towards +z
    tau = model.tensions(np.maximum(y, 0))
    tau = np.maximum(tau, 0.0)
    force = np.array([0.0, 0.0, 0.02])

    rows = []
    cold_t = rod.solve_tensions(tau, tip_force=force, gravity=GRAVITY)
    rows.append(
        (
            "tension control, tip force + gravity, cold",
            _median_ms(lambda: rod.solve_tensions(tau, tip_force=force, gravity=GRAVITY), repeats),
            cold_t.iterations,
            "cold",
        )
    )
    rows.append(
        (
            "tension control, tip force + gravity, warm",
            _median_ms(
                lambda: rod.solve_tensions(
                    tau * 1.005, tip_force=force, gravity=GRAVITY, initial_guess=cold_t
                ),
                repeats,
            ),
            rod.solve_tensions(
                tau * 1.005, tip_force=force, gravity=GRAVITY, initial_guess=cold_t
            ).iterations,
            "warm",
        )
    )
    cold_d = rod.solve_displacements(y, gravity=GRAVITY)
    rows.append(
        (
            "displacement control + slack, gravity, cold",
            _median_ms(lambda: rod.solve_displacements(y, gravity=GRAVITY), repeats),
            cold_d.iterations,
            "cold",
        )
    )
    rows.append(
        (
            "displacement control + slack, gravity, warm",
            _median_ms(
                lambda: rod.solve_displacements(y * 1.005, gravity=GRAVITY, initial_guess=cold_d),
                repeats,
            ),
            rod.solve_displacements(y * 1.005, gravity=GRAVITY, initial_guess=cold_d).iterations,
            "warm",
        )
    )
    big = np.array([1.0, 0.0, 0.0])  # F L^2 / EI = 29 on the distal sections: load steps from rest
    cold_big = rod.solve_tensions(np.zeros(model.n_tendons), tip_force=big)
    rows.append(
        (
            "tension control, 1 N lateral tip force, cold (info)",
            _median_ms(
                lambda: rod.solve_tensions(np.zeros(model.n_tendons), tip_force=big),
                max(3, repeats // 10),
            ),
            cold_big.iterations,
            "info",
        )
    )
    for sol in (cold_t, cold_d, cold_big):
        if not sol.converged:
            print(f"  a benchmark solve did not converge: {sol.status}")
    solver = SlackSolver(model)
    fk = _median_ms(lambda: model.forward_kinematics(y), repeats * 20)
    slack = _median_ms(lambda: solver.solve(y), repeats * 20)
    print(f"\n== solve times (median of {repeats}) beside the linear model in this run")
    print(
        f"   {'case':48} {'ms':>8} {'integrations':>13} {'x linear FK':>12} {'x linear eq. 8':>15}"
    )
    for label, ms, iterations, kind in rows:
        print(f"   {label:48} {ms:8.3f} {iterations:13d} {ms / fk:12.0f} {ms / slack:15.0f}")
    print(f"   {'linear FK q = A y':48} {fk:8.4f}")
    print(f"   {'linear slack-aware FK (eq. 8, OSQP)':48} {slack:8.4f}")

    step_rows = _warm_steps(rod, max(3, repeats // 5))
    _slew(rod, 0.2 if args.quick else 1.0)

    print(
        "\n== tip error of the linear inverse (eq. 9) on the rod: proximal straight, distal "
        "bent towards +z"
    )
    print(
        "   goal tip vs: the linear model's own slack-aware prediction of the command, the rod "
        "driven by it"
        " (no load), the rod under gravity; and the rod (no load) vs the linear prediction"
    )
    print(
        f"   {'distal bend deg':>16} {'linear pred mm':>15} {'rod mm':>8} {'rod+gravity mm':>15} "
        f"{'rod-linear mm':>14}"
        f" {'rod tensions N (gravity)':>28}"
    )
    angles = (0, 90, 180) if args.quick else (0, 15, 30, 45, 60, 90, 120, 150, 180)
    previous = None
    for angle in angles:
        q = fig8_goal(model, math.radians(angle))
        command = ik.solve(q)
        target = backbone(model, q).tip_position
        predicted = backbone(model, command.predicted.configuration).tip_position
        free = rod.solve_displacements(command.displacements)
        heavy = rod.solve_displacements(
            command.displacements, gravity=GRAVITY, initial_guess=previous
        )
        previous = heavy if heavy.converged else None
        cells = [f"{1e3 * np.linalg.norm(predicted - target):.3f}"]
        for sol, ref in ((free, target), (heavy, target), (free, predicted)):
            cells.append(
                f"{1e3 * np.linalg.norm(sol.tip_position - ref):.3f}"
                if sol.converged
                else "no conv."
            )
        tensions = ", ".join(f"{t:.2f}" for t in heavy.tensions) if heavy.converged else "-"
        print(
            f"   {angle:16d} {cells[0]:>15} {cells[1]:>8} {cells[2]:>15} {cells[3]:>14} "
            f"{tensions:>28}"
        )

    print("\n== targets")
    for label, ms, _, kind in rows:
        if kind not in TARGETS_MS:
            continue
        ok = ms <= TARGETS_MS[kind]
        print(
            f"   {'met ' if ok else 'MISS'}  {kind} <= {TARGETS_MS[kind]:g} ms: "
            f"{label}: {ms:.3f} ms"
        )
    worst = max(predicted for _, _, predicted, _, _, _, _ in step_rows)
    print(
        f"   {'met ' if worst <= TARGETS_MS['warm'] else 'MISS'}  warm <= {TARGETS_MS['warm']:g} "
        "ms for every step "
        f"<= {1e3 * max(STEPS_M):g} mm with the predictor: worst {worst:.3f} ms"
    )
    return 0


def _warm_steps(rod: CosseratRod, repeats: int) -> list[tuple]:
    """The warm-step table: (base, step, ms and integrations with / without the predictor, vs cold)
    per row."""
    out = []
    print(
        f"\n== warm displacement-control solves under gravity vs the step from the previous "
        f"solution (median of"
        f" {repeats}); baseline: the same warm start without the predictor, this run"
    )
    print(
        f"   step = h x {STEP_DIRECTION.tolist()}; tensions vs a cold solve of the same "
        "displacements"
    )
    print(
        f"   {'base':>4} {'h mm':>7} {'taut before -> after':>21} {'predictor ms':>13} "
        f"{'integr.':>8}"
        f" {'x_prev ms':>10} {'integr.':>8} {'speed-up':>9} {'max |dtau| N':>13}"
    )
    for b, base in enumerate(STEP_BASES):
        last = rod.solve_displacements(base, gravity=GRAVITY)
        for h in STEPS_M:
            y = base + h * STEP_DIRECTION
            cold = rod.solve_displacements(y, gravity=GRAVITY)
            cells = []
            for predictor in (True, False):
                solution = rod.solve_displacements(
                    y, gravity=GRAVITY, initial_guess=last, predictor=predictor
                )
                ms = _median_ms(
                    lambda: rod.solve_displacements(
                        y, gravity=GRAVITY, initial_guess=last, predictor=predictor
                    ),
                    repeats,
                )
                cells += [ms, solution.iterations if solution.converged else -1]
                if predictor:
                    error = float(np.abs(solution.tensions - cold.tensions).max())
            taut = (
                "".join("1" if t > 0 else "0" for t in last.tensions)
                + " -> "
                + "".join("1" if t > 0 else "0" for t in cold.tensions)
            )
            print(
                f"   {b:4d} {1e3 * h:7.3f} {taut:>21} {cells[0]:13.3f} {cells[1]:8d} "
                f"{cells[2]:10.3f} {cells[3]:8d}"
                f" {cells[2] / cells[0]:9.1f} {error:13.1e}"
            )
            out.append((b, h, cells[0], cells[1], cells[2], cells[3], error))
            if cells[1] < 0 or cells[3] < 0:
                print("  a benchmark solve did not converge")
    return out


def _slew(rod: CosseratRod, duration: float) -> dict[bool, np.ndarray]:
    """The plant at its rate under a 50 mm/s slew back and forth (a triangle wave: tendon 0 pulled,
    its antagonist paid out, the distal pair half as fast) for ``duration`` [s], each solve warm
    from the last: per-solve times [ms], with and without the predictor."""
    n = int(round(duration * PLANT_RATE))
    velocity = SLEW_SPEED * STEP_DIRECTION  # the fastest spool at the slew speed
    period = 2 * SLEW_AMPLITUDE / SLEW_SPEED
    start = STEP_BASES[0]
    times: dict[bool, np.ndarray] = {}
    for predictor in (True, False):
        last = rod.solve_displacements(start, gravity=GRAVITY)
        ms = []
        for k in range(1, n + 1):
            phase = (k / PLANT_RATE) % period
            y = start + velocity * min(phase, period - phase)
            t0 = time.perf_counter()
            solution = rod.solve_displacements(
                y, gravity=GRAVITY, initial_guess=last, predictor=predictor
            )
            ms.append(1e3 * (time.perf_counter() - t0))
            if not solution.converged:
                print(f"  a benchmark solve did not converge: {solution.status}")
                solution = rod.solve_displacements(y, gravity=GRAVITY)
            last = solution
        times[predictor] = np.array(ms)
    print(
        f"\n== the plant at {PLANT_RATE:g} Hz under a {1e3 * SLEW_SPEED:g} mm/s slew back "
        "and forth over "
        f"{1e3 * SLEW_AMPLITUDE:g} mm ({1e3 * SLEW_SPEED / PLANT_RATE:g} mm per solve, {n} "
        "solves), each warm from "
        "the last"
    )
    print(f"   {'start':>12} {'median ms':>10} {'p90 ms':>8} {'max ms':>8} {'total s':>8}")
    for predictor, label in ((True, "predictor"), (False, "x_prev")):
        t = times[predictor]
        print(
            f"   {label:>12} {np.median(t):10.3f} {np.percentile(t, 90):8.3f} {t.max():8.3f} "
            f"{t.sum() / 1e3:8.3f}"
        )
    return times


if __name__ == "__main__":
    raise SystemExit(main())
