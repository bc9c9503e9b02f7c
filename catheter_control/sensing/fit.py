"""Shape sensing: labelled point cloud -> backbone -> per-section arcs -> measured q (§IV-A,
§IV-B).

Camarillo et al. 2009 (§IV-A) fit the vision system's point cloud, register it
to the catheter frame at the proximal-most marker band, fit a circle per section
and take the arc length between the markers as the section's length.
:func:`fit_shape` does that for a cloud in ``catheter_base`` (docs/architecture.md
§2, §4), vectorised, without trusting the input order:

1. **Coarse order**: a polyline through the marker bands' robust centres
   (coordinate-wise median, then a trimmed mean) and, proximal of band 1, the
   shaft's visible end; every point gets the arc position of its closest point
   on the polyline. Points far from it are outliers.
2. **Sections**: the bands' distal edges along that order split the cloud; each
   band edge is ``q90 + (q90 - q10)/8`` of its points' positions (exact for a
   uniformly covered band, robust to stray labels and density gradients).
3. **Arcs**: per section, from a first arc through three robust points (the
   bands and the middle), a plane (principal axes) and Taubin's algebraic circle
   fit in it (``A |p|^2 + B.p + C = 0``, curvature ``2A / sqrt(|B|^2 - 4AC)``: it
   tends to 0 for a straight section without dividing by it) to the backbone
   points under the surface points (over-relaxed tube correction); then two
   Gauss-Newton steps of the geometric fit (distance to the tube, or to the
   backbone), linear in the six coefficients that span every small change of
   a circular arc, so that a near-straight section has no plane to pick from
   the noise. Each pass first drops points beyond ``4 MAD`` of the residual or
   outside the section's ends on the arc.
4. **Registration and frames**: the frame at band 1 is the ``catheter_base``
   frame turned by the minimal rotation onto the measured tangent there (what a
   torsion-free shaft does); each section's frame is its predecessor's turned by
   that section's fitted arc. A section's ``kappa_x``, ``kappa_z`` are its
   curvature vector in its own proximal frame, as in the model's ``backbone``.

The arc geometry is in :mod:`~catheter_control.sensing.arc`, the robust statistics in
:mod:`~catheter_control.sensing.robust` and step 3's fit of one arc in
:mod:`~catheter_control.sensing.arc_fit`.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.checks import numeric_array, positive_number
from ..model.beam import bend_plane_angles
from ..model.schema import ParameterSpec, Schema
from .arc import Arc, min_rotation, polyline_position, three_point_arc, turn, turns, unit
from .arc_fit import fit_arc
from .results import SectionArc, ShapeFit, ShapeFitError
from .robust import band_edge, quantiles, robust_centre

__all__ = [
    "ShapeFitError",
    "SectionArc",
    "ShapeFit",
    "fit_defaults",
    "fit_shape",
    "Arc",
    "three_point_arc",
]

_Y = np.array([0.0, 1.0, 0.0])
_MARGIN = 4e-3  # [m] of coarse order on either side of a section's band edges


#: The shape node's fit parameters (live): what :func:`fit_shape` takes besides the cloud and the
#: catheter. The bounds (``max_points``, ``max_extent``, ``max_curvature``, ``max_axial_strain``)
#: refuse clouds and fits implausible for the catheter before the work they would cost; their
#: defaults follow from the catheter (:func:`fit_defaults`).
FIT_SCHEMA: Schema = (
    ParameterSpec(
        "surface_points",
        "bool",
        "the cloud's points lie on the catheter surface (true) or on its " "backbone (false)",
        read_only=False,
    ),
    ParameterSpec(
        "spacing", "double", "spacing of the resampled backbone", "m", 1e-5, 0.05, read_only=False
    ),
    ParameterSpec(
        "min_points",
        "integer",
        "fewest points a cloud must have",
        "",
        6,
        1_000_000,
        read_only=False,
    ),
    ParameterSpec(
        "max_points",
        "integer",
        "most points a cloud may have (refused before it is read)",
        "",
        6,
        50_000_000,
        read_only=False,
    ),
    ParameterSpec(
        "max_extent",
        "double",
        "largest bounding-box diagonal of a cloud; default twice the catheter's " "length",
        "m",
        1e-3,
        1e3,
        read_only=False,
    ),
    ParameterSpec(
        "max_curvature",
        "double",
        "largest |kappa| of a fitted section; default 1/(2 outer radius)",
        "1/m",
        1e-3,
        1e6,
        read_only=False,
    ),
    ParameterSpec(
        "max_axial_strain",
        "double",
        "largest |axial strain| of a fitted section (its length " "between the bands vs l0)",
        "",
        1e-3,
        10.0,
        read_only=False,
    ),
)
#: Defaults of :data:`FIT_SCHEMA` that do not depend on the catheter (those of :func:`fit_shape`).
FIT_DEFAULTS = {
    "surface_points": True,
    "spacing": 1e-3,
    "min_points": 30,
    "max_points": 1_000_000,
    "max_axial_strain": 0.5,
}


def fit_defaults(section_lengths: object, outer_radius: float) -> dict:
    """Every default of :data:`FIT_SCHEMA` for a catheter of ``section_lengths`` [m] and
    ``outer_radius`` [m].

    ``max_extent`` is twice the catheter's length [m]: a backbone of length L has a bounding-box
    diagonal of at most L, and the margin leaves room for outliers around it; ``max_curvature`` is
    ``1 / (2 r)``
    [1/m]: a tube bent tighter than its own diameter is kinked, not a measurement.
    """
    length = float(np.sum(np.asarray(section_lengths, dtype=float)))
    return {**FIT_DEFAULTS, "max_extent": 2.0 * length, "max_curvature": 0.5 / float(outer_radius)}


# ------------------------------------------------------------------ input checks
def _check_cloud(
    points: object, markers: object, m: int, max_points: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    try:
        xyz = np.asarray(points)
    except (TypeError, ValueError) as exc:
        raise ShapeFitError(
            f"points: expected an N x 3 array of coordinates [m], got {type(points).__name__}"
        ) from exc
    if xyz.dtype.names is not None:
        names = xyz.dtype.names
        missing = [f for f in ("x", "y", "z") if f not in names]
        if missing:
            raise ShapeFitError(
                f"points: structured array lacks field(s) {missing} (has {list(names)})"
            )
        if markers is None and "marker" not in names:
            raise ShapeFitError(
                f"points: structured array lacks field 'marker' (has {list(names)})"
            )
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
    if max_points is not None and len(xyz) > max_points:  # before any copy of it
        raise ShapeFitError(
            f"points: {len(xyz)} points, expected at most {max_points} (max_points)"
        )
    lab = np.asarray(markers)
    if lab.dtype.kind not in "iuf":
        raise ShapeFitError(f"markers: expected numeric labels, got dtype {lab.dtype}")
    if lab.shape != (len(xyz),):
        raise ShapeFitError(
            f"markers: expected shape ({len(xyz)},) (one per point), got {lab.shape}"
        )
    xyz = xyz.astype(float)
    if not np.isfinite(
        xyz.reshape(-1)
    ).all():  # the flat check is cheap; the per-row one only to report
        bad = ~np.isfinite(xyz).all(axis=1)
        raise ShapeFitError(
            f"points: {int(bad.sum())} of {len(xyz)} points hold NaN or inf (first at row "
            f"{int(np.argmax(bad))})"
        )
    lab = lab.astype(float)
    if (
        not np.isfinite(lab).all()
        or (lab != np.round(lab)).any()
        or lab.min() < 0
        or lab.max() > m
    ):
        wrong = lab[~(np.isfinite(lab) & (lab == np.round(lab)) & (lab >= 0) & (lab <= m))]
        raise ShapeFitError(
            f"markers: expected integer labels 0..{m}, got e.g. {wrong[:3].tolist()}"
        )
    return xyz, lab.astype(np.int64)


def _check_plausible(
    index: int, k: float, length: float, l0: float, max_curvature: float, max_axial_strain: float
) -> None:
    """Refuse a section fit that is no shape of this catheter (before its backbone is resampled:
    bounds the work)."""
    if not (math.isfinite(k) and math.isfinite(length)) or length <= 0:
        raise ShapeFitError(
            f"section {index}: fit failed (curvature {k:.3g} 1/m, length {length:.3g} m)"
        )
    if abs(k) > max_curvature:
        raise ShapeFitError(
            f"section {index}: fitted curvature {abs(k):.4g} 1/m, expected at most "
            f"{max_curvature:.4g} "
            f"1/m (max_curvature): not a shape of this catheter"
        )
    # a section's fitted length is its strained l0; without its bands (section 0, a missing tip
    # band) at most that
    strain = 1.0 - length / l0
    if strain < -max_axial_strain:
        raise ShapeFitError(
            f"section {index}: fitted length {length:.4g} m for l0 {l0:.4g} m (axial strain "
            f"{strain:.3g}), expected |axial strain| <= {max_axial_strain:g} (max_axial_strain): "
            f"not a shape of this catheter"
        )


# ------------------------------------------------------------------ the fit
def fit_shape(
    points: object,
    markers: object,
    *,
    section_lengths: object,
    outer_radius: float,
    surface: bool = True,
    spacing: float = 1e-3,
    straight_angle: float = 1e-3,
    min_points: int = 30,
    min_band_points: int = 5,
    max_points: int | None = None,
    max_extent: float | None = None,
    max_curvature: float | None = None,
    max_axial_strain: float | None = None,
) -> ShapeFit:
    """Fit the backbone, the per-section arcs and the configuration to a labelled point cloud.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points in ``catheter_base`` [m], in any order (or a structured array with
        fields ``x, y, z`` and ``marker``, as read from ``vision/points``).
    markers : array_like, shape (N,)
        Label per point: 0 = body, ``i + 1`` = the band at the distal end of
        section ``i`` (docs/architecture.md §4). None with a structured ``points``.
    section_lengths : array_like, shape (m,)
        Undeformed section lengths ``l0`` [m] (for the axial strains).
    outer_radius : float
        Radius of the catheter's surface [m] (used with ``surface=True``).
    surface : bool
        Points lie on the surface tube (True) or on the backbone (False).
    spacing : float
        Arc-length spacing of the resampled backbone [m].
    straight_angle : float
        A section bending less than this in total [rad] is reported straight
        (``bend_plane`` NaN, ``radius`` inf, ``centre`` None); its curvatures stay as fitted.
    min_points, min_band_points : int
        Fewest points a cloud, and a band that counts as seen, must have.
    max_points : int, optional
        Most points a cloud may have (checked before the cloud is copied); default
        ``FIT_DEFAULTS["max_points"]``.
    max_extent : float, optional
        Largest bounding-box diagonal of the cloud [m]; default twice the catheter's
        length. Bounds the fit's work: every arc and the resampled backbone lie within it.
    max_curvature : float, optional
        Largest ``|kappa|`` of a fitted section [1/m]; default ``1 / (2 outer_radius)``.
    max_axial_strain : float, optional
        Largest ``|axial strain|`` of a fitted section, and of ``length / l0 - 1`` of a
        section whose strain is not observable; default 0.5.

    Raises
    ------
    ShapeFitError
        On an empty cloud, a wrong shape or dtype, NaN/inf coordinates, labels
        that are not integers 0..m, too few points, fewer than two bands seen,
        all points (nearly) coincident, or a section left with too few points;
        more than ``max_points`` points, an extent beyond ``max_extent`` (a cloud in
        mm, or far outliers), bands at one place, or a fit beyond ``max_curvature``
        or ``max_axial_strain`` (not a shape of this catheter).
        A missing band is not an error: the sections it bounds come out NaN
        (see ``ShapeFit.configuration``).
    """
    l0, radius, spacing, straight_angle, bounds = _checked_arguments(
        section_lengths,
        outer_radius,
        surface,
        spacing,
        straight_angle,
        max_points,
        max_extent,
        max_curvature,
        max_axial_strain,
    )
    return _fit_cloud(
        points, markers, l0, radius, spacing, straight_angle, min_points, min_band_points, bounds
    )


def _fit_cloud(
    points: object,
    markers: object,
    l0: np.ndarray,
    radius: float,
    spacing: float,
    straight_angle: float,
    min_points: int,
    min_band_points: int,
    bounds: dict,
) -> ShapeFit:
    """:func:`fit_shape` with its arguments checked: the cloud checked, then fitted (a numerical
    failure on a degenerate cloud is a refusal)."""
    m = len(l0)
    xyz, lab = _check_cloud(points, markers, m, bounds["max_points"])
    seen = _seen_bands(xyz, lab, m, radius, min_points, min_band_points, bounds["max_extent"])
    # the fit proper: a numerical failure (a division by zero, an overflow) on a degenerate cloud
    # is a refusal
    try:
        with np.errstate(divide="raise", over="raise", invalid="raise", under="ignore"):
            return _fit(
                xyz,
                lab,
                l0,
                m,
                seen,
                radius,
                spacing,
                straight_angle,
                min_points,
                min_band_points,
                bounds["max_curvature"],
                bounds["max_axial_strain"],
            )
    except (FloatingPointError, np.linalg.LinAlgError) as exc:
        # e.g. a cloud quantised to a grid coarser than the tube: points on the backbone itself,
        # 0/0 in the tube fit
        raise ShapeFitError(
            f"points: a degenerate cloud, not a sampled tube (quantised, scattered or coincident "
            f"points: the fit failed numerically: {exc})"
        ) from None


def _checked_arguments(
    section_lengths: object,
    outer_radius: float,
    surface: bool,
    spacing: float,
    straight_angle: float,
    max_points: int | None,
    max_extent: float | None,
    max_curvature: float | None,
    max_axial_strain: float | None,
) -> tuple[np.ndarray, float, float, float, dict]:
    """:func:`fit_shape`'s catheter and options checked: ``l0``, the tube radius (0: backbone
    points),
    ``spacing``, ``straight_angle`` and the bounds (``max_points`` ... ``max_axial_strain``,
    defaults filled)."""
    try:
        l0 = numeric_array("section_lengths", section_lengths, "section lengths [m]")
        radius = positive_number("outer_radius", outer_radius, "m") if surface else 0.0
        spacing = positive_number("spacing", spacing, "m")
        straight_angle = positive_number("straight_angle", straight_angle, "rad")
    except ValueError as exc:
        raise ShapeFitError(str(exc)) from None
    if l0.ndim != 1 or len(l0) < 1 or not (np.isfinite(l0).all() and (l0 > 0).all()):
        raise ShapeFitError(
            f"section_lengths: expected a vector of lengths > 0 [m], got {section_lengths!r}"
        )
    if not isinstance(surface, (bool, np.bool_)):
        raise ShapeFitError(f"surface: expected a bool, got {surface!r}")
    bounds_default = fit_defaults(
        l0, outer_radius if isinstance(outer_radius, (int, float)) and outer_radius > 0 else 1e-3
    )
    bounds = {
        "max_points": bounds_default["max_points"] if max_points is None else int(max_points),
        "max_extent": bounds_default["max_extent"] if max_extent is None else float(max_extent),
        "max_curvature": bounds_default["max_curvature"]
        if max_curvature is None
        else float(max_curvature),
        "max_axial_strain": (
            bounds_default["max_axial_strain"]
            if max_axial_strain is None
            else float(max_axial_strain)
        ),
    }
    return l0, radius, spacing, straight_angle, bounds


def _seen_bands(
    xyz: np.ndarray,
    lab: np.ndarray,
    m: int,
    radius: float,
    min_points: int,
    min_band_points: int,
    max_extent: float,
) -> list[int]:
    """The bands seen (at least ``min_band_points`` points each); refuses too few points or bands,
    a cloud
    too small to be a tube, or one larger than ``max_extent`` [m]."""
    if len(xyz) < min_points:
        raise ShapeFitError(f"points: too few points ({len(xyz)}; at least {min_points} needed)")
    columns = (
        xyz.T.copy()
    )  # reductions along contiguous rows: ~20x faster than axis=0 on an N x 3 array
    extent = float(np.linalg.norm(columns.max(axis=1) - columns.min(axis=1)))
    if extent < max(5 * radius, 5e-3):
        raise ShapeFitError(
            f"points: all points (nearly) coincident (cloud extent {extent * 1e3:.3g} mm)"
        )
    counts = np.bincount(lab, minlength=m + 1)
    seen = [b for b in range(1, m + 1) if counts[b] >= min_band_points]
    if len(seen) < 2:
        raise ShapeFitError(
            f"markers: fewer than two marker bands seen (bands with >= {min_band_points} points: "
            f"{seen or 'none'}; expected bands 1..{m})"
        )
    if (
        extent > max_extent
    ):  # a cloud in mm, stretched, or with far outliers: refused before the work it would cost
        raise ShapeFitError(
            f"points: cloud extent {extent:.4g} m, expected at most {max_extent:.4g} m "
            "(max_extent, "
            f"about the catheter's length; coordinates in metres?)"
        )
    return seen


# ---------------------------------------- tuning of the coarse order and the first arcs
#: [m] Least distance of consecutive band centres (or the radius, if larger): closer, there is
#: no direction between them.
MIN_BAND_GAP = 1e-4
#: The visible shaft: points behind band 1 within this many radii of the band axis
#: (plus SHAFT_MARGIN).
SHAFT_RADII = 4
#: [m] Slack of the shaft's tube beyond SHAFT_RADII radii: a backbone cloud (radius 0) still
#: finds its shaft.
SHAFT_MARGIN = 5e-3
#: How far the shaft reaches behind band 1: this quantile of its points' distances (a stray
#: point is no reach).
SHAFT_REACH_QUANTILE = 0.99
#: [m] Least length of the polyline's segment behind band 1 (the shaft out of view: still a
#: direction).
MIN_SHAFT_REACH = 1e-3
#: [m] The polyline runs this far past the last band: the tip's points beyond its band get an
#: order.
TIP_EXTENSION = 0.01
#: Points farther from the polyline than this fraction of its longest segment (plus the radius
#: and NEAR_MARGIN) are outliers: an arc stays within 0.35 of its chord up to a 140 degree bend
#: (sagitta / chord = tan(angle / 4) / 2).
NEAR_FRACTION = 0.35
#: [m] Slack of that distance for noise and the coarse polyline's error at a joint.
NEAR_MARGIN = 3e-3
#: A section needs at least ``min_points // SECTION_POINTS_DIVISOR`` points between its bands
#: (a share of what a whole cloud needs).
SECTION_POINTS_DIVISOR = 3
#: The first arc's robust points (ends, middle) are centres of 1/FIRST_ARC_SHARE of a section's
#: points each...
FIRST_ARC_SHARE = 10
#: ... and at least this many points each.
FIRST_ARC_MIN_POINTS = 3


def _coarse_order(
    xyz: np.ndarray, lab: np.ndarray, seen: list[int], radius: float, min_points: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step 1: the seen bands' robust centres, and the points near the polyline through them
    (extended over the
    visible shaft and past the tip) sorted by their position along it: centres, points, labels,
    positions [m]."""
    centres = np.array([robust_centre(xyz[lab == b]) for b in seen])
    gaps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    if gaps.min() < max(
        radius, MIN_BAND_GAP
    ):  # no direction between them: the coarse order would be undefined
        i = int(np.argmin(gaps))
        raise ShapeFitError(
            f"markers: bands {seen[i]} and {seen[i + 1]} lie at one place ({gaps[i] * 1e3:.3g} mm "
            f"apart); expected them a section's length apart"
        )
    back = unit(centres[0] - centres[1])
    ahead = unit(centres[-1] - centres[-2])
    rel = xyz - centres[0]
    along = rel @ back
    lateral2 = np.einsum("ij,ij->i", rel, rel) - along * along
    shaft = (along > 0) & (lateral2 < (SHAFT_RADII * radius + SHAFT_MARGIN) ** 2)
    reach = (
        quantiles(along[shaft], (SHAFT_REACH_QUANTILE,))[0] if shaft.sum() >= min_points else 0.0
    )
    vertices = np.vstack(
        [
            centres[0] + back * max(reach, MIN_SHAFT_REACH),
            centres,
            centres[-1] + ahead * TIP_EXTENSION,
        ]
    )
    order, distance = polyline_position(xyz, vertices)
    longest = np.linalg.norm(np.diff(vertices, axis=0), axis=1).max()
    near = distance <= NEAR_FRACTION * longest + radius + NEAR_MARGIN
    sort = np.argsort(order[near])
    xyz, lab, order = xyz[near][sort], lab[near][sort], order[near][sort]
    for b in seen:
        if (lab == b).sum() == 0:
            raise ShapeFitError(
                f"markers: band {b}'s points all lie far from the line through the bands "
                f"(a scattered cloud)"
            )
    return centres, xyz, lab, order


