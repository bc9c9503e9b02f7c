"""Fault kinds of the node processes: kill -9 and restart in the launched suite, stop signals, a
second SIGINT; issue 16: a second node of one name, a namespace in use, a finalized drive, a
namespace too long for the suite's names, Ctrl-C while starting, modules in the working directory.

Mostly slow kinds (``make faults`` only). The documented behaviour they assert:

* :class:`~catheter_control.tools.launcher.Suite` does not supervise: when a
  node is killed the others keep running, and the node restarted with its
  own command line (``Suite.command``) joins again;
* ``catheter_sim`` (the launcher's ``main``) stops the whole suite when a node
  dies, every other node cleanly (exit 0), and exits 1 naming the dead node:
  a half suite (e.g. a drive without its command node) must not run on;
* SIGINT and SIGTERM stop every node with exit 0, no traceback and no ERROR
  log (:func:`catheter_control.ros.runner.run`; ``bag_recorder`` has its own
  main); a second SIGINT during the shutdown changes nothing;
* a node whose fully qualified name is on the graph already refuses to start (exit 1, one line),
  and
  ``catheter_sim`` refuses a namespace where a node of its suite runs (exit 1, nothing started) and
  stops the suite (exit 1) when the drive is finalized;
* SIGINT at any moment of start-up (``catheter_sim`` importing, its nodes importing, a console
  script
  importing) stops cleanly: exit 0, no traceback, every child stopped;
* nothing is imported from the working directory of ``catheter_sim``'s nodes or a console script.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy

from catheter_control.tools.launcher import NODES, Suite, yaml_string

ALL_NODES = NODES + ("bag_recorder",)
NAMESPACE = "/process_faults"


def env_for_run() -> dict[str, str]:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")


class Graph:
    """A probe node that watches which nodes are up (in this run's ROS domain)."""

    def __init__(self, env: dict[str, str]) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("process_fault_probe", context=self.context)

    def up(self) -> set[str]:
        return {name for name, ns in self.node.get_node_names_and_namespaces() if ns == NAMESPACE}

    def wait(self, condition, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition(self.up()):
                return True
            time.sleep(0.2)
        return condition(self.up())

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    env = env_for_run()
    running = Suite(
        namespace=NAMESPACE,
        record=tmp_path_factory.mktemp("bag") / "bag",
        log_dir=tmp_path_factory.mktemp("logs"),
        env=env,
    ).start()
    graph = Graph(running.env)
    try:
        assert graph.wait(lambda up: set(ALL_NODES) <= up), f"suite did not come up: {graph.up()}"
        yield running, graph
    finally:
        graph.close()
        running.stop()


@pytest.mark.slow_fault
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            n, marks=pytest.mark.fault("processes", f"kill -9 and restart of " f"{n}"), id=n
        )
        for n in ALL_NODES
    ],
)
def test_kill_9_and_restart_of_a_node_leaves_the_others_running(suite, name):
    running, graph = suite
    others = [n for n in running.processes if n != name]
    os.kill(running.group.pid(name), signal.SIGKILL)
    assert running.group.stop(name) == -signal.SIGKILL  # reaped
    assert graph.wait(lambda up: name not in up, 30.0)
    assert all(running.processes[n].poll() is None for n in others), running.failed()
    command = running.command(name)
    if (
        name == "bag_recorder"
    ):  # the killed bag stays as it is (a recorder never writes into an existing bag)
        killed = running.record
        assert any(f.stat().st_size > 0 for f in killed.glob("*.mcap")), list(killed.iterdir())
        # Suite.command gives the path YAML-quoted (yaml_string): the bare path never matched, and
        # the restarted recorder was refused the existing bag
        command = [
            f"output:={yaml_string(f'{killed}_restarted')}" if a.startswith("output:=") else a
            for a in command
        ]
    running.group.start(name, command)
    assert graph.wait(lambda up: set(ALL_NODES) <= up), f"{name} did not come back: {graph.up()}"
    assert running.failed() == {}, {n: running.group.log_tail(n) for n in running.failed()}


