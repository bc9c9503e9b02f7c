"""Constant-curvature arc geometry of the shape fit: frames turned along an arc, the arc itself.

:class:`Arc` (a point, unit tangent, unit normal and signed curvature: straight and bent sections
in one formula), the arc through three points (:func:`three_point_arc`, the fit's building block),
the rotations that carry a frame along an arc (:func:`turns`, :func:`turn`, :func:`min_rotation`)
and the closest points of a cloud on a polyline (:func:`polyline_position`, the coarse order of
:mod:`catheter_control.sensing.fit`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "Arc",
    "cross",
    "min_rotation",
    "polyline_position",
    "three_point_arc",
    "turn",
    "turns",
    "unit",
]


def unit(v: np.ndarray) -> np.ndarray:
    """``v / |v|`` of a vector, or of each row of an array of vectors."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:  # the common case: one vector, without the cost of np.linalg.norm
        return v / math.sqrt(float(v @ v))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def turns(omega: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``exp(s [omega]x)`` for each ``s``, shape ``(len(s), 3, 3)``: a frame carried along an arc
    of curvature ``omega``.

    Rodrigues' formula about the one axis ``omega / |omega|`` (scipy's
    ``Rotation.from_rotvec`` gives the same for ~10x the cost per call here).
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    w = math.sqrt(float(omega @ omega))
    if w < 1e-300:
        return np.broadcast_to(np.eye(3), (len(s), 3, 3)).copy()
    x, y, z = omega / w
    axis = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    angle = s * w
    return (
        np.eye(3)
        + np.sin(angle)[:, None, None] * axis
        + (2.0 * np.sin(0.5 * angle) ** 2)[:, None, None] * (axis @ axis)
    )


def turn(omega: np.ndarray, s: float) -> np.ndarray:
    """One rotation of :func:`turns` (3x3)."""
    return turns(omega, s)[0]


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b`` (3x3)."""
    axis = cross(a, b)
    s, c = math.sqrt(float(axis @ axis)), float(a @ b)
    if s < 1e-15:
        return np.eye(3) if c > 0 else turn(unit(cross(a, np.array([1.0, 0.0, 0.0]))), math.pi)
    return turn(axis / s, math.atan2(s, c))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two 3-vectors (``np.cross`` costs more for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def polyline_position(p: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc position [m] along the polyline ``vertices`` (V, 3) of each point's closest polyline
    point, and its distance [m].

    All segments at once from the dot products of the points with the
    vertices (``|p - a - t(b - a)|^2`` expanded), two products for the cloud.
    """
    pt = p.T.copy()  # (3, N): every array below is segments x points, points contiguous
    dots = vertices @ pt  # (V, N)
    square = pt[0] * pt[0] + pt[1] * pt[1] + pt[2] * pt[2]
    vv = np.einsum("ij,ij->i", vertices, vertices)
    ab = np.einsum("ij,ij->i", vertices[:-1], vertices[1:])
    length2 = (vv[:-1] - 2.0 * ab + vv[1:])[:, None]  # |b - a|^2 per segment
    along = dots[1:] - dots[:-1] - (ab - vv[:-1])[:, None]  # (p - a).(b - a)
    t = np.clip(along / length2, 0.0, 1.0)
    d2 = (square - 2.0 * dots[:-1]) + vv[:-1, None] - t * (2.0 * along - t * length2)
    nearest = d2.argmin(axis=0)
    cols = np.arange(len(p))
    lengths = np.sqrt(length2[:, 0])
    start = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    position = start[nearest] + t[nearest, cols] * lengths[nearest]
    return position, np.sqrt(np.maximum(d2[nearest, cols], 0.0))


