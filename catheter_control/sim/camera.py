"""The simulated vision system: a labelled point cloud of the catheter (Camarillo et al. 2009,
§IV-A).

The paper's vision system extracts a 3-D point cloud of the catheter and
distinguishes coloured marker bands at the section transitions. This one
samples the constant-curvature backbone of a configuration
(:func:`catheter_control.model.backbone`), puts the points on the catheter's
outer surface (or on the backbone), adds Gaussian noise and labels every
point as docs/architecture.md §4 specifies for ``vision/points``:

* ``marker = 0``: catheter body;
* ``marker = i + 1``: the band at the distal end of section ``i`` (band 1 the
  proximal-most, band ``m`` the tip). Band ``i + 1`` covers the last
  ``band_width`` of section ``i``'s arc, i.e. arc lengths
  ``[s_i - band_width, s_i]`` with ``s_i`` the (deformed) arc length at the end
  of section ``i``: its *distal edge* is the section transition.

Only the last ``proximal_margin`` of section 0 is in view (the 700 mm shaft is
not), so band 1 and everything distal to it are visible. Frame: ``catheter_base``.

By default the cloud is clean apart from the Gaussian noise and comes out
sorted proximal to distal. A real camera's clouds are not: the options
``shuffle``, ``outlier_fraction``, ``density_variation``, ``gaps`` and
``missing_bands`` make them realistic (unordered, with spurious points, unevenly
dense, partly occluded, a band not recognised) for testing the shape fit
(:mod:`catheter_control.sensing`).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from ..model import BeamConfigurationModel, backbone
from ..model.checks import instance, positive_integer, positive_number
from ..model.schema import ParameterSpec, Schema
from .catheter import BackboneCurve


def _non_negative(name: str, value: object) -> float:
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or value < 0
    ):
        raise ValueError(f"{name}: expected a finite value >= 0 [m], got {value!r}")
    return float(value)


def _fraction(name: str, value: object) -> float:
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
        or not 0 <= value < 1
    ):
        raise ValueError(f"{name}: expected a fraction in [0, 1), got {value!r}")
    return float(value)


class SimulatedCamera:
    """Labelled point clouds of a catheter configuration, as the vision system would see them.

    Points are evenly spaced in arc length along the visible backbone, at a
    random angle around the circumference (``surface=True``, at the outer
    radius in the plane normal to the backbone tangent) or on the backbone
    (``surface=False``), then displaced by isotropic Gaussian noise.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (section lengths, outer radius).
    outer_radius : float, optional
        Radius of the surface tube [m]; default ``model.parameters.outer_radius``.
    points_per_metre : float
        Points per metre of visible (deformed) backbone arc length [1/m].
    noise_std : float
        Standard deviation of the noise on each coordinate [m] (>= 0).
    band_width : float
        Width of each marker band along the backbone [m] (> 0).
    proximal_margin : float
        Visible length of section 0 proximal to its distal end (band 1) [m] (>= 0).
    surface : bool
        Surface points (True) or backbone points (False).
    seed : int or None
        Seed of the noise and circumferential-angle generator.
    outlier_fraction : float
        Fraction of the points (in ``[0, 1)``) replaced by outliers, uniform in
        the cloud's bounding box grown by ``outlier_margin`` on every side; each
        outlier takes the label of a random cloud point (so some carry band labels).
    outlier_margin : float
        Growth of the bounding box the outliers are drawn from [m] (>= 0).
    density_variation : float
        Relative variation of the point density along the backbone, in ``[0, 1)``:
        density ``∝ 1 + a sin(2 pi s / density_wavelength + phase)`` (random phase).
        The number of points does not change.
    density_wavelength : float
        Wavelength of that variation along the backbone [m] (> 0).
    gaps : sequence of (float, float)
        Arc-length intervals ``(start, end)`` [m from the base] with no points (occlusions).
    missing_bands : sequence of int
        Bands (1..m) the camera does not recognise: their points are labelled 0 (body).
    shuffle : bool
        Return the points in random order (as a real camera does) instead of proximal to distal.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        outer_radius: float | None = None,
        points_per_metre: float = 10_000.0,
        noise_std: float = 0.2e-3,
        band_width: float = 3e-3,
        proximal_margin: float = 0.03,
        surface: bool = True,
        seed: int | None = 0,
        *,
        outlier_fraction: float = 0.0,
        outlier_margin: float = 0.01,
        density_variation: float = 0.0,
        density_wavelength: float = 0.02,
        gaps: tuple[tuple[float, float], ...] = (),
        missing_bands: tuple[int, ...] = (),
        shuffle: bool = False,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        radius = model.parameters.outer_radius if outer_radius is None else outer_radius
        self.outer_radius = positive_number("outer_radius", radius, "m")
        self.points_per_metre = positive_number("points_per_metre", points_per_metre, "1/m")
        self.noise_std = _non_negative("noise_std", noise_std)
        self.band_width = positive_number("band_width", band_width, "m")
        shortest = min(s.length for s in model.parameters.sections)
        if self.band_width > shortest:
            raise ValueError(
                f"band_width: expected at most the shortest section length {shortest} m, got "
                f"{band_width}"
            )
        self.proximal_margin = _non_negative("proximal_margin", proximal_margin)
        if not isinstance(surface, (bool, np.bool_)):
            raise ValueError(f"surface: expected a bool, got {surface!r}")
        self.surface = bool(surface)
        self._rng = np.random.default_rng(seed)
        self._lengths = np.array([s.length for s in model.parameters.sections])
        self.outlier_fraction = _fraction("outlier_fraction", outlier_fraction)
        self.outlier_margin = _non_negative("outlier_margin", outlier_margin)
        self.density_variation = _fraction("density_variation", density_variation)
        self.density_wavelength = positive_number("density_wavelength", density_wavelength, "m")
        try:
            self.gaps = tuple((float(a), float(b)) for a, b in gaps)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"gaps: expected (start, end) arc-length pairs [m], got {gaps!r}"
            ) from exc
        if any(not (math.isfinite(a) and math.isfinite(b) and a < b) for a, b in self.gaps):
            raise ValueError(
                f"gaps: expected finite (start, end) pairs with start < end [m], got {gaps!r}"
            )
        m = model.n_sections
        if any(
            isinstance(b, (bool, np.bool_))
            or not isinstance(b, (int, np.integer))
            or not 1 <= b <= m
            for b in missing_bands
        ):
            raise ValueError(f"missing_bands: expected band numbers 1..{m}, got {missing_bands!r}")
        self.missing_bands = tuple(int(b) for b in missing_bands)
        if not isinstance(shuffle, (bool, np.bool_)):
            raise ValueError(f"shuffle: expected a bool, got {shuffle!r}")
        self.shuffle = bool(shuffle)

    def visible_arc(self, configuration: object) -> tuple[float, float]:
        """Arc-length interval ``(start, end)`` [m] of the backbone in view for
        ``configuration``."""
        q = self.model.check_configuration(configuration).reshape(-1, 3)
        ends = np.cumsum(self._lengths * (1.0 - q[:, 2]))
        return max(0.0, float(ends[0]) - self.proximal_margin), float(ends[-1])

    def n_points(self, configuration: object) -> int:
        """Number of points a cloud of ``configuration`` has: ``round(points_per_metre * visible
        length)``, >= 1."""
        start, end = self.visible_arc(configuration)
        return max(1, int(round(self.points_per_metre * (end - start))))

    def points(
        self, configuration: object, curve: BackboneCurve | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A labelled point cloud of ``configuration``.

        Parameters
        ----------
        configuration : array_like, shape (3m,)
            ``[kappa_x, kappa_z, axial_strain]`` per section (e.g. the simulated
            drive's true ``catheter_state().configuration``).
        curve : BackboneCurve, optional
            The true backbone when it is not constant curvature per section (the
            Cosserat plant's ``catheter_state().curve``): the points are then taken
            on it (a cubic Hermite spline through its nodes and tangents) and
            ``configuration`` is only checked.

        Returns
        -------
        xyz : ndarray of float32, shape (N, 3)
            Points in ``catheter_base`` [m], proximal to distal along the backbone
            (unless ``shuffle``; fewer than :meth:`n_points` with ``gaps``).
        marker : ndarray of float32, shape (N,)
            0 = body, ``i + 1`` = the band at the distal end of section ``i``.

        Raises
        ------
        ValueError
            On a configuration of the wrong size, NaN/inf or an axial strain >= 1.
        """
        q = self.model.check_configuration(configuration).reshape(-1, 3)
        if curve is not None:
            ends = np.asarray(curve.section_ends, dtype=float)
            lengths = np.diff(np.concatenate([[0.0], ends]))
        else:
            lengths = self._lengths * (1.0 - q[:, 2])
            ends = np.cumsum(lengths)
        starts = ends - lengths
        start = max(0.0, float(ends[0]) - self.proximal_margin)
        n = max(1, int(round(self.points_per_metre * (ends[-1] - start))))
        # Cell-centred samples: evenly spaced, never exactly on a transition.
        s = start + (np.arange(n) + 0.5) * ((ends[-1] - start) / n)
        if self.density_variation > 0:
            s = self._density_warped(s, start, ends[-1])
        section = np.minimum(np.searchsorted(ends, s, side="left"), len(lengths) - 1)
        if curve is not None:
            xyz, normals = curve_points(curve, s)
        else:
            xyz, normals = arc_points_and_normals(self.model, q, s, section, starts)
        if self.surface:
            angle = self._rng.uniform(0.0, 2 * np.pi, n)
            xyz += self.outer_radius * (
                np.cos(angle)[:, None] * normals[0] + np.sin(angle)[:, None] * normals[1]
            )
        if self.noise_std > 0:
            xyz += self._rng.normal(0.0, self.noise_std, xyz.shape)

        marker = np.zeros(n, dtype=np.float32)
        in_band = s >= ends[section] - self.band_width
        marker[in_band] = section[in_band] + 1
        if self.missing_bands:
            marker[np.isin(marker, self.missing_bands)] = 0.0
        if self.gaps:
            keep = np.ones(n, dtype=bool)
            for a, b in self.gaps:
                keep &= ~((s >= a) & (s < b))
            xyz, marker = xyz[keep], marker[keep]
        if self.outlier_fraction > 0 and len(xyz):
            self._add_outliers(xyz, marker)
        if self.shuffle:
            order = self._rng.permutation(len(xyz))
            xyz, marker = xyz[order], marker[order]
        return xyz.astype(np.float32), marker

    def _density_warped(self, s: np.ndarray, start: float, end: float) -> np.ndarray:
        """Arc lengths ``s`` on ``[start, end]`` warped so their density varies along the
        backbone."""
        # Inverse-CDF warp of the even samples: density 1 + a sin(2 pi s / wavelength + phase).
        phase = self._rng.uniform(0.0, 2 * np.pi)
        grid = np.linspace(start, end, 4097)
        density = 1.0 + self.density_variation * np.sin(
            2 * np.pi * grid / self.density_wavelength + phase
        )
        cdf = np.concatenate(
            [[0.0], np.cumsum(0.5 * (density[1:] + density[:-1]) * np.diff(grid))]
        )
        return np.interp((s - start) / (end - start) * cdf[-1], cdf, grid)

    def _add_outliers(self, xyz: np.ndarray, marker: np.ndarray) -> None:
        """Replace ``outlier_fraction`` of the points, in place, by uniform points in the cloud's
        box widened by ``outlier_margin``, each with the marker of a random point."""
        k = int(round(self.outlier_fraction * len(xyz)))
        which = self._rng.choice(len(xyz), size=k, replace=False)
        lo = xyz.min(axis=0) - self.outlier_margin
        hi = xyz.max(axis=0) + self.outlier_margin
        xyz[which] = self._rng.uniform(lo, hi, (k, 3))
        marker[which] = marker[self._rng.integers(0, len(xyz), k)]


def curve_points(
    curve: BackboneCurve, s: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Points at arc lengths ``s`` [m] on a sampled backbone (cubic Hermite spline), and its
    frame's x and z axes there."""
    frames = np.asarray(curve.rotations, dtype=float)
    spline = CubicHermiteSpline(curve.arc_length, curve.positions, frames[:, :, 1])
    xyz = spline(s)
    tangent = spline.derivative()(s)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    x = np.column_stack([np.interp(s, curve.arc_length, frames[:, k, 0]) for k in range(3)])
    x -= np.sum(x * tangent, axis=1, keepdims=True) * tangent  # normal to the tangent again
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return xyz, (x, np.cross(x, tangent))


def arc_points_and_normals(
    model: BeamConfigurationModel,
    q: np.ndarray,
    s: np.ndarray,
    section: np.ndarray,
    starts: np.ndarray,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Points at arc lengths ``s`` [m] on the constant-curvature arcs of ``q`` (shape (m, 3)), and
    the frame's x and z axes there.

    ``section`` is the section of each ``s``, ``starts`` the arc length where each section begins
    [m].
    """
    shape = backbone(model, q.ravel(), points_per_section=1)
    local = s - starts[section]
    # Constant-curvature arc in each section's base frame: rotation about
    # a = (kappa_x, 0, kappa_z)/k by k*local (torsion-free, shape.py).
    kx = q[section, 0]
    kz = q[section, 1]
    k = np.hypot(kx, kz)
    phi = k * local
    along = local * np.sinc(phi / np.pi)  # sin(k s)/k
    half = np.sinc(phi / (2 * np.pi))
    across = 0.5 * local * local * half * half  # (1 - cos(k s))/k^2
    p_local = np.column_stack([-kz * across, along, kx * across])
    R = shape.transition_rotations[section]  # frame at each point's section base, (N, 3, 3)
    P = shape.transition_points[section]
    xyz = P + np.einsum("nij,nj->ni", R, p_local)
    n = len(s)
    safe = np.where(k > 0, k, 1.0)
    a = np.column_stack(
        [kx / safe, np.zeros(n), kz / safe]
    )  # unit axis (any where straight: phi=0)
    cos, sin = np.cos(phi)[:, None], np.sin(phi)[:, None]
    normals = []
    for v in (np.tile([1.0, 0.0, 0.0], (n, 1)), np.tile([0.0, 0.0, 1.0], (n, 1))):
        # Rodrigues: rotate v about a by phi -> normal to the tangent at s, in the section's base
        # frame.
        v_rot = (
            v * cos + np.cross(a, v) * sin + a * np.sum(a * v, axis=1, keepdims=True) * (1.0 - cos)
        )
        normals.append(np.einsum("nij,nj->ni", R, v_rot))
    return xyz, (normals[0], normals[1])


#: The camera's parameters (``sim_camera``'s), named as :class:`SimulatedCamera` takes them;
#: ``gaps`` is flattened to ``[start_0, end_0, start_1, end_1, ...]`` [m].
CAMERA_SCHEMA: Schema = (
    ParameterSpec(
        "points_per_metre", "double", "points per metre of visible backbone", "1/m", 1.0, 1e7
    ),
    ParameterSpec("noise_std", "double", "point noise, std per coordinate", "m", 0.0, 1.0),
    ParameterSpec(
        "band_width", "double", "width of each marker band along the backbone", "m", 1e-6, 1.0
    ),
    ParameterSpec(
        "proximal_margin",
        "double",
        "visible length of section 0 proximal to band 1",
        "m",
        0.0,
        100.0,
    ),
    ParameterSpec(
        "surface", "bool", "points on the catheter surface (true) or on its backbone (false)"
    ),
    ParameterSpec("seed", "integer", "seed of the noise", "", 0, (1 << 63) - 1),
    ParameterSpec(
        "outlier_fraction", "double", "fraction of the points replaced by outliers", "", 0.0, 0.99
    ),
    ParameterSpec(
        "outlier_margin",
        "double",
        "growth of the box the outliers are drawn from",
        "m",
        0.0,
        100.0,
    ),
    ParameterSpec(
        "density_variation",
        "double",
        "relative variation of the point density along the backbone",
        "",
        0.0,
        0.99,
    ),
    ParameterSpec(
        "density_wavelength", "double", "wavelength of that variation", "m", 1e-6, 100.0
    ),
    ParameterSpec(
        "gaps",
        "double_array",
        "occluded arc-length intervals, flattened start/end pairs from the base",
        "m",
    ),
    ParameterSpec("missing_bands", "integer_array", "bands (1..m) the camera does not recognise"),
    ParameterSpec(
        "shuffle",
        "bool",
        "points in random order (as a real camera) instead of proximal to distal",
    ),
)


class DelayLine:
    """Frames in flight between a camera's capture and their delivery, ``latency`` [s] later, in
    capture order.

    A real vision pipeline delivers each frame a processing latency after its
    exposure and stamps it with the exposure time; ``sim_camera`` holds its
    clouds here. Times are one clock's [s] (the node's). A frame is due at
    ``capture + latency``, but never before a frame captured earlier (a
    latency lowered while frames are in flight does not reorder them).
    """

    def __init__(self) -> None:
        self._frames: list[
            tuple[float, float, object]
        ] = []  # (release, capture, frame), release non-decreasing

    def push(self, capture: float, frame: object, latency: float) -> float:
        """Queue ``frame`` captured at ``capture`` [s] for ``latency`` [s] (>= 0); its release time
        [s]."""
        if (
            isinstance(latency, (bool, np.bool_))
            or not isinstance(latency, (int, float, np.integer, np.floating))
            or not math.isfinite(latency)
            or latency < 0
        ):
            raise ValueError(f"latency: expected a finite duration >= 0 [s], got {latency!r}")
        release = capture + latency
        if self._frames:
            release = max(release, self._frames[-1][0])
        self._frames.append((release, float(capture), frame))
        return release

    def pop_due(self, now: float) -> list[tuple[float, object]]:
        """``(capture, frame)`` of every frame due at ``now`` [s], oldest first, removed from the
        line."""
        k = 0
        while k < len(self._frames) and self._frames[k][0] <= now:
            k += 1
        due, self._frames = self._frames[:k], self._frames[k:]
        return [(capture, frame) for _, capture, frame in due]

    @property
    def next_release(self) -> float | None:
        """Release time [s] of the oldest frame in flight (None: none)."""
        return self._frames[0][0] if self._frames else None

    def clear(self) -> int:
        """Drop every frame in flight (a camera that stopped); how many were dropped."""
        dropped, self._frames = len(self._frames), []
        return dropped

    def __len__(self) -> int:
        return len(self._frames)


def camera_defaults() -> dict[str, object]:
    """Defaults of :data:`CAMERA_SCHEMA`: :class:`SimulatedCamera`'s own, with ``gaps``
    flattened."""
    signature = inspect.signature(SimulatedCamera.__init__).parameters
    out = {spec.name: signature[spec.name].default for spec in CAMERA_SCHEMA}
    out["gaps"] = [float(x) for pair in out["gaps"] for x in pair]
    out["missing_bands"] = list(out["missing_bands"])
    return out


def camera_from_parameters(
    model: BeamConfigurationModel, values: dict[str, object]
) -> "SimulatedCamera":
    """A :class:`SimulatedCamera` from the values of :data:`CAMERA_SCHEMA` (ValueError naming a bad
    one)."""
    kwargs = dict(values)
    gaps = list(kwargs.pop("gaps"))
    if len(gaps) % 2:
        raise ValueError(
            f"gaps: expected start/end pairs (an even number of values) [m], got {gaps}"
        )
    kwargs["gaps"] = tuple(zip(gaps[0::2], gaps[1::2]))
    kwargs["missing_bands"] = tuple(kwargs["missing_bands"])
    return SimulatedCamera(model, **kwargs)


def sampled_backbone(
    model: BeamConfigurationModel,
    configuration: object,
    curve: BackboneCurve | None = None,
    per_section: int = 40,
) -> BackboneCurve:
    """The true backbone at ``per_section`` even arc-length steps per section: ``m * per_section +
    1`` nodes.

    Node ``i * per_section`` is the distal end of section ``i - 1`` (node 0 the
    base), so a receiver that knows ``m`` finds the section ends without
    labels: the layout of ``sim/true_shape`` (see :func:`curve_from_samples`).

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    configuration : array_like, shape (3m,)
        The true configuration (constant curvature per section), used when ``curve`` is None.
    curve : BackboneCurve, optional
        The true backbone of a plant that is not constant curvature (the Cosserat rod's).
    per_section : int
        Nodes per section (>= 1).
    """
    per_section = positive_integer("per_section", per_section)
    q = model.check_configuration(configuration).reshape(-1, 3)
    m = model.n_sections
    if curve is not None:
        ends = np.asarray(curve.section_ends, dtype=float)
    else:
        ends = np.cumsum(
            np.array([sec.length for sec in model.parameters.sections]) * (1.0 - q[:, 2])
        )
    starts = np.concatenate([[0.0], ends[:-1]])
    steps = np.arange(per_section) / per_section
    s = np.concatenate([starts[i] + (ends[i] - starts[i]) * steps for i in range(m)] + [ends[-1:]])
    section = np.minimum(np.searchsorted(ends, s, side="left"), m - 1)
    if curve is not None:
        xyz, (x, z) = curve_points(curve, s)
    else:
        xyz, (x, z) = arc_points_and_normals(model, q, s, section, starts)
    rotations = np.stack([x, np.cross(z, x), z], axis=2)  # columns x, y = tangent = z cross x, z
    return BackboneCurve(s, xyz, rotations, ends)


def curve_from_samples(
    positions: np.ndarray, rotations: np.ndarray, n_sections: int
) -> BackboneCurve:
    """A :class:`BackboneCurve` from the nodes of :func:`sampled_backbone` (e.g. received on
    ``sim/true_shape``).

    Arc length is the cumulative chord length (the nodes are dense: for a
    section of curvature ``k`` sampled at ``h`` the chord is short of the arc
    by ``(k h)^2 / 24`` relative).

    Raises
    ------
    ValueError
        If the number of nodes is not ``n_sections * K + 1``.
    """
    positions = np.asarray(positions, dtype=float)
    count = len(positions) - 1
    if count < n_sections or count % n_sections:
        raise ValueError(
            f"true backbone: expected {n_sections} * K + 1 nodes (K per section), got "
            f"{len(positions)}"
        )
    per_section = count // n_sections
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    if (np.diff(arc) <= 0).any():
        raise ValueError("true backbone: expected distinct consecutive nodes")
    return BackboneCurve(
        arc, positions, np.asarray(rotations, dtype=float), arc[per_section::per_section].copy()
    )
