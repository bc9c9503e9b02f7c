"""``bag_recorder``: bags read back by independent readers hold exactly the messages published.

The MCAP files are read with the ``mcap`` package and its ROS 2 decoder (not
with rosbags, which wrote them); ``metadata.yaml`` with rosbags' Reader and as
plain YAML (the fields ``ros2 bag info`` parses).
"""

from __future__ import annotations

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
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from catheter_control.ros.interface import (
    CONFIGURATION_GOAL,
    DIAGNOSTICS,
    LATCHED_QOS,
    PREDICTED_CONFIGURATION,
    TOPICS,
)
from catheter_control.ros.recorder import BagRecorder, drain, parse_topic

from ros_helpers import private_nodes, read_bag, spin_until

# DDS never leaves loopback; one domain per run, shared by the processes of a test
# (docs/architecture.md §6).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))

BIN = Path(sys.executable).parent
# Topics live in a namespace unique to this run, so a concurrent run on the same domain cannot add
# messages.
NS = f"/bag_test_{os.getpid()}"
N_GOALS, N_STATES = 50, 30


@pytest.fixture
def ros():
    """A private context, one executor and two nodes (publisher, recorder) in :data:`NS`."""
    with private_nodes(NS, "burst_publisher", "bag_recorder_test") as nodes:
        yield nodes


def goal(i: int) -> Float64MultiArray:
    return Float64MultiArray(data=[float(i), 0.5 * i, -1.0 * i])


def state(i: int) -> JointState:
    return JointState(name=["tendon_0"], position=[1e-4 * i], velocity=[0.0], effort=[0.01 * i])


def record_burst(ros, output: Path, storage: str) -> BagRecorder:
    """Record N_GOALS reliable goals and N_STATES best-effort tendon states; return the closed
    recorder."""
    executor, node, rec_node = ros
    # configuration_goal with its type given, tendon_states with the type discovered from the
    # graph.
    recorder = BagRecorder(
        rec_node,
        output,
        ["configuration_goal:std_msgs/msg/Float64MultiArray", "tendon_states"],
        storage=storage,
    )
    goals = node.create_publisher(Float64MultiArray, "configuration_goal", QoSProfile(depth=10))
    states = node.create_publisher(JointState, "tendon_states", qos_profile_sensor_data)
    assert spin_until(
        executor, lambda: goals.get_subscription_count() and states.get_subscription_count()
    )
    for i in range(N_GOALS):
        goals.publish(goal(i))
        if i < N_STATES:
            states.publish(state(i))
        executor.spin_once(timeout_sec=0.0)  # the recorder keeps up, as a real one does
    assert spin_until(executor, lambda: recorder.total >= N_GOALS + N_STATES), recorder.summary()
    drain(executor, recorder, quiet=0.1)  # nothing beyond the burst may arrive
    recorder.close()
    return recorder


