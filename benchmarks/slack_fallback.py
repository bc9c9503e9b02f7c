"""How often OSQP alone fails on the slack QP (eq. 8), before and after diagonal equilibration.

Draws random catheters like the test suite's hypothesis strategy
``catheters(routed=..., inextensible=...)`` (1–8 sections, 1–6 tendons per
section, random geometry and stiffness, some tendons inextensible), one random
encoder reading ``y_hat`` per catheter that leaves some tendon slack, and
solves every case twice with :class:`SlackSolver` (slack-set reuse off, so
OSQP runs every time): ``equilibrate=False`` (OSQP given the QP scaled by
scalars only) and ``equilibrate=True`` (Jacobi-equilibrated). It prints, for
both, how often the NNLS fallback had to answer, OSQP's status counts, the
OSQP iterations and the time per ``solve`` call, and checks that the two give
the same slack.

Run: ``python benchmarks/slack_fallback.py [--cases N] [--seed S] [--inextensible K]``.
"""

from __future__ import annotations

import argparse
import collections
import math
import time
from typing import Sequence

import numpy as np

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    Section,
    SlackSolver,
    Tendon,
)


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A float in [lo, hi] drawn the way hypothesis draws them: often an end point, often
    log-uniform."""
    c = rng.random()
    if c < 0.1:
        return lo
    if c < 0.2:
        return hi
    if c < 0.5 and lo > 0:
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    return float(rng.uniform(lo, hi))


def random_catheter(
    rng: np.random.Generator,
    inextensible: int,
    max_sections: int = 8,
    max_tendons_per_section: int = 6,
) -> CatheterParameters:
    """A random design mirroring test/conftest.py ``catheters`` (SI units; routed half the time).

    Up to ``inextensible`` tendons get ``K_t = inf``.
    """
    routed = bool(rng.integers(2))
    m = int(rng.integers(1, max_sections + 1))
    sections = [
        Section(_uniform(rng, 0.01, 0.3), _uniform(rng, 100.0, 1e4), _uniform(rng, 1e-4, 1e-1))
        for _ in range(m)
    ]
    tendons = []
    for i in range(m):
        for k in range(int(rng.integers(1, max_tendons_per_section + 1))):
            radius, angle = _uniform(rng, 0.3e-3, 3e-3), _uniform(rng, 0.0, 2 * math.pi)
            stiffness = _uniform(rng, 500.0, 2e4)
            location = np.array([radius * math.cos(angle), radius * math.sin(angle)])
            if routed:
                turns = np.array([_uniform(rng, -0.5, 0.5) for _ in range(i + 1)])
                location = radius * np.column_stack([np.cos(angle + turns), np.sin(angle + turns)])
            tendons.append(Tendon(f"t{i}_{k}", i, location, stiffness))
    count = min(int(rng.integers(0, inextensible + 1)), len(tendons))
    for j in rng.choice(len(tendons), size=count, replace=False):
        t = tendons[j]
        tendons[j] = Tendon(t.name, t.section, t.location, math.inf)
    return CatheterParameters(sections, tendons)


def cases(
    count: int, seed: int, inextensible: int
) -> list[tuple[BeamConfigurationModel, np.ndarray]]:
    """``count`` (model, y_hat [m]) pairs with some tendon slack; singular designs are redrawn."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        try:
            model = BeamConfigurationModel(random_catheter(rng, inextensible))
        except ValueError:  # an inextensible design may be singular, and is refused
            continue
        y_hat = rng.uniform(-3e-3, 6e-3, model.n_tendons)
        if (model.tension_stiffness_matrix @ y_hat).min() < 0:  # else no QP is solved
            out.append((model, y_hat))
    return out


def osqp_outcome(result) -> str:
    """What OSQP did, from the solution's ``method`` and ``status``."""
    if result.method == "osqp":
        return f"osqp {result.status}"
    return result.status.split("; solved by NNLS")[0].replace(
        "OSQP did not converge: ", "did not converge: "
    )


def run(models: list, equilibrate: bool) -> dict:
    """Solve every case once with a fresh solver; solve time only [µs], outcome counts, answers."""
    answers, times = [], []
    for model, y_hat in models:
        solver = SlackSolver(model, reuse_slack_set=False, equilibrate=equilibrate)
        start = time.perf_counter_ns()
        answers.append(solver.solve(y_hat))
        times.append((time.perf_counter_ns() - start) / 1e3)
    return {
        "answers": answers,
        "outcomes": collections.Counter(osqp_outcome(a) for a in answers),
        "fallback": [i for i, a in enumerate(answers) if a.method == "nnls"],
        "failed": sum(not a.converged for a in answers),
        "iterations": np.array([a.iterations for a in answers]),
        "us": np.array(times),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--cases", type=int, default=2400, help="random catheters, one reading each (default 2400)"
    )
    parser.add_argument(
        "--seed", type=int, default=1, help="seed of the designs and readings (default 1)"
    )
    parser.add_argument(
        "--inextensible",
        type=int,
        default=10,
        help="at most this many inextensible tendons per design (default 10)",
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    models = cases(args.cases, args.seed, args.inextensible)
    n = np.array([m.n_tendons for m, _ in models])
    print(
        f"{len(models)} random catheters (seed {args.seed}, {n.min()}–{n.max()} tendons, median "
        f"{np.median(n):.0f}, "
        f"up to {args.inextensible} inextensible), one reading each with some tendon slack"
    )
    before, after = run(models, False), run(models, True)
    for label, f in (("before: equilibrate=False", before), ("after:  equilibrate=True ", after)):
        print(
            f"\n{label}: NNLS fallback answered {len(f['fallback'])}/{len(models)} "
            f"({100 * len(f['fallback']) / len(models):.3f} %), no answer {f['failed']}"
        )
        print(
            f"  time per solve: median {np.median(f['us']):.1f} µs, mean "
            f"{np.mean(f['us']):.1f} µs; "
            f"OSQP iterations median {np.median(f['iterations']):.0f}, 99th percentile "
            f"{np.percentile(f['iterations'], 99):.0f}, max {f['iterations'].max()}"
        )
        for outcome, count in f["outcomes"].most_common():
            print(f"  {count:6d}  {outcome}")
    # The answers must not depend on the scaling: the slack set and slack are solved exactly either
    # way.
    worst, differ = 0.0, 0
    for (model, y_hat), a, b in zip(models, before["answers"], after["answers"]):
        if a.converged and b.converged:
            differ += a.slack_tendons != b.slack_tendons
            worst = max(worst, float(np.abs(a.slack - b.slack).max() / np.abs(y_hat).max()))
    print(
        f"\nbefore vs after: slack sets differ in {differ} cases, slack differs by up to "
        f"{worst:.1e} x max|y_hat|"
    )
    hard = sorted(set(before["fallback"]) | set(after["fallback"]))
    if hard:
        print(
            "cases that needed the fallback (index, tendons, inextensible, H_jj span [decades], "
            "OSQP before -> after):"
        )
        for i in hard:
            model = models[i][0]
            h = np.diag(model.tension_stiffness_matrix)
            rigid = sum(math.isinf(t.stiffness) for t in model.parameters.tendons)
            print(
                f"  {i:6d} {model.n_tendons:3d} {rigid:3d} {np.log10(h.max() / h.min()):5.1f}  "
                f"{osqp_outcome(before['answers'][i])} -> {osqp_outcome(after['answers'][i])}"
            )
    print(f"\n{time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
