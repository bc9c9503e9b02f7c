"""``catheter_sim``: the whole node suite in simulation, with one command and no ``ros2 launch``.

::

    catheter_sim                              # default catheter, namespace /catheter
    catheter_sim --params my_catheter.yaml --record runs/today
    catheter_sim --plant-params true_catheter.yaml --record runs/excite   # a "true" catheter unlike the model

Every node runs as its own process (``python -m catheter_control.nodes.<node>``,
which works in a virtual environment and in a colcon install alike) with
``--ros-args -r __ns:=/catheter --params-file FILE``. Ctrl-C (or SIGTERM) stops
the nodes in reverse order and the recorder last, so the bag holds everything
up to the end and is closed whole. DDS discovery is kept on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``): a simulation must never talk to
a real robot. Without a ``ROS_DOMAIN_ID`` one is chosen for the run and printed.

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
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Callable, Iterable, Sequence

from catheter_control.model import default_parameters_path
from catheter_control.ros.interface import DEFAULT_NAMESPACE, FOXGLOVE_VIEW, SUITE_NODES
from catheter_control.ros.parameter_files import check_suite_parameter_files
from catheter_control.ros.recorder import DEFAULT_PROFILE, PROFILES

#: The simulated suite, in start order: the drive first (it publishes ``sim/true_shape``), then the camera
#: that turns it into ``vision/points``, then the estimators and the command node.
NODES = SUITE_NODES
NAMESPACE = DEFAULT_NAMESPACE
#: The node whose plant ``--plant-params`` parameterises (the sim backend of the drive).
PLANT_NODE = "tendon_drive"
#: Signals a stop sends, in order, each followed by a wait of the stop's timeout.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def check_namespace(namespace: str) -> str:
    """``namespace`` as a fully qualified ROS namespace (``left`` -> ``/left``), checked by rcl's own rules
    (``rclpy.validate_namespace``).

    Raises
    ------
    ValueError
        Unless it is ``/``-separated tokens of letters, digits and underscores, none starting with a digit,
        naming what was wrong.
    """
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    if not isinstance(namespace, str) or not namespace.strip():
        raise ValueError(f"namespace: expected a ROS namespace such as /left, got {namespace!r}")
    ns = "/" + namespace.strip().strip("/")
    try:
        validate_namespace(ns)
    except InvalidNamespaceException as exc:
        why = str(exc).splitlines()[0].removeprefix("Invalid namespace: ").rstrip(":")
        raise ValueError(f"namespace: expected /-separated names of letters, digits and underscores, none "
                         f"starting with a digit (such as /left or /lab/left), got {namespace!r}: {why}") from None
    return ns


def yaml_string(text: str) -> str:
    """``text`` as a YAML single-quoted scalar: what rcl's ``-p name:=value`` reads back as that very string."""
    return "'" + text.replace("'", "''") + "'"


