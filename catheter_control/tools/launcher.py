"""``catheter_sim``: the whole node suite in simulation, with one command and no ``ros2 launch``.

::

    catheter_sim                              # default catheter, namespace /catheter
    catheter_sim --params my_catheter.yaml --record runs/today
    catheter_sim --plant-params true_catheter.yaml --record runs/excite   # a "true" catheter
    unlike the model

Every node runs as its own process (``python -P -m catheter_control.nodes.<node>``,
which works in a virtual environment and in a colcon install alike; ``-P``:
nothing is imported from the working directory) with
``--ros-args -r __ns:=/catheter --params-file FILE``. Ctrl-C (or SIGTERM) stops
the nodes in reverse order and the recorder last, so the bag holds everything
up to the end and is closed whole; at any moment, also while the nodes start
(exit status 0, as any Ctrl-C stop). DDS discovery is kept on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``): a simulation must never talk to
a real robot. Without a ``ROS_DOMAIN_ID`` one is chosen for the run and printed.

One suite per namespace: a namespace where a node of the suite is on the graph
already (another suite's, or one started by hand) is refused before anything
starts (exit 1), and every node refuses to start when its name is taken
(:func:`catheter_control.ros.runner.run`). A namespace is
also refused when the longest name the suite would create in it
(``<ns>/tendon_drive/get_available_transitions`` and the like) is longer than
ROS 2 takes. The suite stops (exit 1) when a node exits, and when the drive is
finalized (``shutdown``: the process lives on) or leaves the graph.

A simulated catheter that differs from the nominal one (the "true" plant an
identification should recover, ``catheter_identify``): ``--plant-params FILE``
gives one more parameter file to ``tendon_drive`` only, after the common one,
so that whatever it sets wins for the drive's plant alone: a complete
``catheter.*`` block (the true catheter, its ``tendon_zero_offsets`` being the
drive's encoder zero errors; every node but the drive keeps the nominal model of
``--params``) and the sim backend's own parameters. Write it under ``/**:`` (it
reaches no other node). (The same can be
done in the common file with a ``/**/tendon_drive:`` entry written *after* the
``/**:`` one -- rcl lets the later entry win, and a bare ``tendon_drive:`` key
matches no node in ``/catheter`` -- but a separate file cannot get that wrong.)

The process handling (own sessions, logs, death with the parent, the ordered
SIGINT -> SIGTERM -> SIGKILL stop) is :class:`ProcessGroup`, which
:class:`Suite` is built on and which the benchmarks reuse for their children.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import signal
import site
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import catheter_control
from catheter_control.control import COMMANDER_DEFAULTS
from catheter_control.control.limits import check_drive_margin
from catheter_control.drive import SafetyLimits
from catheter_control.model import default_parameters_path
from catheter_control.model.parameter_files import node_parameters
from catheter_control.ros.interface import (
    CONFIGURATION_COMMAND,
    DEFAULT_NAMESPACE,
    FOXGLOVE_VIEW,
    SERVICES,
    SUITE_NODES,
    TENDON_DRIVE,
    TOPICS,
)
from catheter_control.ros.parameter_files import check_suite_parameter_files
from catheter_control.ros.recorder import DEFAULT_PROFILE, PROFILES
from catheter_control.tools.processes import (  # noqa: F401 - re-exported
    SIGINT_REPEAT,
    STOP_SIGNALS,
    ProcessGroup,
)

#: The simulated suite, in start order: the drive first (it publishes ``sim/true_shape``), then the
#: camera that turns it into ``vision/points``, then the estimators and the command node.
NODES = SUITE_NODES
NAMESPACE = DEFAULT_NAMESPACE
#: The node whose plant ``--plant-params`` parameterises (the sim backend of the drive).
PLANT_NODE = TENDON_DRIVE
#: The services and topics rclpy gives every node (parameters, type description) and a lifecycle
#: node, by name under the node: with the interface's own, the names whose length
#: :func:`check_suite_names` bounds.
NODE_SERVICES = (
    "describe_parameters",
    "get_parameter_types",
    "get_parameters",
    "get_type_description",
    "list_parameters",
    "set_parameters",
    "set_parameters_atomically",
)
LIFECYCLE_NAMES = (
    "change_state",
    "get_available_states",
    "get_available_transitions",
    "get_state",
    "get_transition_graph",
    "transition_event",
)


class NamespaceInUse(RuntimeError):
    """The suite's namespace has nodes in it already (another suite, or a node started by hand)."""


