"""``bag_recorder`` as a process under faults (issue 9): a full disk, ``kill -9`` then
``--reindex``.

The bags are read back with readers other than the writer's: the ``mcap``
package (which needs the summary a whole MCAP has) and rosbags' AnyReader
(which needs ``metadata.yaml``).
"""

from __future__ import annotations

import base64
import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from std_msgs.msg import String

from catheter_control.ros.interface import DIAGNOSTICS

pytestmark = pytest.mark.system

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
NS = f"/recorder_faults_{os.getpid()}"
RECORDER = [sys.executable, "-m", "catheter_control.nodes.bag_recorder"]

#: Runs the recorder in a mount namespace of its own on a 2 MiB tmpfs, and copies the bag out
#: before the namespace (and with it the tmpfs) goes. SIGTERM is passed on to the recorder; SIGINT
#: is sent to the whole process group, as Ctrl-C on a terminal is, and the wrapper ignores it. (It
#: used to pass SIGINT on with a trap, but a non-interactive bash cannot trap a signal ignored when
#: it started, as SIGINT is under a test run started in the background: the recorder never got it.)
TMPFS_SCRIPT = r'''
mount -t tmpfs -o size=2m tmpfs "$MNT" || exit 97
"$@" &
pid=$!
trap '' INT
trap 'kill -TERM $pid' TERM
wait $pid; rc=$?
while kill -0 $pid 2>/dev/null; do wait $pid; rc=$?; done
cp -a "$MNT/bag" "$OUT/bag" 2>/dev/null
exit $rc
'''


def can_unshare() -> str:
    """Empty if a private mount namespace with a tmpfs can be made here, else why not."""
    if os.geteuid() != 0:
        return "disk full needs root (a tmpfs in a private mount namespace)"
    if shutil.which("unshare") is None:
        return "disk full needs util-linux unshare"
    probe = subprocess.run(
        [
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            "mount -t tmpfs -o size=1m tmpfs /mnt",
        ],
        capture_output=True,
        text=True,
    )
    return (
        ""
        if probe.returncode == 0
        else f"unshare/mount not permitted here: {probe.stderr.strip()}"
    )


class Peer:
    """A private context in this process: a publisher of ``chatter`` and a /diagnostics
    listener."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("fault_peer", namespace=NS, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pub = self.node.create_publisher(String, "chatter", QoSProfile(depth=1000))
        self.statuses: list[DiagnosticStatus] = []
        name = f"{NS}/bag_recorder".lstrip("/")
        self.node.create_subscription(
            DiagnosticArray,
            DIAGNOSTICS.name,
            lambda m: self.statuses.extend(s for s in m.status if s.name == name),
            DIAGNOSTICS.qos,
        )

    def spin_until(self, condition, timeout: float, proc: subprocess.Popen | None = None) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not condition():
            if proc is not None and proc.poll() is not None:
                break
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def value(self, key: str) -> str | None:
        for status in reversed(self.statuses):
            for kv in status.values:
                if kv.key == key:
                    return kv.value
        return None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def peer():
    p = Peer()
    yield p
    p.close()


def recorder_args(output: Path, *extra: str) -> list[str]:
    return [
        "--ros-args",
        "-r",
        f"__ns:={NS}",
        "-p",
        f"output:={output}",
        "-p",
        "topics:=['chatter:std_msgs/msg/String']",
        *extra,
    ]


def ready(peer: Peer, proc: subprocess.Popen) -> None:
    """Wait until the recorder reports OK (it has seen the publisher, so both sides have
    matched)."""
    ok = peer.spin_until(
        lambda: peer.pub.get_subscription_count()
        and any(s.level == DiagnosticStatus.OK for s in peer.statuses),
        30,
        proc,
    )
    if not ok:
        proc.kill()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signal.SIGKILL)  # the tmpfs wrapper's group
        pytest.fail(f"recorder not ready: {proc.communicate(timeout=10)}")


def read_back(bag: Path) -> tuple[list[str], dict]:
    """The chatter strings in the bag (mcap reader, needs the summary) and metadata.yaml's
    information."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    [mcap_file] = bag.glob("*.mcap")
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None, "the MCAP has no summary"
        data = [m.data for _, _, _, m in reader.iter_decoded_messages(log_time_order=True)]
    with AnyReader([bag]) as reader:  # opens through metadata.yaml
        assert reader.message_count == len(data)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return data, info


