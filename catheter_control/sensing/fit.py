"""Shape sensing: labelled point cloud -> backbone curve -> per-section arcs -> measured q (§IV-A, §IV-B).

Camarillo et al. 2009 (§IV-A) fit a curve to the vision system's point cloud,
register it to the catheter frame at the proximal-most marker band, fit a
circle to each section and take the arc length between markers as the
section's length. :func:`fit_shape` does that for a cloud in ``catheter_base``
(architecture.md §2, §4), with no ROS and no per-point Python loops:

1. **Coarse order** (input order is not used): points are binned into voxels;
   a k-nearest-neighbour graph of the voxel centroids (components joined
   across gaps up to ``max_gap``) gives a geodesic distance from the proximal
   end, oriented by the marker bands. Points in small detached components are
   outliers.
2. **Centreline**: a cubic least-squares spline (``scipy.interpolate.make_lsq_spline``)
   of 1 mm bin means against arc length, with double (C1) knots at the bands
   where the curvature jumps. Points are projected onto it by Newton steps.
   Surface points are moved onto the backbone along their estimated normal
   (``p - r n``), over-relaxed (``2 (p - r n) - C``): the Gauss-Newton step of
   a tube fit, which converges in one pass when points surround the tube.
3. **Outliers**: robust (median/MAD) rejection of the distance to the current
   curve, minus the radius for surface points, twice (lenient then tight).
4. **Bands**: each band's distal edge along the arc is ``median + IQR`` of its
   points' arc lengths (exact for a uniformly covered band; robust to stray labels).
5. **Sections**: per section a plane by SVD and Taubin's algebraic circle fit
   in it (``A |p|^2 + B.p + D = 0``), whose curvature ``2A/sqrt(|B|^2 - 4AD)``
   tends to 0 for a straight section without dividing by it.
6. **Registration and frames**: the frame at band 1 is the ``catheter_base``
   frame carried along section 0 by the minimal rotation onto the curve's
   tangent (what a torsion-free section-0 arc does), then parallel-transported
   along the curve. A section's ``kappa_x``, ``kappa_z`` are its curvature
   vector in its own proximal frame, the model's ``backbone`` convention.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline, make_lsq_spline
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from ..model.beam import bend_plane_angles
from ..model._checks import numeric_array, positive_number

__all__ = ["ShapeFitError", "SectionArc", "ShapeFit", "fit_shape"]

_Y = np.array([0.0, 1.0, 0.0])
_BIN = 1e-3  # bin width along the arc for the spline's data [m]


class ShapeFitError(ValueError):
    """A point cloud that cannot be fitted; the message names what was wrong with it."""


@dataclass(frozen=True)
class SectionArc:
    """The circular-arc fit of one section (all in ``catheter_base``, SI).

    Attributes
    ----------
    index : int
        Section number (0 = the shaft, proximal to distal).
    kappa_x, kappa_z : float
        Curvature vector in the section's proximal frame [1/m] (architecture.md §2).
    axial_strain : float
        ``1 - arc_length / l0`` (positive = compression); NaN for section 0 (its
        proximal end is out of view) and for a last section whose tip band is not seen.
    bend_plane : float
        ``atan2(kappa_z, kappa_x) + pi/2`` in ``[0, 2 pi)`` [rad] (§IV-B); NaN if straight.
    residual : float
        RMS distance of the section's points from the fitted arc (backbone
        points) or tube (surface points) [m].
    arc_length : float
        Length of the fitted curve between the section's bands [m] (section 0:
        the visible part only).
    start, end : ndarray, shape (3,)
        The arc's ends [m] (on the fitted circle, at the bands).
    centre : ndarray, shape (3,) or None
        Circle centre [m]; None if straight.
    normal : ndarray, shape (3,)
        Unit normal of the arc's plane (``tangent x curvature direction``; any
        normal to the tangent if straight).
    radius : float
        Bend radius [m]; ``inf`` if straight.
    """

    index: int
    kappa_x: float
    kappa_z: float
    axial_strain: float
    bend_plane: float
    residual: float
    arc_length: float
    start: np.ndarray
    end: np.ndarray
    centre: np.ndarray | None
    normal: np.ndarray
    radius: float

    @property
    def curvature(self) -> float:
        """``|kappa|`` [1/m]."""
        return math.hypot(self.kappa_x, self.kappa_z)


@dataclass(frozen=True)
class ShapeFit:
    """The measured shape of the catheter.

    Attributes
    ----------
    points : ndarray, shape (M, 3)
        Backbone resampled every ``spacing`` along the arc, proximal to distal [m]
        (the last interval ends at the tip and may be shorter).
    arc_length : ndarray, shape (M,)
        Arc length of each point from the proximal end of the fitted curve (the
        proximal-most point in view, not ``catheter_base``) [m].
    tangents : ndarray, shape (M, 3)
        Unit tangents.
    frames : ndarray, shape (M, 3, 3)
        Frames (columns x, y = tangent, z), torsion-free: parallel-transported
        from the registration frame at band 1 (or at the curve's start if band 1
        is not seen).
    band_arc_lengths : ndarray, shape (m,)
        Arc length of each band's distal edge, i.e. each section's distal end [m]; NaN if not seen.
    sections : tuple of SectionArc
        The sections that could be fitted (both ends bounded by a seen band, or
        the last section with band m - 1 seen), proximal to distal.
    configuration : ndarray, shape (3m,)
        Measured ``[kappa_x, kappa_z, axial_strain]`` per section. NaN where not
        observable: the axial strain of section 0 (its proximal end is out of
        view) always; everything of a section next to a missing band (except the
        curvature of the last section, fitted from the points distal to band
        m - 1); the last section's strain if the tip band is missing.
    tip_position : ndarray, shape (3,)
        Tip (the distal edge of band m on the last arc; the curve's end if band m is not seen) [m].
    tip_direction : ndarray, shape (3,)
        Unit tangent at the tip.
    registered : bool
        True if band 1 was seen and the frames are registered to it.
    residual : float
        RMS distance of all inliers from the fitted centreline (minus the radius for surface points) [m].
    n_inliers : int
        Points used (the rest were rejected as outliers).
    """

    points: np.ndarray
    arc_length: np.ndarray
    tangents: np.ndarray
    frames: np.ndarray
    band_arc_lengths: np.ndarray
    sections: tuple[SectionArc, ...]
    configuration: np.ndarray
    tip_position: np.ndarray
    tip_direction: np.ndarray
    registered: bool
    residual: float
    n_inliers: int = 0

    @property
    def length(self) -> float:
        """Length of the fitted curve [m]."""
        return float(self.arc_length[-1])


# ------------------------------------------------------------------ input checks
def _check_cloud(points: object, markers: object, m: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        xyz = np.asarray(points)
    except (TypeError, ValueError) as exc:
        raise ShapeFitError(f"points: expected an N x 3 array of coordinates [m], got {type(points).__name__}") from exc
    if xyz.dtype.names is not None:
        names = xyz.dtype.names
        missing = [f for f in ("x", "y", "z") if f not in names]
        if missing:
            raise ShapeFitError(f"points: structured array lacks field(s) {missing} (has {list(names)})")
        if markers is None and "marker" not in names:
            raise ShapeFitError(f"points: structured array lacks field 'marker' (has {list(names)})")
        if markers is None:
            markers = xyz["marker"]
        xyz = np.column_stack([xyz["x"], xyz["y"], xyz["z"]])
    if markers is None:
        raise ShapeFitError("markers: missing (expected one marker label per point)")
    if xyz.dtype.kind not in "iuf":
        raise ShapeFitError(f"points: expected real coordinates [m], got dtype {xyz.dtype}")
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ShapeFitError(f"points: expected shape (N, 3), got {xyz.shape}")
    if len(xyz) == 0:
        raise ShapeFitError("points: the cloud is empty")
    lab = np.asarray(markers)
    if lab.dtype.kind not in "iuf":
        raise ShapeFitError(f"markers: expected numeric labels, got dtype {lab.dtype}")
    if lab.shape != (len(xyz),):
        raise ShapeFitError(f"markers: expected shape ({len(xyz)},) (one per point), got {lab.shape}")
    xyz = xyz.astype(float)
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        raise ShapeFitError(f"points: {int(bad.sum())} of {len(xyz)} points hold NaN or inf (first at row {int(np.argmax(bad))})")
    lab = lab.astype(float)
    if not np.isfinite(lab).all() or (lab != np.round(lab)).any() or lab.min() < 0 or lab.max() > m:
        wrong = lab[~(np.isfinite(lab) & (lab == np.round(lab)) & (lab >= 0) & (lab <= m))]
        raise ShapeFitError(f"markers: expected integer labels 0..{m}, got e.g. {wrong[:3].tolist()}")
    return xyz, lab.astype(np.int64)


# ------------------------------------------------------------------ geometry helpers
def _normalise(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix of the smallest rotation taking unit ``a`` to unit ``b`` (Rodrigues)."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-12:  # opposite: any half turn about an axis normal to a
        axis = _normalise(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 0.0, 1.0]))
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternion arrays ``(..., 4)`` in ``[w, x, y, z]`` order."""
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def _transport(tangents: np.ndarray) -> np.ndarray:
    """Cumulative minimal rotations between successive unit tangents, as quaternions ``(M, 4)``.

    ``Q[k]`` carries ``tangents[0]`` to ``tangents[k]`` along the curve without
    twist (discrete parallel transport). The running product is a parallel
    prefix scan (log2 M vectorised steps), not a Python loop over the points.
    """
    a, b = tangents[:-1], tangents[1:]
    # half-way quaternion: q = (1 + a.b, a x b) normalised is the minimal rotation a -> b
    q = np.concatenate([1.0 + np.sum(a * b, axis=1)[:, None], np.cross(a, b)], axis=1)
    q = _normalise(q)
    q = np.concatenate([[[1.0, 0.0, 0.0, 0.0]], q])
    step = 1
    while step < len(q):  # Hillis-Steele scan: Q[k] = q[k] q[k-1] ... q[0]
        q = np.concatenate([q[:step], _qmul(q[step:], q[:-step])])
        step *= 2
    return q


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


# ------------------------------------------------------------------ coarse ordering
def _coarse_order(xyz: np.ndarray, lab: np.ndarray, bands: np.ndarray, voxel: float, max_gap: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Voxel centroids, their geodesic distance from the proximal end, each point's voxel (-1 = outlier), voxel counts."""
    key = np.floor((xyz - xyz.min(axis=0)) / voxel).astype(np.int64)
    key = (key[:, 0] * 1_000_003 + key[:, 1]) * 1_000_003 + key[:, 2]
    _, inv, count = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    nv = len(count)
    cen = np.column_stack([np.bincount(inv, xyz[:, j], nv) for j in range(3)]) / count[:, None]
    k = min(9, nv)
    dist, nb = cKDTree(cen).query(cen, k=k)
    dist, nb = dist.reshape(nv, k), nb.reshape(nv, k)
    ok = np.isfinite(dist) & (nb != np.arange(nv)[:, None]) & (dist <= max_gap)
    rows = np.broadcast_to(np.arange(nv)[:, None], nb.shape)[ok]
    graph = coo_matrix((dist[ok] + 1e-12, (rows, nb[ok])), shape=(nv, nv)).tocsr()
    ncomp, comp = connected_components(graph, directed=False)
    # Components that hold a useful share of the points are catheter pieces split by a gap:
    # join them by their closest voxel pair if within max_gap. The rest are outliers.
    size = np.bincount(comp, count, ncomp)
    big = np.flatnonzero(size >= max(5, 0.02 * len(xyz)))
    main = int(np.argmax(size))
    if len(big) > 1:
        extra_r, extra_c, extra_d = [], [], []
        joined = {main}
        todo = [int(c) for c in big if c != main]
        while todo:
            members = np.flatnonzero(np.isin(comp, list(joined)))
            tree = cKDTree(cen[members])
            best = None
            for c in todo:
                other = np.flatnonzero(comp == c)
                d, j = tree.query(cen[other])
                i = int(np.argmin(d))
                if best is None or d[i] < best[0]:
                    best = (float(d[i]), c, int(other[i]), int(members[j[i]]))
            if best[0] > max_gap:
                break
            extra_r.append(best[2]), extra_c.append(best[3]), extra_d.append(best[0])
            joined.add(best[1])
            todo.remove(best[1])
        if extra_r:
            graph = graph + coo_matrix((extra_d, (extra_r, extra_c)), shape=(nv, nv)).tocsr()
    # Geodesics from the most distal band's voxel; its farthest voxel is one end of the catheter.
    high, low = int(bands[-1]), int(bands[0])
    seed = int(np.argmax(np.bincount(inv[lab == high], minlength=nv)))
    d = dijkstra(graph, directed=False, indices=seed)
    reach = np.isfinite(d)
    end = int(np.argmax(np.where(reach, d, -1.0)))
    d = dijkstra(graph, directed=False, indices=end)
    if not reach[inv[lab == low]].any():
        raise ShapeFitError(f"points: band {low} is not connected to band {high} "
                            f"(a gap wider than max_gap = {max_gap} m, or outliers labelled as bands)")
    med = lambda b: float(np.median(d[inv[(lab == b) & reach[inv]]]))  # noqa: E731
    if med(low) > med(high):  # that end was the tip: start from the other one
        end = int(np.argmax(np.where(reach, d, -1.0)))
        d = dijkstra(graph, directed=False, indices=end)
    vox = np.where(reach[inv], inv, -1)
    return cen, d, vox, count


# ------------------------------------------------------------------ centreline spline
def _knots(s: np.ndarray, lo: float, hi: float, spacing: float, fixed: np.ndarray) -> np.ndarray:
    """Cubic knot vector on ``[lo, hi]``: interior knots at data quantiles about ``spacing`` apart, doubled at ``fixed``."""
    n = max(0, int(round((hi - lo) / spacing)) - 1)
    inner = np.quantile(s, np.arange(1, n + 1) / (n + 1)) if n else np.empty(0)
    fixed = fixed[(fixed > lo + 0.3 * spacing) & (fixed < hi - 0.3 * spacing)]
    if len(fixed):
        inner = inner[np.min(np.abs(inner[:, None] - fixed[None, :]), axis=1) > 0.4 * spacing] if len(inner) else inner
        inner = np.sort(np.concatenate([inner, fixed, fixed]))
    return np.concatenate([[lo] * 4, inner, [hi] * 4])


def _fit_spline(s: np.ndarray, c: np.ndarray, lo: float, hi: float, spacing: float, fixed: np.ndarray) -> BSpline:
    """Least-squares cubic spline of points ``c`` against ``s``, via bin means (1 mm) weighted by their counts."""
    idx = np.floor((s - lo) / _BIN).astype(np.int64)
    idx -= idx.min()
    nb = int(idx.max()) + 1
    cnt = np.bincount(idx, minlength=nb)
    use = cnt > 0
    sb = np.bincount(idx, s, nb)[use] / cnt[use]
    cb = np.column_stack([np.bincount(idx, c[:, j], nb)[use] for j in range(3)]) / cnt[use, None]
    w = np.sqrt(cnt[use].astype(float))
    lo, hi = min(lo, sb[0]), max(hi, sb[-1])
    for attempt in range(4):  # fewer knots until the Schoenberg-Whitney condition holds (gaps)
        t = _knots(sb, lo, hi, spacing * (1.5 ** attempt), fixed if attempt < 2 else np.empty(0))
        try:
            spl = make_lsq_spline(sb, cb, t, k=3, w=w)
            if np.isfinite(spl.c).all():
                return spl
        except (ValueError, np.linalg.LinAlgError):
            pass
    raise ShapeFitError("points: too few points along the catheter to fit a curve (gaps?)")


class _Table:
    """A spline tabulated every ``step`` (position, first and second derivative), extended by tangent lines.

    Evaluating a BSpline at thousands of points is the fit's bottleneck; a
    table lookup with linear interpolation is 5-10x cheaper and, at 0.25 mm
    steps, within ``kappa h^2 / 8`` (< 1 µm) of the spline. Beyond the ends the
    curve continues straight, so projections of stray points there stay tame.
    """

    def __init__(self, spl: BSpline, lo: float, hi: float, ext: float, step: float = 2.5e-4) -> None:
        n = max(8, int(math.ceil((hi - lo) / step)) + 1)
        u = np.linspace(lo, hi, n)
        self.h = (hi - lo) / (n - 1)
        pad = int(math.ceil(ext / self.h))
        c, d1, d2 = spl(u), spl.derivative(1)(u), spl.derivative(2)(u)
        k = np.arange(1, pad + 1)[:, None] * self.h
        c = np.vstack([c[0] - k[::-1] * d1[0], c, c[-1] + k * d1[-1]])
        d1 = np.vstack([np.repeat(d1[:1], pad, 0), d1, np.repeat(d1[-1:], pad, 0)])
        d2 = np.vstack([np.zeros((pad, 3)), d2, np.zeros((pad, 3))])
        self.u0 = lo - pad * self.h
        self.n = len(c)
        self.data = np.hstack([c, d1, d2])  # (n, 9)
        self.lo, self.hi = self.u0, self.u0 + (self.n - 1) * self.h
        # arc length along the table (chord sums at 0.25 mm: exact to ~1e-7 relative)
        self.s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])

    def __call__(self, u: np.ndarray) -> np.ndarray:
        x = (np.clip(u, self.lo, self.hi) - self.u0) / self.h
        i = np.minimum(x.astype(np.int64), self.n - 2)
        f = (x - i)[:, None]
        return self.data[i] * (1 - f) + self.data[i + 1] * f

    def arc(self, u: np.ndarray) -> np.ndarray:
        """Arc length of parameters ``u`` from the table's start [m]."""
        return np.interp(u, self.u0 + self.h * np.arange(self.n), self.s)


