"""The recorder's MCAP as ``ros2 bag record`` (rosbag2 Jazzy, ``rosbag2_storage_mcap``) writes it,
and checkable.

Issue 12 §5: chunk, data and summary CRCs (a flipped bit is refused, not
returned as a wrong value), ``topic_type_hash`` in each channel's metadata,
the ``rosbag2`` metadata record with ``ROS_DISTRO``, zstd chunks; a bag whose
recorder was SIGKILLed comes back from ``--reindex`` whole for the readers that
need a summary, CRCs validated. Read with the ``mcap`` package (indexed and
stream readers) and rosbags, never with the code that wrote them.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest
import yaml
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray

from catheter_control.ros.recorder import ROS_DISTRO, BagRecorder, drain

from ros_helpers import private_nodes, spin_until

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))

NS = f"/bag_integrity_{os.getpid()}"
N = 40
#: A value no other field of the bag holds, to find (and flip a bit of) in an uncompressed chunk.
MARK = 12345.678
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


@pytest.fixture
def ros():
    with private_nodes(NS, "integrity_publisher", "integrity_recorder") as nodes:
        yield nodes


def record(
    ros, output: Path, compression: str = "zstd"
) -> tuple[BagRecorder, list[list[float]], str]:
    """Record N goals (message i: [i, MARK, -i]); the closed recorder, the data sent, the
    publisher's type hash."""
    executor, node, rec_node = ros
    recorder = BagRecorder(
        rec_node, output, ["goal:std_msgs/msg/Float64MultiArray"], compression=compression
    )
    pub = node.create_publisher(Float64MultiArray, "goal", QoSProfile(depth=100))
    assert spin_until(executor, lambda: pub.get_subscription_count() and recorder.subscribed)
    sent = [[float(i), MARK, -float(i)] for i in range(N)]
    for data in sent:
        pub.publish(Float64MultiArray(data=data))
        executor.spin_once(timeout_sec=0.0)
    assert spin_until(executor, lambda: recorder.total >= N), recorder.summary()
    [info] = node.get_publishers_info_by_topic(f"{NS}/goal")
    drain(executor, recorder, quiet=0.1)
    recorder.close()
    return recorder, sent, str(info.topic_type_hash)


def mcap_file(bag: Path) -> Path:
    [path] = bag.glob("*.mcap")
    return path


def indexed_messages(path: Path, validate: bool = True) -> list[list[float]]:
    """Decoded ``data`` of every message, through the summary (chunk indexes), CRCs validated."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=validate, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None and reader.get_summary().chunk_indexes
        return [
            list(decoded.data)
            for _, _, _, decoded in reader.iter_decoded_messages(log_time_order=True)
        ]


def stream_records(path: Path, emit_chunks: bool = False) -> list:
    """Every record, read in order; chunk CRCs (when broken up) and the data-section CRC
    validated."""
    from mcap.stream_reader import StreamReader

    with path.open("rb") as f:
        return list(StreamReader(f, validate_crcs=True, emit_chunks=emit_chunks).records)


def check_summary_crc(path: Path) -> int:
    """The footer's summary CRC recomputed (the Python reader does not check it); returns it."""
    data = path.read_bytes()
    footer = data[-8 - 29 : -8]
    opcode, length, summary_start, offsets_start, crc = struct.unpack("<BQQQI", footer)
    assert opcode == 0x02 and length == 20 and summary_start > 0
    assert crc != 0 and crc == zlib.crc32(
        data[summary_start : -8 - 4]
    ), "summary CRC does not match"
    return crc