def read_mcap(path: Path) -> dict[str, list]:
    """Decoded messages per topic, in log-time order, read with the mcap package's ROS 2
    decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            out.setdefault(channel.topic, []).append(decoded)
    return out


def test_mcap_bag_holds_exactly_the_burst(ros, tmp_path):
    recorder = record_burst(ros, tmp_path / "bag", "mcap")
    assert recorder.counts == {
        f"{NS}/configuration_goal": N_GOALS,
        f"{NS}/tendon_states": N_STATES,
    }
    assert recorder.storage_file == tmp_path / "bag" / "bag.mcap"

    messages = read_mcap(recorder.storage_file)
    assert set(messages) == {f"{NS}/configuration_goal", f"{NS}/tendon_states"}
    assert [list(m.data) for m in messages[f"{NS}/configuration_goal"]] == [
        list(goal(i).data) for i in range(N_GOALS)
    ]
    assert [
        (list(m.name), list(m.position), list(m.effort)) for m in messages[f"{NS}/tendon_states"]
    ] == [(["tendon_0"], [1e-4 * i], [0.01 * i]) for i in range(N_STATES)]

    # metadata.yaml: what ros2 bag info reads (rosbag2 format version 9).
    from rosbags.interfaces import QosReliability
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == N_GOALS + N_STATES
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic[f"{NS}/configuration_goal"].msgtype == "std_msgs/msg/Float64MultiArray"
        assert by_topic[f"{NS}/tendon_states"].msgtype == "sensor_msgs/msg/JointState"
        assert by_topic[f"{NS}/configuration_goal"].msgcount == N_GOALS
        assert by_topic[f"{NS}/tendon_states"].msgcount == N_STATES
        [goal_qos] = by_topic[f"{NS}/configuration_goal"].ext.offered_qos_profiles
        [state_qos] = by_topic[f"{NS}/tendon_states"].ext.offered_qos_profiles
        assert goal_qos.reliability == QosReliability.RELIABLE
        assert state_qos.reliability == QosReliability.BEST_EFFORT
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert (
        info["relative_file_paths"] == ["bag.mcap"] and info["message_count"] == N_GOALS + N_STATES
    )
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    meta = topics[f"{NS}/tendon_states"]["topic_metadata"]
    assert meta["serialization_format"] == "cdr"
    assert meta["offered_qos_profiles"][0]["reliability"] == "best_effort"
    # The hash ROS itself computes for the type (announced by the publisher) is the one in the bag.
    _, node, _ = ros
    [endpoint] = node.get_publishers_info_by_topic(f"{NS}/tendon_states")
    assert meta["type_description_hash"] == str(endpoint.topic_type_hash)

    summary = recorder.summary()
    assert (
        str(tmp_path / "bag") in summary
        and f"{NS}/tendon_states" in summary
        and "messages: 80" in summary
    )


def test_sqlite3_bag_holds_exactly_the_burst(ros, tmp_path):
    recorder = record_burst(ros, tmp_path / "bag", "sqlite3")
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == N_GOALS + N_STATES
    values = read_bag(tmp_path / "bag")
    assert (tmp_path / "bag" / "bag.db3").is_file() and recorder.storage == "sqlite3"
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert info["storage_identifier"] == "sqlite3" and info["relative_file_paths"] == ["bag.db3"]
    assert [m.data.tolist() for m in values[f"{NS}/configuration_goal"]] == [
        list(goal(i).data) for i in range(N_GOALS)
    ]
    assert [m.position.tolist() for m in values[f"{NS}/tendon_states"]] == [
        [1e-4 * i] for i in range(N_STATES)
    ]


def test_flushed_messages_survive_a_crash(ros, tmp_path):
    """After the periodic flush an MCAP that is never closed (a killed process) holds what was
    received."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node, tmp_path / "bag", ["chatter:std_msgs/msg/String"], flush_period=0.1
    )
    pub = node.create_publisher(String, "chatter", 10)
    assert spin_until(executor, lambda: pub.get_subscription_count())
    for i in range(5):
        pub.publish(String(data=f"m{i}"))
    assert spin_until(executor, lambda: recorder.total == 5)
    spin_until(executor, lambda: False, timeout=0.3)  # the flush timer runs
    # Read the file as a killed process leaves it: no summary, no footer, no metadata.yaml.
    raw = []
    with recorder.storage_file.open("rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    raw.append(record.data)
        except EndOfFile:  # the file ends where the last flush left it, as `mcap recover` expects
            pass
    assert len(raw) == 5
    recorder.close()
    assert recorder.close() == recorder.summary()  # idempotent


def test_bad_arguments_are_refused_with_the_reason(ros, tmp_path):
    _, _, rec_node = ros
    cases = {
        "storage 'xyz'": dict(topics=["a"], storage="xyz"),
        "empty list": dict(topics=[]),
        "is listed twice": dict(topics=["a", f"{NS}/a"]),
        "not of the form pkg/msg/Type": dict(topics=["a:std_msgs/String/x"]),
        "'no_such_pkg' is not an installed ROS interface package": dict(
            topics=["a:no_such_pkg/msg/X"]
        ),
        "has no message 'Nope'": dict(topics=["a:std_msgs/msg/Nope"]),
        "invalid topic name": dict(topics=["a b"]),
    }
    for reason, kwargs in cases.items():
        with pytest.raises(ValueError, match=reason):
            BagRecorder(rec_node, tmp_path / "bag", **kwargs)
        assert not (tmp_path / "bag").exists(), "a refused recorder leaves nothing behind"
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists already"):
        BagRecorder(rec_node, tmp_path / "taken", ["a"])
    assert parse_topic(" x : std_msgs/String ") == ("x", "std_msgs/msg/String")


def test_a_topic_of_another_type_is_logged_and_the_rest_recorded(ros, tmp_path, capfd):
    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node, tmp_path / "bag", ["wrong:std_msgs/msg/String", "right:std_msgs/msg/String"]
    )
    # The other type comes from another participant, as from another process: within one
    # participant DDS refuses a writer whose type differs from the recorder's reader's.
    other = rclpy.Context()
    rclpy.init(context=other)
    try:
        other_node = rclpy.create_node("other_publisher", namespace=NS, context=other)
        wrong = other_node.create_publisher(Float64MultiArray, "wrong", 10)
        right = node.create_publisher(String, "right", 10)
        assert spin_until(
            executor,
            lambda: right.get_subscription_count() and recorder.topics[f"{NS}/wrong"].problem,
        )
        wrong.publish(goal(1))
        right.publish(String(data="ok"))
        assert spin_until(executor, lambda: recorder.total == 1)
        spin_until(
            executor, lambda: False, timeout=0.2
        )  # nothing of the other type may be written
        assert recorder.counts == {f"{NS}/wrong": 0, f"{NS}/right": 1}
        assert recorder.subscribed == {f"{NS}/right"}
        assert "std_msgs/msg/Float64MultiArray" in recorder.topics[f"{NS}/wrong"].problem
        other_node.destroy_node()
    finally:
        rclpy.shutdown(context=other)
    recorder.close()
    assert "not the given std_msgs/msg/String" in capfd.readouterr().err


