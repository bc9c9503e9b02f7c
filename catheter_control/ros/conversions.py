"""Message conversions: the interface's messages to and from numpy arrays in SI units (architecture.md §2, §4).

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
SECTION_COLOURS = ((0.6, 0.6, 0.6), (0.1, 0.5, 1.0), (1.0, 0.4, 0.1), (0.2, 0.8, 0.3), (0.8, 0.2, 0.8))


def configuration_message(configuration: np.ndarray) -> Float64MultiArray:
    """``q`` as the Float64MultiArray of architecture.md §4 (dim[0] section, dim[1] the triple)."""
    m = len(configuration) // 3
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=CONFIGURATION_LABELS[0], size=m, stride=3 * m),
        MultiArrayDimension(label=CONFIGURATION_LABELS[1], size=3, stride=3),
    ]
    msg.data = np.asarray(configuration, dtype=float).tolist()
    return msg


def configuration_from_message(msg: Float64MultiArray, n_sections: int) -> np.ndarray:
    """The configuration in ``msg``; ValueError saying what was wrong and what was expected.

    Accepts the layout of architecture.md §4 or a bare data array of length 3m.
    """
    data = np.asarray(msg.data, dtype=float)
    expected = 3 * n_sections
    dims = list(msg.layout.dim)
    if dims:
        sizes = [d.size for d in dims]
        labels = [d.label for d in dims]
        if len(dims) != 2 or sizes != [n_sections, 3]:
            raise ValueError(
                f"configuration layout: expected dims {list(CONFIGURATION_LABELS)} of sizes [{n_sections}, 3], "
                f"got labels {labels} sizes {sizes}"
            )
        if msg.layout.data_offset:
            raise ValueError(f"configuration layout: expected data_offset 0, got {msg.layout.data_offset}")
    if data.shape != (expected,):
        raise ValueError(
            f"configuration: expected {expected} values (3 per section: kappa_x, kappa_z, axial_strain), "
            f"got {data.size}"
        )
    if not np.isfinite(data).all():
        raise ValueError(f"configuration: expected finite values, got NaN or inf at index {np.flatnonzero(~np.isfinite(data)).tolist()}")
    return data


def displacements_from_joint_state(msg: JointState, names: Sequence[str], topic: str) -> np.ndarray:
    """Positions [m] of ``names`` from ``msg`` in model order; ValueError naming ``topic`` on missing names, sizes or NaN."""
    if len(msg.position) != len(msg.name):
        raise ValueError(f"{topic}: {len(msg.name)} names but {len(msg.position)} positions")
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ValueError(f"{topic}: missing tendons {', '.join(missing)}; expected {', '.join(names)}")
    y = np.array([msg.position[index[n]] for n in names], dtype=float)
    if not np.isfinite(y).all():
        raise ValueError(f"{topic}: non-finite positions {y.tolist()}")
    return y


def joint_state_message(names: Sequence[str], stamp, position: np.ndarray, velocity: np.ndarray | None = None,
                        effort: np.ndarray | None = None) -> JointState:
    """A JointState of the tendons ``names``: position [m], velocity [m/s], effort = tension [N] (empty when None)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = np.asarray(position, dtype=float).tolist()
    if velocity is not None:
        msg.velocity = np.asarray(velocity, dtype=float).tolist()
    if effort is not None:
        msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


#: PointCloud2 layout of vision/points (architecture.md §4): x, y, z, marker, all float32.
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
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, name in enumerate(POINT_FIELDS)]
    msg.is_bigendian = False
    msg.point_step = _POINT_DTYPE.itemsize
    msg.row_step = msg.point_step * n
    msg.is_dense = True
    msg.data = cloud.tobytes()
    return msg


_POINTFIELD_TYPES = {PointField.INT8: "i1", PointField.UINT8: "u1", PointField.INT16: "i2", PointField.UINT16: "u2",
                     PointField.INT32: "i4", PointField.UINT32: "u4", PointField.FLOAT32: "f4", PointField.FLOAT64: "f8"}


