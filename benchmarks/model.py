"""Benchmark of the model: per-call times beside baselines measured in the same run.

``python benchmarks/model.py`` (or ``make bench``) times, on the default
catheter (Table I) and on a 10-section, 40-tendon catheter:

* forward kinematics ``q = A y`` (eq. 5) and inverse kinematics (eq. 9);
* slack-aware forward kinematics (eq. 8, :class:`SlackSolver`) on a stream of
  encoder readings (successive readings close together, as a drive publishes
  them) and "cold" (every call from a different random reading, slack-set reuse
  off, so every call runs OSQP);
* the raw OSQP solve of the same QP (``update`` + ``solve`` of the same set-up
  problem, nothing else), OSQP on eq. 8 as the paper writes it, and scipy's
  SLSQP on the same QP. The raw OSQP and SLSQP calls are built from the
  solver's public attributes (``problem``, ``equilibration``) and the model's
  ``tension_stiffness_matrix``: the same dimensionless, equilibrated QP.

* the tension-constrained inverse (:class:`TensionConstrainedInverse`)
  beside eq. 9 in the same run: warm (one solver, a stream of nearby
  goals that ask some tendon to push: the previous active set answers), on
  independent goals (one solver), OSQP every call (``reuse_active_set=False``)
  and cold (a fresh object per call: OSQP set-up included);
* the task-space inverse (:class:`~catheter_control.control.task_space.TipInverse`)
  per tip goal: warm (a stream of nearby tip goals, each started
  from the last solution) and cold (``reset()``: from pre-tension, a goal far
  from the last), and its set-up.

Times are medians over repeats of per-call means; the machine is shared, so
read ratios (measured back to back) rather than absolute numbers. The run ends
with the targets on the default catheter, ``met`` or ``MISS``; a MISS line says
in the same line what the target is measured against (a wall-time budget for
one idle core, or a baseline of the same run) and why it missed here (the load
average beside the core count); a row not run says why.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable, Sequence

import numpy as np
import scipy.optimize

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    Section,
    SlackSolver,
    Tendon,
    TensionConstrainedInverse,
    backbone,
    default_parameters,
)

try:  # the task-space inverse; the benchmark runs without it
    from catheter_control.control.task_space import TipInverse

    TIP_IMPORT_ERROR = ""
except ImportError as exc:  # pragma: no cover - a partial install
    TipInverse = None
    TIP_IMPORT_ERROR = f"catheter_control.control.task_space not importable: {exc}"

from common import machine_load, per_call_us, readings

TARGETS = {
    "ik_us": 10.0,
    "slack_vs_raw": 1.3,
    "slsqp_speedup": 20.0,
    "slack_default_us": 50.0,
    "constrained_warm_us": 60.0,
}


def goal_stream(model: BeamConfigurationModel, count: int, seed: int) -> list[np.ndarray]:
    """Configuration goals along a slow random walk of ``A y`` with ``y`` of either sign: eq. 9
    asks some tendon
    to push, so tension bounds are active (the Fig. 8 situation), and successive goals are
    close."""
    rng = np.random.default_rng(seed)
    y = rng.normal(0.0, 2e-3, model.n_tendons)
    goals = []
    for _ in range(count):
        y = y + rng.normal(0.0, 2e-5, model.n_tendons)
        goals.append(model.forward_matrix @ y)
    return goals


def constrained_figures(model: BeamConfigurationModel, calls: int, repeats: int) -> dict:
    """The tension-constrained inverse per call, beside eq. 9 on the same goals (same run)."""
    f = {}
    stream = goal_stream(model, 256, 4)
    rng = np.random.default_rng(5)
    independent = [
        model.forward_matrix @ rng.normal(0.0, 2e-3, model.n_tendons) for _ in range(64)
    ]
    ik = InverseKinematics(model)
    warm = TensionConstrainedInverse(model)
    every = TensionConstrainedInverse(model, reuse_active_set=False)
    f["c_eq9"] = per_call_us(lambda i: ik.solve(stream[i % 256]), calls, repeats)
    f["c_warm"] = per_call_us(lambda i: warm.solve(stream[i % 256]), calls, repeats)
    f["c_independent"] = per_call_us(lambda i: warm.solve(independent[i % 64]), calls, repeats)
    f["c_osqp"] = per_call_us(lambda i: every.solve(stream[i % 256]), calls, repeats)
    cold_calls = max(calls // 10, 1)
    f["c_cold"] = per_call_us(
        lambda i: TensionConstrainedInverse(model).solve(independent[i % 64]), cold_calls, repeats
    )
    methods = [warm.solve(g).method for g in stream]
    f["c_by_active_set"] = methods.count("active_set")
    f["c_stream_active"] = float(
        np.mean([len(warm.solve(g).tension_bounds_active) for g in stream])
    )
    f["c_converged"] = sum(every.solve(g).converged for g in independent)
    return f


def tip_figures(model: BeamConfigurationModel, calls: int, repeats: int) -> dict | None:
    """The task-space inverse per tip goal: warm (nearby goals, from the last solution) and cold
    (reset)."""
    if TipInverse is None or calls < 1:
        return None
    f = {}
    solver = TensionConstrainedInverse(model)
    # reachable tip goals: the tips of taut commands along the goal walk, every few steps (~0.1-1
    # mm apart)
    tips = [
        backbone(model, solver.solve(g).configuration).tip_position
        for g in goal_stream(model, 512, 6)[::8]
    ]
    far = [tips[(7 * k) % len(tips)] for k in range(len(tips))]  # successive goals far apart
    tip = TipInverse(model)
    f["t_warm"] = per_call_us(lambda i: tip.solve(tips[i % len(tips)]), calls, repeats)

    def cold(i: int):
        tip.reset()
        return tip.solve(far[i % len(far)])

    f["t_cold"] = per_call_us(cold, calls, repeats)
    f["t_setup"] = per_call_us(lambda i: TipInverse(model), max(calls // 4, 1), repeats)
    answers = [tip.solve(p) for p in tips]
    f["t_reached"] = sum(a.reachable for a in answers)
    f["t_of"] = len(tips)
    f["t_iterations"] = float(np.median([a.iterations for a in answers]))
    f["t_error_um"] = max(a.position_error for a in answers) * 1e6
    return f


def ten_section_catheter(tendons_per_section: int = 4) -> CatheterParameters:
    """10 sections of Table I's articulating section, 4 tendons each at 90° (rotated per section),
    40 tendons."""
    sections = [Section(0.7, 8890.0, 10.0)] + [Section(0.03, 530.0, 5.3e-4) for _ in range(9)]
    tendons = []
    for i in range(10):
        for k in range(tendons_per_section):
            angle = 2 * math.pi * k / tendons_per_section + i * math.pi / 20
            tendons.append(
                Tendon(
                    f"s{i}_t{k}", i, 2e-3 * np.array([math.cos(angle), math.sin(angle)]), 4450.0
                )
            )
    return CatheterParameters(sections, tendons)


def scaled_qp(solver: SlackSolver) -> tuple[np.ndarray, np.ndarray]:
    """The solver's dimensionless QP: the diagonal of ``D`` and ``M = D H D`` (``model.slack``
    docstring).

    Both from public attributes: ``SlackSolver.equilibration`` (``D``) and the
    model's ``tension_stiffness_matrix`` (``H``).
    """
    d = np.asarray(solver.equilibration, dtype=float)
    return d, d[:, None] * solver.model.tension_stiffness_matrix * d


def scaled_bounds(y_hat: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, float]:
    """``l = D^-1 y_hat / s`` and ``s = max |D^-1 y_hat|``: the QP's bounds for reading
    ``y_hat``."""
    lower = y_hat / d  # l
    s = float(abs(lower).max())
    return lower / s, s


def raw_osqp(solver: SlackSolver) -> Callable[[np.ndarray], object]:
    """The bare OSQP call on the solver's own (set-up) problem: scale, update the vectors,
    solve."""
    problem, n = solver.problem, solver.model.n_tendons
    d, M = scaled_qp(solver)
    if solver.formulation == "energy":

        def call(y_hat: np.ndarray):
            problem.update(l=scaled_bounds(y_hat, d)[0])
            return problem.solve(raise_error=False)
    else:
        lower = np.zeros(2 * n)

        def call(y_hat: np.ndarray):
            b = M @ scaled_bounds(y_hat, d)[0]
            lower[:n] = -b
            problem.update(q=b, l=lower)
            return problem.solve(raise_error=False)

    return call


def raw_slack(solver: SlackSolver, y_hat: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The slack [m] that OSQP's answer ``x`` of the energy QP means on its own (no slack set, no
    check)."""
    d = np.asarray(solver.equilibration, dtype=float)
    return d * x * scaled_bounds(y_hat, d)[1] - y_hat


