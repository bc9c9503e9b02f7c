"""Fault kinds of the node processes: kill -9 and restart in the launched suite, stop signals, a second SIGINT.

Slow kinds (``make faults`` only). The documented behaviour they assert:

* :class:`~catheter_control.tools.launcher.Suite` does not supervise: when a
  node is killed the others keep running, and the node restarted with its
  own command line (``Suite.command``) joins again;
* ``catheter_sim`` (the launcher's ``main``) stops the whole suite when a node
  dies, every other node cleanly (exit 0), and exits 1 naming the dead node:
  a half suite (e.g. a drive without its command node) must not run on;
* SIGINT and SIGTERM stop every node with exit 0, no traceback and no ERROR
  log (:func:`catheter_control.ros.runner.run`; ``bag_recorder`` has its own
  main); a second SIGINT during the shutdown changes nothing.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy

from catheter_control.tools.launcher import NODES, Suite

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
    running = Suite(namespace=NAMESPACE, record=tmp_path_factory.mktemp("bag") / "bag",
                    log_dir=tmp_path_factory.mktemp("logs"), env=env).start()
    graph = Graph(running.env)
    try:
        assert graph.wait(lambda up: set(ALL_NODES) <= up), f"suite did not come up: {graph.up()}"
        yield running, graph
    finally:
        graph.close()
        running.stop()


@pytest.mark.slow_fault
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.fault("processes", f"kill -9 and restart of "
                                                                           f"{n}"), id=n) for n in ALL_NODES])
def test_kill_9_and_restart_of_a_node_leaves_the_others_running(suite, name):
    running, graph = suite
    others = [n for n in running.processes if n != name]
    os.kill(running.group.pid(name), signal.SIGKILL)
    assert running.group.stop(name) == -signal.SIGKILL  # reaped
    assert graph.wait(lambda up: name not in up, 30.0)
    assert all(running.processes[n].poll() is None for n in others), running.failed()
    command = running.command(name)
    if name == "bag_recorder":  # the killed bag stays as it is (a recorder never writes into an existing bag)
        killed = running.record
        assert any(f.stat().st_size > 0 for f in killed.glob("*.mcap")), list(killed.iterdir())
        command = [f"output:={killed}_restarted" if a == f"output:={killed}" else a for a in command]
    running.group.start(name, command)
    assert graph.wait(lambda up: set(ALL_NODES) <= up), f"{name} did not come back: {graph.up()}"
    assert running.failed() == {}, {n: running.group.log_tail(n) for n in running.failed()}


@pytest.mark.slow_fault
@pytest.mark.fault("processes", "a node dies under catheter_sim")
def test_catheter_sim_stops_the_suite_when_a_node_dies(tmp_path):
    env = env_for_run()
    sim = subprocess.Popen([sys.executable, "-m", "catheter_control.tools.launcher", "--namespace", NAMESPACE + "_sim"],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    graph = Graph(env)
    try:
        ok = graph.wait(lambda _: set(NODES) <= {n for n, ns in graph.node.get_node_names_and_namespaces()
                                                 if ns == NAMESPACE + "_sim"})
        assert ok, "catheter_sim did not come up"
        children = subprocess.run(["pgrep", "-P", str(sim.pid), "-f", "catheter_control.nodes.shape"],
                                  capture_output=True, text=True).stdout.split()
        assert len(children) == 1
        os.kill(int(children[0]), signal.SIGKILL)
        out, err = sim.communicate(timeout=90)
    finally:
        graph.close()
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
    assert sim.returncode == 1
    assert "catheter_sim: stopped unexpectedly: {'shape': -9}; stopping the suite" in err
    assert ("catheter_sim: stopped (configuration_command: 0, shape: -9, slack_estimator: 0, sim_camera: 0, "
            "tendon_drive: 0)") in out


def _start_alone(name: str, tmp_path) -> tuple[subprocess.Popen, Graph]:
    env = env_for_run()
    extra = ["-p", f"output:={tmp_path / 'bag'}"] if name == "bag_recorder" else []
    proc = subprocess.Popen([sys.executable, "-m", f"catheter_control.nodes.{name}", "--ros-args", "-r",
                             f"__ns:={NAMESPACE}_alone", *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    graph = Graph(env)
    up = graph.wait(lambda _: name in {n for n, ns in graph.node.get_node_names_and_namespaces()
                                       if ns == NAMESPACE + "_alone"})
    if not up:
        proc.kill()
        graph.close()
        pytest.fail(f"{name} did not start: {proc.communicate()[1][-2000:]}")
    return proc, graph


SIGNALS = [pytest.param(n, s, marks=pytest.mark.fault("processes", f"{s.name} to {n}"), id=f"{n}-{s.name}")
           for n in ALL_NODES for s in (signal.SIGINT, signal.SIGTERM)]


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
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.fault("processes", f"second SIGINT during the "
                                                                           f"shutdown of {n}"), id=n)
                                  for n in ALL_NODES])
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
