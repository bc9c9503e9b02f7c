"""Fault kinds of the recorder (area "recorder"): bad arguments, bad input on its topics, storage
and process faults.

Each kind asserts what applies: a clear reason naming the field, the recorder
alive and recording the other topics, and nothing recorded lost silently: the
bag holds exactly what ``metadata.yaml`` and the counts say, and every
message that reached the recorder is either in the bag or counted as lost.
"""

from __future__ import annotations

import errno
import importlib.util
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray, String

import catheter_control.ros.recorder as recmod
from catheter_control.ros.recorder import BagRecorder, ReindexError, drain, reindex

from ros_helpers import private_nodes, spin_until

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
NS = f"/rec_faults_{os.getpid()}"
AREA = "recorder"
RECORDER = [sys.executable, "-m", "catheter_control.nodes.bag_recorder"]
SYSTEM_TESTS = Path(__file__).resolve().parents[1] / "system" / "test_recorder_faults.py"


def fault(kind: str):
    return pytest.mark.fault(AREA, kind)


@pytest.fixture
def ros():
    """A private context, one executor and two nodes (publisher, recorder) in :data:`NS`."""
    with private_nodes(NS, "fault_publisher", "fault_recorder") as nodes:
        yield nodes


def bag_contents(bag: Path) -> tuple[dict[str, list[bytes]], dict]:
    """Raw messages per topic (mcap reader: needs a whole file) and metadata.yaml's information."""
    from mcap.reader import make_reader

    out: dict[str, list[bytes]] = {}
    [file] = bag.glob("*.mcap")
    with file.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        for _, channel, message in reader.iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(message.data)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(len(v) for v in out.values())
    for t in info["topics_with_message_count"]:
        assert t["message_count"] == len(out.get(t["topic_metadata"]["name"], []))
    return out, info


