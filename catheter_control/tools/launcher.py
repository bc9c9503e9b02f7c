"""``catheter_sim``: the whole node suite in simulation, with one command and no ``ros2 launch``.

::

    catheter_sim                              # default catheter, namespace /catheter
    catheter_sim --params my_catheter.yaml --record runs/today

Every node runs as its own process (``python -m catheter_control.nodes.<node>``,
which works in a virtual environment and in a colcon install alike) with
``--ros-args -r __ns:=/catheter --params-file FILE``. Ctrl-C (or SIGTERM) stops
the nodes in reverse order and the recorder last, so the bag holds everything
up to the end and is closed whole. DDS discovery is kept on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``): a simulation must never talk to
a real robot. Without a ``ROS_DOMAIN_ID`` one is chosen for the run and printed.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from catheter_control.model import default_parameters_path

#: The simulated suite, in start order.
NODES = ("tendon_drive", "slack_estimator", "shape", "configuration_command")
NAMESPACE = "/catheter"


def suite_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of the suite: loopback-only discovery and a domain id for this run."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 90)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


class Suite:
    """The node processes of one simulated run.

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
    log_dir : path, optional
        Write each process's output to ``<log_dir>/<node>.log`` instead of this terminal.
    env : dict, optional
        Base environment (default ``os.environ``); see :func:`suite_environment`.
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
    ) -> None:
        self.params_file = Path(params_file) if params_file else default_parameters_path()
        if not self.params_file.is_file():
            raise ValueError(f"params_file: no such parameter file {self.params_file}")
        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage: expected 'mcap' or 'sqlite3', got {storage!r}")
        self.namespace = namespace
        self.record = Path(record) if record else None
        self.storage = storage
        self.node_parameters = node_parameters or {}
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = suite_environment(env)
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs = []

    def command(self, node: str) -> list[str]:
        cmd = [sys.executable, "-m", f"catheter_control.nodes.{node}", "--ros-args", "-r", f"__ns:={self.namespace}",
               "--params-file", str(self.params_file)]
        for name, value in self.node_parameters.get(node, {}).items():
            cmd += ["-p", f"{name}:={value}"]
        if node == "bag_recorder":
            cmd += ["-p", f"output:={self.record}", "-p", f"storage:={self.storage}"]
        return cmd

    def start(self) -> "Suite":
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        names = (["bag_recorder"] if self.record else []) + list(NODES)
        for node in names:
            out = None
            if self.log_dir:
                out = open(self.log_dir / f"{node}.log", "w")
                self._logs.append(out)
            # Own session: a terminal's Ctrl-C reaches the launcher only, which stops the nodes in order.
            self.processes[node] = subprocess.Popen(self.command(node), env=self.env, stdout=out,
                                                    stderr=subprocess.STDOUT if out else None, start_new_session=True,
                                                    preexec_fn=_die_with_parent)
        return self

    def failed(self) -> dict[str, int]:
        """Processes that have exited, with their exit codes."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """Stop every node (SIGINT, then SIGTERM, then SIGKILL), the recorder last; returns exit codes."""
        order = [n for n in reversed(list(self.processes)) if n != "bag_recorder"]
        if "bag_recorder" in self.processes:
            order.append("bag_recorder")
        codes = {}
        for name in order:
            codes[name] = _stop(self.processes[name], timeout)
        for log in self._logs:
            log.close()
        return codes

    def __enter__(self) -> "Suite":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _die_with_parent() -> None:
    """In the child: SIGTERM when the launcher dies, even by SIGKILL (Linux), so no drive is left running."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:  # not Linux: the launcher's own stop() is all there is
        pass


def _stop(process: subprocess.Popen, timeout: float) -> int:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        process.send_signal(sig)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            continue
    return process.wait()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="catheter_sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", metavar="FILE", help="ROS 2 parameter file (default: config/catheter.yaml)")
    parser.add_argument("--namespace", default=NAMESPACE, help=f"namespace of every node (default {NAMESPACE})")
    parser.add_argument("--record", metavar="PATH", help="record a rosbag2 bag of every topic there")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    args = parser.parse_args(argv)
    try:
        suite = Suite(args.params, args.namespace, args.record, args.storage)
    except ValueError as exc:
        print(f"catheter_sim: error: {exc}", file=sys.stderr)
        return 2
    stop = {"now": False}

    def request_stop(*_):
        stop["now"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    suite.start()
    print(f"catheter_sim: {', '.join(suite.processes)} in {args.namespace}; "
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
