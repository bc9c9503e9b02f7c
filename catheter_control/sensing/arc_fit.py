"""Fit of one section's arc to its points (step 3 of :mod:`catheter_control.sensing.fit`).

From a first arc: trimmed passes that refit a plane (principal axes) and Taubin's algebraic circle
in it (:func:`plane_circle`), then Gauss-Newton steps of the geometric fit to the tube or the
backbone (:func:`gauss_newton_arc`), each pass first dropping points beyond ``4 MAD`` of the
residual or outside the section's ends on the arc (:func:`fit_arc`).
"""

from __future__ import annotations

import math

import numpy as np

from .arc import Arc, cross, three_point_arc, unit
from .results import ShapeFitError
from .robust import band_edge, median, quantiles

__all__ = ["fit_arc", "gauss_newton_arc", "plane_circle"]


def gauss_newton_arc(
    arc: Arc,
    rows: np.ndarray,
    s: np.ndarray,
    foot_a: np.ndarray,
    foot_b: np.ndarray,
    off_n: np.ndarray,
    off_b: np.ndarray,
    dist: np.ndarray,
    radius: float,
    ends: tuple[float, float],
) -> Arc:
    """One Gauss-Newton step of the geometric fit of an arc (tube of ``radius``, or backbone if 0).

    The perturbations of a circular arc, seen in its normal plane at ``s``,
    are spanned exactly by ``1, sin(ks)/k, (1 - cos ks)/k^2`` in both the
    normal and the binormal direction (translations, rotations and the
    curvature vector; ``1, s, s^2/2`` when straight), so the step is a linear
    least-squares problem in six coefficients, with no plane to choose: a
    near-straight section's curvature comes out unbiased in every direction.
    Surface points weigh their radial residual ``|p - foot| - r`` by the unit
    offset (the exact Gauss-Newton rows of the tube fit). The corrected arc is
    the one through the corrected curve at the section's ends and middle.
    """
    k = arc.k
    h = max(abs(ends[0]), abs(ends[1]), 1e-6)  # scale of s: a well-conditioned normal matrix

    def basis(x: np.ndarray, along: np.ndarray, across: np.ndarray) -> np.ndarray:
        second = across / k if abs(k) >= 1e-12 else 0.5 * x * x  # (1 - cos kx)/k^2
        return np.array([np.ones_like(x), along / h, second / (h * h)])

    f = basis(s, foot_a, foot_b)  # (3, K)
    if radius > 0:
        jac = np.vstack([f * (off_n / dist), f * (off_b / dist)])  # (6, K)
        coef = np.linalg.solve(jac @ jac.T, jac @ (dist - radius))
        cn, cb = coef[:3], coef[3:]
    else:
        gram = f @ f.T
        cn, cb = np.linalg.solve(gram, f @ np.column_stack([off_n, off_b])).T
    at = np.array([ends[0], 0.5 * (ends[0] + ends[1]), ends[1]])
    along, across = arc.foot_local(at)
    fa = basis(at, along, across)
    dn, db = cn @ fa, cb @ fa
    phase = k * at
    local = np.column_stack([along - dn * np.sin(phase), across + dn * np.cos(phase), db])
    p = arc.q0 + local @ rows
    return three_point_arc(p[0], p[1], p[2])


def plane_circle(work: np.ndarray, order_sign: np.ndarray) -> Arc:
    """Plane by principal axes and Taubin's circle in it, as an arc at the conic point nearest the
    centroid.

    ``work`` holds the points as columns (3 x K: row-wise sums are the fast ones).
    Taubin's algebraic fit ``A |x|^2 + B.x + C = 0`` (``x`` in the plane, about
    the centroid) is the smallest eigenvector of the normal matrix of the
    scaled design ``[(|x|^2 - mean)/s, x]``; in the principal axes its lower
    2x2 block is the diagonal of the two largest principal moments, so only
    the first row needs the points.
    """
    o = work.mean(axis=1)
    centred = work - o[:, None]
    moments, vectors = np.linalg.eigh(centred @ centred.T)
    basis = vectors[:, [2, 1]].T  # the plane of the two largest principal axes
    xy = basis @ centred
    z = xy[0] * xy[0] + xy[1] * xy[1]
    zm = float(z.mean())
    scale = 2.0 * math.sqrt(zm)
    zs = (z - zm) / scale
    normal = np.zeros((3, 3))
    normal[0, 0] = zs @ zs
    normal[0, 1:] = normal[1:, 0] = xy @ zs
    normal[1, 1], normal[2, 2] = moments[2], moments[1]
    v = np.linalg.eigh(normal)[1][:, 0]
    a, b = v[0] / scale, v[1:3]
    c = -zm * a
    root = math.sqrt(max(float(b @ b - 4 * a * c), 1e-300))
    curvature = 2 * a / root  # signed: > 0 bends towards n0
    if (
        abs(curvature) > 1e-9
    ):  # a circle, centre -b/2a, radius root/2|a|: the centroid's foot on it
        middle = -b / (2 * a)
        x = middle * (1.0 - root / (2 * abs(a)) / math.sqrt(float(middle @ middle)))
    else:  # a line b.x + c = 0
        x = -c * b / float(b @ b)
    g = 2 * a * x + b
    n0 = unit((-g / math.sqrt(float(g @ g))) @ basis)  # towards the centre when a > 0
    t0 = unit(cross(n0, cross(basis[0], basis[1])))
    if t0 @ order_sign < 0:  # run proximal to distal
        t0 = -t0
    return Arc(o + x @ basis, t0, n0, curvature)


