"""Regenerate ``slack_badly_scaled.json``: badly scaled catheters on which OSQP alone failed the
slack QP.

The designs are random catheters with inextensible tendons drawn by
``benchmarks/slack_fallback.py`` (``--seed 1 --inextensible 10``, the case
indices below), on which ``SlackSolver(equilibrate=False)`` needed the NNLS
fallback (OSQP reported convergence with a wrong slack set) and the
Jacobi-equilibrated solver did not. The reference slack is solved here
independently of ``SlackSolver``: Lawson–Hanson NNLS on
``min ||R (y_hat + delta)||, delta >= 0`` with ``C_m^-1 = R^T R`` picks the
slack set, the slack is the exact solution of that set's linear system, and
the complementarity conditions of eq. 8 are checked. Infinite tendon
stiffness is stored as null. Run: python test/data/make_slack_badly_scaled.py
"""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import scipy.optimize

REPO = Path(__file__).resolve().parents[2]
SEED, INEXTENSIBLE, COUNT = 1, 10, 2400
INDICES = [527, 833, 1265, 1404, 1462, 1636, 1692]


def reference(H: np.ndarray, y_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(delta, tau)`` of eq. 8 by NNLS and the exact solve of its slack set, checked."""
    R = np.linalg.cholesky(H).T
    slack = scipy.optimize.nnls(R, -(R @ y_hat), maxiter=50 * len(y_hat))[0] > 0
    s = np.flatnonzero(slack)
    delta = np.zeros(len(y_hat))
    delta[s] = np.linalg.solve(H[np.ix_(s, s)], -(H @ y_hat)[s])
    tau = H @ (y_hat + delta)
    tau_scale = np.abs(H).sum(axis=1).max() * np.abs(y_hat).max()
    assert delta.min() >= 0 and tau.min() >= -1e-9 * tau_scale
    assert np.abs(tau[s]).max(initial=0.0) <= 1e-9 * tau_scale
    return delta, tau


def main() -> None:
    spec = importlib.util.spec_from_file_location(
        "slack_fallback", REPO / "benchmarks" / "slack_fallback.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    drawn = bench.cases(COUNT, SEED, INEXTENSIBLE)
    cases = []
    for index in INDICES:
        model, y_hat = drawn[index]
        p = model.parameters
        H = model.tension_stiffness_matrix
        delta, tau = reference(H, y_hat)
        h = np.diag(H)
        cases.append(
            {
                "index": index,
                "h_diagonal_decades": float(np.log10(h.max() / h.min())),
                "sections": [
                    [s.length, s.axial_stiffness, s.bending_stiffness] for s in p.sections
                ],
                "tendons": [
                    {
                        "name": t.name,
                        "section": t.section,
                        "location": np.asarray(t.location).tolist(),
                        "stiffness": None if math.isinf(t.stiffness) else t.stiffness,
                    }
                    for t in p.tendons
                ],
                "measured_displacements": y_hat.tolist(),
                "slack": delta.tolist(),
                "tensions": tau.tolist(),
                "slack_tendons": [model.tendon_names[j] for j in np.flatnonzero(delta > 0)],
            }
        )
    out = Path(__file__).with_name("slack_badly_scaled.json")
    out.write_text(json.dumps({"source": __doc__.splitlines()[0], "cases": cases}, indent=1))
    print(f"wrote {len(cases)} cases to {out}")


if __name__ == "__main__":
    main()
