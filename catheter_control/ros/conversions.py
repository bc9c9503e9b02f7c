"""Message conversions: the interface's messages to and from numpy arrays in SI units
(docs/architecture.md §2, §4).

Every ``*_from_message`` raises ValueError naming the topic, what was wrong
and what was expected; nodes log it and keep their last good state.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from catheter_control.ros.interface import SIM_TRUE_SHAPE, VISION_POINTS
from catheter_control.sensing import ShapeFit

CONFIGURATION_LABELS = ("section", "kappa_x,kappa_z,axial_strain")
#: Line-strip colours of the fitted sections, proximal to distal (RGB).
SECTION_COLOURS = (
    (0.6, 0.6, 0.6),
    (0.1, 0.5, 1.0),
    (1.0, 0.4, 0.1),
    (0.2, 0.8, 0.3),
    (0.8, 0.2, 0.8),
)


def configuration_message(configuration: np.ndarray) -> Float64MultiArray:
    """``q`` as the Float64MultiArray of docs/architecture.md §4 (dim[0] section, dim[1] the
    triple)."""
    m = len(configuration) // 3
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=CONFIGURATION_LABELS[0], size=m, stride=3 * m),
        MultiArrayDimension(label=CONFIGURATION_LABELS[1], size=3, stride=3),
    ]
    msg.data = np.asarray(configuration, dtype=float).tolist()
    return msg


#: Names of the three values of a section, in order (the message's dim[1] label spells them).
CONFIGURATION_FIELDS = ("kappa_x", "kappa_z", "axial_strain")


def configuration_from_message(
    msg: Float64MultiArray, n_sections: int, topic: str = "configuration", allow_nan: bool = False
) -> np.ndarray:
    """The configuration in ``msg``; ValueError naming ``topic``, the field, what was wrong and
    what was expected.

    Accepts the layout of docs/architecture.md §4 (labels may be left empty, a
    stride 0 is taken as unset) or a bare data array of length 3m. With
    ``allow_nan`` (a measured configuration: NaN = not observable) NaN
    passes; inf never does.
    """
    expected = 3 * n_sections
    dims = list(msg.layout.dim)
    if dims:
        sizes = [d.size for d in dims]
        labels = [d.label for d in dims]
        if len(dims) != 2 or sizes != [n_sections, 3]:
            raise ValueError(
                f"{topic}: layout.dim: expected dims {list(CONFIGURATION_LABELS)} of sizes "
                f"[{n_sections}, 3], "
                f"got labels {labels} sizes {sizes}"
            )
        wrong = [
            i
            for i, (got, want) in enumerate(zip(labels, CONFIGURATION_LABELS))
            if got and got != want
        ]
        if wrong:
            raise ValueError(
                f"{topic}: layout.dim[{wrong[0]}].label: expected "
                f"{CONFIGURATION_LABELS[wrong[0]]!r} "
                f"(or empty), got {labels[wrong[0]]!r}"
            )
        strides = [d.stride for d in dims]
        for i, (got, want) in enumerate(zip(strides, (expected, 3))):
            if got and got != want:
                raise ValueError(
                    f"{topic}: layout.dim[{i}].stride: expected {want} (or 0, unset), got {got}"
                )
        if msg.layout.data_offset:
            raise ValueError(
                f"{topic}: layout.data_offset: expected 0, got {msg.layout.data_offset}"
            )
    if len(msg.data) != expected:
        raise ValueError(
            f"{topic}: data: expected {expected} values (3 per section: kappa_x, kappa_z, "
            "axial_strain), "
            f"got {len(msg.data)}"
        )
    data = np.asarray(msg.data, dtype=float)
    bad = np.isinf(data) if allow_nan else ~np.isfinite(data)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{topic}: data[{i}] (section {i // 3} {CONFIGURATION_FIELDS[i % 3]}) = "
            f"{data[i]}: expected "
            f"finite values{' or NaN' if allow_nan else ''} (at indices "
            f"{np.flatnonzero(bad).tolist()})"
        )
    return data


def displacements_from_joint_state(
    msg: JointState, names: Sequence[str], topic: str
) -> np.ndarray:
    """Positions [m] of ``names`` from ``msg`` in model order; ValueError naming ``topic`` on
    missing names, sizes or NaN."""
    if len(msg.position) != len(msg.name):
        raise ValueError(
            f"{topic}: position: {len(msg.name)} names but {len(msg.position)} positions; "
            "expected one "
            f"position per name"
        )
    index = {n: i for i, n in enumerate(msg.name)}
    if len(index) != len(msg.name):
        duplicated = sorted({n for n in msg.name if list(msg.name).count(n) > 1})
        raise ValueError(
            f"{topic}: name: duplicated {', '.join(duplicated)}; expected each tendon once"
        )
    missing = [n for n in names if n not in index]
    if missing:
        raise ValueError(
            f"{topic}: missing tendons {', '.join(missing)}; expected {', '.join(names)}"
        )
    y = np.array([msg.position[index[n]] for n in names], dtype=float)
    if not np.isfinite(y).all():
        bad = [n for n, v in zip(names, y) if not np.isfinite(v)]
        raise ValueError(
            f"{topic}: position of {', '.join(bad)} non-finite: expected finite values [m], got "
            f"{y.tolist()}"
        )
    return y


def joint_state_message(
    names: Sequence[str],
    stamp,
    position: np.ndarray,
    velocity: np.ndarray | None = None,
    effort: np.ndarray | None = None,
) -> JointState:
    """A JointState of the tendons ``names``: position [m], velocity [m/s], effort = tension [N]
    (empty when None)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = np.asarray(position, dtype=float).tolist()
    if velocity is not None:
        msg.velocity = np.asarray(velocity, dtype=float).tolist()
    if effort is not None:
        msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


