"""Regenerate ``slack_reference.json``: eq. 8 on the Table I catheter, solved independently.

The matrices are built here straight from Table I (in millimetres, N and
N mm^2, as the paper prints them) without the library, and eq. 8 is solved
by enumerating every slack set and keeping the one that satisfies the
complementarity conditions delta >= 0, tau >= 0, delta_j tau_j = 0. The file
stores SI values. Run: python test/data/make_slack_reference.py
"""

import itertools
import json
from pathlib import Path

import numpy as np

# Table I (mm, N, N mm^2)
L0 = [700.0, 64.0, 61.0]
KA = [8890.0, 530.0, 530.0]
KB = [1e7, 530.0, 530.0]
KT = 4450.0
TENDONS = [
    (1, 1.98, -0.21),
    (1, 0.01, -2.00),
    (2, -1.94, 0.48),
    (2, -0.15, 1.99),
]  # section, d_x, d_z


def matrices():
    D = np.zeros((9, 4))
    for j, (section, dx, dz) in enumerate(TENDONS):
        for i in range(section + 1):
            D[3 * i : 3 * i + 3, j] = (dz, -dx, 1.0)
    Km = np.diag([v for i in range(3) for v in (KB[i], KB[i], KA[i])])
    L0m = np.diag([L0[i] for i in range(3) for _ in range(3)])
    Lt = np.diag([sum(L0[: s + 1]) for s, _, _ in TENDONS])
    C = D.T @ L0m @ np.linalg.inv(Km) @ D + Lt / KT  # mm/N
    return D, Km, C


def solve(C, y_hat_mm):
    H = np.linalg.inv(C)
    tau_hat = H @ y_hat_mm
    for size in range(5):
        for subset in itertools.combinations(range(4), size):
            s = list(subset)
            delta = np.zeros(4)
            if s:
                delta[s] = np.linalg.solve(H[np.ix_(s, s)], -tau_hat[s])
            tau = H @ (y_hat_mm + delta)
            if delta.min() >= -1e-12 and tau.min() >= -1e-12:
                return delta, tau
    raise RuntimeError("no solution")


def main():
    D, Km, C = matrices()
    A = np.linalg.inv(Km) @ D @ np.linalg.inv(C)
    rng = np.random.default_rng(20091)
    # The Fig. 8 decoupled command (eq. 9), the geometric "coupled" command, and random readings.
    W = np.diag([0, 0, 0, 1, 1, 0, 1, 1, 0.0])
    goal = np.zeros(9)
    goal[6] = (np.pi / 2) / L0[2]  # 1/mm
    fig8 = np.linalg.pinv(W @ A) @ W @ goal
    coupled = np.array([0, 0, 0, 1.99 * np.pi / 2])
    inputs = [fig8, coupled, np.zeros(4), np.array([1.0, 1.0, 1.0, 1.0])]
    inputs += [rng.uniform(-3.0, 8.0, 4) for _ in range(12)]
    cases = []
    for y_mm in inputs:
        delta, tau = solve(C, y_mm)
        q = A @ (y_mm + delta)
        q_si = q.reshape(3, 3) * np.array([1e3, 1e3, 1.0])  # 1/mm -> 1/m
        cases.append(
            {
                "measured_displacements": (y_mm * 1e-3).tolist(),
                "slack": (delta * 1e-3).tolist(),
                "tensions": tau.tolist(),
                "configuration": q_si.ravel().tolist(),
                "slack_tendons": [f"tendon_{j}" for j in range(4) if delta[j] > 0],
            }
        )
    out = Path(__file__).with_name("slack_reference.json")
    out.write_text(json.dumps({"source": __doc__.splitlines()[0], "cases": cases}, indent=1))
    print(f"wrote {len(cases)} cases to {out}")


if __name__ == "__main__":
    main()
