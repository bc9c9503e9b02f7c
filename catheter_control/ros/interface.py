"""The suite's ROS interface in one place (docs/architecture.md §4): every topic and service, its
type and QoS.

No topic or service name appears as a string literal anywhere else: nodes,
the recorder's default topic list, the client, the launcher and the tests
take them from here. Names are relative (the launcher puts every node in
``/catheter``) except ``/diagnostics``; services are private to their node
(``~/enable``) and reached from outside as ``<node>/<service>``.
"""

from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Path
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from catheter_control.model import topic_names

#: Commands and goals: reliable, depth 10.
COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: The current value of a slowly changing output (``predicted_configuration``,
#: ``configuration_reference``): reliable, transient local, depth 1, so a late
#: subscriber (``ros2 topic echo --once``) gets the current one at once.
LATCHED_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: Measured streams: the sensor-data profile (best effort, depth 5).
SENSOR_QOS = qos_profile_sensor_data
#: A high-rate sensor subscription: best effort like SENSOR_QOS, deeper than its 5 so that a few
#: milliseconds of descheduling on a loaded machine drop nothing at 1 kHz (depth bounds the queue).
SENSOR_STREAM_QOS = QoSProfile(
    depth=50,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=qos_profile_sensor_data.durability,
    history=qos_profile_sensor_data.history,
)
#: ``/diagnostics``: rclpy's default (reliable, volatile, depth 10), as diagnostic_updater
#: publishes.
DIAGNOSTICS_QOS = QoSProfile(depth=10)


@dataclass(frozen=True)
class Topic:
    """One topic of the interface.

    Attributes
    ----------
    name : str
        Relative name (resolved in the node's namespace), or absolute.
    type : type
        The message class.
    qos : QoSProfile
        The profile its publisher offers (and a matching subscriber asks for).
    description : str
        Its content, units and frame.
    """

    name: str
    type: type
    qos: QoSProfile
    description: str

    @property
    def type_name(self) -> str:
        """The type as ``pkg/msg/Name`` (rosbag2's and ``ros2 topic``'s spelling)."""
        module = self.type.__module__.split(".")[0]
        return f"{module}/msg/{self.type.__name__}"


@dataclass(frozen=True)
class Service:
    """One service of the interface: its name relative to the node that offers it, and its type."""

    node: str
    name: str
    type: type
    description: str

    @property
    def private_name(self) -> str:
        """The name the offering node creates it under (``~/enable``)."""
        return f"~/{self.name}"

    @property
    def name_from_namespace(self) -> str:
        """The name a client in the node's namespace calls (``tendon_drive/enable``)."""
        return f"{self.node}/{self.name}"


CONFIGURATION_GOAL = Topic(
    "configuration_goal",
    Float64MultiArray,
    COMMAND_QOS,
    "desired q: [kappa_x 1/m, kappa_z 1/m, axial_strain] per section, proximal to distal",
)
TENDON_COMMAND = Topic(
    "tendon_command",
    JointState,
    COMMAND_QOS,
    "commanded tendon displacement [m] (positive = pulled), effort = model-predicted tension [N]",
)
PREDICTED_CONFIGURATION = Topic(
    "predicted_configuration",
    Float64MultiArray,
    LATCHED_QOS,
    "the q the commanded displacements produce under the slack-aware model (eq. 8)",
)
CONFIGURATION_REFERENCE = Topic(
    "configuration_reference",
    Float64MultiArray,
    LATCHED_QOS,
    "the configuration sent to the inverse kinematics (goal after task-space solve and "
    "closed-loop correction)",
)
TENDON_STATES = Topic(
    topic_names.TENDON_STATES,
    JointState,
    SENSOR_QOS,
    "measured displacement [m] (encoders), velocity [m/s], effort = tension [N] (torque sensors)",
)
SLACK = Topic(
    "slack",
    JointState,
    SENSOR_QOS,
    "slack displacement delta [m] (eq. 7), effort = estimated tension [N]",
)
CONFIGURATION_ESTIMATE = Topic(
    "configuration_estimate",
    Float64MultiArray,
    SENSOR_QOS,
    "q from forward kinematics with slack (eq. 8)",
)
VISION_POINTS = Topic(
    "vision/points",
    PointCloud2,
    SENSOR_QOS,
    "catheter points in catheter_base, fields x, y, z, marker (float32; marker i+1 = band at the "
    "end of section i)",
)
SHAPE_PATH = Topic(
    "shape/path", Path, SENSOR_QOS, "fitted backbone, proximal to distal; pose y axis = tangent"
)
SHAPE_MARKERS = Topic(
    "shape/markers", MarkerArray, SENSOR_QOS, "backbone, per-section arcs, bands (RViz/Foxglove)"
)
CONFIGURATION_MEASURED = Topic(
    topic_names.CONFIGURATION_MEASURED,
    Float64MultiArray,
    SENSOR_QOS,
    "q measured by per-section arc fits (NaN: not observable)",
)
TIP_GOAL = Topic(
    "tip_goal",
    PoseStamped,
    COMMAND_QOS,
    "task-space goal in catheter_base [m]; pose y axis = tangent",
)
TIP_MEASURED = Topic(
    topic_names.TIP_MEASURED,
    PoseStamped,
    SENSOR_QOS,
    "the fitted tip pose from the vision fit (y = tangent)",
)
TRACKING_ERROR = Topic(
    "tracking_error",
    Vector3Stamped,
    SENSOR_QOS,
    "measured tip minus goal tip in catheter_base [m]",
)
SIM_TRUE_SHAPE = Topic(
    "sim/true_shape",
    Path,
    SENSOR_QOS,
    "simulation ground truth: the plant's backbone (pose y axis = tangent)",
)
DIAGNOSTICS = Topic(
    "/diagnostics",
    DiagnosticArray,
    DIAGNOSTICS_QOS,
    "OK/WARN/ERROR of every node, with key-values",
)

#: Every topic of the interface, in the order of docs/architecture.md §4 (the recorder's default
#: list).
TOPICS: tuple[Topic, ...] = (
    CONFIGURATION_GOAL,
    TENDON_COMMAND,
    PREDICTED_CONFIGURATION,
    CONFIGURATION_REFERENCE,
    TENDON_STATES,
    SLACK,
    CONFIGURATION_ESTIMATE,
    VISION_POINTS,
    SHAPE_PATH,
    SHAPE_MARKERS,
    CONFIGURATION_MEASURED,
    TIP_GOAL,
    TIP_MEASURED,
    TRACKING_ERROR,
    SIM_TRUE_SHAPE,
    DIAGNOSTICS,
)

#: Node names (a client reaches their parameter services as ``<namespace>/<node>/get_parameters``).
CONFIGURATION_COMMAND = "configuration_command"
#: The tendon drive's node name and services.
TENDON_DRIVE = "tendon_drive"
ENABLE = Service(TENDON_DRIVE, "enable", SetBool, "true: enable the motors; false: disable")
ESTOP = Service(
    TENDON_DRIVE, "estop", Trigger, "disable the motors and latch a fault until reset_fault"
)
RESET_FAULT = Service(
    TENDON_DRIVE,
    "reset_fault",
    Trigger,
    "clear a latched fault or e-stop, in any lifecycle state (a tension fault resumes enabled, "
    "else disabled)",
)
SERVICES: tuple[Service, ...] = (ENABLE, ESTOP, RESET_FAULT)

#: Frame of every pose, cloud and path (docs/architecture.md §2).
BASE_FRAME = "catheter_base"
#: Namespace the launcher puts every node in.
DEFAULT_NAMESPACE = "/catheter"


def topic(name: str) -> Topic:
    """The interface's topic called ``name``; KeyError naming the known ones otherwise."""
    for t in TOPICS:
        if t.name == name:
            return t
    raise KeyError(
        f"{name!r} is not a topic of the interface; expected one of "
        f"{', '.join(t.name for t in TOPICS)}"
    )


#: The Foxglove live view's node name (its Foxglove channels are named in ros/foxglove.py).
FOXGLOVE_VIEW = "foxglove_view"

#: The suite's nodes (the launcher's and sim.launch.py's), in start order; the recorder, started
#: first and stopped last, waits for these to leave the graph of its namespace before it closes its
#: bag.
SUITE_NODES = (TENDON_DRIVE, "sim_camera", "slack_estimator", "shape", CONFIGURATION_COMMAND)
