"""What every node shares: the catheter parameters, message layouts, QoS, diagnostics, ``main``.

Kept here once so that the node files stay thin wrappers (architecture.md §1).
"""

from __future__ import annotations

import sys
from typing import Callable, Iterable, Mapping

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from catheter_control.model import (
    PARAMETER_PREFIX,
    PARAMETER_TYPES,
    BeamConfigurationModel,
    CatheterParameters,
    default_parameters,
)

#: architecture.md §4: commands and goals are reliable, depth 10.
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: architecture.md §4: measured streams use the sensor-data profile (best effort).
SENSOR_QOS = qos_profile_sensor_data
#: A high-rate sensor subscription: best effort like SENSOR_QOS, deeper than its 5 so that a few
#: milliseconds of descheduling on a loaded machine drop nothing at 1 kHz (depth bounds the queue).
SENSOR_STREAM_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT,
                               durability=qos_profile_sensor_data.durability,
                               history=qos_profile_sensor_data.history)

CONFIGURATION_LABELS = ("section", "kappa_x,kappa_z,axial_strain")

_TYPES = {
    "double": Parameter.Type.DOUBLE,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "integer_array": Parameter.Type.INTEGER_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
}
_DESCRIPTIONS = {
    "section_lengths": "l0 per section, proximal to distal [m]",
    "section_axial_stiffness": "K_a (EA) per section [N]",
    "section_bending_stiffness": "K_b (EI) per section [N m^2]",
    "tendon_names": "tendon names, grouped by termination section",
    "tendon_sections": "section each tendon terminates on",
    "tendon_locations_x": "d_x per tendon (or per tendon and section passed) [m]",
    "tendon_locations_z": "d_z per tendon (or per tendon and section passed) [m]",
    "tendon_stiffness": "K_t (EA) per tendon [N]; .inf = inextensible",
    "outer_radius": "catheter outer radius [m]",
}


class ParameterError(ValueError):
    """A parameter given at start-up is missing, of the wrong type or inconsistent."""


