"""Record profiles (issue 12 §5): each records exactly its topics; ``compact``'s cloud decimated,
nothing lost.

Every topic of the interface gets a publisher of its type and QoS; the bag is
read back with the ``mcap`` package and rosbags.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
import yaml

from catheter_control.nodes.bag_recorder import DEFAULTS, BagRecorderNode
from catheter_control.ros.interface import TOPICS, VISION_POINTS
from catheter_control.ros.recorder import (
    COMPACT_CLOUD_RATE,
    DEFAULT_PROFILE,
    PROFILES,
    BagRecorder,
    drain,
)

from ros_helpers import private_nodes, spin_until

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))

NS = f"/bag_profiles_{os.getpid()}"
CLOUD_RATE = 30.0  # Hz, the camera's
SECONDS = 3.3


@pytest.fixture
def ros():
    with private_nodes(NS, "profile_publisher", "profile_recorder") as nodes:
        yield nodes


def resolved(topic) -> str:
    return topic.name if topic.name.startswith("/") else f"{NS}/{topic.name}"


def test_the_profiles_are_what_the_issue_asks():
    names = {p: {t.name for t in profile.topics} for p, profile in PROFILES.items()}
    assert names["full"] == {t.name for t in TOPICS}
    assert names["control"] == names["full"] - {VISION_POINTS.name, "shape/markers"}
    assert names["compact"] == names["control"] | {VISION_POINTS.name}
    assert (
        PROFILES["compact"].max_rates == {VISION_POINTS.name: COMPACT_CLOUD_RATE}
        and COMPACT_CLOUD_RATE == 1.0
    )
    assert not PROFILES["full"].max_rates and not PROFILES["control"].max_rates
    assert DEFAULT_PROFILE == DEFAULTS["profile"] == "compact"


@pytest.mark.parametrize("profile", list(PROFILES))
def test_each_profile_records_exactly_its_topics(ros, tmp_path, profile):
    from mcap.reader import make_reader

    executor, node, rec_node = ros
    chosen = PROFILES[profile]
    recorder = BagRecorder(rec_node, tmp_path / "bag", chosen.entries, max_rates=chosen.max_rates)
    # Every topic of the interface is published, whether the profile records it or not.
    by_name = {t.name: t for t in TOPICS}
    pubs = {t.name: node.create_publisher(t.type, t.name, t.qos) for t in TOPICS}
    wanted = {t.name for t in chosen.topics}
    assert spin_until(
        executor,
        lambda: all(pubs[t].get_subscription_count() for t in wanted)
        and recorder.subscribed == {resolved(by_name[t]) for t in wanted},
    ), recorder.summary()
    sent = {t: 0 for t in pubs}
    start = time.monotonic()
    n = 0
    while (
        time.monotonic() - start < SECONDS
    ):  # the cloud at 30 Hz, every other topic once a frame too
        for name, pub in pubs.items():
            pub.publish(by_name[name].type())
            sent[name] += 1
        n += 1
        while time.monotonic() < start + n / CLOUD_RATE:
            executor.spin_once(timeout_sec=0.005)
    expected = sum(sent[t] for t in wanted)
    assert spin_until(executor, lambda: recorder.received >= expected), recorder.summary()
    drain(executor, recorder, quiet=0.2)
    recorder.close()
    assert recorder.lost == 0 and recorder.missed == 0, recorder.summary()

    log_times: dict[str, list[int]] = {}
    with next((tmp_path / "bag").glob("*.mcap")).open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for _, channel, message in reader.iter_messages(log_time_order=True):
            log_times.setdefault(channel.topic, []).append(message.log_time)
    assert set(log_times) == {resolved(by_name[t]) for t in wanted}
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    in_bag = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    for t in wanted:
        name = resolved(by_name[t])
        status = recorder.topics[name]
        # Nothing recorded is lost: what arrived is in the bag, or was decimated on purpose.
        assert status.received == sent[t] == status.count + status.decimated, recorder.summary()
        assert in_bag[name] == len(log_times[name]) == status.count
        if t in chosen.max_rates:
            rate = chosen.max_rates[t]
            slots = [int(stamp * rate // 1_000_000_000) for stamp in log_times[name]]
            # One per slot of 1/rate, and none skipped while the 30 Hz stream ran.
            assert slots == list(range(slots[0], slots[0] + len(slots)))
            assert (
                SECONDS * rate - 1 <= status.count <= SECONDS * rate + 2 and status.decimated > 0
            )
        else:
            assert status.decimated == 0 and status.count == sent[t]
    summary = recorder.summary()
    if chosen.max_rates:
        assert f"decimated {recorder.topics[resolved(VISION_POINTS)].decimated} to 1 Hz" in summary


@pytest.mark.parametrize("profile", [None, "full", "control"])
def test_the_node_records_its_profiles_topics(ros, tmp_path, profile):
    from rclpy.parameter import Parameter

    executor, node, _ = ros
    overrides = [Parameter("output", value=str(tmp_path / "bag"))]
    if profile is not None:
        overrides.append(Parameter("profile", value=profile))
    recorder_node = BagRecorderNode(
        namespace=NS, context=node.context, parameter_overrides=overrides
    )
    try:
        chosen = PROFILES[profile or DEFAULT_PROFILE]
        assert set(recorder_node.recorder.topics) == {resolved(t) for t in chosen.topics}
        rates = {
            name: s.max_rate
            for name, s in recorder_node.recorder.topics.items()
            if s.max_rate is not None
        }
        assert rates == {resolved(VISION_POINTS): 1.0} if chosen.max_rates else rates == {}
        assert recorder_node.get_parameter("profile").value == chosen.name
    finally:
        recorder_node.destroy_node()


def test_a_bad_profile_is_refused_with_one_message(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "catheter_control.nodes.bag_recorder",
            "--ros-args",
            "-r",
            f"__ns:={NS}",
            "-p",
            "profile:=tiny",
            "-p",
            f"output:={tmp_path / 'bag'}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [
        "bag_recorder: error: profile: expected one of 'full', 'control', 'compact', got 'tiny'"
    ], proc.stderr
    assert not (tmp_path / "bag").exists()


def test_a_rate_that_is_not_positive_is_refused(ros, tmp_path):
    _, _, rec_node = ros
    with pytest.raises(ValueError, match="max_rates 'vision/points': 0.0 is not a rate > 0 Hz"):
        BagRecorder(
            rec_node,
            tmp_path / "bag",
            PROFILES["compact"].entries,
            max_rates={"vision/points": 0.0},
        )
    assert not (tmp_path / "bag").exists()