def _project(tab: _Table, xyz: np.ndarray, u: np.ndarray, steps: int = 2):
    """Newton steps of the closest-point projection of ``xyz`` onto the tabulated curve from parameters ``u``."""
    for _ in range(steps):
        v = tab(u)
        r = xyz - v[:, :3]
        t = v[:, 3:6]
        tt = np.einsum("ij,ij->i", t, t)
        den = np.maximum(tt - np.einsum("ij,ij->i", r, v[:, 6:]), 0.5 * tt)
        u = np.clip(u + np.einsum("ij,ij->i", r, t) / den, tab.lo, tab.hi)
    v = tab(u)
    return u, xyz - v[:, :3], v[:, 3:6]


def _robust_inliers(e: np.ndarray, k: float, floor: float) -> np.ndarray:
    med = np.median(e)
    mad = 1.4826 * np.median(np.abs(e - med))
    return np.abs(e - med) <= max(k * mad, floor)


# ------------------------------------------------------------------ circular arc
class _Arc:
    """Plane (SVD) + Taubin circle fit of 3-D points; well posed for a straight section."""

    def __init__(self, c: np.ndarray) -> None:
        self.mean = c.mean(axis=0)
        x = c - self.mean
        _, _, vt = np.linalg.svd(x, full_matrices=False)
        self.basis = vt  # rows: e1, e2 (in plane), e3 (normal)
        uv = x @ vt[:2].T
        self.scale = scale = max(float(np.sqrt(np.mean(np.sum(uv * uv, axis=1)))), 1e-12)
        uv = uv / scale
        z = np.sum(uv * uv, axis=1)
        zm = z.mean()
        z0 = (z - zm) / (2 * np.sqrt(zm))
        _, _, v = np.linalg.svd(np.column_stack([z0, uv]), full_matrices=False)
        a = v[2]
        A = a[0] / (2 * np.sqrt(zm))
        # circle A |p|^2 + B.p + D = 0 in scaled plane coordinates; A -> 0 is a line
        self.A, self.B, self.D = A, a[1:], -zm * A
        self.disc = float(self.B @ self.B - 4 * A * self.D)

    def _plane(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = (p - self.mean) @ self.basis.T
        return x[..., :2] / self.scale, x[..., 2]

    def _world(self, uv: np.ndarray, h: np.ndarray | float = 0.0) -> np.ndarray:
        return self.mean + (uv * self.scale) @ self.basis[:2] + np.multiply.outer(h, self.basis[2])

    def project(self, p: np.ndarray) -> np.ndarray:
        """Nearest points of the circle (Newton on the implicit form, exact in both limits)."""
        uv, _ = self._plane(p)
        for _ in range(3):
            f = self.A * np.sum(uv * uv, axis=-1) + uv @ self.B + self.D
            g = 2 * self.A * uv + self.B
            uv = uv - (f / np.sum(g * g, axis=-1))[..., None] * g
        return self._world(uv)

    def distance(self, p: np.ndarray) -> np.ndarray:
        uv, h = self._plane(p)
        f = self.A * np.sum(uv * uv, axis=-1) + uv @ self.B + self.D
        g = np.linalg.norm(2 * self.A * uv + self.B, axis=-1)
        return np.hypot(self.scale * f / g, h)

    def curvature_vector(self, p_on: np.ndarray) -> np.ndarray:
        """Curvature vector [1/m] at a point on the circle: ``-2A (2A p + B) / (|B|^2 - 4AD)`` in the plane."""
        uv, _ = self._plane(p_on)
        k = -2 * self.A * (2 * self.A * uv + self.B) / (self.disc * self.scale)
        return k @ self.basis[:2]

    def tangent(self, p_on: np.ndarray, along: np.ndarray) -> np.ndarray:
        uv, _ = self._plane(p_on)
        g = 2 * self.A * uv + self.B
        t = np.array([-g[1], g[0]]) @ self.basis[:2]
        t = t / np.linalg.norm(t)
        return t if t @ along >= 0 else -t

    @property
    def curvature(self) -> float:
        return 2 * abs(self.A) / (np.sqrt(self.disc) * self.scale)

    def centre(self) -> np.ndarray:
        return self._world(-self.B / (2 * self.A))


# ------------------------------------------------------------------ the fit
def fit_shape(
    points: object,
    markers: object,
    *,
    section_lengths: object,
    outer_radius: float,
    surface: bool = True,
    spacing: float = 1e-3,
    smoothing: float | None = None,
    max_gap: float = 0.01,
    straight_angle: float = 1e-3,
    min_points: int = 30,
) -> ShapeFit:
    """Fit the backbone, the per-section arcs and the configuration to a labelled point cloud.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points in ``catheter_base`` [m], in any order (or a structured array with
        fields ``x, y, z`` and ``marker``, as read from ``vision/points``).
    markers : array_like, shape (N,)
        Label per point: 0 = body, ``i + 1`` = the band at the distal end of
        section ``i`` (architecture.md §4). None with a structured ``points``.
    section_lengths : array_like, shape (m,)
        Undeformed section lengths ``l0`` [m] (for the axial strains).
    outer_radius : float
        Radius of the catheter's surface [m] (used with ``surface=True``).
    surface : bool
        Points lie on the surface tube (True) or on the backbone (False).
    spacing : float
        Arc-length spacing of the resampled backbone [m].
    smoothing : float, optional
        Knot spacing of the centreline spline [m] (larger = smoother); default
        8 mm. The arcs do not depend on it (they are fitted to the points).
    max_gap : float
        Largest gap along the catheter bridged when ordering the points [m].
    straight_angle : float
        A section bending less than this in total [rad] is reported straight
        (``bend_plane`` NaN, ``radius`` inf, ``centre`` None); its curvatures stay as fitted.
    min_points : int
        Fewest points a cloud (and a fitted section) must have.

    Returns
    -------
    ShapeFit

    Raises
    ------
    ShapeFitError
        On an empty cloud, a wrong shape or dtype, NaN/inf coordinates, labels
        that are not integers 0..m, too few points, fewer than two marker bands
        seen, bands out of order, all points (nearly) coincident, or a cloud
        split by a gap wider than ``max_gap``. A missing band is not an error:
        the sections it bounds come out NaN (see ``ShapeFit.configuration``).
    """
    try:
        l0 = numeric_array("section_lengths", section_lengths, "section lengths [m]")
    except ValueError as exc:
        raise ShapeFitError(str(exc)) from exc
    if l0.ndim != 1 or len(l0) < 1 or not (np.isfinite(l0).all() and (l0 > 0).all()):
        raise ShapeFitError(f"section_lengths: expected a vector of lengths > 0 [m], got {section_lengths!r}")
    try:
        radius = positive_number("outer_radius", outer_radius, "m")
        spacing = positive_number("spacing", spacing, "m")
        knot = 8e-3 if smoothing is None else positive_number("smoothing", smoothing, "m")
        max_gap = positive_number("max_gap", max_gap, "m")
        straight_angle = positive_number("straight_angle", straight_angle, "rad")
    except ValueError as exc:
        raise ShapeFitError(str(exc)) from exc
    if not isinstance(surface, (bool, np.bool_)):
        raise ShapeFitError(f"surface: expected a bool, got {surface!r}")
    m = len(l0)
    xyz, lab = _check_cloud(points, markers, m)
    if len(xyz) < min_points:
        raise ShapeFitError(f"points: too few points ({len(xyz)}; at least {min_points} needed)")
    extent = float(np.linalg.norm(np.ptp(xyz, axis=0)))
    if extent < 5 * radius if surface else extent < 5e-3:
        raise ShapeFitError(f"points: all points (nearly) coincident (cloud extent {extent:.3g} m)")
    counts = np.bincount(lab, minlength=m + 1)
    seen = np.flatnonzero(counts[1:] >= 3) + 1
    if len(seen) < 2:
        raise ShapeFitError(f"markers: at least two marker bands must be seen to orient the curve; "
                            f"saw band(s) {seen.tolist()} of 1..{m}")
    r0 = radius if surface else 0.0

    # 1. coarse order: geodesic parameter of each point's voxel
    voxel = max(1.5 * r0, 1.5e-3)
    cen, g, vox, vcount = _coarse_order(xyz, lab, seen, voxel, max_gap)
    keep = vox >= 0
    X, L = xyz[keep], lab[keep]
    u = g[vox[keep]]
    vk = np.isfinite(g)
    lo, hi = float(u.min()), float(u.max())
    spl = _fit_spline(g[vk], cen[vk], lo, hi, max(knot, 2 * voxel), np.empty(0))
    ext = 3 * voxel

    # 2./3. project, reject, move surface points onto the backbone, refit against arc length
    band = np.full(m, np.nan)
    # Every pass re-judges every point against the current curve (a point rejected against the
    # rough first curve, e.g. at the ends, can come back); the threshold tightens as the curve improves.
    XA, LA = X, L
    for k, floor in [(6.0, max(3e-3, 1.5 * r0)), (5.0, 0.5e-3), (4.5, 0.25e-3), (4.5, 0.25e-3)]:
        tab = _Table(spl, lo, hi, ext)
        u, r, t = _project(tab, XA, u)
        dist = np.linalg.norm(r, axis=1)
        inl = _robust_inliers(dist - r0, k, floor)
        inl &= (u > lo - 1.5e-3) & (u < hi + 1.5e-3)  # beyond the ends: stray points near the tangent lines
        X, L, r = XA[inl], LA[inl], r[inl]
        s = tab.arc(u)
        s -= s[inl].min()
        u = s  # every point's parameter on the next (arc-length) spline
        s = s[inl]
        if surface:
            centre = 2.0 * (X - r0 * _normalise(r)) - (X - r)  # Gauss-Newton step of the tube fit (module doc)
        else:
            centre = X
        for b in seen:
            sb = s[L == b]
            if len(sb) >= 3:
                q1, q2, q3 = np.quantile(sb, [0.25, 0.5, 0.75])
                # distal edge of a uniformly covered band (n/(n-1): exact for evenly spaced samples)
                band[b - 1] = q2 + (q3 - q1) * len(sb) / (len(sb) - 1)
        lo, hi = 0.0, float(s.max())
        spl = _fit_spline(s, centre, lo, hi, knot, band[np.isfinite(band)])
    tab = _Table(spl, lo, hi, ext)
    u, r, t = _project(tab, XA, u)
    dist = np.linalg.norm(r, axis=1)
    inl = _robust_inliers(dist - r0, 4.5, 0.25e-3) & (u > lo - 1.5e-3) & (u < hi + 1.5e-3)
    X, L, u, r, dist = XA[inl], LA[inl], u[inl], r[inl], dist[inl]
    residual = float(np.sqrt(np.mean((dist - r0) ** 2)))
    on_axis = X - r0 * _normalise(r) if surface else X
    centre = (2.0 * on_axis - (X - r)) if surface else X
    s = u  # the final spline's parameter is its arc length (to the table's accuracy)
    ordered = np.all(np.diff(band[np.isfinite(band)]) > 0)
    if not ordered:
        raise ShapeFitError(f"markers: bands out of order along the curve (arc lengths {np.round(band, 4).tolist()} m)")

    # 4. resampled curve, tangents, parallel-transported frames
    s_start = float(np.quantile(s, 0.002))
    s_tip = band[m - 1] if np.isfinite(band[m - 1]) else float(np.quantile(s, 0.998))
    length = s_tip - s_start
    fine = max(1, int(math.ceil(spacing / 2.5e-4)))
    grid = np.arange(0.0, length, spacing / fine)
    grid = np.append(grid[grid < length - 1e-9], length)
    P = spl(grid + s_start)
    T = _normalise(spl.derivative(1)(grid + s_start))
    # discrete arc length of the resampled curve (spline parameter is arc length to ~1e-4)
    Q = _transport(T)
    registered = bool(np.isfinite(band[0]))
    s_reg = band[0] - s_start if registered else 0.0
    j = int(np.clip(np.searchsorted(grid, s_reg), 0, len(grid) - 1))
    F_reg = _min_rotation(_Y, T[j])  # catheter_base frame carried along a torsion-free shaft
    R = _quat_matrix(Q)
    # frames: F(k) = R_k R_j^T F_reg  (transport from the registration point)
    frames = np.einsum("kab,cb,cd->kad", R, R[j], F_reg)
    frames[:, :, 1] = T  # exact tangent column (the transport keeps it to rounding)

    def frame_at(arc: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(grid, arc - s_start), 0, len(grid) - 1))
        Fi = frames[i]
        ti = _normalise(spl.derivative(1)(arc))
        return _min_rotation(Fi[:, 1], ti) @ Fi

    # 5. per-section arcs
    bounds = np.concatenate([[s_start], band])
    q_out = np.full(3 * m, np.nan)
    arcs = []
    margin = 0.5e-3  # keep the fit clear of the transitions (labels and curvature jump there)
    for i in range(m):
        a, b = bounds[i], bounds[i + 1]
        last_open = i == m - 1 and not np.isfinite(b) and np.isfinite(a)
        if last_open:
            b = s_tip
        if not (np.isfinite(a) and np.isfinite(b)) or (i > 0 and not np.isfinite(band[i - 1])):
            continue
        sel = (s > a + margin) & (s < b - margin)
        if sel.sum() < min_points or b - a < 4 * margin:
            continue
        arc = _Arc(centre[sel])
        p_start = arc.project(spl(a))
        p_end = arc.project(spl(b))
        F = frame_at(a)
        kvec = arc.curvature_vector(p_start)
        # dt/ds = kappa x t: in the frame (-kappa_z, 0, kappa_x) (shape.py)
        kx, kz = float(F[:, 2] @ kvec), -float(F[:, 0] @ kvec)
        kappa = math.hypot(kx, kz)
        arc_len = float(b - a)
        straight = kappa * arc_len < straight_angle
        strain = np.nan if (i == 0 or last_open) else float(1.0 - arc_len / l0[i])
        t_start = arc.tangent(p_start, F[:, 1])
        normal = _normalise(np.cross(t_start, kvec)) if not straight else F[:, 2]
        res = arc.distance(on_axis[sel])
        arcs.append(SectionArc(
            index=i, kappa_x=kx, kappa_z=kz, axial_strain=strain,
            bend_plane=float("nan") if straight else float(bend_plane_angles(kx, kz)),
            residual=float(np.sqrt(np.mean(res ** 2))), arc_length=arc_len,
            start=p_start, end=p_end, centre=None if straight else arc.centre(),
            normal=normal, radius=math.inf if straight else 1.0 / kappa))
        q_out[3 * i:3 * i + 3] = [kx, kz, strain]
        if i == m - 1:
            tip_arc = arc
    if arcs and arcs[-1].index == m - 1:
        tip = arcs[-1].end
        tip_dir = tip_arc.tangent(tip, T[-1])
    else:
        tip, tip_dir = P[-1], T[-1]

    out = slice(None, None, fine)
    idx = np.arange(len(grid))[out]
    if idx[-1] != len(grid) - 1:
        idx = np.append(idx, len(grid) - 1)
    return ShapeFit(
        points=P[idx], arc_length=grid[idx], tangents=T[idx], frames=frames[idx],
        band_arc_lengths=band - s_start, sections=tuple(arcs), configuration=q_out,
        tip_position=np.asarray(tip, dtype=float), tip_direction=np.asarray(tip_dir, dtype=float),
        registered=registered, residual=residual, n_inliers=int(len(X)),
    )