def test_a_type_missing_from_the_typestore_is_read_from_its_msg_file(ros, tmp_path, monkeypatch):
    """A custom type (here: an empty store) is loaded from share/<pkg>/msg through the ament
    index."""
    from rosbags.typesys import Stores, get_typestore

    monkeypatch.setenv(
        "AMENT_PREFIX_PATH", sys.prefix
    )  # the venv is the ament prefix of the ROS wheels
    _, _, rec_node = ros
    store = get_typestore(Stores.EMPTY)
    recorder = BagRecorder(
        rec_node, tmp_path / "bag", ["s:sensor_msgs/msg/JointState"], typestore=store
    )
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    assert store.hash_rihs01("sensor_msgs/msg/JointState") == jazzy.hash_rihs01(
        "sensor_msgs/msg/JointState"
    )
    recorder.close()


#: What ``ros2 topic pub`` offers by default (Jazzy's ros2topic: reliable, transient local, depth
#: 1).
TOPIC_PUB_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def test_a_once_publisher_that_is_gone_before_discovery_is_recorded(ros, tmp_path):
    """``ros2 topic pub --once``: matched, one goal, gone within 0.1 s; the goal must be in the
    bag.

    ``pub --once`` waits for one matching subscription (here the goal's consumer, as the
    configuration_command node in the suite), publishes, keeps alive until the sample is
    delivered, and exits. The recorder's executor does not run in between, so a recorder that
    subscribes only once its graph poll has seen the publisher never sees it.
    """
    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node, tmp_path / "bag", [f"{CONFIGURATION_GOAL.name}:{CONFIGURATION_GOAL.type_name}"]
    )
    consumer = node.create_subscription(
        Float64MultiArray, CONFIGURATION_GOAL.name, lambda _: None, CONFIGURATION_GOAL.qos
    )
    once = node.create_publisher(Float64MultiArray, CONFIGURATION_GOAL.name, TOPIC_PUB_QOS)
    deadline = time.monotonic() + 5
    while not once.get_subscription_count() and time.monotonic() < deadline:
        time.sleep(0.01)  # as pub --once waits: no spinning of the recorder's executor
    assert once.get_subscription_count()
    once.publish(goal(7))
    assert once.wait_for_all_acked(
        Duration(seconds=5)
    )  # pub's keep-alive: the sample reached the readers
    node.destroy_publisher(once)
    node.destroy_subscription(consumer)
    spin_until(executor, lambda: recorder.total >= 1, timeout=3.0)
    drain(executor, recorder, quiet=0.1)
    recorder.close()
    messages = read_bag(tmp_path / "bag")
    assert [m.data.tolist() for m in messages.get(f"{NS}/{CONFIGURATION_GOAL.name}", [])] == [
        list(goal(7).data)
    ], recorder.summary()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_gives_the_ros_distro(ros, tmp_path, storage):
    """``ros2 bag info`` shows the distro the bag was recorded on: jazzy (rosbags alone writes
    'rosbags')."""
    from rosbags.rosbag2 import Reader

    _, _, rec_node = ros
    BagRecorder(
        rec_node, tmp_path / "bag", ["chatter:std_msgs/msg/String"], storage=storage
    ).close()
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert info["ros_distro"] == "jazzy"
    with Reader(tmp_path / "bag") as reader:
        assert reader.ros_distro == "jazzy"
    if storage == "sqlite3":  # the copy rosbag2 keeps inside the database as well
        import sqlite3

        with sqlite3.connect(tmp_path / "bag" / "bag.db3") as db:
            assert db.execute("SELECT ros_distro FROM schema").fetchall() == [("jazzy",)]
            [(text,)] = db.execute("SELECT metadata FROM metadata").fetchall()
        assert yaml.safe_load(text)["ros_distro"] == "jazzy"


