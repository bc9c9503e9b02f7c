"""Benchmark of the shape fit (:func:`catheter_control.sensing.fit_shape`) beside a naive baseline.

``python benchmarks/sensing.py [--quick]`` generates clouds of known
configurations on the default catheter (Table I) with the simulated camera:
straight, the Fig. 8 and Fig. 9 shapes and random shapes over the workspace;
surface points, 0.2 mm Gaussian noise, 5 % outliers, uneven density (±50 %),
shuffled, ~3000 points. It prints per set the error distribution (median /
p95 / max) of the curvature vector (relative to ``|kappa|``, and absolute for
near-straight sections, ``|kappa| < 10 1/m``), the bend plane [deg] and the tip
position [mm], for the fit and for the baseline (an unsmoothed polyline through
the points sorted by the fit's own coarse order, 3-point circles per section),
and the fit time of a 3000-point cloud (median, p95), with met/MISS against the
targets. Section 0 (the 0.7 m shaft, of which only the last 30 mm are in view)
is reported beside its noise floor and is not held to the curvature target: the
Cramer-Rao bound of a curvature component from N surface points with noise
sigma over a length L is ``2 sqrt(2) sigma sqrt(180 / N) / L^2`` (a parabola
fit; the tube's radial residual halves the information of a point), ~0.34 1/m
per component for 600 points over 30 mm, a p95 of ~0.8 1/m for the error
vector: four times the 0.2 1/m target, whatever the fit.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Sequence

import numpy as np

from catheter_control.model import (
    BeamConfigurationModel,
    backbone,
    bend_plane_angles,
    default_parameters,
)
from catheter_control.model.scenarios import fig8_goal, fig9_goal
from catheter_control.sensing import fit_shape, polyline_position
from catheter_control.sim import SimulatedCamera

TARGETS = {"kappa_rel": 0.02, "kappa_abs": 0.2, "bend_deg": 1.0, "tip_mm": 0.3, "time_ms": 5.0}
NEAR_STRAIGHT = 10.0  # |kappa| [1/m] below which the absolute target (0.2 1/m = 2 % of 10) applies


def shapes(
    model: BeamConfigurationModel, n_random: int, seed: int = 1
) -> dict[str, list[np.ndarray]]:
    """Named configuration sets: straight, Fig. 8, Fig. 9 (the paper's scenarios), random over the
    workspace."""
    m = model.n_sections
    rng = np.random.default_rng(seed)
    rand = []
    for _ in range(n_random):
        q = np.zeros((m, 3))
        q[0, :2] = rng.normal(0, 0.3, 2)  # the stiff shaft: barely bent
        for i in range(1, m):
            k = rng.uniform(0, 40.0)  # up to ~140 deg over a 61-64 mm section
            a = rng.uniform(0, 2 * math.pi)
            q[i] = [k * math.cos(a), k * math.sin(a), rng.uniform(-0.005, 0.02)]
        q[0, 2] = rng.uniform(0, 1e-3)
        rand.append(q.ravel())
    return {
        "straight": [np.zeros(3 * m)],
        "fig8": [fig8_goal(model)],
        "fig9": [fig9_goal(model)],
        "random": rand,
    }


def naive_fit(xyz: np.ndarray, marker: np.ndarray, m: int, voxel: float = 3e-3):
    """Baseline: points ordered along the polyline of the bands' plain means, no outlier
    rejection/surface model.

    Per section, the circle through the mean points at its two bands and at its middle; curvature
    vectors expressed in frames made by minimal rotations of catheter_base onto each chord tangent.
    """
    xyz = xyz.astype(float)
    lab = marker.astype(int)
    seen = np.flatnonzero(np.bincount(lab, minlength=m + 1)[1:] >= 3) + 1
    means = np.array([xyz[lab == b].mean(axis=0) for b in seen])
    g = polyline_position(xyz, means)[0]
    order = np.argsort(g)
    P, L, G = xyz[order], lab[order], g[order]
    band_pos = [P[L == b].mean(axis=0) if np.any(L == b) else None for b in range(1, m + 1)]
    band_g = [G[L == b].mean() if np.any(L == b) else np.nan for b in range(1, m + 1)]
    q = np.full((m, 3), np.nan)
    tip = P[-1]
    frame = np.eye(3)
    for i in range(1, m):
        a, b = band_pos[i - 1], band_pos[i]
        mid = P[np.argmin(np.abs(G - 0.5 * (band_g[i - 1] + band_g[i])))]
        # circle through a, mid, b
        u, v = mid - a, b - a
        w = np.cross(u, v)
        ww = w @ w
        centre = (
            a + (np.cross(w, u) * (v @ v) + np.cross(v, w) * (u @ u)) / (2 * ww)
            if ww > 0
            else None
        )
        kvec = np.zeros(3) if centre is None else (centre - a) / np.sum((centre - a) ** 2)
        t0 = np.cross(w, a - centre) if centre is not None else v
        t0 = t0 / np.linalg.norm(t0)
        if t0 @ v < 0:
            t0 = -t0
        F = _minrot(frame[:, 1], t0) @ frame
        q[i, :2] = [F[:, 2] @ kvec, -(F[:, 0] @ kvec)]
        frame = F
    return q.ravel(), tip


def _minrot(a, b):
    v = np.cross(a, b)
    c = float(a @ b)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def errors(
    q_true: np.ndarray, q_fit: np.ndarray, tip_true: np.ndarray, tip_fit: np.ndarray, m: int
):
    """Per section (1..m-1): relative/abs curvature-vector error, bend-plane error [deg]; tip error
    [mm]; section 0 abs error."""
    t, f = q_true.reshape(-1, 3), q_fit.reshape(-1, 3)
    rel, ab, bend = [], [], []
    for i in range(1, m):
        k = math.hypot(*t[i, :2])
        e = float(np.hypot(*(f[i, :2] - t[i, :2]))) if np.isfinite(f[i, :2]).all() else math.inf
        if k >= NEAR_STRAIGHT:
            rel.append(e / k)
            bt = float(bend_plane_angles(t[i, 0], t[i, 1]))
            bf = (
                float(np.mod(np.arctan2(f[i, 1], f[i, 0]) + 0.5 * np.pi, 2 * np.pi))
                if math.isfinite(e)
                else math.nan
            )
            d = abs((bf - bt + math.pi) % (2 * math.pi) - math.pi)
            bend.append(math.degrees(d) if math.isfinite(d) else math.inf)
        else:
            ab.append(e)
    e0 = float(np.hypot(*(f[0, :2] - t[0, :2]))) if np.isfinite(f[0, :2]).all() else math.inf
    return rel, ab, bend, 1e3 * float(np.linalg.norm(tip_fit - tip_true)), e0


def _dist(x):
    x = np.asarray(x, dtype=float)
    if x.size == 0 or not np.isfinite(x).any():
        return "      -        -        -" if x.size == 0 else "  not measured"
    if not np.isfinite(
        x
    ).all():  # failed fits count as inf errors: order statistics, no interpolation with inf
        return (
            f"{np.quantile(x, 0.5, method='higher'):8.4g} "
            f"{np.quantile(x, 0.95, method='higher'):8.4g} {x.max():8.4g}"
        )
    return f"{np.median(x):8.4g} {np.quantile(x, 0.95):8.4g} {x.max():8.4g}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python benchmarks/sensing.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer random shapes and repeats (smoke test)"
    )
    args = parser.parse_args(argv)
    params = default_parameters()
    model = BeamConfigurationModel(params)
    m = model.n_sections
    l0 = [s.length for s in params.sections]
    n_random = 10 if args.quick else 100
    clouds_per_shape = 1 if args.quick else 3
    all_ok = True
    print(
        "shape fit on the default catheter: surface points, 0.2 mm noise, 5 % outliers, density "
        "±50 %, shuffled"
    )
    print(
        f"targets: curvature <= {TARGETS['kappa_rel']:.0%} of |kappa| (<= {TARGETS['kappa_abs']} "
        f"1/m if |kappa| < {NEAR_STRAIGHT}),"
        f" bend plane <= {TARGETS['bend_deg']} deg, tip <= {TARGETS['tip_mm']} mm, 3000 points in "
        f"<= {TARGETS['time_ms']} ms\n"
    )
    totals = {"fit": [[], [], [], [], []], "naive": [[], [], [], [], []]}
    failures = 0
    for name, qs in shapes(model, n_random).items():
        acc = {"fit": [[], [], [], [], []], "naive": [[], [], [], [], []]}
        for j, q in enumerate(qs):
            visible = 0.03 + float(np.sum(np.array(l0[1:]) * (1 - q.reshape(-1, 3)[1:, 2])))
            truth = backbone(model, q)
            for c in range(clouds_per_shape):
                cam = SimulatedCamera(
                    model,
                    points_per_metre=3000 / visible,
                    outlier_fraction=0.05,
                    density_variation=0.5,
                    shuffle=True,
                    seed=1000 * j + c,
                )
                xyz, mk = cam.points(q)
                try:
                    fit = fit_shape(xyz, mk, section_lengths=l0, outer_radius=params.outer_radius)
                    res = errors(q, fit.configuration, truth.tip_position, fit.tip_position, m)
                except ValueError as exc:
                    failures += 1
                    print(f"  {name}[{j}] cloud {c}: fit failed: {exc}")
                    res = ([math.inf], [], [math.inf], math.inf, math.inf)
                qn, tip_n = naive_fit(xyz, mk, m)
                resn = errors(q, qn, truth.tip_position, tip_n, m)
                for key, r in (("fit", res), ("naive", resn)):
                    for k in range(3):
                        acc[key][k] += r[k]
                    acc[key][3].append(r[3])
                    acc[key][4].append(r[4])
        print(f"== {name}: {len(qs)} configuration(s) x {clouds_per_shape} cloud(s)")
        print(f"   {'':6} {'metric':28} {'median':>8} {'p95':>8} {'max':>8}")
        for key in ("fit", "naive"):
            a = acc[key]
            for label, data in (
                ("curvature rel (|k|>=10)", a[0]),
                ("curvature abs 1/m (|k|<10)", a[1]),
                ("bend plane deg", a[2]),
                ("tip mm", a[3]),
                ("shaft (sec 0) abs 1/m", a[4]),
            ):
                print(f"   {key:6} {label:28} {_dist(data)}")
            for k in range(5):
                totals[key][k] += a[k]
    # timing: a 3000-point Fig. 9 cloud
    q = shapes(model, 0)["fig9"][0]
    cam = SimulatedCamera(
        model,
        points_per_metre=3000 / 0.155,
        outlier_fraction=0.05,
        density_variation=0.5,
        shuffle=True,
        seed=5,
    )
    xyz, mk = cam.points(q)
    for _ in range(5):
        fit_shape(xyz, mk, section_lengths=l0, outer_radius=params.outer_radius)
    times = []
    for _ in range(30 if args.quick else 200):
        t0 = time.perf_counter()
        fit_shape(xyz, mk, section_lengths=l0, outer_radius=params.outer_radius)
        times.append(1e3 * (time.perf_counter() - t0))
    tn = []
    for _ in range(30 if args.quick else 200):
        t0 = time.perf_counter()
        naive_fit(xyz, mk, m)
        tn.append(1e3 * (time.perf_counter() - t0))
    print(
        f"\n== time, {len(xyz)}-point cloud: fit median {np.median(times):.2f} ms, p95 "
        f"{np.quantile(times, 0.95):.2f} ms;"
        f" naive median {np.median(tn):.2f} ms"
    )
    t = totals["fit"]
    checks = [
        (
            "curvature rel p95 <= 2 %",
            np.quantile(t[0], 0.95) if t[0] else 0.0,
            TARGETS["kappa_rel"],
        ),
        (
            "curvature abs p95 <= 0.2 1/m (sections 1..m-1)",
            np.quantile(t[1], 0.95) if t[1] else 0.0,
            TARGETS["kappa_abs"],
        ),
        ("bend plane p95 <= 1 deg", np.quantile(t[2], 0.95) if t[2] else 0.0, TARGETS["bend_deg"]),
        ("tip p95 <= 0.3 mm", np.quantile(t[3], 0.95), TARGETS["tip_mm"]),
        ("fit time median <= 5 ms", float(np.median(times)), TARGETS["time_ms"]),
    ]
    print("\n== targets (all sets, fit)")
    for label, value, target in checks:
        ok = value <= target
        all_ok &= ok
        print(f"   {'met ' if ok else 'MISS'}  {label}: {value:.4g}")
    print(f"   failed fits: {failures}")
    shaft_points = 3000 * 0.03 / 0.155
    floor = 2 * math.sqrt(2) * 0.2e-3 * math.sqrt(180 / shaft_points) / 0.03**2
    print(
        f"   info  shaft (section 0, 30 mm in view) abs p95: {np.quantile(t[4], 0.95):.4g} "
        "1/m; noise floor"
        f" (Cramer-Rao, {shaft_points:.0f} points): {floor:.3g} 1/m per component, p95 "
        f"{2.448 * floor:.3g} 1/m"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