class StartInterrupted(RuntimeError):
    """A stop was requested while the suite was starting."""


@functools.cache
def name_limit(kind: str) -> int:
    """The longest name rcl accepts [characters]: ``kind`` "namespace" or "topic" (a topic or
    service name).

    Asked of rcl itself (its validators), because its messages name a C macro
    (``RMW_NAMESPACE_MAX_NAME_LENGTH``, ``'255U - 8U'``) rather than the number; Jazzy: 247 for a
    name, 245 for a namespace.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    invalid = {
        "namespace": _rclpy.rclpy_get_validation_error_for_namespace,
        "topic": _rclpy.rclpy_get_validation_error_for_full_topic_name,
    }[kind]
    low, high = 2, 1 << 16  # "/a" is valid; the limit is far below 64 k
    while low < high:  # the longest valid "/aaa..." by bisection
        mid = (low + high + 1) // 2
        low, high = (mid, high) if invalid("/" + "a" * (mid - 1)) is None else (low, mid - 1)
    return low


def check_namespace(namespace: str) -> str:
    """``namespace`` as a fully qualified ROS namespace (``left`` -> ``/left``), checked by rcl's
    own rules (``rclpy.validate_namespace``).

    Raises
    ------
    ValueError
        Unless it is ``/``-separated tokens of letters, digits and underscores, none starting with
        a digit, naming what was wrong.
    """
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    if not isinstance(namespace, str) or not namespace.strip():
        raise ValueError(f"namespace: expected a ROS namespace such as /left, got {namespace!r}")
    ns = "/" + namespace.strip().strip("/")
    if len(ns) > name_limit("namespace"):
        raise ValueError(
            f"namespace: {ns!r} ({len(ns)} characters) is too long: ROS 2 takes at most "
            f"{name_limit('namespace')} characters for a namespace"
        )
    try:
        validate_namespace(ns)
    except InvalidNamespaceException as exc:
        why = str(exc).splitlines()[0].removeprefix("Invalid namespace: ").rstrip(":")
        raise ValueError(
            f"namespace: expected /-separated names of letters, digits and underscores, none "
            f"starting with a digit (such as /left or /lab/left), got {namespace!r}: {why}"
        ) from None
    return ns


def suite_names(namespace: str) -> list[str]:
    """Every fully qualified node, service and topic name a suite in ``namespace`` creates (the
    recorder and
    the live view included), for :func:`check_suite_names`."""
    ns = namespace.rstrip("/")
    names = []
    for node in SUITE_NODES + ("bag_recorder", FOXGLOVE_VIEW):
        under = (
            NODE_SERVICES
            + tuple(s.name for s in SERVICES if s.node == node)
            + (LIFECYCLE_NAMES if node == PLANT_NODE else ())
        )
        names += [f"{ns}/{node}"] + [f"{ns}/{node}/{name}" for name in under]
    return names + [t.name if t.name.startswith("/") else f"{ns}/{t.name}" for t in TOPICS]


def check_suite_names(namespace: str) -> None:
    """ValueError unless every name a suite in ``namespace`` (fully qualified) creates fits ROS 2's
    limit, naming the longest one, the limit and the longest namespace that fits (checked before
    anything starts: a node that cannot create its services dies at start)."""
    longest = max(suite_names(namespace), key=len)
    limit = name_limit("topic")
    if len(longest) > limit:
        fits = len(namespace) - (len(longest) - limit)
        raise ValueError(
            f"namespace: {namespace!r} ({len(namespace)} characters) is too long for "
            "the suite: it "
            f"would create {longest} ({len(longest)} characters), over ROS 2's limit of {limit} "
            f"characters for a service or topic name; use a namespace of at most {fits} characters"
        )


def yaml_string(text: str) -> str:
    """``text`` as a YAML single-quoted scalar: what rcl's ``-p name:=value`` reads back as that
    very string."""
    return "'" + text.replace("'", "''") + "'"


def check_flag(name: str, value: object) -> bool:
    """A boolean launch argument: ``true``/``false`` (any case) or a bool; ValueError naming
    ``name`` otherwise."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text not in ("true", "false"):
        raise ValueError(f"{name}: expected true or false, got {value!r}")
    return text == "true"