def test_a_best_effort_publisher_beside_a_reliable_one_is_recorded_once(ros, tmp_path):
    """A user's best-effort goal publisher gets a matching second subscription; no message is
    written twice."""
    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node, tmp_path / "bag", [f"{CONFIGURATION_GOAL.name}:{CONFIGURATION_GOAL.type_name}"]
    )
    reliable = node.create_publisher(
        Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos
    )
    best_effort = node.create_publisher(
        Float64MultiArray, CONFIGURATION_GOAL.name, qos_profile_sensor_data
    )
    # The poll sees the best-effort publisher and adds the subscription that matches it.
    # Both subscriptions match the reliable writer, only the best-effort one the best-effort
    # writer.
    assert spin_until(
        executor,
        lambda: best_effort.get_subscription_count() == 1
        and reliable.get_subscription_count() == 2,
    )
    for i in range(10):
        reliable.publish(goal(i))
        best_effort.publish(goal(100 + i))
        executor.spin_once(timeout_sec=0.0)
    assert spin_until(executor, lambda: recorder.total >= 20), recorder.summary()
    drain(executor, recorder, quiet=0.2)
    recorder.close()
    got = sorted(
        m.data.tolist()[0] for m in read_bag(tmp_path / "bag")[f"{NS}/{CONFIGURATION_GOAL.name}"]
    )
    assert got == [float(i) for i in range(10)] + [float(100 + i) for i in range(10)]
    assert recorder.counts == {f"{NS}/{CONFIGURATION_GOAL.name}": 20}


def test_a_latched_value_published_before_the_recorder_started_is_recorded(ros, tmp_path):
    """``predicted_configuration`` is transient local: a recorder started later still gets the
    current value."""
    executor, node, rec_node = ros
    latched = node.create_publisher(Float64MultiArray, PREDICTED_CONFIGURATION.name, LATCHED_QOS)
    latched.publish(goal(3))
    recorder = BagRecorder(
        rec_node,
        tmp_path / "bag",
        [f"{PREDICTED_CONFIGURATION.name}:{PREDICTED_CONFIGURATION.type_name}"],
    )
    assert spin_until(executor, lambda: recorder.total >= 1, timeout=5.0), recorder.summary()
    drain(
        executor, recorder, quiet=0.2
    )  # the poll's reliable transient-local match adds no second copy
    recorder.close()
    [value] = read_bag(tmp_path / "bag")[f"{NS}/{PREDICTED_CONFIGURATION.name}"]
    assert value.data.tolist() == list(goal(3).data)
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    [meta] = [t["topic_metadata"] for t in info["topics_with_message_count"]]
    assert meta["offered_qos_profiles"][0]["durability"] == "transient_local"