def slsqp(
    model: BeamConfigurationModel, formulation: str = "energy"
) -> Callable[[np.ndarray], np.ndarray]:
    """scipy SLSQP on the same dimensionless QP as OSQP (with exact gradients); returns the slack
    [m]."""
    d, M = scaled_qp(SlackSolver(model, formulation=formulation))
    options = {"ftol": 1e-14, "maxiter": 500}

    def energy(y_hat: np.ndarray) -> np.ndarray:
        lower, s = scaled_bounds(y_hat, d)
        res = scipy.optimize.minimize(
            lambda x: 0.5 * x @ M @ x,
            lower,
            jac=lambda x: M @ x,
            method="SLSQP",
            bounds=[(lo, None) for lo in lower],
            options=options,
        )
        return d * res.x * s - y_hat

    def eq8(y_hat: np.ndarray) -> np.ndarray:
        lower, s = scaled_bounds(y_hat, d)
        b = M @ lower
        tension = {"type": "ineq", "fun": lambda x: M @ x + b, "jac": lambda x: M}
        res = scipy.optimize.minimize(
            lambda x: x @ M @ x + x @ b,
            np.zeros(len(b)),
            jac=lambda x: 2 * M @ x + b,
            method="SLSQP",
            bounds=[(0, None)] * len(b),
            constraints=[tension],
            options=options,
        )
        return d * res.x * s

    return energy if formulation == "energy" else eq8


