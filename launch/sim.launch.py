"""The simulated node suite on a ROS 2 Jazzy install: ``ros2 launch catheter_control
sim.launch.py``.

The same suite as the package's pure-Python launcher ``catheter_sim``, with the same checks and
order:

* Arguments: ``params_file`` (default: the installed config/catheter.yaml), ``namespace`` (default
  ``/catheter``, as ``catheter_sim --namespace``), ``record`` (a bag path; empty = no recording),
  ``storage`` (mcap | sqlite3), ``profile`` (full | control | compact), ``foxglove_port`` (also run
  the live view), ``manual_activation`` (true: leave the managed ``tendon_drive`` unconfigured).
  All are checked before any node starts (``catheter_control.tools.launcher.suite_arguments``); a
  bad one ends the launch with its reason and a non-zero exit status. Arguments are text, never
  evaluated as Python, and reach the nodes as strings (``record:=2024`` is the folder ``2024``).
* One suite per namespace, as ``catheter_sim``: a namespace where a node of the suite is on the
  graph already
  ends the launch before any node starts
  (``catheter_control.tools.launcher.check_namespace_free``), and each node refuses to start when
  its name is taken (``catheter_control.ros.runner``), which ends the launch.
* ``tendon_drive`` is a lifecycle node: configured once its process starts, activated once it is
  inactive.
  Finalized (``shutdown``; its process lives on), it ends the launch, as ``catheter_sim`` stops the
  suite.
* The recorder starts first; every node that exits ends the launch (``OnProcessExit`` ->
  ``Shutdown``), as
  ``catheter_sim`` stops the suite when one of its processes dies.
* Stop with SIGINT (Ctrl-C, ``kill -INT``, ``timeout -s INT``): ``ros2 launch`` does not forward
  SIGTERM to
  its children (an upstream limitation). The nodes ignore the second SIGINT that launch sends
  during their shutdown (``catheter_control.ros.runner``): motors off first, always.
"""

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
    Shutdown,
)
from launch.event_handlers import OnProcessExit, OnProcessStart
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue
from lifecycle_msgs.msg import Transition

from catheter_control.model import default_parameters_path
from catheter_control.ros.interface import FOXGLOVE_VIEW
from catheter_control.tools.launcher import (
    NAMESPACE,
    NODES,
    PLANT_NODE,
    check_namespace_free,
    suite_arguments,
)

#: Launch arguments with their defaults and descriptions.
ARGUMENTS = {
    "params_file": ("", "ROS 2 parameter file (empty: the installed config/catheter.yaml)"),
    "namespace": (NAMESPACE, "namespace of every node, as catheter_sim --namespace"),
    "record": ("", "bag path; empty: no recording"),
    "storage": ("mcap", "bag storage: mcap | sqlite3"),
    "manual_activation": ("false", "true: leave the managed tendon_drive unconfigured"),
    "profile": ("compact", "what the bag keeps: full | control | compact"),
    "foxglove_port": (
        "",
        "also run the foxglove_view live view on this port (0: any free one); empty: none",
    ),
}