def _near_points(residual: np.ndarray, keep: np.ndarray, radius: float, first: bool) -> np.ndarray:
    """Points near the current arc: within the tube plus 2.5 mm (``first`` pass), else within
    4 MAD of the residual of the points kept."""
    if first:
        near = np.abs(residual) <= radius + 2.5e-3
    else:
        kept = residual[keep][
            ::4
        ]  # a threshold needs no more: a quarter of the points, a quarter of the cost
        med = median(kept)
        mad = 1.4826 * median(np.abs(kept - med)) + 1e-6
        near = np.abs(residual - med) <= 4.0 * mad
    return near


def _section_ends(
    arc: Arc,
    s: np.ndarray,
    near: np.ndarray,
    distal: np.ndarray | None,
    start: np.ndarray | None,
    min_band_points: int,
) -> tuple[float, float]:
    """The section's ends on the arc [m]: ``start`` projected onto it (or the first points in
    view), and the distal band's edge (or the last point in view)."""
    if distal is not None and (distal & near).sum() >= min_band_points:
        s_end = band_edge(s[distal & near])
    else:  # no distal band: the last point in view
        s_end = quantiles(s[near], (0.995,))[0]
    s_start = (
        float(arc.param(start[None])[0]) if start is not None else quantiles(s[near], (0.005,))[0]
    )
    return s_start, s_end


def _relaxed_plane_circle(
    arc: Arc,
    rows: np.ndarray,
    local: np.ndarray,
    off_a: np.ndarray,
    off_b: np.ndarray,
    dist: np.ndarray,
    keep: np.ndarray,
    radius: float,
) -> Arc:
    """The arc refitted by :func:`plane_circle` to the kept points (``local``: in the frame
    ``rows`` of ``arc``), surface points first moved onto the backbone under them."""
    a, b, c = local[:, 0], local[:, 1], local[:, 2]
    # from the rough first arc: plane and circle of the backbone points under the surface points,
    # over-relaxed (foot + 2 (p - r n - foot)): Gauss-Newton's step for a tube seen from all sides
    if radius > 0:
        g = 1.0 - 2.0 * radius / np.maximum(dist[keep], 1e-12)
        work = np.array(
            [a[keep] + off_a[keep] * g, b[keep] + off_b[keep] * g, c[keep] * (1.0 + g)]
        )
    else:
        work = local[keep].T
    fitted = plane_circle(work, np.array([1.0, 0.0, 0.0]))
    return Arc(arc.q0 + fitted.q0 @ rows, fitted.t0 @ rows, fitted.n0 @ rows, fitted.k)


def fit_arc(
    points: np.ndarray,
    labels: np.ndarray,
    initial: Arc,
    radius: float,
    start: np.ndarray | None,
    distal_band: int | None,
    min_band_points: int,
    passes: int = 3,
    section: int | str = "?",
):
    """One section from an initial arc: trimmed, then refitted (plane and circle, then Gauss-Newton
    steps).

    Each pass keeps the points near the current arc (first: within the tube plus
    2.5 mm; then within 4 MAD of the residual) and between the section's ends on
    it: ``start`` (the previous section's end) projected onto it, and the
    distal band's edge (or the last point in view).

    Returns the arc, the inlier mask, the RMS residual [m] and the ends' arc positions.
    """
    arc = initial
    distal = labels == distal_band if distal_band is not None else None
    keep = np.ones(len(points), dtype=bool)
    for k in range(passes + 1):
        # everything in the arc's own frame (t0, n0, b0): one product instead of a foot point per
        # point
        rows = np.array([arc.t0, arc.n0, cross(arc.t0, arc.n0)])
        local = (points - arc.q0) @ rows.T
        a, b, c = local[:, 0], local[:, 1], local[:, 2]
        s = arc.param_local(a, b)
        half_sin, half_cos = arc.half_angle(s)
        foot_a, foot_b = arc.foot_local(s, half_sin, half_cos)
        off_a, off_b = a - foot_a, b - foot_b
        dist = np.sqrt(off_a * off_a + off_b * off_b + c * c)
        residual = dist - radius
        near = _near_points(residual, keep, radius, k == 0)
        if near.sum() < 6:
            raise ShapeFitError(
                f"section {section}: fewer than 6 points near its fitted arc (a degenerate cloud)"
            )
        s_start, s_end = _section_ends(arc, s, near, distal, start, min_band_points)
        keep = near & (s >= s_start) & (s <= s_end)
        if keep.sum() < 6:
            raise ShapeFitError(
                f"section {section}: fewer than 6 points left after outlier rejection"
            )
        if k == passes:
            break
        if k > 0:  # near the answer: Gauss-Newton steps of the geometric fit
            sh, ch = half_sin[keep], half_cos[keep]
            sin_ks, cos_ks = 2.0 * sh * ch, 1.0 - 2.0 * sh * sh
            off_n = cos_ks * off_b[keep] - sin_ks * off_a[keep]
            arc = gauss_newton_arc(
                arc,
                rows,
                s[keep],
                foot_a[keep],
                foot_b[keep],
                off_n,
                c[keep],
                dist[keep],
                radius,
                (s_start, s_end),
            )
            continue
        arc = _relaxed_plane_circle(arc, rows, local, off_a, off_b, dist, keep, radius)
    rms = float(np.sqrt(np.mean(residual[keep] ** 2)))
    return arc, keep, rms, s_start, s_end