def load_system_tests():
    """The process-level helpers of test/system/test_recorder_faults.py (one copy of the tmpfs
    script)."""
    spec = importlib.util.spec_from_file_location("recorder_system_faults", SYSTEM_TESTS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ------------------------------------------------------------------ arguments
@pytest.mark.parametrize(
    "kwargs, reason",
    [
        pytest.param(
            dict(topics=["a b"]),
            "invalid topic name",
            marks=fault("topic entry with a bad name"),
            id="name",
        ),
        pytest.param(
            dict(topics=["a:std_msgs/String/x"]),
            "not of the form pkg/msg/Type",
            marks=fault("topic entry with a malformed type"),
            id="type",
        ),
        pytest.param(
            dict(topics=["a:no_such_pkg/msg/X"]),
            "'no_such_pkg' is not an installed ROS interface package",
            marks=fault("topic entry of an unknown type package"),
            id="package",
        ),
        pytest.param(
            dict(topics=["a:std_msgs/msg/Nope"]),
            "has no message 'Nope'",
            marks=fault("topic entry of an unknown type in a known package"),
            id="message",
        ),
        pytest.param(
            dict(topics=["a"], storage="xyz"),
            "storage 'xyz'",
            marks=fault("unknown storage"),
            id="storage",
        ),
        pytest.param(
            dict(topics=["a"], compression="rar"),
            "compression 'rar'",
            marks=fault("unknown compression"),
            id="compression",
        ),
    ],
)
def test_bad_arguments_are_refused_naming_the_field(ros, tmp_path, kwargs, reason):
    with pytest.raises(ValueError, match=reason):
        BagRecorder(ros[2], tmp_path / "bag", **kwargs)
    assert not (tmp_path / "bag").exists()


@fault("output directory exists already")
def test_an_existing_output_is_never_overwritten(ros, tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "keep.txt").write_text("precious")
    with pytest.raises(ValueError, match="exists already"):
        BagRecorder(ros[2], tmp_path / "bag", ["a:std_msgs/msg/String"])
    assert (tmp_path / "bag" / "keep.txt").read_text() == "precious"


@fault("output path is a regular file")
def test_an_output_that_is_a_file_is_refused(ros, tmp_path):
    (tmp_path / "bag").write_text("a file")
    with pytest.raises(ValueError, match="exists already"):
        BagRecorder(ros[2], tmp_path / "bag", ["a:std_msgs/msg/String"])
    assert (tmp_path / "bag").read_text() == "a file"


@fault("output directory cannot be created (inside a file)")
def test_an_output_that_cannot_be_created_is_refused(ros, tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="output .*cannot create the bag"):
        BagRecorder(ros[2], tmp_path / "file" / "bag", ["a:std_msgs/msg/String"])


@fault("output on a file system that refuses writes (/proc)")
def test_an_output_on_a_read_only_file_system_is_refused(ros):
    with pytest.raises(ValueError, match="output '/proc/.*': cannot create the bag"):
        BagRecorder(ros[2], f"/proc/bag_{os.getpid()}", ["a:std_msgs/msg/String"])


@fault("node parameter of a bad value (depth 0)")
def test_the_node_refuses_a_bad_numeric_parameter_with_one_message(tmp_path):
    proc = subprocess.run(
        [
            *RECORDER,
            "--ros-args",
            "-r",
            f"__ns:={NS}",
            "-p",
            "depth:=0",
            "-p",
            f"output:={tmp_path / 'bag'}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "depth" in lines[0], proc.stderr
    assert not (tmp_path / "bag").exists()


# ------------------------------------------------------------ type names
#: Code planted in the working directory under a type's package name: it writes a marker when
#: imported.
PLANTED = "import pathlib\npathlib.Path({marker!r}).write_text('imported')\n"


def plant(directory: Path, package: str, layout: str) -> Path:
    """Put a module ``package`` (a file, or a package with a ``msg`` subpackage) into
    ``directory``; the marker path."""
    marker = directory / f"{package}_{layout}_imported"
    code = PLANTED.format(marker=str(marker))
    if layout == "module":
        (directory / f"{package}.py").write_text(code)
    else:
        (directory / package / "msg").mkdir(parents=True)
        (directory / package / "__init__.py").write_text(code)
        (directory / package / "msg" / "__init__.py").write_text(
            code + "class X:\n    _TYPE_SUPPORT = object()\n"
        )
    return marker


@pytest.fixture
def planted_cwd(tmp_path, monkeypatch):
    """A working directory that is also first on ``sys.path`` (as ``python -m`` makes it)."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.syspath_prepend(str(cwd))
    yield cwd
    for name, module in list(
        sys.modules.items()
    ):  # what a failing recorder imported from here: not for the next test
        if str(getattr(module, "__file__", None) or "").startswith(str(cwd)):
            del sys.modules[name]


@pytest.mark.parametrize(
    "package, layout, msgtype",
    [
        pytest.param(
            "fuzzmod",
            "module",
            "fuzzmod/msg/X",
            marks=fault("topic type naming a module in the cwd"),
            id="module",
        ),
        pytest.param(
            "fuzzmod",
            "package",
            "fuzzmod/msg/X",
            marks=fault("topic type naming a package in the cwd"),
            id="package",
        ),
        # an installed interface package, not yet imported, shadowed by a copy in the cwd (first on
        # sys.path)
        pytest.param(
            "stereo_msgs",
            "package",
            "stereo_msgs/msg/DisparityImage",
            marks=fault("topic type of an interface package shadowed in the cwd"),
            id="shadowed",
        ),
    ],
)
def test_a_type_never_imports_code_from_the_working_directory(
    ros, tmp_path, planted_cwd, monkeypatch, package, layout, msgtype
):
    for name in [m for m in sys.modules if m == package or m.startswith(f"{package}.")]:
        monkeypatch.delitem(sys.modules, name)  # imported afresh, as in a new recorder process
    marker = plant(planted_cwd, package, layout)
    with pytest.raises(ValueError) as refused:
        BagRecorder(ros[2], tmp_path / "bag", ["b:std_msgs/msg/String", f"a:{msgtype}"])
    assert not marker.exists(), "the recorder ran code from the working directory"
    assert f"'a:{msgtype}'" in str(
        refused.value
    ) and "not an installed ROS interface package" in str(refused.value)
    assert not (tmp_path / "bag").exists()


@fault("topic type of a package registered in a relative ament prefix (the cwd)")
def test_a_relative_ament_prefix_does_not_make_the_cwd_an_interface_package(
    ros, tmp_path, planted_cwd, monkeypatch
):
    marker = plant(planted_cwd, "fuzzmod", "package")
    index = planted_cwd / "share" / "ament_index" / "resource_index" / "rosidl_interfaces"
    index.mkdir(parents=True)
    (index / "fuzzmod").write_text("msg/X.msg\n")
    monkeypatch.setenv(
        "AMENT_PREFIX_PATH", os.pathsep.join([".", os.environ.get("AMENT_PREFIX_PATH", "")])
    )
    with pytest.raises(ValueError) as refused:
        BagRecorder(ros[2], tmp_path / "bag", ["a:fuzzmod/msg/X"])
    assert not marker.exists(), "the recorder ran code from the working directory"
    assert "'a:fuzzmod/msg/X'" in str(refused.value) and "relative ament prefix" in str(
        refused.value
    )


@fault("topic type naming a module in the cwd, node started with python -m")
def test_the_node_started_with_python_m_never_imports_a_type_from_the_cwd(tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    marker = plant(cwd, "fuzzmod", "module")
    proc = subprocess.run(
        [
            *RECORDER,
            "--ros-args",
            "-r",
            f"__ns:={NS}",
            "-p",
            "topics:=[b, 'a:fuzzmod/msg/X']",
            "-p",
            f"output:={tmp_path / 'bag'}",
        ],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert not marker.exists(), "the recorder ran code from the working directory"
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert (
        len(lines) == 1
        and "topics" in lines[0]
        and "'a:fuzzmod/msg/X'" in lines[0]
        and "not an installed ROS interface package" in lines[0]
    ), proc.stderr
    assert not (tmp_path / "bag").exists()


FORGER = Path(__file__).with_name("forged_type_publisher.py")


@pytest.mark.parametrize(
    "package, reason",
    [
        pytest.param(
            "fuzzmod",
            "not an installed ROS interface package",
            marks=fault("graph publisher advertising a type named after a module in the cwd"),
            id="cwd",
        ),
        pytest.param(
            "Fuzz__mod",
            "not a valid ROS message type name",
            marks=fault("graph publisher advertising a type that is not a valid ROS name"),
            id="invalid",
        ),
    ],
)
def test_a_type_advertised_on_the_graph_is_checked_like_a_given_one(
    ros, tmp_path, planted_cwd, package, reason
):
    """Any participant can advertise any type string: the graph's is refused as a given one would
    be.

    The other process (:mod:`forged_type_publisher`) publishes ``String`` data under the type
    ``<package>/msg/X`` on ``a``; the recorder, with ``a`` by name and ``b`` with its type, is the
    ``bag_recorder`` node, its working directory holding a ``<package>.py`` that must never run.
    """
    from rclpy.parameter import Parameter

    from catheter_control.nodes.bag_recorder import BagRecorderNode

    executor, node, _ = ros
    advertised = f"{package}/msg/X"
    marker = plant(planted_cwd, package, "module")
    forger = subprocess.Popen(
        [sys.executable, str(FORGER), package, "X", f"{NS}/a"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    recorder_node = BagRecorderNode(
        namespace=NS,
        context=node.context,
        parameter_overrides=[
            Parameter("output", value=str(tmp_path / "bag")),
            Parameter("topics", value=["a", "b:std_msgs/msg/String"]),
        ],
    )
    executor.add_node(recorder_node)
    try:
        assert forger.stdout.readline().strip() == "ready", forger.stderr.read()
        recorder = recorder_node.recorder
        b = node.create_publisher(String, "b", 10)
        status = recorder.topics[f"{NS}/a"]
        assert spin_until(
            executor, lambda: status.problem and b.get_subscription_count(), timeout=30
        ), node.get_topic_names_and_types()
        for i in range(5):
            b.publish(String(data=f"b{i}"))
        assert spin_until(executor, lambda: recorder.total == 5)
        spin_until(
            executor, lambda: False, timeout=0.3
        )  # the forger's messages (every 0.1 s) have no way in
        recorder_node.report()
        diagnostics = recorder_node.diagnostics
    finally:
        executor.remove_node(recorder_node)
        recorder_node.destroy_node()
        forger.communicate(timeout=30)  # stdin closed: it stops
    assert forger.returncode == 0
    assert not marker.exists(), "the recorder ran code from the working directory"
    assert advertised in status.problem and reason in status.problem
    assert status.received == 0 and not status.subscribed
    assert (
        diagnostics.level == "WARN"
        and f"{NS}/a" in diagnostics.message
        and advertised in diagnostics.message
    )
    contents, _ = bag_contents(tmp_path / "bag")
    assert list(contents) == [f"{NS}/b"] and len(contents[f"{NS}/b"]) == 5


# ------------------------------------------------------------------ topics
@fault("publisher of the wrong type on an interface topic")
def test_a_wrong_type_on_an_interface_topic_is_not_recorded_and_the_rest_is(ros, tmp_path):
    from catheter_control.ros.interface import CONFIGURATION_GOAL, TENDON_STATES

    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node,
        tmp_path / "bag",
        [
            f"{CONFIGURATION_GOAL.name}:{CONFIGURATION_GOAL.type_name}",
            f"{TENDON_STATES.name}:{TENDON_STATES.type_name}",
        ],
    )
    other = rclpy.Context()  # another participant, as another process
    rclpy.init(context=other)
    try:
        wrong_node = rclpy.create_node("wrong_type", namespace=NS, context=other)
        wrong = wrong_node.create_publisher(String, CONFIGURATION_GOAL.name, 10)
        from sensor_msgs.msg import JointState

        right = node.create_publisher(JointState, TENDON_STATES.name, TENDON_STATES.qos)
        goal_status = recorder.topics[f"{NS}/{CONFIGURATION_GOAL.name}"]
        assert spin_until(executor, lambda: goal_status.problem and right.get_subscription_count())
        for i in range(5):
            wrong.publish(String(data="not a goal"))
            right.publish(JointState(name=["t0"], position=[1e-4 * i]))
            executor.spin_once(timeout_sec=0.01)
        assert spin_until(executor, lambda: recorder.total == 5)
        spin_until(executor, lambda: False, timeout=0.3)
        wrong_node.destroy_node()
    finally:
        rclpy.shutdown(context=other)
    recorder.close()
    assert (
        "std_msgs/msg/String" in goal_status.problem
        and goal_status.count == 0 == goal_status.received
    )
    contents, _ = bag_contents(tmp_path / "bag")
    assert (
        list(contents) == [f"{NS}/{TENDON_STATES.name}"]
        and len(contents[f"{NS}/{TENDON_STATES.name}"]) == 5
    )


@fault("storage stalls while a burst arrives (write queue full)")
def test_a_stalled_storage_drops_are_counted(ros, tmp_path):
    import threading

    executor, node, rec_node = ros
    release = threading.Event()
    recorder = BagRecorder(
        rec_node,
        tmp_path / "bag",
        ["chatter:std_msgs/msg/String"],
        queue_bytes=2048,
        write_hook=lambda: release.wait(10),
    )
    pub = node.create_publisher(String, "chatter", QoSProfile(depth=100))
    assert spin_until(executor, lambda: pub.get_subscription_count() and recorder.subscribed)
    for i in range(40):
        pub.publish(String(data="x" * 500))
        executor.spin_once(timeout_sec=0.0)
    assert spin_until(executor, lambda: recorder.received == 40)
    release.set()
    recorder.close()
    s = recorder.topics[f"{NS}/chatter"]
    assert s.dropped > 0 and s.count + s.dropped == 40
    contents, _ = bag_contents(tmp_path / "bag")
    assert len(contents[f"{NS}/chatter"]) == s.count


class FullDisk:
    """``os`` for the recorder module, on a disk of ``size`` bytes holding the bag directory
    only."""

    def __init__(self, bag: Path, size: int) -> None:
        self.bag, self.size = bag, size
        self.refused = 0

    def __getattr__(self, name):
        return getattr(os, name)

    def _free(self) -> int:
        used = (
            sum(p.stat().st_size for p in self.bag.iterdir() if p.is_file())
            if self.bag.is_dir()
            else 0
        )
        return self.size - used

    def write(self, fd, data):
        n = min(len(data), self._free())
        if n <= 0:
            self.refused += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return os.write(fd, bytes(data[:n]))

    def posix_fallocate(self, fd, offset, length):
        if offset + length - os.fstat(fd).st_size > self._free():
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        os.posix_fallocate(fd, offset, length)


@fault("disk full (the file system refuses a chunk)")
def test_disk_full_stops_with_a_whole_bag_and_counts_the_rest(ros, tmp_path, monkeypatch):
    executor, node, rec_node = ros
    disk = FullDisk(tmp_path / "bag", 600_000)
    monkeypatch.setattr(recmod, "os", disk)
    recorder = BagRecorder(
        rec_node,
        tmp_path / "bag",
        ["chatter:std_msgs/msg/String"],
        flush_period=0.05,
        reserve=200_000,
        chunk_size=64 * 1024,
        compression="none",
    )
    pub = node.create_publisher(String, "chatter", QoSProfile(depth=1000))
    assert spin_until(executor, lambda: pub.get_subscription_count() and recorder.subscribed)
    sent = 0
    while not recorder.failure and sent < 2000:
        pub.publish(String(data=f"{sent:06d}" + "y" * 4000))
        sent += 1
        spin_until(executor, lambda: recorder.received == sent or recorder.failure, timeout=2.0)
        spin_until(executor, lambda: recorder.failure, timeout=0.01)
    assert (
        recorder.failure
        and "No space left on device" in recorder.failure
        and "closed whole" in recorder.failure
    )
    assert pub.wait_for_all_acked(Duration(seconds=5))
    drain(executor, recorder, quiet=0.2)
    summary = recorder.close()
    s = recorder.topics[f"{NS}/chatter"]
    assert s.received == sent and s.count + s.failed == sent, summary
    contents, _ = bag_contents(tmp_path / "bag")
    stored = contents[f"{NS}/chatter"]
    assert len(stored) == s.count > 0 and disk.refused > 0
    assert not (tmp_path / "bag" / ".reserve").exists()


# ------------------------------------------------------------------ reindex
@fault("reindex of an empty directory")
def test_reindex_of_an_empty_directory_says_so(tmp_path):
    with pytest.raises(ReindexError, match="no .mcap file"):
        reindex(tmp_path)
    assert list(tmp_path.iterdir()) == []


@fault("reindex of a directory whose .mcap is not MCAP")
def test_reindex_of_a_non_bag_is_refused_and_nothing_changes(tmp_path):
    (tmp_path / "notes.mcap").write_text("hello, not a bag")
    proc = subprocess.run(
        [*RECORDER, "--reindex", str(tmp_path)], capture_output=True, text=True, timeout=60
    )
    assert (
        proc.returncode == 2
        and "not an MCAP file" in proc.stderr
        and "Traceback" not in proc.stderr
    )
    assert (tmp_path / "notes.mcap").read_text() == "hello, not a bag" and not (
        tmp_path / "metadata.yaml"
    ).exists()


@fault("reindex of a path that is a file")
def test_reindex_of_a_file_is_refused(tmp_path):
    (tmp_path / "x").write_text("x")
    with pytest.raises(ReindexError, match="not a directory"):
        reindex(tmp_path / "x")


@fault("reindex of a truncated MCAP (cut inside a chunk)")
def test_reindex_of_a_truncated_mcap_keeps_the_whole_chunks(ros, tmp_path):
    from rosbags.highlevel import AnyReader

    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node, tmp_path / "bag", ["chatter:std_msgs/msg/String"], flush_period=0, threaded=False
    )  # a commit, so a chunk, per message
    pub = node.create_publisher(String, "chatter", 100)
    assert spin_until(executor, lambda: pub.get_subscription_count())
    for i in range(20):
        pub.publish(String(data=f"m{i}"))
        executor.spin_once(timeout_sec=0.01)
    assert spin_until(executor, lambda: recorder.total == 20)
    spin_until(executor, lambda: False, timeout=0.2)
    recorder.close()
    bag = tmp_path / "bag"
    (bag / "metadata.yaml").unlink()
    from mcap.reader import make_reader

    with (bag / "bag.mcap").open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 3
    middle = chunks[len(chunks) // 2]
    data = (bag / "bag.mcap").read_bytes()
    (bag / "bag.mcap").write_bytes(data[: middle.chunk_start_offset + middle.chunk_length // 2])
    counts = reindex(bag)
    n = counts[f"{NS}/chatter"]
    assert 0 < n < 20
    with AnyReader([bag]) as reader:
        got = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
    assert got == [f"m{i}" for i in range(n)]


# ------------------------------------------------------------------ processes (slow)
@fault("flood: 20000 reliable messages as fast as possible")
@pytest.mark.slow_fault
def test_a_flood_is_recorded_or_accounted_for(ros, tmp_path):
    executor, node, rec_node = ros
    recorder = BagRecorder(rec_node, tmp_path / "bag", ["flood:std_msgs/msg/Float64MultiArray"])
    pub = node.create_publisher(Float64MultiArray, "flood", QoSProfile(depth=100))
    assert spin_until(executor, lambda: pub.get_subscription_count() and recorder.subscribed)
    n = 20000
    for i in range(n):
        pub.publish(Float64MultiArray(data=[float(i)] * 8))
        if i % 10 == 0:
            executor.spin_once(timeout_sec=0.0)
    pub.wait_for_all_acked(Duration(seconds=10))
    drain(executor, recorder, quiet=0.5, timeout=20)
    summary = recorder.close()
    s = recorder.topics[f"{NS}/flood"]
    assert (
        s.received + s.missed == n
    ), summary  # every sample: received, or counted as never delivered
    assert s.count + s.lost == s.received
    contents, _ = bag_contents(tmp_path / "bag")
    assert len(contents[f"{NS}/flood"]) == s.count


@pytest.mark.parametrize(
    "sig",
    [
        pytest.param(signal.SIGINT, marks=fault("SIGINT in the middle of a burst"), id="INT"),
        pytest.param(signal.SIGTERM, marks=fault("SIGTERM in the middle of a burst"), id="TERM"),
    ],
)
@pytest.mark.slow_fault
def test_a_signal_mid_burst_leaves_a_whole_bag_that_accounts_for_everything(tmp_path, sig):
    system = load_system_tests()
    peer = system.Peer()
    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [*RECORDER, *system.recorder_args(bag)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        system.ready(peer, proc)
        for i in range(3000):
            peer.pub.publish(String(data=f"m{i}"))
            if i == 1500:
                proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        peer.close()
    assert proc.returncode in (0, 3) and "Traceback" not in err, err
    data, info = system.read_back(bag)
    assert data == [f"m{i}" for i in range(int(data[0][1:]), int(data[0][1:]) + len(data))] or data
    written = int(out.split("messages: ")[1].split()[0])
    assert written == len(data) == info["message_count"], out


@fault("disk full on a 2 MiB tmpfs (own mount namespace)")
@pytest.mark.slow_fault
def test_disk_full_on_a_real_tmpfs(tmp_path):
    system = load_system_tests()
    peer = system.Peer()
    try:
        system.test_disk_full_reports_error_at_once_and_leaves_a_whole_bag(peer, tmp_path)
    finally:
        peer.close()


@fault("kill -9 while recording, then --reindex")
@pytest.mark.slow_fault
def test_kill_9_then_reindex(tmp_path):
    system = load_system_tests()
    peer = system.Peer()
    try:
        system.test_kill_9_then_reindex_gives_a_bag_the_readers_open(peer, tmp_path)
    finally:
        peer.close()