#: PointCloud2 layout of vision/points (docs/architecture.md §4): x, y, z, marker, all float32.
POINT_FIELDS = ("x", "y", "z", "marker")
_POINT_DTYPE = np.dtype([(name, "<f4") for name in POINT_FIELDS])


def point_cloud_message(xyz: np.ndarray, marker: np.ndarray, frame_id: str, stamp) -> PointCloud2:
    """An unordered PointCloud2 with fields ``x, y, z, marker`` (float32) in ``frame_id``."""
    n = len(xyz)
    cloud = np.empty(n, dtype=_POINT_DTYPE)
    cloud["x"], cloud["y"], cloud["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    cloud["marker"] = marker
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.height, msg.width = 1, n
    msg.fields = [
        PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, name in enumerate(POINT_FIELDS)
    ]
    msg.is_bigendian = False
    msg.point_step = _POINT_DTYPE.itemsize
    msg.row_step = msg.point_step * n
    msg.is_dense = True
    msg.data = cloud.tobytes()
    return msg


_POINTFIELD_TYPES = {
    PointField.INT8: "i1",
    PointField.UINT8: "u1",
    PointField.INT16: "i2",
    PointField.UINT16: "u2",
    PointField.INT32: "i4",
    PointField.UINT32: "u4",
    PointField.FLOAT32: "f4",
    PointField.FLOAT64: "f8",
}
_POINTFIELD_NAMES = {
    PointField.INT8: "INT8",
    PointField.UINT8: "UINT8",
    PointField.INT16: "INT16",
    PointField.UINT16: "UINT16",
    PointField.INT32: "INT32",
    PointField.UINT32: "UINT32",
    PointField.FLOAT32: "FLOAT32",
    PointField.FLOAT64: "FLOAT64",
}
#: Datatypes a coordinate may have: integers would be a quantised, unit-less coordinate (an INT32
#: ``y`` once read as metres reached 18 GB of backbone). A marker label may also be an integer
#: type.
COORDINATE_DATATYPES = (PointField.FLOAT32, PointField.FLOAT64)


def _named_point_fields(msg: PointCloud2, topic: str) -> dict:
    """The cloud's fields by name, each of :data:`POINT_FIELDS` present once (else ValueError)."""
    names = [f.name for f in msg.fields]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise ValueError(
            f"{topic}: fields: duplicated field name(s) {duplicated}; expected each of "
            f"{list(POINT_FIELDS)} once"
        )
    fields = {f.name: f for f in msg.fields}
    missing = [name for name in POINT_FIELDS if name not in fields]
    if missing:
        raise ValueError(
            f"{topic}: missing field(s) {missing}; expected {list(POINT_FIELDS)} "
            f"(got {list(fields)})"
        )
    return fields


def _point_field_layout(
    fields: dict, order: str, point_step: int, topic: str
) -> tuple[list[str], list[int]]:
    """``(formats, offsets)`` of :data:`POINT_FIELDS` in a point, each field's datatype, count
    and byte range checked (within ``point_step``, disjoint from the others; else ValueError)."""
    formats, offsets, spans = [], [], []
    for name in POINT_FIELDS:
        f = fields[name]
        allowed = COORDINATE_DATATYPES if name != "marker" else tuple(_POINTFIELD_TYPES)
        if f.datatype not in allowed:
            kind = _POINTFIELD_NAMES.get(f.datatype, f"unknown datatype {f.datatype}")
            raise ValueError(
                f"{topic}: field {name!r} has datatype {kind}; expected "
                f"{' or '.join(_POINTFIELD_NAMES[d] for d in allowed)}"
            )
        if f.count != 1:
            raise ValueError(
                f"{topic}: field {name!r} has count {f.count}; expected one number (count 1)"
            )
        size = np.dtype(_POINTFIELD_TYPES[f.datatype]).itemsize
        if point_step <= 0 or f.offset + size > point_step:
            raise ValueError(
                f"{topic}: field {name!r} at offset {f.offset} ({size} bytes) lies "
                "beyond point_step "
                f"{point_step}; expected offset + size <= point_step"
            )
        formats.append(order + _POINTFIELD_TYPES[f.datatype])
        offsets.append(f.offset)
        spans.append((f.offset, f.offset + size, name))
    spans.sort()
    for (_, end, a), (begin, _, b) in zip(spans[:-1], spans[1:]):
        if begin < end:
            raise ValueError(
                f"{topic}: fields {a!r} and {b!r} overlap; expected disjoint byte "
                "ranges in a point"
            )
    return formats, offsets


def points_from_message(
    msg: PointCloud2, max_points: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(xyz (N, 3) float64 [m], marker (N,))`` from a PointCloud2 with fields x, y, z, marker
    (numpy only).

    Every size is checked before anything is allocated: ``width x height``
    against ``max_points``, ``row_step`` against ``width x point_step``, the
    data's length against ``row_step x height``, each field within
    ``point_step`` and not overlapping another. The points are then read in
    place (a strided view of the message's buffer), so only the N x 3 result is
    allocated. Big-endian clouds are read as such.

    Parameters
    ----------
    msg : PointCloud2
        The cloud.
    max_points : int, optional
        Most points accepted (None: no bound).

    Raises
    ------
    ValueError
        Naming the field and what was expected: a missing or duplicated field, a
        coordinate that is not FLOAT32/FLOAT64, a count other than 1, a field beyond
        ``point_step``, sizes that do not add up, too many points.
    """
    topic = VISION_POINTS.name
    fields = _named_point_fields(msg, topic)
    width, height, point_step, row_step = (
        int(msg.width),
        int(msg.height),
        int(msg.point_step),
        int(msg.row_step),
    )
    n = width * height  # Python integers: no overflow of the uint32 product
    if max_points is not None and n > max_points:
        raise ValueError(
            f"{topic}: width x height = {width} x {height} = {n} points, expected at most "
            f"{max_points} (max_points)"
        )
    order = ">" if msg.is_bigendian else "<"
    formats, offsets = _point_field_layout(fields, order, point_step, topic)
    if row_step < width * point_step:
        raise ValueError(
            f"{topic}: row_step {row_step} is less than width x point_step = "
            f"{width * point_step}; "
            f"expected row_step >= width x point_step"
        )
    expected = row_step * height
    if len(msg.data) != expected:
        raise ValueError(
            f"{topic}: data has {len(msg.data)} bytes; expected row_step x height = {row_step} x "
            f"{height} = {expected}"
        )
    dtype = np.dtype(
        {
            "names": list(POINT_FIELDS),
            "formats": formats,
            "offsets": offsets,
            "itemsize": point_step,
        }
    )
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0)
    buffer = (
        msg.data if isinstance(msg.data, (bytes, bytearray)) else memoryview(msg.data).cast("B")
    )
    cloud = np.ndarray(
        shape=(height, width), dtype=dtype, buffer=buffer, strides=(row_step, point_step)
    ).reshape(-1)
    xyz = np.empty((n, 3))
    with np.errstate(
        invalid="ignore", over="ignore"
    ):  # NaN bit patterns are the fit's to refuse, by name
        xyz[:, 0], xyz[:, 1], xyz[:, 2] = cloud["x"], cloud["y"], cloud["z"]
        marker = cloud["marker"].astype(float)
    return xyz, marker


def path_message(points: np.ndarray, frames: np.ndarray, frame_id: str, stamp) -> Path:
    """A backbone as a Path: ``points`` (N, 3) [m], ``frames`` (N, 3, 3) whose columns are x, y =
    tangent, z."""
    path = Path()
    path.header.frame_id, path.header.stamp = frame_id, stamp
    quaternions = Rotation.from_matrix(frames).as_quat()
    for p, quat in zip(points, quaternions):
        pose = PoseStamped()
        pose.header = path.header
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, p)
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = map(float, quat)
        path.poses.append(pose)
    return path


def markers_message(fit: ShapeFit, frame_id: str, stamp, radius: float) -> MarkerArray:
    """A shape fit as a MarkerArray for RViz/Foxglove: backbone line strip, per-section arcs,
    marker bands."""
    out = MarkerArray()

    def marker(ns: str, ident: int, kind: int, colour, scale: float) -> Marker:
        m = Marker()
        m.header.frame_id, m.header.stamp = frame_id, stamp
        m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color = ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]), a=1.0)
        return m

    strip = marker("backbone", 0, Marker.LINE_STRIP, (1.0, 1.0, 1.0), 0.5 * radius)
    strip.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in fit.points[::2]]
    out.markers.append(strip)
    for section in fit.sections:
        inside = (fit.arc_length >= np.nan_to_num(_start(fit, section.index))) & (
            fit.arc_length <= np.nan_to_num(fit.band_arc_lengths[section.index], nan=np.inf)
        )
        arc = marker(
            "sections",
            section.index,
            Marker.LINE_STRIP,
            SECTION_COLOURS[section.index % len(SECTION_COLOURS)],
            2 * radius,
        )
        arc.points = [
            Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in fit.points[inside]
        ]
        out.markers.append(arc)
        band = marker("bands", section.index, Marker.SPHERE, (1.0, 0.9, 0.0), 3 * radius)
        band.pose.position = Point(
            x=float(section.end[0]), y=float(section.end[1]), z=float(section.end[2])
        )
        out.markers.append(band)
    return out


def _start(fit: ShapeFit, index: int) -> float:
    return 0.0 if index == 0 else float(fit.band_arc_lengths[index - 1])


def path_from_message(
    msg: Path, topic: str = SIM_TRUE_SHAPE.name
) -> tuple[np.ndarray, np.ndarray]:
    """``(points (N, 3) [m], frames (N, 3, 3))`` of a backbone Path (pose y axis = tangent).

    Raises
    ------
    ValueError
        Naming ``topic``: fewer than two poses, non-finite values or a zero quaternion.
    """
    n = len(msg.poses)
    if n < 2:
        raise ValueError(f"{topic}: expected a backbone of at least 2 poses, got {n}")
    raw = np.array(
        [
            (
                p.pose.position.x,
                p.pose.position.y,
                p.pose.position.z,
                p.pose.orientation.x,
                p.pose.orientation.y,
                p.pose.orientation.z,
                p.pose.orientation.w,
            )
            for p in msg.poses
        ]
    )
    if not np.isfinite(raw).all():
        raise ValueError(
            f"{topic}: non-finite pose values at poses "
            f"{np.flatnonzero(~np.isfinite(raw).all(1)).tolist()}"
        )
    norms = np.linalg.norm(raw[:, 3:], axis=1)
    if (norms < 1e-9).any():
        raise ValueError(
            f"{topic}: zero orientation quaternion at poses "
            f"{np.flatnonzero(norms < 1e-9).tolist()}"
        )
    return raw[:, :3], Rotation.from_quat(raw[:, 3:] / norms[:, None]).as_matrix()


def tangent_frame(tangent: np.ndarray) -> np.ndarray:
    """A rotation matrix whose y column is the unit ``tangent`` (x, z completing it, minimal
    rotation from identity).

    The pose convention of ``tip_goal``/``tip_measured``/``shape/path``: the
    y axis is the tangent; the roll about it is not observable from a
    backbone, so the frame is the one reached from ``catheter_base`` by the
    smallest rotation that turns ``y`` onto the tangent.
    """
    t = np.asarray(tangent, dtype=float)
    t = t / np.linalg.norm(t)
    axis = np.cross([0.0, 1.0, 0.0], t)
    s, c = float(np.linalg.norm(axis)), float(t[1])
    if s < 1e-12:
        return (
            np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        )  # straight ahead / turned back (about x)
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def pose_message(position: np.ndarray, rotation: np.ndarray, frame_id: str, stamp) -> PoseStamped:
    """A PoseStamped at ``position`` [m] with orientation ``rotation`` (3, 3; y column =
    tangent)."""
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp = frame_id, stamp
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, position)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = map(float, Rotation.from_matrix(rotation).as_quat())
    return msg


def tip_from_pose(msg: PoseStamped, topic: str, frame_id: str) -> tuple[np.ndarray, np.ndarray]:
    """``(position [m], unit tangent)`` of a tip pose (``tip_goal``/``tip_measured``: the pose's y
    axis is the tangent).

    An empty ``frame_id`` in the header is taken as ``frame_id`` (the
    catheter's base frame); any other frame is refused, since the suite has no
    tf tree to transform through.

    Raises
    ------
    ValueError
        Naming ``topic``: a frame other than ``frame_id``, non-finite values or a zero quaternion.
    """
    frame = msg.header.frame_id
    if frame and frame != frame_id:
        raise ValueError(
            f"{topic}: expected a pose in frame {frame_id!r} (or an empty frame_id), got {frame!r}"
        )
    p, o = msg.pose.position, msg.pose.orientation
    raw = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w], dtype=float)
    if not np.isfinite(raw).all():
        names = (
            "position.x",
            "position.y",
            "position.z",
            "orientation.x",
            "orientation.y",
            "orientation.z",
            "orientation.w",
        )
        bad = [names[i] for i in np.flatnonzero(~np.isfinite(raw))]
        raise ValueError(f"{topic}: expected finite pose values, got non-finite {', '.join(bad)}")
    norm = float(np.linalg.norm(raw[3:]))
    if norm < 1e-9:
        raise ValueError(f"{topic}: expected a unit orientation quaternion, got a zero quaternion")
    return raw[:3], Rotation.from_quat(raw[3:] / norm).as_matrix()[:, 1]