def _section_bounds(
    order: np.ndarray, lab: np.ndarray, seen: list[int], m: int
) -> list[tuple[float, float, int | None]]:
    """Step 2: each section's span ``(lo, hi, index)`` of the coarse order between the bands'
    distal edges
    (index None: two sections merged by a missing band)."""
    edge = {b: band_edge(order[lab == b]) for b in seen}
    bounds = [(-np.inf, edge[seen[0]], seen[0] - 1 if seen[0] == 1 else None)]
    for b0, b1 in zip(seen[:-1], seen[1:]):
        bounds.append((edge[b0], edge[b1], b1 - 1 if b1 == b0 + 1 else None))
    if seen[-1] == m - 1:  # tip band missing: the last section from the points past band m-1
        bounds.append((edge[seen[-1]], np.inf, m - 1))
    return bounds


def _first_arc(pts: np.ndarray, index: int, anchor: dict[int, np.ndarray]) -> Arc:
    """A robust first arc of section ``index`` through the proximal anchor, the middle and the
    distal anchor
    (a band's centre, or the robust centre of the section's first or last points)."""
    tenth = max(len(pts) // FIRST_ARC_SHARE, FIRST_ARC_MIN_POINTS)
    p0 = anchor[index] if index in anchor else robust_centre(pts[:tenth])
    p1 = anchor[index + 1] if index + 1 in anchor else robust_centre(pts[-tenth:])
    mid = len(pts) // 2
    pm = robust_centre(pts[max(mid - tenth // 2, 0) : mid + tenth // 2 + 1])
    return three_point_arc(p0, pm, p1)


def _section_frames(
    index: int, arc: Arc, s_start: float, s_end: float, frame: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Step 4: the section's frame at its proximal end, and the axes its curvature is expressed
    in."""
    if index == 0:
        # registration at band 1: the base frame turned onto the measured tangent there (the shaft
        # is a torsion-free arc from the base); its frames along the visible part are that one
        # turned back
        at_band = min_rotation(_Y, arc.tangent(s_end))
        frame = turn(arc.curvature_vector, s_start - s_end) @ at_band
        return frame, np.eye(3)  # section 0's proximal frame is catheter_base itself
    if (
        frame is None
    ):  # no fitted predecessor: register to the measured tangent at its proximal band
        frame = min_rotation(_Y, arc.tangent(s_start))
    return frame, frame


def _section_arc(
    index: int,
    arc: Arc,
    s_start: float,
    s_end: float,
    frame: np.ndarray,
    axes: np.ndarray,
    distal_seen: bool,
    rms: float,
    l0: float,
    straight_angle: float,
    max_axial_strain: float,
) -> SectionArc:
    """The section's curvatures in ``axes``, its strain (NaN unless both bands bound it), its
    arc."""
    length = s_end - s_start
    omega = arc.curvature_vector
    kappa_x, kappa_z = float(omega @ axes[:, 0]), float(omega @ axes[:, 2])
    strain = float("nan") if index == 0 or not distal_seen else 1.0 - length / l0
    if strain > max_axial_strain:  # compressed beyond the bound (stretched ones are refused above)
        raise ShapeFitError(
            f"section {index}: fitted axial strain {strain:.3g}, expected |axial strain| <= "
            f"{max_axial_strain:g} (max_axial_strain): not a shape of this catheter"
        )
    bend = abs(arc.k) * length
    straight = bend < straight_angle
    return SectionArc(
        index=index,
        kappa_x=kappa_x,
        kappa_z=kappa_z,
        axial_strain=strain,
        bend_plane=float("nan") if straight else float(bend_plane_angles(kappa_x, kappa_z)),
        residual=rms,
        arc_length=float(length),
        start=arc.at(s_start)[0],
        end=arc.at(s_end)[0],
        centre=None if straight else arc.q0 + arc.n0 / arc.k,
        normal=unit(omega) if not straight else np.cross(arc.tangent(s_start), frame[:, 0]),
        radius=math.inf if straight else 1.0 / abs(arc.k),
    )


def _fit_section_arc(
    index: int,
    lo: float,
    hi: float,
    ordered: tuple[np.ndarray, np.ndarray, np.ndarray],
    anchor: dict[int, np.ndarray],
    seen: list[int],
    radius: float,
    previous_end: np.ndarray | None,
    min_points: int,
    min_band_points: int,
) -> tuple[Arc, np.ndarray, float, float, float]:
    """Step 3 for section ``index``: its points between ``lo`` and ``hi`` of the coarse order
    (with a margin), and :func:`fit_arc` from its first arc.

    ``ordered`` is the cloud in coarse order: its points, labels and positions [m] along it.
    """
    xyz, lab, order = ordered
    # the coarse order is only good to a few mm at a joint: take a margin, trim by the fitted
    # arc below
    i0, i1 = np.searchsorted(order, [lo - _MARGIN, hi + _MARGIN], side="right")
    pts, labels = xyz[i0:i1], lab[i0:i1]
    if len(pts) < min_points // SECTION_POINTS_DIVISOR:
        raise ShapeFitError(
            f"section {index}: too few points ({len(pts)}) between its marker bands"
        )
    return fit_arc(
        pts,
        labels,
        _first_arc(pts, index, anchor),
        radius,
        previous_end,
        index + 1 if index + 1 in seen else None,
        min_band_points,
        section=index,
    )


def _shape_fit(
    sections: list[SectionArc],
    seen: list[int],
    samples: list[np.ndarray],
    arc_at: list[np.ndarray],
    tangents: list[np.ndarray],
    frames: list[np.ndarray],
    band_arc: np.ndarray,
    configuration: np.ndarray,
    residuals: list[float],
    n_inliers: int,
) -> ShapeFit:
    """The :class:`ShapeFit` of the fitted sections and their resampled backbone; refuses a cloud
    with no section bounded by two consecutive bands."""
    if not sections:
        raise ShapeFitError(
            f"markers: no section is bounded by two consecutive bands (bands seen: {seen})"
        )
    frames_all = np.concatenate(frames)
    return ShapeFit(
        points=np.vstack(samples),
        arc_length=np.concatenate(arc_at),
        tangents=np.vstack(tangents),
        frames=frames_all,
        band_arc_lengths=band_arc,
        sections=tuple(sections),
        configuration=configuration,
        tip_position=sections[-1].end,
        tip_direction=frames_all[-1][:, 1],
        registered=1 in seen,
        residual=float(math.sqrt(sum(residuals) / max(n_inliers, 1))),
        n_inliers=n_inliers,
    )


def _fit(
    xyz: np.ndarray,
    lab: np.ndarray,
    l0: np.ndarray,
    m: int,
    seen: list[int],
    radius: float,
    spacing: float,
    straight_angle: float,
    min_points: int,
    min_band_points: int,
    max_curvature: float,
    max_axial_strain: float,
) -> ShapeFit:
    """:func:`fit_shape` on a checked cloud (steps 1-4 of the module's docstring)."""
    centres, xyz, lab, order = _coarse_order(xyz, lab, seen, radius, min_points)
    bounds = _section_bounds(order, lab, seen, m)
    anchor = dict(zip(seen, centres))
    ordered = (xyz, lab, order)
    # 3. per-section arcs, proximal to distal, each registered to the previous section's end
    configuration = np.full(3 * m, np.nan)
    sections: list[SectionArc] = []
    samples, tangents, frames, arc_at = [], [], [], []
    band_arc = np.full(m, np.nan)
    frame = None
    previous_end: np.ndarray | None = None
    travelled = 0.0
    residuals, n_inliers = [], 0
    for lo, hi, index in bounds:
        if index is None:  # two sections merged by a missing band: not observable
            frame, previous_end = None, None
            continue
        arc, keep, rms, s_start, s_end = _fit_section_arc(
            index, lo, hi, ordered, anchor, seen, radius, previous_end, min_points, min_band_points
        )
        length = s_end - s_start
        _check_plausible(index, arc.k, length, l0[index], max_curvature, max_axial_strain)
        frame, axes = _section_frames(index, arc, s_start, s_end, frame)
        section = _section_arc(
            index,
            arc,
            s_start,
            s_end,
            frame,
            axes,
            index + 1 in seen,
            rms,
            l0[index],
            straight_angle,
            max_axial_strain,
        )
        sections.append(section)
        q = (section.kappa_x, section.kappa_z, section.axial_strain)
        configuration[3 * index : 3 * index + 3] = q
        # the resampled backbone of this section and its frames (turned by the arc)
        omega = arc.curvature_vector
        n = max(int(math.ceil(length / spacing)), 1)
        grid = np.linspace(s_start, s_end, n + 1)[(1 if samples else 0) :]
        samples.append(arc.at(grid))
        frames.append(turns(omega, grid - s_start) @ frame)
        tangents.append(frames[-1][:, :, 1])
        arc_at.append(travelled + grid - s_start)
        travelled += length
        band_arc[index] = travelled if index + 1 in seen else np.nan
        frame = turn(omega, length) @ frame
        previous_end = section.end
        residuals.append(rms**2 * keep.sum())
        n_inliers += int(keep.sum())
    return _shape_fit(
        sections,
        seen,
        samples,
        arc_at,
        tangents,
        frames,
        band_arc,
        configuration,
        residuals,
        n_inliers,
    )