def run(
    name: str,
    model: BeamConfigurationModel,
    calls: int,
    repeats: int,
    slsqp_calls: int,
    tip_calls: int,
    tip_skipped: str = "--tip-calls 0",
) -> dict:
    """Every figure of one catheter: ``calls`` per repeat (``slsqp_calls`` for SLSQP), median of
    ``repeats``.

    ``tip_skipped`` is the reason printed when ``tip_calls`` is 0 (no task-space figures).
    """
    n = model.n_tendons
    rng = np.random.default_rng(1)
    ik = InverseKinematics(model)
    goals = [model.A @ rng.uniform(0, 4e-3, n) for _ in range(64)]
    ys = [rng.uniform(-1e-3, 5e-3, n) for _ in range(64)]
    stream = readings(model, 256, 2, stream=True)
    cold = readings(model, calls, 3, stream=False)  # one new reading per call

    stream_solver = SlackSolver(model)
    cold_solver = SlackSolver(model, reuse_slack_set=False)
    raw_solver = SlackSolver(model, reuse_slack_set=False)
    raw = raw_osqp(raw_solver)
    generic, generic_eq8 = slsqp(model), slsqp(model, "eq8")

    f = {}
    f["fk"] = per_call_us(lambda i: model.forward_kinematics(ys[i % 64]), calls, repeats)
    f["ik"] = per_call_us(lambda i: ik.solve(goals[i % 64]), calls, repeats)
    f["ik_predicted"] = per_call_us(lambda i: ik.solve(goals[i % 64]).predicted, calls, repeats)
    f["slack_stream"] = per_call_us(lambda i: stream_solver.solve(stream[i % 256]), calls, repeats)
    f["raw_stream"] = per_call_us(lambda i: raw(stream[i % 256]), calls, repeats)

    # Cold: a new solver (empty slack-set cache) every repeat and a new reading every call.
    def fresh(formulation: str) -> Callable[[int], object]:
        solver = SlackSolver(model, formulation=formulation, reuse_slack_set=False)
        return lambda i: solver.solve(cold[i])

    f["slack_cold"] = per_call_us(None, calls, repeats, fresh=lambda: fresh("energy"))

    def fresh_raw(formulation: str) -> Callable[[int], object]:
        bare = raw_osqp(SlackSolver(model, formulation=formulation, reuse_slack_set=False))
        return lambda i: bare(cold[i])

    f["raw_cold"] = per_call_us(None, calls, repeats, fresh=lambda: fresh_raw("energy"))
    f["slack_eq8_cold"] = per_call_us(None, calls, repeats, fresh=lambda: fresh("eq8"))
    f["raw_eq8_cold"] = per_call_us(None, calls, repeats, fresh=lambda: fresh_raw("eq8"))
    f["slsqp_cold"] = per_call_us(lambda i: generic(cold[i]), slsqp_calls, max(1, repeats // 2))
    f["slsqp_eq8_cold"] = per_call_us(
        lambda i: generic_eq8(cold[i]), slsqp_calls, max(1, repeats // 2)
    )

    # Accuracy beside speed, against the solver's checked answer: SLSQP, and OSQP alone (no exact
    # slack set).
    answers = [cold_solver.solve(y) for y in cold]
    exact = [a.slack for a in answers]
    f["slsqp_error_mm"] = (
        max(float(np.abs(generic(y) - d).max()) for y, d in zip(cold[:20], exact)) * 1e3
    )
    f["slsqp_eq8_error_mm"] = (
        max(float(np.abs(generic_eq8(y) - d).max()) for y, d in zip(cold[:20], exact)) * 1e3
    )
    f["raw_error_mm"] = (
        max(
            float(np.abs(raw_slack(raw_solver, y, raw(y).x) - d).max())
            for y, d in zip(cold[:200], exact)
        )
        * 1e3
    )
    f["converged"] = sum(a.converged for a in answers)
    f["by_nnls"] = sum(a.method == "nnls" for a in answers)
    f["cold_iterations"] = float(np.median([a.iterations for a in answers]))
    eq8_solver = SlackSolver(model, formulation="eq8", reuse_slack_set=False)
    f["eq8_by_nnls"] = sum(eq8_solver.solve(y).method == "nnls" for y in cold)
    f["slack_tendons"] = float(np.mean([len(a.slack_tendons) for a in answers]))
    f["reused"] = sum(stream_solver.solve(y).method == "reused" for y in stream)
    f["name"], f["n_tendons"], f["n_sections"], f["converged_of"] = (
        name,
        n,
        model.n_sections,
        len(cold),
    )
    f.update(constrained_figures(model, calls, repeats))
    f["tip"] = tip_figures(model, tip_calls, repeats)
    f["tip_skipped"] = TIP_IMPORT_ERROR or tip_skipped
    return f


def report(f: dict) -> None:
    """Print one catheter's figures, each beside its baseline."""
    readings_count = f["converged_of"]
    print(f"\n== {f['name']}: {f['n_sections']} sections, {f['n_tendons']} tendons ==")
    row = "  {:<52}{:>10}   {}"
    print(row.format("call", "µs/call", "beside"))
    print(row.format("forward kinematics q = A y (eq. 5)", f"{f['fk']:.2f}", ""))
    print(
        row.format(
            "inverse kinematics (eq. 9), command + tensions",
            f"{f['ik']:.2f}",
            f"target <= {TARGETS['ik_us']:.0f} µs",
        )
    )
    print(
        row.format("  ... + slack-aware prediction of the command", f"{f['ik_predicted']:.2f}", "")
    )
    print(
        row.format(
            "slack FK, stream of readings (SlackSolver)",
            f"{f['slack_stream']:.2f}",
            f"{f['slack_stream'] / f['raw_stream']:.2f} x raw OSQP (reused slack set, "
            "OSQP not run)",
        )
    )
    print(
        row.format(
            "  raw OSQP update+solve, same QP, same readings",
            f"{f['raw_stream']:.2f}",
            f"slack set reused in {f['reused']}/256 calls",
        )
    )
    print(
        row.format(
            "slack FK, cold: OSQP every call (SlackSolver)",
            f"{f['slack_cold']:.2f}",
            f"{f['slack_cold'] / f['raw_cold']:.2f} x raw OSQP; median "
            f"{f['cold_iterations']:.0f} iterations",
        )
    )
    print(
        row.format(
            "  raw OSQP update+solve, same QP",
            f"{f['raw_cold']:.2f}",
            f"its slack off by up to {f['raw_error_mm']:.1e} mm (no exact slack set, no check)",
        )
    )
    print(
        row.format(
            "  SlackSolver on eq. 8 as written (formulation=eq8)",
            f"{f['slack_eq8_cold']:.2f}",
            f"OSQP failed, NNLS answered: {f['eq8_by_nnls']}/{readings_count}",
        )
    )
    print(row.format("  raw OSQP update+solve, eq. 8 as written", f"{f['raw_eq8_cold']:.2f}", ""))
    print(
        row.format(
            "  scipy SLSQP, same QP",
            f"{f['slsqp_cold']:.1f}",
            f"SlackSolver cold {f['slsqp_cold'] / f['slack_cold']:.0f} x, stream "
            f"{f['slsqp_cold'] / f['slack_stream']:.0f} x faster; slack off by "
            f"{f['slsqp_error_mm']:.1e} mm",
        )
    )
    print(
        row.format(
            "  scipy SLSQP, eq. 8 as written",
            f"{f['slsqp_eq8_cold']:.1f}",
            f"SlackSolver cold {f['slsqp_eq8_cold'] / f['slack_cold']:.0f} x faster; "
            f"slack off by {f['slsqp_eq8_error_mm']:.1e} mm",
        )
    )
    print(
        f"  cold readings: {f['converged']}/{readings_count} converged, {f['by_nnls']} needed the "
        "NNLS fallback, "
        f"{f['slack_tendons']:.1f} slack tendons on average"
    )
    print(
        row.format(
            "inverse kinematics (eq. 9), goals of the stream below",
            f"{f['c_eq9']:.2f}",
            "baseline",
        )
    )
    print(
        row.format(
            "constrained inverse, warm (stream of nearby goals)",
            f"{f['c_warm']:.2f}",
            f"{f['c_warm'] / f['c_eq9']:.1f} x eq. 9; active set reused in "
            f"{f['c_by_active_set']}/256, "
            f"{f['c_stream_active']:.1f} bounds active",
        )
    )
    print(
        row.format(
            "  ... independent goals, same solver",
            f"{f['c_independent']:.2f}",
            f"{f['c_independent'] / f['c_eq9']:.1f} x eq. 9",
        )
    )
    print(
        row.format(
            "  ... OSQP every call (reuse_active_set=False)",
            f"{f['c_osqp']:.2f}",
            f"{f['c_osqp'] / f['c_warm']:.1f} x warm; {f['c_converged']}/64 independent "
            "goals converged",
        )
    )
    print(
        row.format(
            "  ... cold: a fresh object per call (set-up + solve)",
            f"{f['c_cold']:.1f}",
            f"{f['c_cold'] / f['c_eq9']:.0f} x eq. 9",
        )
    )
    t = f["tip"]
    if t is None:
        print(f"  task-space inverse: not run ({f['tip_skipped']})")
        return
    print(
        row.format(
            "task-space inverse per tip goal, warm (nearby goals)",
            f"{t['t_warm']:.1f}",
            f"{t['t_warm'] / f['c_eq9']:.0f} x eq. 9; median {t['t_iterations']:.0f} iterations",
        )
    )
    print(
        row.format(
            "  ... cold (reset: from pre-tension, far goal)",
            f"{t['t_cold']:.1f}",
            f"{t['t_cold'] / t['t_warm']:.1f} x warm",
        )
    )
    print(
        row.format(
            "  ... set-up of a TipInverse",
            f"{t['t_setup']:.1f}",
            f"reached {t['t_reached']}/{t['t_of']} goals, largest error {t['t_error_um']:.2g} µm",
        )
    )


def miss_reason(kind: str, baseline: str) -> str:
    """One line: what the target is measured against and why a run on this machine can miss it.

    ``kind`` is ``"wall"`` (a per-call wall time, a budget for one idle core) or ``"ratio"`` (to a
    baseline timed back to back in the same run); ``baseline`` names that baseline and its figure.
    """
    load, cores = machine_load()
    where = f"load average {load:.1f} on {cores} cores"
    if load < 0.5 * cores:
        what = "an idle-core wall-time budget" if kind == "wall" else "vs"
        return f"{what} {baseline}; {where}: the machine was idle, look for a regression"
    if kind == "wall":
        return (
            f"a wall-time budget for one idle core; {where}: other processes took the CPU "
            f"({baseline})"
        )
    return f"vs {baseline}; {where}: the two back-to-back timings stretch unequally"


def print_targets(d: dict) -> None:
    """The targets on the default catheter, met or MISS; a MISS says why in the same line."""
    print("\ntargets on the default catheter:")
    fk = f"forward kinematics q = A y took {d['fk']:.2f} µs in the same run"
    checks = [
        (
            "inverse kinematics <= 10 µs",
            d["ik"] <= TARGETS["ik_us"],
            f"{d['ik']:.2f} µs",
            "wall",
            fk,
        ),
        (
            "slack FK <= 50 µs (stream / cold)",
            max(d["slack_stream"], d["slack_cold"]) <= TARGETS["slack_default_us"],
            f"{d['slack_stream']:.1f} / {d['slack_cold']:.1f} µs",
            "wall",
            f"raw OSQP on the same QP took {d['raw_cold']:.1f} µs cold",
        ),
        (
            "slack FK within 1.3 x raw OSQP (stream, OSQP skipped)",
            d["slack_stream"] <= TARGETS["slack_vs_raw"] * d["raw_stream"],
            f"{d['slack_stream'] / d['raw_stream']:.2f} x",
            "ratio",
            f"raw OSQP update+solve on the same readings, {d['raw_stream']:.2f} µs",
        ),
        (
            "slack FK within 1.3 x raw OSQP (cold)",
            d["slack_cold"] <= TARGETS["slack_vs_raw"] * d["raw_cold"],
            f"{d['slack_cold'] / d['raw_cold']:.2f} x",
            "ratio",
            f"raw OSQP update+solve on the same readings, {d['raw_cold']:.2f} µs "
            "(SlackSolver adds "
            "the exact slack-set solve and its checks)",
        ),
        (
            ">= 20 x faster than SLSQP, same QP (cold)",
            d["slsqp_cold"] >= TARGETS["slsqp_speedup"] * d["slack_cold"],
            f"{d['slsqp_cold'] / d['slack_cold']:.0f} x",
            "ratio",
            f"scipy SLSQP on the same QP, {d['slsqp_cold']:.0f} µs",
        ),
        (
            ">= 20 x faster than SLSQP, eq. 8 (cold)",
            d["slsqp_eq8_cold"] >= TARGETS["slsqp_speedup"] * d["slack_cold"],
            f"{d['slsqp_eq8_cold'] / d['slack_cold']:.0f} x",
            "ratio",
            f"scipy SLSQP on eq. 8 as written, {d['slsqp_eq8_cold']:.0f} µs",
        ),
        (
            "constrained inverse <= 60 µs (warm)",
            d["c_warm"] <= TARGETS["constrained_warm_us"],
            f"{d['c_warm']:.1f} µs (eq. 9 {d['c_eq9']:.1f} µs)",
            "wall",
            f"eq. 9 on the same goals took {d['c_eq9']:.1f} µs",
        ),
    ]
    for label, ok, value, kind, baseline in checks:
        line = f"  {'met ' if ok else 'MISS'}  {label:<55} {value}"
        print(line if ok else f"{line}  (why: {miss_reason(kind, baseline)})")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/model.py", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--calls", type=int, default=2000, help="calls per repeat (default 2000)")
    parser.add_argument("--repeats", type=int, default=7, help="repeats per figure (default 7)")
    parser.add_argument(
        "--slsqp-calls", type=int, default=100, help="SLSQP calls per repeat (default 100)"
    )
    parser.add_argument(
        "--tip-calls", type=int, help="task-space solves per repeat (default calls / 10)"
    )
    args = parser.parse_args(argv)
    tip_calls = args.tip_calls if args.tip_calls is not None else max(args.calls // 10, 1)
    figures = [
        run(
            "default catheter (Table I)",
            BeamConfigurationModel(default_parameters()),
            args.calls,
            args.repeats,
            args.slsqp_calls,
            tip_calls,
        ),
        # task space on the default catheter only: on 40 tendons the set-up takes seconds and a
        # goal tenths of a second (4.5 s and 0.3 s at load 14 on 2 cores), which would dominate the
        # run
        run(
            "10-section catheter",
            BeamConfigurationModel(ten_section_catheter()),
            max(args.calls // 4, 1),
            args.repeats,
            max(args.slsqp_calls // 5, 1),
            0,
            "timed on the default catheter only: on 40 tendons a TipInverse takes "
            "seconds to set up "
            "and tenths of a second per goal, which would dominate the run",
        ),
    ]
    for f in figures:
        report(f)
    print_targets(figures[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
