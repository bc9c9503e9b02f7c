"""Benchmark of the identification (issue 11): batch forward kinematics and a whole fit, beside the
per-sample loop.

Run as ``python benchmarks/identify.py`` (``make bench-identify``). Figures:

* slack-aware forward kinematics + tip of N encoder readings at once
  (:func:`catheter_control.model.batch_configurations`, :func:`~catheter_control.model.batch_tip`)
  per sample, beside the per-sample loop (``SlackSolver`` + ``backbone``) on the same readings, for
  readings that leave some tendon slack and for taut ones;
* the cost of building a ``BeamConfigurationModel`` (a fit rebuilds it per residual evaluation);
* a whole identification of N samples on the default catheter, ~20 parameters (stiffnesses, zero
  offsets, free
  lengths, tip offset, registration), beside one residual evaluation through the per-sample loop.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from catheter_control.identify.fit import FitOptions, Registration, identify
from catheter_control.identify.synthetic import synthetic_samples
from catheter_control.model import (
    BeamConfigurationModel,
    SlackSolver,
    backbone,
    batch_configurations,
    batch_tip,
    default_parameters,
)

TARGET_BATCH_US = 10.0  # per sample, 1000 samples (issue 11 §3)
TARGET_FIT_S = 30.0  # 1000 samples, 20 parameters


def best(call, repeats: int) -> float:
    """Shortest of ``repeats`` wall times [s] of ``call()``."""
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        out.append(time.perf_counter() - start)
    return min(out)


def true_catheter(p):
    """The default catheter with the articulating sections' stiffness off by +30 / -30 % and zero
    offsets."""
    sections = tuple(
        s
        if i == 0
        else dataclasses.replace(s, bending_stiffness=s.bending_stiffness * (1.3, 0.7)[i - 1])
        for i, s in enumerate(p.sections)
    )
    return dataclasses.replace(
        p,
        sections=sections,
        tendon_zero_offsets=np.array([0.8e-3, -0.5e-3, 0.3e-3, -1e-3]),
        tip_offset=3e-3,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/identify.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--samples", type=int, default=1000, help="samples (default 1000)")
    parser.add_argument(
        "--repeats", type=int, default=3, help="repeats of the timed calls (default 3)"
    )
    args = parser.parse_args(argv)
    p = default_parameters()
    model = BeamConfigurationModel(p)
    rng = np.random.default_rng(0)
    n = args.samples
    print(f"== identification, default catheter, {n} samples ==")
    print(f"  {'call':<62}{'per sample':>12}   beside")
    for label, readings in (
        ("readings leaving a tendon slack", rng.uniform(-4e-3, 6e-3, (n, 4))),
        ("taut readings", rng.uniform(0.2, 3.0, (n, 4)) @ model.compliance_matrix.T),
    ):
        solver = SlackSolver(model)
        loop = best(
            lambda: [
                backbone(model, solver.solve(y).configuration).tip_position for y in readings
            ],
            args.repeats,
        )
        batch = best(
            lambda: batch_tip(model, batch_configurations(model, readings)), args.repeats * 5
        )
        print(
            f"  {'batch FK + tip, ' + label:<62}{batch / n * 1e6:10.2f} µs   loop (SlackSolver "
            "+ backbone) "
            f"{loop / n * 1e6:.1f} µs: {loop / batch:.0f} x"
        )
    build = best(lambda: BeamConfigurationModel(p), 50)
    print(
        f"  {'BeamConfigurationModel(parameters), per fit evaluation':<62}{build * 1e6:10.1f} "
        "µs   no OSQP built"
    )

    truth = true_catheter(p)
    registration = Registration(
        np.array([0.01, -0.02, 0.8]), np.array([np.pi / 2, 0.0, 0.0])
    )  # z along the axis
    samples = synthetic_samples(
        truth, registration, max(n // 10, 4), 10, 0.2e-3, np.random.default_rng(1)
    )
    groups = ("Kb", "Kt", "zero_offsets", "free_lengths", "tip_offset", "registration")
    start = time.perf_counter()
    result = identify(p, samples, FitOptions(groups=groups))
    fit = time.perf_counter() - start
    solver = SlackSolver(BeamConfigurationModel(p))
    loop_eval = best(
        lambda: [
            backbone(model, solver.solve(y).configuration).tip_position
            for y in samples.displacements
        ],
        1,
    )
    total = len(result.values) + len(result.fixed)
    after = result.errors["after"]["test"]
    print(
        f"  {'whole fit: ' + ', '.join(groups):<62}{fit:10.2f} s    one residual evaluation "
        "through the loop "
        f"{loop_eval * 1e3:.0f} ms ({total} parameters, {len(result.fixed)} of them fixed as "
        "inseparable; held-out "
        f"median tip error {after['median'] * 1e3:.2f} mm, noise 0.2 mm per coordinate)"
    )
    print(
        f"\ntargets: batch FK <= {TARGET_BATCH_US:g} µs/sample (taut and slack), whole fit of "
        "1000 samples x 20 "
        f"parameters <= {TARGET_FIT_S:g} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