def suite_arguments(
    params_file: str | Path | None = None,
    namespace: str = NAMESPACE,
    record: str | Path | None = None,
    storage: str = "mcap",
    manual_activation: object = False,
    plant_params_file: str | Path | None = None,
    profile: str = DEFAULT_PROFILE,
    foxglove_port: object = None,
) -> dict:
    """Every argument of a suite checked and normalised, before anything starts (``catheter_sim``
    and ``sim.launch.py`` alike; launch arguments arrive as strings and are taken as text, never
    evaluated).

    Returns
    -------
    dict
        ``params_file`` (Path), ``namespace`` (fully qualified), ``record`` (Path or None),
        ``storage``, ``manual_activation`` (bool), ``plant_params_file`` (Path or None),
        ``profile`` (the recorder's), ``foxglove_port`` (int, or None: no live view).

    Raises
    ------
    ValueError
        Naming the argument and what was expected: a parameter file that does not exist, a bad
        namespace (or one too long for the names the suite creates in it), an unknown storage, a
        flag that is not true/false.
    """
    params = Path(params_file) if params_file else default_parameters_path()
    if not params.is_file():
        raise ValueError(
            f"params_file: no such parameter file {params}; expected a ROS 2 parameter file "
            f"(YAML) such as {default_parameters_path()}"
        )
    plant = Path(plant_params_file) if plant_params_file else None
    if plant is not None and not plant.is_file():
        raise ValueError(f"plant_params_file: no such parameter file {plant}")
    if storage not in ("mcap", "sqlite3"):
        raise ValueError(f"storage: expected 'mcap' or 'sqlite3', got {storage!r}")
    if profile not in PROFILES:
        raise ValueError(f"profile: expected one of {', '.join(PROFILES)}, got {profile!r}")
    if foxglove_port in (None, ""):
        port = None
    else:
        try:
            port = int(str(foxglove_port))
        except ValueError:
            port = -1
        if not 0 <= port <= 65535:
            raise ValueError(
                "foxglove_port: expected a TCP port 0..65535 (0: any free one), got "
                f"{foxglove_port!r}"
            )
    ns = check_namespace(namespace)
    check_suite_names(ns)
    check_suite_parameter_files(params, ns, plant)  # every section reaches a suite node
    check_suite_limits(params, ns, plant)
    return {
        "profile": profile,
        "foxglove_port": port,
        "params_file": params,
        "namespace": ns,
        "record": Path(str(record)) if record not in (None, "") else None,
        "storage": storage,
        "manual_activation": check_flag("manual_activation", manual_activation),
        "plant_params_file": plant,
    }


def check_suite_limits(
    params_file: str | Path, namespace: str, plant_params_file: str | Path | None = None
) -> None:
    """Check that the commander's bounds the files give keep their margin below the drive's, before
    anything starts.

    The values are what the files give ``configuration_command`` and ``tendon_drive`` in
    ``namespace`` (fully qualified; ``plant_params_file`` after ``params_file`` for the drive),
    over the nodes' defaults; the rule is
    :func:`catheter_control.control.limits.check_drive_margin` (the running commander checks the
    live drive the same way).

    Raises
    ------
    ValueError
        Naming both values and the margin.
    """
    base = namespace.rstrip("/")
    commander = {
        **COMMANDER_DEFAULTS,
        **node_parameters(params_file, f"{base}/{CONFIGURATION_COMMAND}"),
    }
    drive = {**vars(SafetyLimits()), **node_parameters(params_file, f"{base}/{TENDON_DRIVE}")}
    if plant_params_file is not None:
        drive.update(node_parameters(plant_params_file, f"{base}/{TENDON_DRIVE}"))
    try:
        check_drive_margin(commander, drive)
    except ValueError as exc:
        raise ValueError(f"params_file: {exc}") from None


def suite_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of the suite: loopback-only discovery, a domain id for this run, and (when
    this package is not installed in a site directory, e.g. a source checkout) its own root on
    ``PYTHONPATH``, so that the nodes, which run with ``python -P`` (nothing from their working
    directory), run this very package."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 90)
    env.setdefault("PYTHONUNBUFFERED", "1")
    root = str(Path(catheter_control.__file__).resolve().parents[1])
    sites = {str(Path(p).resolve()) for p in site.getsitepackages() + [site.getusersitepackages()]}
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in sites and root not in paths:
        env["PYTHONPATH"] = os.pathsep.join([root] + paths)
    return env


def namespace_users(
    node, namespace: str, names: Iterable[str], cancelled: Callable[[], bool] | None = None
) -> list[str]:
    """The nodes called ``names`` in ``namespace`` on ``node``'s graph (fully qualified), read
    while discovery
    completes: at once when one is seen, else for
    :data:`~catheter_control.ros.graph.DISCOVERY_TIMEOUT`."""
    from catheter_control.ros.graph import fully_qualified, node_names_until

    wanted = {fully_qualified(name, namespace) for name in names}

    def inside(found: list[str]) -> list[str]:
        return [name for name in found if name in wanted]

    return inside(node_names_until(node, lambda found: bool(inside(found)), cancelled))