class Arc:
    """A constant-curvature arc: point ``q0``, unit tangent ``t0``, unit normal ``n0``, signed
    curvature ``k``.

    ``p(s) = q0 + t0 sin(ks)/k + n0 (1 - cos ks)/k``: written with sinc, it is a
    straight line at ``k = 0``, so straight and bent sections are one case.
    """

    def __init__(self, q0: np.ndarray, t0: np.ndarray, n0: np.ndarray, k: float) -> None:
        self.q0, self.t0, self.n0, self.k = q0, t0, n0, float(k)

    def at(self, s: np.ndarray) -> np.ndarray:
        """Arc points (K, 3) [m] at arc positions ``s`` [m] (measured from ``q0``)."""
        along, across = self.foot_local(np.atleast_1d(np.asarray(s, dtype=float)))
        return self.q0 + along[:, None] * self.t0 + across[:, None] * self.n0

    def half_angle(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``sin(ks/2)``, ``cos(ks/2)``: every trigonometric term of the arc at ``s`` follows from
        these two."""
        half = 0.5 * self.k * s
        return np.sin(half), np.cos(half)

    def foot_local(
        self, s: np.ndarray, half_sin: np.ndarray | None = None, half_cos: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The arc point at ``s`` in the arc's frame: its ``t0`` and ``n0`` components (given
        :meth:`half_angle`, or not)."""
        k = self.k
        if abs(k) < 1e-12:
            return s, 0.5 * k * s * s
        if half_sin is None:
            half_sin, half_cos = self.half_angle(s)
        return (
            2.0 * half_sin * half_cos / k,
            2.0 * half_sin * half_sin / k,
        )  # (1 - cos ks)/k without cancellation

    def param_local(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """:meth:`param` from a point's ``t0`` and ``n0`` components ``a``, ``b`` (relative to
        ``q0``)."""
        if abs(self.k) < 1e-12:
            return a
        return np.arctan2(self.k * a, 1.0 - self.k * b) / self.k

    def tangent(self, s: float) -> np.ndarray:
        """Unit tangent at arc position ``s`` [m]."""
        ks = self.k * s
        return self.t0 * math.cos(ks) + self.n0 * math.sin(ks)

    def param(self, p: np.ndarray) -> np.ndarray:
        """Arc position of the closest arc point of each point (any distance from the arc)."""
        d = p - self.q0
        return self.param_local(d @ self.t0, d @ self.n0)

    @property
    def curvature_vector(self) -> np.ndarray:
        """``omega`` with ``t' = omega x t`` [1/m] (world frame)."""
        return self.k * cross(self.t0, self.n0)


def three_point_arc(p0: np.ndarray, pm: np.ndarray, p1: np.ndarray) -> Arc:
    """The arc through three points [m], at ``pm``, running from ``p0`` to ``p1``.

    The fit's building block: its first arc per section (through robust points at the bands and the
    middle), and the arc through the corrected curve after each Gauss-Newton step.

    Curvature ``2|a x b| / (|a||b||a - b|)`` (``a = p0 - pm``, ``b = p1 - pm``:
    0 when collinear, no division by it); normal towards the circumcentre
    ``((|a|^2 b - |b|^2 a) x (a x b)) / (2 |a x b|^2)``, tangent at ``pm`` normal to it.
    """
    a, b = p0 - pm, p1 - pm
    w = cross(a, b)
    sin_area = math.sqrt(float(w @ w))
    la, lb, lab = (
        math.sqrt(float(a @ a)),
        math.sqrt(float(b @ b)),
        math.sqrt(float((a - b) @ (a - b))),
    )
    k = 2 * sin_area / max(la * lb * lab, 1e-300)
    towards = cross(la * la * b - lb * lb * a, w)
    size = math.sqrt(float(towards @ towards))
    if k * max(la, lb) < 1e-12 or size == 0.0:  # collinear: a line along the chord
        t0 = unit(p1 - p0)
        n0 = (
            cross(t0, np.array([1.0, 0.0, 0.0]))
            if abs(t0[0]) < 0.9
            else cross(t0, np.array([0.0, 0.0, 1.0]))
        )
        return Arc(pm, t0, unit(n0), 0.0)
    n0 = towards / size
    t0 = unit(cross(n0, w))
    if t0 @ (p1 - p0) < 0:
        t0 = -t0
    return Arc(pm, t0, n0, k)