def generate_launch_description():
    actions = [
        DeclareLaunchArgument(name, default_value=default, description=text)
        for name, (default, text) in ARGUMENTS.items()
    ]
    # A simulation must never talk to a real robot (docs/architecture.md section 6).
    actions.append(SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    actions.append(OpaqueFunction(function=_suite))
    return LaunchDescription(actions)


def _stop_the_suite(event, context):
    """A node exited while the suite runs: stop the whole suite (nothing once the launch is
    stopping anyway)."""
    if context.is_shutdown:
        return None
    reason = f"{event.action.name} exited with {event.returncode}: stopping the suite"
    return [LogInfo(msg=reason), Shutdown(reason=reason)]


def _drive_finalized(context):
    """The drive was finalized while the suite runs (not the launch's own stop): stop the suite."""
    if context.is_shutdown:
        return None
    reason = f"{PLANT_NODE} is finalized: stopping the suite"
    return [LogInfo(msg=reason), Shutdown(reason=reason)]


def _suite(context):
    """The suite's actions, once every argument is checked (a ValueError here ends the launch,
    nothing started)."""
    values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    args = suite_arguments(
        values["params_file"] or default_parameters_path(),
        values["namespace"],
        values["record"],
        values["storage"],
        values["manual_activation"],
        profile=values["profile"],
        foxglove_port=values["foxglove_port"],
    )
    params, namespace = str(args["params_file"]), args["namespace"]
    names = (
        (["bag_recorder"] if args["record"] is not None else [])
        + list(NODES)
        + ([FOXGLOVE_VIEW] if args["foxglove_port"] is not None else [])
    )
    # the graph of the domain the nodes will join (NamespaceInUse here ends the launch, nothing
    # started)
    check_namespace_free(
        namespace,
        dict(
            context.environment,
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_DOMAIN_ID=context.environment.get("ROS_DOMAIN_ID") or "0",
        ),
        names,
    )
    processes = []
    if args["record"] is not None:
        processes.append(
            Node(
                package="catheter_control",
                executable="bag_recorder",
                name="bag_recorder",
                namespace=namespace,
                parameters=[
                    params,
                    {
                        "output": ParameterValue(str(args["record"]), value_type=str),
                        "storage": ParameterValue(args["storage"], value_type=str),
                        "profile": ParameterValue(args["profile"], value_type=str),
                    },
                ],
                output="screen",
            )
        )
    drive = None
    for name in NODES:
        kind = LifecycleNode if name == PLANT_NODE else Node
        node = kind(
            package="catheter_control",
            executable=name,
            name=name,
            namespace=namespace,
            parameters=[params],
            output="screen",
        )
        drive = node if name == PLANT_NODE else drive
        processes.append(node)
    if args["foxglove_port"] is not None:
        processes.append(
            Node(
                package="catheter_control",
                executable=FOXGLOVE_VIEW,
                name=FOXGLOVE_VIEW,
                namespace=namespace,
                parameters=[params, {"port": args["foxglove_port"]}],
                output="screen",
            )
        )
    actions = list(processes)
    for process in processes:
        actions.append(
            RegisterEventHandler(OnProcessExit(target_action=process, on_exit=_stop_the_suite))
        )
    for start, failed in (("configuring", "unconfigured"), ("activating", "inactive")):
        # a drive that cannot come up stops the suite, as catheter_sim exits 1: never a suite
        # without its drive
        actions.append(
            RegisterEventHandler(
                OnStateTransition(
                    target_lifecycle_node=drive,
                    start_state=start,
                    goal_state=failed,
                    entities=[
                        LogInfo(
                            msg=f"{PLANT_NODE}: {start[:-3]}e failed (its log says why): "
                            "stopping the suite"
                        ),
                        Shutdown(reason=f"{PLANT_NODE} {start[:-3]}e failed"),
                    ],
                )
            )
        )
    actions.append(
        RegisterEventHandler(
            OnStateTransition(
                target_lifecycle_node=drive,
                goal_state="finalized",
                entities=[OpaqueFunction(function=_drive_finalized)],
            )
        )
    )
    if not args["manual_activation"]:
        actions.append(
            RegisterEventHandler(
                OnProcessStart(
                    target_action=drive,
                    on_start=[
                        EmitEvent(
                            event=ChangeState(
                                lifecycle_node_matcher=matches_action(drive),
                                transition_id=Transition.TRANSITION_CONFIGURE,
                            )
                        )
                    ],
                )
            )
        )
        actions.append(
            RegisterEventHandler(
                OnStateTransition(
                    target_lifecycle_node=drive,
                    start_state="configuring",
                    goal_state="inactive",
                    entities=[
                        EmitEvent(
                            event=ChangeState(
                                lifecycle_node_matcher=matches_action(drive),
                                transition_id=Transition.TRANSITION_ACTIVATE,
                            )
                        )
                    ],
                )
            )
        )
    return actions