def test_the_node_records_every_topic_of_the_interface_by_default():
    from catheter_control.nodes.bag_recorder import DEFAULT_TOPICS

    assert DEFAULT_TOPICS == [f"{t.name}:{t.type_name}" for t in TOPICS]


# ------------------------------------------------------------------ the console script, as a user
# runs it
def start_recorder(*ros_args: str) -> subprocess.Popen:
    # The module, as the console script runs it (the installed scripts may be older than the tree).
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "catheter_control.nodes.bag_recorder",
            "--ros-args",
            "-r",
            f"__ns:={NS}",
            *ros_args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_console_script_records_a_burst_and_stops_cleanly(sig, tmp_path):
    output = tmp_path / "bag"
    topic = f"chatter_{sig.name}"
    proc = start_recorder(
        "-p", f"output:={output}", "-p", f"topics:=['{topic}:std_msgs/msg/String']"
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("burst_publisher", namespace=NS, context=context)
        pub = node.create_publisher(
            String, topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        )
        # The recorder subscribes before it sees the publisher, so the writer can match its reader
        # (subscription count 1) before the reader has matched the writer, and a volatile reader
        # drops what arrives in between. Both sides have matched once the recorder sees the
        # publisher too, which its diagnostics report (OK: every topic has a publisher).
        statuses = []
        node.create_subscription(
            DiagnosticArray, DIAGNOSTICS.name, lambda m: statuses.extend(m.status), DIAGNOSTICS.qos
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        ready = f"{NS}/bag_recorder".lstrip("/")
        deadline = (
            time.monotonic() + 60
        )  # a Python ROS process starting on a loaded machine: a bound, not a timing
        while (
            time.monotonic() < deadline
            and proc.poll() is None
            and not (
                pub.get_subscription_count()
                and any(s.name == ready and s.level == DiagnosticStatus.OK for s in statuses)
            )
        ):
            executor.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() and any(
            s.level == DiagnosticStatus.OK for s in statuses
        ), proc.communicate(timeout=5)
        for i in range(40):
            pub.publish(String(data=f"burst {i}"))
            time.sleep(0.002)  # a paced stream, not a flood into a depth-10 history
        # Every sample is in the recorder's reader queue; the signal must not lose any of them.
        assert pub.wait_for_all_acked(Duration(seconds=5))
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=15)
        executor.shutdown()
        node.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.shutdown(context=context)
    assert proc.returncode == 0, err
    assert f"bag: {output} (mcap)" in out and f"{NS}/{topic}" in out and "messages: 40" in out
    messages = read_mcap(output / "bag.mcap")
    assert [m.data for m in messages[f"{NS}/{topic}"]] == [f"burst {i}" for i in range(40)]
    assert (
        yaml.safe_load((output / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
            "version"
        ]
        == 9
    )


def test_console_script_refuses_a_bad_parameter_with_one_message(tmp_path):
    proc = start_recorder("-p", "storage:=xyz", "-p", f"output:={tmp_path / 'bag'}")
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines == [
        "bag_recorder: error: storage: expected one of 'mcap', 'sqlite3', got 'xyz'"
    ], err
    assert not (tmp_path / "bag").exists()


# ------------------------------------------------------------------ issue 9: nothing lost silently
def test_messages_the_write_queue_cannot_hold_are_counted_dropped(ros, tmp_path):
    """A storage that stalls while a burst arrives: what does not fit the queue is dropped and
    counted.

    The bag then holds exactly the messages counted as written, ``metadata.yaml``
    says so, and received = written + dropped.
    """
    import threading

    executor, node, rec_node = ros
    release = threading.Event()

    def stalled_write():  # a disk that stops answering for a while
        release.wait(10)

    recorder = BagRecorder(
        rec_node,
        tmp_path / "bag",
        ["chatter:std_msgs/msg/String"],
        queue_bytes=4096,
        write_hook=stalled_write,
    )
    pub = node.create_publisher(String, "chatter", QoSProfile(depth=100))
    assert spin_until(executor, lambda: pub.get_subscription_count() and recorder.subscribed)
    for i in range(60):
        pub.publish(String(data=f"{i:04d}" * 250))  # 1000 bytes
        executor.spin_once(timeout_sec=0.0)
    assert spin_until(executor, lambda: recorder.received == 60), recorder.summary()
    release.set()
    drain(executor, recorder, quiet=0.1)
    summary = recorder.close()
    status = recorder.topics[f"{NS}/chatter"]
    assert status.dropped > 0 and status.count + status.dropped == 60 == status.received, summary
    assert f"dropped {status.dropped}" in summary and "INCOMPLETE" in summary
    stored = read_mcap(tmp_path / "bag" / "bag.mcap")[f"{NS}/chatter"]
    assert len(stored) == status.count
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    assert info["message_count"] == status.count


def test_messages_the_middleware_never_delivered_are_counted_missed(ros, tmp_path):
    """A reader queue that overflows (depth 5, executor not spinning): the gaps in the sequence
    numbers say how many."""
    executor, node, rec_node = ros
    recorder = BagRecorder(rec_node, tmp_path / "bag", ["chatter:std_msgs/msg/String"], depth=5)
    pub = node.create_publisher(String, "chatter", QoSProfile(depth=100))
    assert spin_until(executor, lambda: pub.get_subscription_count() and recorder.subscribed)
    pub.publish(String(data="first"))
    assert spin_until(executor, lambda: recorder.received == 1)
    for i in range(50):  # the recorder does not run: its reader keeps the newest 5
        pub.publish(String(data=f"m{i}"))
    assert pub.wait_for_all_acked(Duration(seconds=5))
    drain(executor, recorder, quiet=0.2)
    summary = recorder.close()
    status = recorder.topics[f"{NS}/chatter"]
    assert status.received == 6 and status.count == 6 and status.missed == 45, summary
    assert "missed 45" in summary and status.lost == 0


def test_reindex_rebuilds_a_bag_that_was_never_closed(ros, tmp_path):
    """A recorder that never closes (killed): reindex makes a bag the usual readers open, with what
    was committed."""
    from rosbags.highlevel import AnyReader

    from catheter_control.ros.recorder import reindex

    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node,
        tmp_path / "bag",
        ["chatter:std_msgs/msg/String", "empty:std_msgs/msg/String"],
        flush_period=0.1,
    )
    pub = node.create_publisher(String, "chatter", 10)
    assert spin_until(executor, lambda: pub.get_subscription_count())
    for i in range(7):
        pub.publish(String(data=f"m{i}"))
    assert spin_until(executor, lambda: recorder.total == 7)
    spin_until(executor, lambda: False, timeout=0.4)  # the writer thread commits
    # The state a kill -9 leaves (a copy of the running recorder's bag): no summary, no footer,
    # no metadata.yaml, a reserve file.
    killed = tmp_path / "killed"
    shutil.copytree(tmp_path / "bag", killed)
    (killed / "bag.mcap").rename(killed / "killed.mcap")
    assert not (killed / "metadata.yaml").exists() and (killed / ".reserve").exists()
    counts = reindex(killed)
    assert counts == {f"{NS}/chatter": 7}
    assert not (killed / ".reserve").exists()
    with AnyReader([killed]) as reader:
        got = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
        [connection] = reader.connections
        assert connection.msgcount == 7 and connection.digest == store_hash("std_msgs/msg/String")
    assert got == [f"m{i}" for i in range(7)]
    recorder.close()


def store_hash(msgtype: str) -> str:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY).hash_rihs01(msgtype)