def rosbags_messages(bag: Path) -> list[list[float]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return [list(reader.deserialize(raw, c.msgtype).data) for c, _, raw in reader.messages()]


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_chunk_data_and_summary_crcs_are_written_and_hold(ros, tmp_path, compression):
    from mcap.records import Chunk, DataEnd

    _, sent, _ = record(ros, tmp_path / "bag", compression)
    path = mcap_file(tmp_path / "bag")
    stream_records(path)  # raises on any chunk or data CRC mismatch
    records = stream_records(path, emit_chunks=True)
    chunks = [r for r in records if isinstance(r, Chunk)]
    [data_end] = [r for r in records if isinstance(r, DataEnd)]
    assert chunks and all(c.uncompressed_crc != 0 for c in chunks)
    assert data_end.data_section_crc != 0
    check_summary_crc(path)
    assert indexed_messages(path) == sent
    assert rosbags_messages(tmp_path / "bag") == sent


def flip_a_bit_of_the_mark(path: Path) -> None:
    """Flip the lowest mantissa bit of one MARK in the (uncompressed) chunk: still a plausible
    double."""
    data = bytearray(path.read_bytes())
    at = data.find(struct.pack("<d", MARK))
    assert at > 0
    data[at] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_flipped_bit_in_a_chunk_is_refused_not_returned(ros, tmp_path):
    from mcap.stream_reader import CRCValidationError
    from rosbags.rosbag2 import ReaderError

    _, sent, _ = record(ros, tmp_path / "bag", "none")
    path = mcap_file(tmp_path / "bag")
    flip_a_bit_of_the_mark(path)
    # What the CRC is for: without it the reader returns a wrong value, silently.
    wrong = indexed_messages(path, validate=False)
    assert wrong != sent and sum(a != b for a, b in zip(wrong, sent)) == 1
    with pytest.raises(CRCValidationError):
        indexed_messages(path)
    with pytest.raises(CRCValidationError):
        stream_records(path)
    with pytest.raises(ReaderError, match="checksum"):
        rosbags_messages(tmp_path / "bag")


def test_a_flipped_bit_in_a_zstd_chunk_is_refused(ros, tmp_path):
    from mcap.reader import make_reader

    record(ros, tmp_path / "bag", "zstd")
    path = mcap_file(tmp_path / "bag")
    with path.open("rb") as f:
        [index] = make_reader(f).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    # The chunk record: opcode, length, start, end, size, crc, compression (len + "zstd"), records
    # length, records.
    records_at = index.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8
    assert data[records_at : records_at + 4] == ZSTD_MAGIC
    data[records_at + index.compressed_size // 2] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(Exception):  # the decompressor or the CRC: never a silently wrong message
        indexed_messages(path)


def test_compressed_chunks_are_zstd_by_default(ros, tmp_path):
    from mcap.reader import make_reader

    record(ros, tmp_path / "bag")
    path = mcap_file(tmp_path / "bag")
    data = path.read_bytes()
    with path.open("rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
    assert indexes and {i.compression for i in indexes} == {"zstd"}
    for i in indexes:
        at = i.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8
        assert data[at : at + 4] == ZSTD_MAGIC and i.compressed_size < i.uncompressed_size


def installed_hash(msgtype: str) -> str:
    from ament_index_python.packages import get_package_share_directory

    pkg, _, cls = msgtype.split("/")
    description = json.loads(
        (Path(get_package_share_directory(pkg)) / "msg" / f"{cls}.json").read_text()
    )
    return next(h["hash_string"] for h in description["type_hashes"] if h["type_name"] == msgtype)


def test_channel_metadata_holds_the_types_real_hash(ros, tmp_path):
    from mcap.reader import make_reader

    _, _, wire = record(ros, tmp_path / "bag")
    assert wire.startswith("RIHS01_") and wire == installed_hash("std_msgs/msg/Float64MultiArray")
    with mcap_file(tmp_path / "bag").open("rb") as f:
        [channel] = make_reader(f).get_summary().channels.values()
    assert channel.metadata["topic_type_hash"] == wire
    assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    [topic] = info["topics_with_message_count"]
    assert topic["topic_metadata"]["type_description_hash"] == wire


def test_the_rosbag2_metadata_record_gives_the_ros_distro(ros, tmp_path):
    from mcap.reader import make_reader

    record(ros, tmp_path / "bag")
    with mcap_file(tmp_path / "bag").open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        [metadata] = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        [index] = reader.get_summary().metadata_indexes
    assert ROS_DISTRO == "jazzy" and metadata.metadata["ROS_DISTRO"] == "jazzy"
    assert index.name == "rosbag2"
    # rosbags' copy of metadata.yaml, as before (its own reader and tools use it)
    serialized = yaml.safe_load(metadata.metadata["serialized_metadata"])
    assert serialized["ros_distro"] == "jazzy"


def test_a_sigkilled_recorder_is_reindexed_into_a_bag_the_indexed_readers_open(tmp_path):
    """SIGKILL mid-recording; ``--reindex`` rewrites summary and footer; indexed readers, CRCs
    validated, read it."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "catheter_control.nodes.bag_recorder",
            "--ros-args",
            "-r",
            f"__ns:={NS}",
            "-p",
            f"output:={bag}",
            "-p",
            "flush_period:=0.1",
            "-p",
            "topics:=['goal:std_msgs/msg/Float64MultiArray']",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("killer", namespace=NS, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        pub = node.create_publisher(Float64MultiArray, "goal", QoSProfile(depth=100))
        assert spin_until(
            executor, lambda: pub.get_subscription_count() > 0 or proc.poll() is not None, 30
        )
        assert proc.poll() is None, proc.communicate(timeout=5)
        spin_until(
            executor, lambda: False, 1.0
        )  # both sides matched (a volatile reader drops what comes before)
        sent = []
        for i in range(200):
            sent.append([float(i), MARK, -float(i)])
            pub.publish(Float64MultiArray(data=sent[-1]))
            time.sleep(0.005)
        spin_until(
            executor, lambda: False, 0.6
        )  # > flush_period: committed; the recorder is still recording
        assert proc.poll() is None
        proc.kill()  # SIGKILL: no summary, no footer, no metadata.yaml
        proc.communicate(timeout=10)
        executor.shutdown()
        node.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.shutdown(context=context)
    path = mcap_file(bag)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(Exception):  # the indexed reader refuses a file without summary and footer
        indexed_messages(path)
    fixed = subprocess.run(
        [sys.executable, "-m", "catheter_control.nodes.bag_recorder", "--reindex", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert fixed.returncode == 0, fixed.stderr
    got = indexed_messages(path)  # summary, chunk indexes, chunk CRCs validated
    assert got == sent  # everything published before the last commit, nothing else
    stream_records(path)  # data-section CRC too
    check_summary_crc(path)
    assert rosbags_messages(bag) == sent
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f)
        [channel] = reader.get_summary().channels.values()
        [metadata] = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert channel.metadata["topic_type_hash"] == installed_hash("std_msgs/msg/Float64MultiArray")
    assert metadata.metadata["ROS_DISTRO"] == "jazzy"