def check_namespace_free(
    namespace: str,
    env: dict[str, str],
    names: Iterable[str],
    cancelled: Callable[[], bool] | None = None,
) -> None:
    """NamespaceInUse (naming them) if a node of the suite, ``names``, is in ``namespace`` on the
    graph of ``env``'s ``ROS_DOMAIN_ID`` already (:func:`namespace_users`): another suite, or a
    node started by hand. A second suite there would start nodes of taken names and its lifecycle
    client would read the first suite's drive. Other nodes in the namespace (a client, a probe, a
    live view the suite does not start) are no conflict. Read by a hidden node on a context of its
    own."""
    import rclpy

    context = rclpy.Context()
    with suite_ros_environment(env):
        rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
        node = rclpy.create_node(
            f"_catheter_sim_{os.getpid()}",
            context=context,
            start_parameter_services=False,
            enable_rosout=False,
        )
    try:
        users = namespace_users(node, namespace, names, cancelled)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    if users:
        one = len(users) == 1
        raise NamespaceInUse(
            f"namespace {namespace} is in use: {', '.join(users)} {'is' if one else 'are'} on "
            f"the graph (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}); stop {'it' if one else 'them'} "
            f"or choose another --namespace"
        )


@contextlib.contextmanager
def suite_ros_environment(env: dict[str, str]) -> Iterator[None]:
    """This process's ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` as the suite's
    ``env`` while the
    block runs (rcl reads them when a context starts: create the suite's client inside)."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: env[k] for k in keys})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Suite:
    """The node processes of one simulated run, on a :class:`ProcessGroup`.

    Parameters
    ----------
    params_file : path, optional
        ROS 2 parameter file (default: the installed ``config/catheter.yaml``).
    namespace : str
        Namespace of every node.
    record : path, optional
        Record a bag there (``bag_recorder``), stopped last.
    storage : {"mcap", "sqlite3"}
        Bag storage.
    node_parameters : dict, optional
        Extra ``-p name:=value`` per node name.
    plant_params_file : path, optional
        A second parameter file for ``tendon_drive`` only, after ``params_file`` (its values win
        there): the simulated plant's "true" catheter (its ``catheter.tendon_zero_offsets``: the
        drive's encoder zero errors) and the sim backend's parameters.
    log_dir : path, optional
        Write each process's output to ``<log_dir>/<node>.log`` instead of this terminal.
    env : dict, optional
        Base environment (default ``os.environ``); see :func:`suite_environment`.
    manual_activation : bool
        Leave the managed ``tendon_drive`` unconfigured (default: :meth:`start` configures and
        activates it through its lifecycle services, as ``sim.launch.py`` does).
    activation_timeout : float
        Longest wait for the drive's lifecycle services and each transition [s].
    profile : {"full", "control", "compact"}
        The recorder's profile (``catheter_control.ros.recorder.PROFILES``).
    foxglove_port : int, optional
        Also run the ``foxglove_view`` live view on this port (0: any free one); None: no view.
    """

    def __init__(
        self,
        params_file: str | Path | None = None,
        namespace: str = NAMESPACE,
        record: str | Path | None = None,
        storage: str = "mcap",
        node_parameters: dict[str, dict[str, str]] | None = None,
        log_dir: str | Path | None = None,
        env: dict[str, str] | None = None,
        plant_params_file: str | Path | None = None,
        manual_activation: bool = False,
        activation_timeout: float = 30.0,
        profile: str = DEFAULT_PROFILE,
        foxglove_port: int | None = None,
    ) -> None:
        args = suite_arguments(
            params_file,
            namespace,
            record,
            storage,
            manual_activation,
            plant_params_file,
            profile,
            foxglove_port,
        )
        self.profile, self.foxglove_port = args["profile"], args["foxglove_port"]
        self.params_file, self.plant_params_file = args["params_file"], args["plant_params_file"]
        self.namespace, self.record, self.storage = (
            args["namespace"],
            args["record"],
            args["storage"],
        )
        self.manual_activation = args["manual_activation"]
        self.activation_timeout = float(activation_timeout)
        self.node_parameters = node_parameters or {}
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = suite_environment(env)
        self.group = ProcessGroup(self.env, self.log_dir)
        #: The suite's lifecycle client of the drive, from :meth:`start` to :meth:`stop` (its graph
        #: view too).
        self.client = None

    @property
    def processes(self) -> dict[str, subprocess.Popen]:
        """The running node processes, in start order."""
        return self.group.processes

    def command(self, node: str) -> list[str]:
        """The command line of ``node`` (``-P``: the working directory is not on its ``sys.path``,
        so nothing there
        is imported in place of a module of the package or its dependencies)."""
        cmd = [
            sys.executable,
            "-P",
            "-m",
            f"catheter_control.nodes.{node}",
            "--ros-args",
            "-r",
            f"__ns:={self.namespace}",
            "--params-file",
            str(self.params_file),
        ]
        if node == PLANT_NODE and self.plant_params_file is not None:
            # after the common file (the later file wins) and before any -p (which wins over both)
            cmd += ["--params-file", str(self.plant_params_file)]
        for name, value in self.node_parameters.get(node, {}).items():
            cmd += ["-p", f"{name}:={value}"]
        if node == "bag_recorder":
            # rcl reads a -p value as YAML: a path such as 2024 or true must stay a string
            cmd += [
                "-p",
                f"output:={yaml_string(str(self.record))}",
                "-p",
                f"storage:={yaml_string(self.storage)}",
                "-p",
                f"profile:={yaml_string(self.profile)}",
            ]
        if node == FOXGLOVE_VIEW:
            cmd += ["-p", f"port:={self.foxglove_port}"]
        return cmd

    def start(self, cancelled: Callable[[], bool] | None = None) -> "Suite":
        """Check that the namespace is free, start the recorder (if recording) and every node of
        :data:`NODES`, in that order, then configure and activate the managed ``tendon_drive``
        (unless ``manual_activation``).

        Parameters
        ----------
        cancelled : callable, optional
            A stop request (``catheter_sim``'s Ctrl-C): checked before each node starts and while
            the drive's answers are awaited; once true, :class:`StartInterrupted` is raised
            (:meth:`stop` what started).

        Raises
        ------
        NamespaceInUse
            If a node of the suite is in the namespace already (:func:`check_namespace_free`);
            nothing started.
        LifecycleError
            If the drive refused or failed a transition, or its services did not answer (the
            processes keep running: :meth:`stop` them).
        StartInterrupted
            If ``cancelled()`` became true.
        """
        from catheter_control.ros.lifecycle import (
            LifecycleClient,
        )  # rclpy only when a suite really starts

        cancelled = cancelled or (lambda: False)
        if self.client is None:
            with suite_ros_environment(
                self.env
            ):  # this process joins the suite's graph (domain, loopback)
                self.client = LifecycleClient(
                    self.node_name(PLANT_NODE), self.activation_timeout, cancelled
                )
        self.client.cancelled = cancelled
        try:
            self._start(cancelled)
        finally:
            self.client.cancelled = None  # from here on a stop request is the caller's to act on
        return self

    def _start(self, cancelled: Callable[[], bool]) -> None:
        from catheter_control.ros.lifecycle import LifecycleCancelled

        names = self.node_names()
        check_namespace_free(self.namespace, self.env, names, cancelled)
        for node in names:
            if cancelled():
                raise StartInterrupted("stopped while the suite started")
            self.group.start(node, self.command(node), shielded=True)
        if not self.manual_activation:
            try:
                self.activate()
            except LifecycleCancelled:
                raise StartInterrupted(
                    "stopped while the drive was configured and activated"
                ) from None

    def node_names(self) -> list[str]:
        """The nodes this suite starts, in start order: the recorder (if recording), :data:`NODES`,
        the live view
        (if asked for)."""
        return (
            (["bag_recorder"] if self.record else [])
            + list(NODES)
            + ([FOXGLOVE_VIEW] if self.foxglove_port is not None else [])
        )

    def activate(self) -> str:
        """Configure and activate ``<namespace>/tendon_drive`` through its lifecycle services; its
        new state."""
        if self.client is None:
            raise RuntimeError("activate: the suite is not started")
        return self.client.bring_up()

    def lost(self, timeout: float = 0.0) -> str | None:
        """Why the suite has no drive any more (``"<ns>/tendon_drive is finalized"``, ``"... left
        the graph"``),
        after waiting up to ``timeout`` [s] for news; None while it is unconfigured, inactive or
        active."""
        if self.client is None:
            time.sleep(timeout)
            return None
        why = self.client.lost(timeout)
        return None if why is None else f"{self.node_name(PLANT_NODE)} {why}"

    def node_name(self, node: str) -> str:
        """Fully qualified name of ``node`` in this suite."""
        return f"{self.namespace.rstrip('/')}/{node}"

    def failed(self) -> dict[str, int]:
        """Processes that have exited, with their exit codes."""
        return self.group.failed()

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """Stop every node (SIGINT, then SIGTERM, then SIGKILL), the recorder last; returns exit
        codes."""
        # Nodes in reverse start order, the recorder after them: the bag holds everything up to the
        # end.
        order = [n for n in reversed(list(self.processes)) if n != "bag_recorder"] + [
            "bag_recorder"
        ]
        try:
            return self.group.stop_all(order, timeout)
        finally:
            if self.client is not None:
                self.client.close()
                self.client = None

    def __enter__(self) -> "Suite":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _argument_parser() -> argparse.ArgumentParser:
    """``catheter_sim``'s command line."""
    parser = argparse.ArgumentParser(prog="catheter_sim", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)"
    )
    parser.add_argument(
        "--plant-params",
        metavar="FILE",
        help="a parameter file for tendon_drive only, after --params: the simulated plant's true "
        "catheter (catheter.*, its tendon_zero_offsets = the encoder zero errors) and "
        "sim parameters",
    )
    parser.add_argument(
        "--namespace", default=NAMESPACE, help=f"namespace of every node (default {NAMESPACE})"
    )
    parser.add_argument(
        "--record", metavar="PATH", help="record a rosbag2 bag of every topic there"
    )
    parser.add_argument(
        "--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)"
    )
    parser.add_argument(
        "--profile",
        choices=tuple(PROFILES),
        default=DEFAULT_PROFILE,
        help=f"what the bag keeps (default {DEFAULT_PROFILE}): "
        + "; ".join(f"{n}: {p.description}" for n, p in PROFILES.items()),
    )
    parser.add_argument(
        "--foxglove",
        metavar="PORT",
        nargs="?",
        type=int,
        const=8765,
        help="also run the foxglove_view live view on ws://127.0.0.1:PORT (default 8765; one port "
        "per namespace)",
    )
    parser.add_argument(
        "--manual-activation",
        action="store_true",
        help="leave the managed tendon_drive unconfigured (configure and activate it yourself "
        "through <namespace>/tendon_drive/change_state)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _argument_parser().parse_args(argv)
    try:
        suite = Suite(
            args.params,
            args.namespace,
            args.record,
            args.storage,
            plant_params_file=args.plant_params,
            manual_activation=args.manual_activation,
            profile=args.profile,
            foxglove_port=args.foxglove,
        )
    except ValueError as exc:
        print(f"catheter_sim: error: {exc}", file=sys.stderr)
        return 2
    from catheter_control.ros.start import (
        STOP as stop,
        request_stop,
    )  # kept from the console script's start

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    if stop.is_set():  # Ctrl-C while this module was imported: nothing started
        return 0
    status = 0
    try:
        suite.start(cancelled=stop.is_set)
    except NamespaceInUse as exc:  # nothing started
        print(f"catheter_sim: error: {exc}", file=sys.stderr)
        suite.stop()
        return 1
    except StartInterrupted:  # Ctrl-C while starting: the same clean stop as later on
        stop.set()
    except Exception as exc:  # noqa: BLE001 - the drive did not come up: nothing runs half-started
        print(f"catheter_sim: error: {exc}; stopping the suite", file=sys.stderr)
        suite.stop()
        return 1
    else:
        state = "unconfigured (--manual-activation)" if args.manual_activation else "active"
        print(
            f"catheter_sim: {', '.join(suite.processes)} in {suite.namespace} "
            f"(tendon_drive {state}); "
            f"ROS_DOMAIN_ID={suite.env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
            "Ctrl-C stops",
            flush=True,
        )
    while not stop.is_set():
        failed = suite.failed()
        if failed:
            print(
                f"catheter_sim: stopped unexpectedly: {failed}; stopping the suite",
                file=sys.stderr,
            )
            status = 1
            break
        lost = suite.lost(0.2)  # also the wait between two checks
        if lost is not None:
            print(f"catheter_sim: {lost}; stopping the suite", file=sys.stderr)
            status = 1
            break
    codes = suite.stop()
    print(
        f"catheter_sim: stopped ({', '.join(f'{n}: {c}' for n, c in codes.items())})", flush=True
    )
    return status or int(any(codes.values()))


if __name__ == "__main__":
    raise SystemExit(main())