@pytest.mark.slow_fault
@pytest.mark.fault("processes", "a node dies under catheter_sim")
def test_catheter_sim_stops_the_suite_when_a_node_dies(tmp_path):
    env = env_for_run()
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "catheter_control.tools.launcher",
            "--namespace",
            NAMESPACE + "_sim",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    graph = Graph(env)
    try:
        ok = graph.wait(
            lambda _: set(NODES)
            <= {
                n
                for n, ns in graph.node.get_node_names_and_namespaces()
                if ns == NAMESPACE + "_sim"
            }
        )
        assert ok, "catheter_sim did not come up"
        children = subprocess.run(
            ["pgrep", "-P", str(sim.pid), "-f", "catheter_control.nodes.shape"],
            capture_output=True,
            text=True,
        ).stdout.split()
        assert len(children) == 1
        os.kill(int(children[0]), signal.SIGKILL)
        out, err = sim.communicate(timeout=90)
    finally:
        graph.close()
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
    assert sim.returncode == 1
    assert "catheter_sim: stopped unexpectedly: {'shape': -9}; stopping the suite" in err
    assert (
        "catheter_sim: stopped (configuration_command: 0, shape: -9, slack_estimator: 0, "
        "sim_camera: 0, "
        "tendon_drive: 0)"
    ) in out


def _start_alone(name: str, tmp_path) -> tuple[subprocess.Popen, Graph]:
    env = env_for_run()
    extra = ["-p", f"output:={tmp_path / 'bag'}"] if name == "bag_recorder" else []
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            f"catheter_control.nodes.{name}",
            "--ros-args",
            "-r",
            f"__ns:={NAMESPACE}_alone",
            *extra,
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    graph = Graph(env)
    up = graph.wait(
        lambda _: name
        in {
            n for n, ns in graph.node.get_node_names_and_namespaces() if ns == NAMESPACE + "_alone"
        }
    )
    if not up:
        proc.kill()
        graph.close()
        pytest.fail(f"{name} did not start: {proc.communicate()[1][-2000:]}")
    return proc, graph


SIGNALS = [
    pytest.param(
        n, s, marks=pytest.mark.fault("processes", f"{s.name} to {n}"), id=f"{n}-{s.name}"
    )
    for n in ALL_NODES
    for s in (signal.SIGINT, signal.SIGTERM)
]


@pytest.mark.slow_fault
@pytest.mark.parametrize("name, sig", SIGNALS)
def test_a_stop_signal_ends_the_node_cleanly(name, sig, tmp_path):
    proc, graph = _start_alone(name, tmp_path)
    graph.close()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=20)  # a bound on a hang, not a performance figure
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "ERROR" not in err, err
    if name == "bag_recorder":
        assert (tmp_path / "bag" / "metadata.yaml").is_file()


@pytest.mark.slow_fault
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            n,
            marks=pytest.mark.fault("processes", f"second SIGINT during the " f"shutdown of {n}"),
            id=n,
        )
        for n in ALL_NODES
    ],
)
def test_a_second_sigint_during_shutdown_changes_nothing(name, tmp_path):
    proc, graph = _start_alone(name, tmp_path)
    graph.close()
    proc.send_signal(signal.SIGINT)
    time.sleep(0.02)  # inside the shutdown (it takes longer than this)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "ERROR" not in err, err
    if name == "bag_recorder":
        assert (tmp_path / "bag" / "metadata.yaml").is_file()


# --- issue 16: one node per name, one suite per namespace, a finalized drive, long names, Ctrl-C
# at start, cwd ---


def _nodes_in(graph: Graph, namespace: str) -> list[str]:
    return [n for n, ns in graph.node.get_node_names_and_namespaces() if ns == namespace]


@contextlib.contextmanager
def _running_alone(name: str, tmp_path):
    """``name`` started alone in ``<NAMESPACE>_alone`` (:func:`_start_alone`), stopped
    afterwards."""
    first, graph = _start_alone(name, tmp_path)
    try:
        yield first, graph
    finally:
        graph.close()
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=30)


def _importing_rclpy(pid: int) -> bool:
    """Whether ``pid`` has loaded rcl (its node module's imports have begun; /proc's maps)."""
    try:
        with open(f"/proc/{pid}/maps") as maps:
            return "librcl.so" in maps.read()
    except (FileNotFoundError, ProcessLookupError):
        return False