def check_flag(name: str, value: object) -> bool:
    """A boolean launch argument: ``true``/``false`` (any case) or a bool; ValueError naming ``name`` otherwise."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text not in ("true", "false"):
        raise ValueError(f"{name}: expected true or false, got {value!r}")
    return text == "true"


def suite_arguments(params_file: str | Path | None = None, namespace: str = NAMESPACE,
                    record: str | Path | None = None, storage: str = "mcap", manual_activation: object = False,
                    plant_params_file: str | Path | None = None, profile: str = DEFAULT_PROFILE,
                    foxglove_port: object = None) -> dict:
    """Every argument of a suite checked and normalised, before anything starts (``catheter_sim`` and
    ``sim.launch.py`` alike; launch arguments arrive as strings and are taken as text, never evaluated).

    Returns
    -------
    dict
        ``params_file`` (Path), ``namespace`` (fully qualified), ``record`` (Path or None), ``storage``,
        ``manual_activation`` (bool), ``plant_params_file`` (Path or None), ``profile`` (the recorder's),
        ``foxglove_port`` (int, or None: no live view).

    Raises
    ------
    ValueError
        Naming the argument and what was expected: a parameter file that does not exist, a bad namespace,
        an unknown storage, a flag that is not true/false.
    """
    params = Path(params_file) if params_file else default_parameters_path()
    if not params.is_file():
        raise ValueError(f"params_file: no such parameter file {params}; expected a ROS 2 parameter file "
                         f"(YAML) such as {default_parameters_path()}")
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
            raise ValueError(f"foxglove_port: expected a TCP port 0..65535 (0: any free one), got {foxglove_port!r}")
    check_suite_parameter_files(params, check_namespace(namespace), plant)  # every section reaches a suite node
    return {"profile": profile, "foxglove_port": port, "params_file": params, "namespace": check_namespace(namespace),
            "record": Path(str(record)) if record not in (None, "") else None, "storage": storage,
            "manual_activation": check_flag("manual_activation", manual_activation), "plant_params_file": plant}


def suite_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of the suite: loopback-only discovery and a domain id for this run."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 90)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


class ProcessGroup:
    """Named child processes, started one by one and stopped in order.

    Every child runs in its own session, so a terminal's Ctrl-C reaches only
    this process, which then stops the children in the order it chooses; and
    it gets SIGTERM when this process dies, even by SIGKILL (Linux), so no
    drive is left running. A stop sends SIGINT (the nodes' clean shutdown),
    then SIGTERM, then SIGKILL, waiting ``timeout`` after each.

    Parameters
    ----------
    env : dict, optional
        Environment of every child unless :meth:`start` is given one (default ``os.environ``).
    log_dir : path, optional
        Write each child's output (stdout and stderr) to ``<log_dir>/<name>.log``;
        None: the children write to this process's terminal.
    stdin : int or file, optional
        The children's standard input, as ``subprocess.Popen`` takes it
        (None: inherited; ``subprocess.DEVNULL`` for unattended runs).

    Examples
    --------
    >>> with ProcessGroup(suite_environment(), log_dir="logs") as group:  # doctest: +SKIP
    ...     group.start("shape", [sys.executable, "-m", "catheter_control.nodes.shape"])
    ...     group.check()
    """

    def __init__(self, env: dict[str, str] | None = None, log_dir: str | Path | None = None,
                 stdin: int | IO | None = None) -> None:
        self.env = dict(os.environ if env is None else env)
        self.log_dir = Path(log_dir) if log_dir else None
        self.stdin = stdin
        #: The running children (started and not stopped yet), in start order.
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, IO] = {}
        self._log_paths: dict[str, Path] = {}

    def start(self, name: str, command: Sequence[str], env: dict[str, str] | None = None) -> subprocess.Popen:
        """Start ``command`` as the child ``name``.

        Parameters
        ----------
        name : str
            Unique among the running children; names its log file.
        command : sequence of str
            The program and its arguments.
        env : dict, optional
            Its environment (default: the group's).

        Returns
        -------
        subprocess.Popen

        Raises
        ------
        ValueError
            If a child called ``name`` is running already.
        """
        if name in self.processes:
            raise ValueError(f"name: a process called {name!r} is running already")
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            path = self.log_dir / f"{name}.log"
            out = open(path, "w")
            self._logs[name], self._log_paths[name] = out, path
        _prepare_parent_death_signal()  # resolved here: the forked child only makes one call
        try:
            process = subprocess.Popen(list(command), env=self.env if env is None else env, stdin=self.stdin,
                                       stdout=out, stderr=subprocess.STDOUT if out else None,
                                       start_new_session=True, preexec_fn=_die_with_parent)
        except BaseException:
            if out is not None:
                self._logs.pop(name).close()
            raise
        self.processes[name] = process
        return process

    def pid(self, name: str) -> int:
        """Process id of the running child ``name``."""
        return self.processes[name].pid

    def failed(self) -> dict[str, int]:
        """Children that have exited on their own, with their exit codes."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}

    def check(self) -> None:
        """Raise RuntimeError naming the first child that has exited, with the end of its log.

        Raises
        ------
        RuntimeError
            If a running child has exited.
        """
        for name, code in self.failed().items():
            tail = self.log_tail(name)
            raise RuntimeError(f"{name} exited with {code}" + (f":\n{tail}" if tail else ""))

    def log_tail(self, name: str, lines: int = 20) -> str:
        """The last ``lines`` lines of the log of ``name`` ('' without a log file)."""
        path = self._log_paths.get(name)
        if path is None:
            return ""
        if name in self._logs:
            self._logs[name].flush()
        text = path.read_text(errors="replace")
        return "\n".join(text.splitlines()[-lines:])

    def stop(self, name: str, timeout: float = 10.0) -> int:
        """Stop the child ``name`` (SIGINT, SIGTERM, SIGKILL, ``timeout`` [s] after each); returns its exit code."""
        process = self.processes.pop(name)
        try:
            for sig in STOP_SIGNALS:
                if process.poll() is not None:
                    break
                process.send_signal(sig)
                try:
                    process.wait(timeout)
                except subprocess.TimeoutExpired:
                    continue
            return process.wait()
        finally:
            log = self._logs.pop(name, None)
            if log is not None:
                log.close()

    def stop_all(self, order: Iterable[str] | None = None, timeout: float = 10.0) -> dict[str, int]:
        """Stop every running child, in ``order`` (default: reverse start order), then any not named there.

        Returns
        -------
        dict
            Exit code per child, in the order they were stopped.
        """
        names = [n for n in (reversed(list(self.processes)) if order is None else order) if n in self.processes]
        names += [n for n in reversed(list(self.processes)) if n not in names]
        return {name: self.stop(name, timeout) for name in names}

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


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
        A second parameter file for ``tendon_drive`` only, after ``params_file`` (its values win there): the
        simulated plant's "true" catheter (its ``catheter.tendon_zero_offsets``: the drive's encoder zero
        errors) and the sim backend's parameters.
    log_dir : path, optional
        Write each process's output to ``<log_dir>/<node>.log`` instead of this terminal.
    env : dict, optional
        Base environment (default ``os.environ``); see :func:`suite_environment`.
    manual_activation : bool
        Leave the managed ``tendon_drive`` unconfigured (default: :meth:`start` configures and activates it
        through its lifecycle services, as ``sim.launch.py`` does).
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
        args = suite_arguments(params_file, namespace, record, storage, manual_activation, plant_params_file,
                               profile, foxglove_port)
        self.profile, self.foxglove_port = args["profile"], args["foxglove_port"]
        self.params_file, self.plant_params_file = args["params_file"], args["plant_params_file"]
        self.namespace, self.record, self.storage = args["namespace"], args["record"], args["storage"]
        self.manual_activation = args["manual_activation"]
        self.activation_timeout = float(activation_timeout)
        self.node_parameters = node_parameters or {}
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = suite_environment(env)
        self.group = ProcessGroup(self.env, self.log_dir)

    @property
    def processes(self) -> dict[str, subprocess.Popen]:
        """The running node processes, in start order."""
        return self.group.processes

    def command(self, node: str) -> list[str]:
        """The command line of ``node``."""
        cmd = [sys.executable, "-m", f"catheter_control.nodes.{node}", "--ros-args", "-r", f"__ns:={self.namespace}",
               "--params-file", str(self.params_file)]
        if node == PLANT_NODE and self.plant_params_file is not None:
            # after the common file (the later file wins) and before any -p (which wins over both)
            cmd += ["--params-file", str(self.plant_params_file)]
        for name, value in self.node_parameters.get(node, {}).items():
            cmd += ["-p", f"{name}:={value}"]
        if node == "bag_recorder":
            # rcl reads a -p value as YAML: a path such as 2024 or true must stay a string
            cmd += ["-p", f"output:={yaml_string(str(self.record))}", "-p", f"storage:={yaml_string(self.storage)}",
                    "-p", f"profile:={yaml_string(self.profile)}"]
        if node == FOXGLOVE_VIEW:
            cmd += ["-p", f"port:={self.foxglove_port}"]
        return cmd

    def start(self) -> "Suite":
        """Start the recorder (if recording) and every node of :data:`NODES`, in that order, then configure and
        activate the managed ``tendon_drive`` (unless ``manual_activation``).

        Raises
        ------
        LifecycleError
            If the drive refused or failed a transition, or its services did not answer (the processes keep
            running: :meth:`stop` them).
        """
        names = (["bag_recorder"] if self.record else []) + list(NODES) + \
            ([FOXGLOVE_VIEW] if self.foxglove_port is not None else [])
        for node in names:
            self.group.start(node, self.command(node))
        if not self.manual_activation:
            self.activate()
        return self

    def activate(self) -> str:
        """Configure and activate ``<namespace>/tendon_drive`` through its lifecycle services; its new state."""
        from catheter_control.ros.lifecycle import LifecycleClient  # rclpy only when a suite really starts

        # this process joins the suite's graph: its domain, loopback only (read when the client's context starts)
        keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
        saved = {k: os.environ.get(k) for k in keys}
        os.environ.update({k: self.env[k] for k in keys})
        try:
            with LifecycleClient(self.node_name(PLANT_NODE), self.activation_timeout) as client:
                return client.bring_up()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def node_name(self, node: str) -> str:
        """Fully qualified name of ``node`` in this suite."""
        return f"{self.namespace.rstrip('/')}/{node}"

    def failed(self) -> dict[str, int]:
        """Processes that have exited, with their exit codes."""
        return self.group.failed()

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """Stop every node (SIGINT, then SIGTERM, then SIGKILL), the recorder last; returns exit codes."""
        # Nodes in reverse start order, the recorder after them: the bag holds everything up to the end.
        order = [n for n in reversed(list(self.processes)) if n != "bag_recorder"] + ["bag_recorder"]
        return self.group.stop_all(order, timeout)

    def __enter__(self) -> "Suite":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


_PRCTL: Callable[..., int] | None = None


def _prepare_parent_death_signal() -> None:
    """Resolve libc's ``prctl`` in this process, so that the forked child imports and loads nothing."""
    global _PRCTL
    if _PRCTL is None:
        try:
            import ctypes

            _PRCTL = ctypes.CDLL("libc.so.6", use_errno=True).prctl
        except (OSError, AttributeError):  # not Linux: the parent's own stop() is all there is
            _PRCTL = _no_prctl


def _no_prctl(*_args) -> int:
    return 0


def _die_with_parent() -> None:
    """In the child: SIGTERM when the parent dies, even by SIGKILL (Linux), so no drive is left running."""
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="catheter_sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)")
    parser.add_argument("--plant-params", metavar="FILE",
                        help="a parameter file for tendon_drive only, after --params: the simulated plant's true "
                             "catheter (catheter.*, its tendon_zero_offsets = the encoder zero errors) and sim parameters")
    parser.add_argument("--namespace", default=NAMESPACE, help=f"namespace of every node (default {NAMESPACE})")
    parser.add_argument("--record", metavar="PATH", help="record a rosbag2 bag of every topic there")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    parser.add_argument("--profile", choices=tuple(PROFILES), default=DEFAULT_PROFILE,
                        help=f"what the bag keeps (default {DEFAULT_PROFILE}): " +
                             "; ".join(f"{n}: {p.description}" for n, p in PROFILES.items()))
    parser.add_argument("--foxglove", metavar="PORT", nargs="?", type=int, const=8765,
                        help="also run the foxglove_view live view on ws://127.0.0.1:PORT (default 8765; one port "
                             "per namespace)")
    parser.add_argument("--manual-activation", action="store_true",
                        help="leave the managed tendon_drive unconfigured (configure and activate it yourself "
                             "through <namespace>/tendon_drive/change_state)")
    args = parser.parse_args(argv)
    try:
        suite = Suite(args.params, args.namespace, args.record, args.storage, plant_params_file=args.plant_params,
                      manual_activation=args.manual_activation, profile=args.profile, foxglove_port=args.foxglove)
    except ValueError as exc:
        print(f"catheter_sim: error: {exc}", file=sys.stderr)
        return 2
    stop = {"now": False}

    def request_stop(*_):
        stop["now"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    try:
        suite.start()
    except Exception as exc:  # noqa: BLE001 - the drive did not come up: nothing runs half-started
        print(f"catheter_sim: error: {exc}; stopping the suite", file=sys.stderr)
        suite.stop()
        return 1
    state = "unconfigured (--manual-activation)" if args.manual_activation else "active"
    print(f"catheter_sim: {', '.join(suite.processes)} in {suite.namespace} (tendon_drive {state}); "
          f"ROS_DOMAIN_ID={suite.env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; Ctrl-C stops",
          flush=True)
    status = 0
    while not stop["now"]:
        failed = suite.failed()
        if failed:
            print(f"catheter_sim: stopped unexpectedly: {failed}; stopping the suite", file=sys.stderr)
            status = 1
            break
        time.sleep(0.2)
    codes = suite.stop()
    print(f"catheter_sim: stopped ({', '.join(f'{n}: {c}' for n, c in codes.items())})", flush=True)
    return status or int(any(codes.values()))


if __name__ == "__main__":
    raise SystemExit(main())