def payload(i: int) -> str:
    """About 16 kB that does not compress (so the disk fills), numbered."""
    return f"{i:06d} " + base64.b64encode(os.urandom(12_000)).decode()


def test_disk_full_reports_error_at_once_and_leaves_a_whole_bag(peer, tmp_path):
    why = can_unshare()
    if why:
        pytest.skip(why)
    mnt, out = tmp_path / "mnt", tmp_path / "out"
    mnt.mkdir()
    out.mkdir()
    env = dict(os.environ, MNT=str(mnt), OUT=str(out), PYTHONFAULTHANDLER="1")
    proc = subprocess.Popen(
        [
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "bash",
            "-c",
            TMPFS_SCRIPT,
            "bash",
            *RECORDER,
            *recorder_args(mnt / "bag", "-p", "flush_period:=0.1"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )  # killed as a group: the recorder is a grandchild
    try:
        ready(peer, proc)
        sent = []
        deadline = time.monotonic() + 60
        # Publish until the recorder says the disk is full (2 MiB hold ~100 of these), then a few
        # more.
        while time.monotonic() < deadline and not any(
            s.level == DiagnosticStatus.ERROR for s in peer.statuses
        ):
            peer.pub.publish(String(data=payload(len(sent))))
            sent.append(len(sent))
            peer.spin_until(lambda: False, 0.01)
        errors = [s for s in peer.statuses if s.level == DiagnosticStatus.ERROR]
        assert errors, f"no ERROR on /diagnostics after {len(sent)} messages"
        assert (
            "No space left on device" in errors[0].message and "closed whole" in errors[0].message
        )
        for _ in range(5):  # received after the stop: counted, not silently ignored
            peer.pub.publish(String(data=payload(len(sent))))
            sent.append(len(sent))
        peer.spin_until(lambda: peer.value("received") == str(len(sent)), 10, proc)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the recorder and its wrapper
        try:
            stdout, stderr = proc.communicate(timeout=30)
        except (
            subprocess.TimeoutExpired
        ):  # say where it hangs: faulthandler dumps every thread on SIGABRT
            os.killpg(proc.pid, signal.SIGABRT)
            stdout, stderr = proc.communicate(timeout=30)
            pytest.fail(
                f"the recorder did not exit within 30 s of SIGINT; its threads:\n{stderr[-20000:]}"
            )
    finally:
        try:
            os.killpg(
                proc.pid, signal.SIGKILL
            )  # whatever is left of the group (nothing after a clean stop)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)
    assert proc.returncode == 3, (
        stdout,
        stderr,
    )  # EXIT_INCOMPLETE: a clean stop, a bag lacking messages
    assert "Traceback" not in stderr, stderr
    data, info = read_back(out / "bag")
    assert data and [int(d.split()[0]) for d in data] == list(
        range(len(data))
    ), "the bag holds a prefix of the stream"
    # metadata.yaml says exactly what the file holds; the summary and diagnostics account for the
    # rest.
    [topic] = info["topics_with_message_count"]
    assert info["message_count"] == topic["message_count"] == len(data)
    assert (
        f"{len(data):>8d}  (received {len(sent)}, failed {len(sent) - len(data)})" in stdout
    ), stdout
    assert errors[0].values and peer.value("written") == str(len(data))
    assert not (out / "bag" / ".reserve").exists()


def test_kill_9_then_reindex_gives_a_bag_the_readers_open(peer, tmp_path):
    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [*RECORDER, *recorder_args(bag, "-p", "flush_period:=0.1")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready(peer, proc)
        for i in range(50):
            peer.pub.publish(String(data=f"m{i}"))
            time.sleep(0.002)
        assert peer.spin_until(lambda: peer.value("written") == "50", 10, proc), peer.statuses[-1:]
        peer.spin_until(lambda: False, 0.5)  # > flush_period: committed
        proc.kill()
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (bag / "metadata.yaml").exists()
    reindex = subprocess.run(
        [*RECORDER, "--reindex", str(bag)], capture_output=True, text=True, timeout=60
    )
    assert reindex.returncode == 0, reindex.stderr
    assert f"{NS}/chatter  50" in reindex.stdout
    data, info = read_back(bag)
    assert data == [f"m{i}" for i in range(50)] and info["message_count"] == 50