def _wait(condition, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


@pytest.mark.slow_fault
@pytest.mark.parametrize(
    "name, addressed",
    [
        pytest.param(
            n, False, marks=pytest.mark.fault("processes", f"a second {n} in a namespace"), id=n
        )
        for n in ("tendon_drive", "configuration_command")
    ]
    + [
        pytest.param(
            "configuration_command",
            True,
            id="configuration_command-by-a-rule-addressed-to-it",
            marks=pytest.mark.fault(
                "processes",
                "a second node put in the namespace by a rule addressed to " "it (name:__ns:=)",
            ),
        )
    ],
)
def test_a_node_whose_name_is_on_the_graph_refuses_to_start(name, addressed, tmp_path):
    """Issue 16 §2: a second drive answered the first one's e-stop and shared its /diagnostics
    name. Was too: the
    check ignored rules addressed to the node by name (``configuration_command:__ns:=/x``)."""
    with _running_alone(name, tmp_path) as (first, graph):
        rule = f"{name + ':' if addressed else ''}__ns:={NAMESPACE}_alone"
        second = subprocess.run(
            [sys.executable, "-m", f"catheter_control.nodes.{name}", "--ros-args", "-r", rule],
            env=env_for_run(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert second.returncode == 1, second.stderr
        assert second.stderr.strip() == (
            f"{name}: error: a node {NAMESPACE}_alone/{name} is on the graph already "
            f"(ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}); refusing to start a "
            f"second one"
        ), second.stderr
        assert first.poll() is None and _nodes_in(graph, NAMESPACE + "_alone").count(name) == 1


@pytest.mark.slow_fault
@pytest.mark.fault("processes", "a second catheter_sim in a namespace in use")
def test_catheter_sim_refuses_a_namespace_in_use(tmp_path):
    """Issue 16 §2: the second suite's lifecycle client read the first suite's drive ("tendon_drive
    active")."""
    with _running_alone("slack_estimator", tmp_path) as (_, graph):
        sim = subprocess.run(
            [
                sys.executable,
                "-m",
                "catheter_control.tools.launcher",
                "--namespace",
                NAMESPACE + "_alone",
            ],
            env=env_for_run(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert sim.returncode == 1, sim.stderr
        assert sim.stderr.strip() == (
            f"catheter_sim: error: namespace {NAMESPACE}_alone is in use: "
            f"{NAMESPACE}_alone/slack_estimator is on the graph (ROS_DOMAIN_ID="
            f"{os.environ['ROS_DOMAIN_ID']}); stop it or choose another --namespace"
        )
        assert sim.stdout == ""  # nothing started
        assert _nodes_in(graph, NAMESPACE + "_alone") == ["slack_estimator"]


@pytest.mark.slow_fault
@pytest.mark.fault("processes", "the drive finalized under catheter_sim")
def test_catheter_sim_stops_the_suite_when_the_drive_is_finalized():
    """Issue 16 §2: a finalized drive stays alive as a process; the suite ran on without a
    drive."""
    from catheter_control.ros.lifecycle import LifecycleClient

    env = env_for_run()
    namespace = NAMESPACE + "_final"
    sim = subprocess.Popen(
        [sys.executable, "-m", "catheter_control.tools.launcher", "--namespace", namespace],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert sim.stdout.readline().startswith(
            "catheter_sim: tendon_drive,"
        ), "catheter_sim did not come up"
        with LifecycleClient(f"{namespace}/tendon_drive", timeout=60.0) as drive:
            assert drive.transition("shutdown") == "finalized"
        out, err = sim.communicate(timeout=90)
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
    assert sim.returncode == 1, err
    assert f"catheter_sim: {namespace}/tendon_drive is finalized; stopping the suite" in err
    assert (
        "catheter_sim: stopped (configuration_command: 0, shape: 0, slack_estimator: 0, "
        "sim_camera: 0, "
        "tendon_drive: 0)"
    ) in out
    assert "Traceback" not in err


@pytest.mark.fault("processes", "catheter_sim with a 200-character namespace")
def test_catheter_sim_refuses_a_namespace_too_long_for_its_names():
    """Issue 16 §4: the namespace passed its check and configuration_command died with
    InvalidServiceNameException."""
    sim = subprocess.run(
        [sys.executable, "-m", "catheter_control.tools.launcher", "--namespace", "/" + "a" * 199],
        env=env_for_run(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert sim.returncode == 2 and sim.stdout == "", sim.stderr
    (line,) = sim.stderr.strip().splitlines()
    assert (
        line.startswith("catheter_sim: error: namespace: ")
        and "characters" in line
        and "Traceback" not in line
    )


def _terminal_sigint() -> None:
    """In a child: SIGINT as a terminal's shell leaves it (default), even when pytest runs with it
    ignored (a
    background job), so that a SIGINT during the child's start-up is what it is for a user."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _script(name: str) -> str:
    """The console script ``name`` of this environment (``ros2 run`` runs the same file)."""
    return os.path.join(os.path.dirname(sys.executable), name)


@pytest.mark.slow_fault
@pytest.mark.parametrize(
    "moment",
    [
        pytest.param(
            "catheter_sim imports",
            marks=pytest.mark.fault("processes", "Ctrl-C while catheter_sim imports"),
            id="launcher",
        ),
        pytest.param(
            "nodes import",
            marks=pytest.mark.fault("processes", "Ctrl-C while catheter_sim's nodes start"),
            id="nodes",
        ),
    ],
)
def test_ctrl_c_while_catheter_sim_starts_stops_every_child_cleanly(moment):
    """Issue 16 §4: KeyboardInterrupt tracebacks and exit 1. A Ctrl-C stop, at any moment, exits 0
    (as after
    the start) with every child stopped."""
    sim = subprocess.Popen(
        [_script("catheter_sim"), "--namespace", NAMESPACE + "_ctrlc"],
        env=env_for_run(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_terminal_sigint,
    )
    children: list[str] = []
    try:

        def started() -> bool:  # the first children exist and are inside their imports
            children[:] = subprocess.run(
                ["pgrep", "-P", str(sim.pid)], capture_output=True, text=True
            ).stdout.split()
            return len(children) >= 2 and all(_importing_rclpy(int(c)) for c in children)

        ready = (
            (lambda: _importing_rclpy(sim.pid)) if moment == "catheter_sim imports" else started
        )
        assert (
            _wait(lambda: ready() or sim.poll() is not None) and sim.poll() is None
        ), "catheter_sim did not start"
        sim.send_signal(
            signal.SIGINT
        )  # what a terminal's Ctrl-C sends (the nodes run in their own sessions)
        out, err = sim.communicate(timeout=120)
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
    assert sim.returncode == 0, out + err
    assert "Traceback" not in out + err and "KeyboardInterrupt" not in out + err, out + err
    assert all(not os.path.exists(f"/proc/{c}") for c in children), children


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            n,
            marks=pytest.mark.fault("processes", f"SIGINT while {n} starts " f"(console script)"),
            id=n,
        )
        for n in ALL_NODES
    ],
)
def test_sigint_while_a_console_script_starts_ends_it_cleanly(name, tmp_path):
    """Issue 16 §4: a node interrupted before it spins (its imports, its __init__) ended with a
    traceback."""
    extra = ["-p", f"output:={tmp_path / 'bag'}"] if name == "bag_recorder" else []
    proc = subprocess.Popen(
        [_script(name), "--ros-args", "-r", f"__ns:={NAMESPACE}_early", *extra],
        env=env_for_run(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_terminal_sigint,
    )
    # once its node module is being imported (before: Python's own start-up, not the node's)
    assert _wait(
        lambda: _importing_rclpy(proc.pid) or proc.poll() is not None
    ), "the node did not start"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


SHADOW = (
    "import pathlib\npathlib.Path({marker!r}).write_text('imported from the working directory')\n"
)


@pytest.mark.fault(
    "processes", "a catheter_control package in the working directory of catheter_sim's nodes"
)
def test_the_suites_nodes_do_not_import_from_the_working_directory(tmp_path):
    """Issue 16 §4: ``python -m`` put the cwd on sys.path, so a module there could be imported by a
    node."""
    cwd, marker = tmp_path / "cwd", tmp_path / "marker"
    (cwd / "catheter_control").mkdir(parents=True)
    (cwd / "catheter_control" / "__init__.py").write_text(SHADOW.format(marker=str(marker)))
    (cwd / "numpy.py").write_text(SHADOW.format(marker=str(marker)))
    suite = Suite(namespace=NAMESPACE + "_cwd", env=env_for_run())
    proc = subprocess.Popen(
        suite.command("shape"),
        cwd=cwd,
        env=suite.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    graph = Graph(suite.env)
    try:
        up = graph.wait(
            lambda _: "shape" in _nodes_in(graph, NAMESPACE + "_cwd") or proc.poll() is not None
        )
    finally:
        graph.close()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert not marker.exists(), err
    assert up and proc.returncode == 0, err


@pytest.mark.fault(
    "processes", "a catheter_control package in the working directory of a console script"
)
def test_a_console_script_does_not_import_from_the_working_directory(tmp_path):
    cwd, marker = tmp_path / "cwd", tmp_path / "marker"
    (cwd / "catheter_control").mkdir(parents=True)
    (cwd / "catheter_control" / "__init__.py").write_text(SHADOW.format(marker=str(marker)))
    proc = subprocess.Popen(
        [_script("shape"), "--ros-args", "-r", f"__ns:={NAMESPACE}_cwd_script"],
        cwd=cwd,
        env=env_for_run(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert _wait(lambda: _importing_rclpy(proc.pid) or proc.poll() is not None)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert not marker.exists(), err
    assert proc.returncode == 0 and "Traceback" not in err, err
