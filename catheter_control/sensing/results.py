"""What :func:`~catheter_control.sensing.fit.fit_shape` returns: the measured shape and its arcs,
or its refusal."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
        Curvature vector in the section's proximal frame [1/m] (docs/architecture.md §2).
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
        RMS distance of all inliers from the fitted centreline (minus the radius for surface
        points) [m].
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