def points_from_message(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    """``(xyz (N, 3) float64 [m], marker (N,))`` from a PointCloud2 with fields x, y, z, marker (numpy only).

    Raises
    ------
    ValueError
        Naming what is wrong: a missing field, an unsupported type, a size that does not add up.
    """
    fields = {f.name: f for f in msg.fields}
    missing = [name for name in POINT_FIELDS if name not in fields]
    if missing:
        raise ValueError(f"{VISION_POINTS.name}: missing field(s) {missing}; expected {list(POINT_FIELDS)} "
                         f"(got {list(fields)})")
    n = msg.width * msg.height
    if msg.point_step <= 0 or len(msg.data) < n * msg.point_step:
        raise ValueError(f"{VISION_POINTS.name}: {len(msg.data)} bytes of data for {n} points of {msg.point_step} bytes")
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for name in POINT_FIELDS:
        f = fields[name]
        if f.datatype not in _POINTFIELD_TYPES or f.count != 1:
            raise ValueError(f"{VISION_POINTS.name}: field {name!r} has datatype {f.datatype} x {f.count}; expected one number")
        names.append(name)
        formats.append(order + _POINTFIELD_TYPES[f.datatype])
        offsets.append(f.offset)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
    cloud = np.frombuffer(bytes(msg.data), dtype=dtype, count=n) if msg.height == 1 or msg.row_step == \
        msg.width * msg.point_step else np.concatenate([
            np.frombuffer(bytes(msg.data[r * msg.row_step: r * msg.row_step + msg.width * msg.point_step]), dtype=dtype)
            for r in range(msg.height)])
    xyz = np.column_stack([cloud["x"], cloud["y"], cloud["z"]]).astype(float)
    return xyz, cloud["marker"].astype(float)


def path_message(points: np.ndarray, frames: np.ndarray, frame_id: str, stamp) -> Path:
    """A backbone as a Path: ``points`` (N, 3) [m], ``frames`` (N, 3, 3) whose columns are x, y = tangent, z."""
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
    """A shape fit as a MarkerArray for RViz/Foxglove: backbone line strip, per-section arcs, marker bands."""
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
        inside = (fit.arc_length >= np.nan_to_num(_start(fit, section.index))) & \
                 (fit.arc_length <= np.nan_to_num(fit.band_arc_lengths[section.index], nan=np.inf))
        arc = marker("sections", section.index, Marker.LINE_STRIP,
                     SECTION_COLOURS[section.index % len(SECTION_COLOURS)], 2 * radius)
        arc.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in fit.points[inside]]
        out.markers.append(arc)
        band = marker("bands", section.index, Marker.SPHERE, (1.0, 0.9, 0.0), 3 * radius)
        band.pose.position = Point(x=float(section.end[0]), y=float(section.end[1]), z=float(section.end[2]))
        out.markers.append(band)
    return out


def _start(fit: ShapeFit, index: int) -> float:
    return 0.0 if index == 0 else float(fit.band_arc_lengths[index - 1])


def path_from_message(msg: Path, topic: str = SIM_TRUE_SHAPE.name) -> tuple[np.ndarray, np.ndarray]:
    """``(points (N, 3) [m], frames (N, 3, 3))`` of a backbone Path (pose y axis = tangent).

    Raises
    ------
    ValueError
        Naming ``topic``: fewer than two poses, non-finite values or a zero quaternion.
    """
    n = len(msg.poses)
    if n < 2:
        raise ValueError(f"{topic}: expected a backbone of at least 2 poses, got {n}")
    raw = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x,
                     p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w) for p in msg.poses])
    if not np.isfinite(raw).all():
        raise ValueError(f"{topic}: non-finite pose values at poses {np.flatnonzero(~np.isfinite(raw).all(1)).tolist()}")
    norms = np.linalg.norm(raw[:, 3:], axis=1)
    if (norms < 1e-9).any():
        raise ValueError(f"{topic}: zero orientation quaternion at poses {np.flatnonzero(norms < 1e-9).tolist()}")
    return raw[:, :3], Rotation.from_quat(raw[:, 3:] / norms[:, None]).as_matrix()