# ------------------------------------------------------------------ parameters
def declare_catheter(node: Node) -> BeamConfigurationModel:
    """Declare the read-only ``catheter.*`` parameters on ``node`` and build the model from them.

    With no ``catheter.*`` parameter given (no parameter file) the node runs on
    the embedded default catheter (``config/catheter.yaml``, the paper's Table I).
    A parameter file that gives some fields must give all of them: a partial
    catheter would silently mix two designs.

    Raises
    ------
    ParameterError
        Naming the field and what was expected.
    """
    # Which catheter fields came from the command line / parameter file (before declaring defaults).
    given = {
        name for name in getattr(node, "_parameter_overrides", {}) if name.startswith(PARAMETER_PREFIX + ".")
    }
    defaults = default_parameters().to_ros_parameters()
    if given:
        missing = [k for k in PARAMETER_TYPES if f"{PARAMETER_PREFIX}.{k}" not in given and k != "outer_radius"]
        if missing:
            raise ParameterError(
                f"{PARAMETER_PREFIX}.{missing[0]}: missing from the parameter file; a catheter given in a file "
                f"needs all of {', '.join(PARAMETER_TYPES)} (outer_radius optional)"
            )
    values = {}
    for key, kind in PARAMETER_TYPES.items():
        name = f"{PARAMETER_PREFIX}.{key}"
        descriptor = ParameterDescriptor(description=_DESCRIPTIONS[key], read_only=True)
        try:
            parameter = node.declare_parameter(name, defaults[key], descriptor)
        except InvalidParameterTypeException as exc:
            raise ParameterError(f"{name}: expected a {kind.replace('_', ' ')} ({exc})") from None
        value = parameter.value
        values[key] = value if isinstance(value, (float, str)) else list(value)
    try:
        parameters = CatheterParameters.from_ros_parameters(values)
        return BeamConfigurationModel(parameters)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def descriptor(
    description: str,
    *,
    read_only: bool = False,
    floating: tuple[float, float] | None = None,
    integer: tuple[int, int] | None = None,
) -> ParameterDescriptor:
    """A ``ParameterDescriptor`` with an optional range (inclusive)."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if floating is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(floating[0]), to_value=float(floating[1]))]
    if integer is not None:
        d.integer_range = [IntegerRange(from_value=int(integer[0]), to_value=int(integer[1]), step=1)]
    return d


def declare_rod(node: Node, model: BeamConfigurationModel):
    """Declare the read-only ``rod.*`` parameters (the Cosserat plant's) on ``node``; defaults where not given.

    Raises
    ------
    ParameterError
        Naming the field and what was expected.
    """
    from catheter_control.sim.cosserat import ROD_PARAMETER_PREFIX, ROD_PARAMETER_TYPES, RodParameters

    defaults = RodParameters.default(model.parameters).to_ros_parameters()
    descriptions = {
        "section_torsional_stiffness": "torsional stiffness GJ per section [N m^2] (Cosserat plant)",
        "section_linear_density": "mass per unit length per section [kg/m] (Cosserat plant, gravity)",
        "steps_per_section": "RK4 steps per section of the Cosserat rod",
    }
    values = {}
    for key, kind in ROD_PARAMETER_TYPES.items():
        name = f"{ROD_PARAMETER_PREFIX}.{key}"
        try:
            values[key] = list(node.declare_parameter(
                name, defaults[key], ParameterDescriptor(description=descriptions[key], read_only=True)).value)
        except InvalidParameterTypeException as exc:
            raise ParameterError(f"{name}: expected a {kind.replace('_', ' ')} ({exc})") from None
    try:
        return RodParameters.from_ros_parameters(values, model.parameters)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def declare(node: Node, name: str, default, desc: ParameterDescriptor):
    """Declare one parameter; a wrong type or out-of-range value becomes a ParameterError naming it."""
    try:
        return node.declare_parameter(name, default, desc).value
    except (InvalidParameterTypeException, ParameterUninitializedException) as exc:
        raise ParameterError(f"{name}: {exc}") from None
    except rclpy.exceptions.InvalidParameterValueException as exc:
        raise ParameterError(f"{name}: {exc}") from None


def reject(reason: str) -> SetParametersResult:
    """A refused parameter change with its reason."""
    return SetParametersResult(successful=False, reason=reason)


ACCEPT = SetParametersResult(successful=True)


# -------------------------------------------------------------------- messages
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


def displacements_from_joint_state(msg: JointState, names: list[str]) -> np.ndarray:
    """Positions of ``names`` from ``msg`` in model order; ValueError on missing names, sizes or NaN."""
    if len(msg.position) != len(msg.name):
        raise ValueError(f"tendon_states: {len(msg.name)} names but {len(msg.position)} positions")
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise ValueError(f"tendon_states: missing tendons {', '.join(missing)}; expected {', '.join(names)}")
    y = np.array([msg.position[index[n]] for n in names], dtype=float)
    if not np.isfinite(y).all():
        raise ValueError(f"tendon_states: non-finite positions {y.tolist()}")
    return y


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
        raise ValueError(f"vision/points: missing field(s) {missing}; expected {list(POINT_FIELDS)} "
                         f"(got {list(fields)})")
    n = msg.width * msg.height
    if msg.point_step <= 0 or len(msg.data) < n * msg.point_step:
        raise ValueError(f"vision/points: {len(msg.data)} bytes of data for {n} points of {msg.point_step} bytes")
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for name in POINT_FIELDS:
        f = fields[name]
        if f.datatype not in _POINTFIELD_TYPES or f.count != 1:
            raise ValueError(f"vision/points: field {name!r} has datatype {f.datatype} x {f.count}; expected one number")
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


# ----------------------------------------------------------------- diagnostics
class Diagnostics:
    """A small equivalent of ``diagnostic_updater``: one status per node on ``/diagnostics``.

    Publishes at ``period`` and whenever the level changes.

    Parameters
    ----------
    node : Node
        The node that publishes.
    period : float
        Publishing period [s].
    """

    LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR,
              "STALE": DiagnosticStatus.STALE}

    def __init__(self, node: Node, period: float = 1.0) -> None:
        self._node = node
        self._publisher = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._name = f"{node.get_namespace().rstrip('/')}/{node.get_name()}".lstrip("/")
        self.level = "OK"
        self.message = "starting"
        self.values: dict[str, str] = {}
        self._timer = node.create_timer(period, self.publish)

    def set(self, level: str, message: str, values: Mapping[str, object] | None = None) -> None:
        """Set the status; publishes at once if the level changed."""
        changed = level != self.level
        self.level, self.message = level, message
        if values is not None:
            self.values = {k: _text(v) for k, v in values.items()}
        if changed:
            self.publish()

    def publish(self) -> None:
        status = DiagnosticStatus(level=self.LEVELS[self.level], name=self._name, message=self.message,
                                  hardware_id="catheter_control")
        status.values = [KeyValue(key=k, value=v) for k, v in self.values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(msg)


def _text(value: object) -> str:
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value)) or "none"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


# ------------------------------------------------------------------------ main
def run(make_node: Callable[[], Node], name: str, args: Iterable[str] | None = None) -> int:
    """The Jazzy main pattern for one node: init, spin, clean shutdown on SIGINT/SIGTERM.

    rclpy's default signal handlers turn both signals into a context shutdown,
    which ends the spin with ``ExternalShutdownException``. A
    :class:`ParameterError` at start prints one message naming ``name`` and returns 2.
    """
    try:
        rclpy.init(args=args)  # returns None in this rclpy: no ``with``
    except Exception as exc:  # rcl refuses malformed --ros-args or an unreadable/invalid parameter file
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    node = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except ParameterError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # a callback that was running when the signal shut the context down (a publish on the dead
        # context raises RCLError): the stop was asked for, not a failure
        if node is None or node.context.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
