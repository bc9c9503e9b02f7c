"""Benchmark of ``bag_recorder`` under the default suite plus a 1 kHz goal stream: before/after,
same run.

``python benchmarks/recorder.py`` (``--seconds 20``; ``--quick``: 8 s) starts
the simulated suite (:class:`catheter_control.tools.launcher.Suite`, every
node of it, in a namespace of its own), then records it twice, one recorder
after the other, while this process publishes ``configuration_goal`` at
1 kHz (reliable, the interface's QoS):

* **before**: the first recorder's way: writing in the executor's callbacks,
  reader depth 100, no chunk compression (``threaded:=false depth:=100
  compression:=none``);
* **after**: the defaults: a writer thread behind a bounded queue, reader
  depth 1000, zstd chunks.

Per topic it prints what was published (goals: counted here; the suite's topics: what the recorder
received plus the gaps in the publishers' sequence numbers it saw), received, written
(``metadata.yaml``), lost (received, not written), missed (never delivered) and the written rate
[messages/s: goals over the goal stream's time, the others over the recorder's]. The machine is
shared and noisy: nothing here asserts a timing.

``--profiles`` (issue 12 §5) instead records the running suite with three
recorders at once, one per profile (``full``, ``control``, ``compact``; the
same messages reach all three), while this process alternates the Fig. 8
goal and the straight catheter every 3 s, and prints per profile the bag size
and MB per minute of messages span, the messages per topic, and the
write throughput of the chunk compressions on the ``full`` bag's messages
(rewritten in memory with each compression, same run).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))

from catheter_control.model import BeamConfigurationModel, default_parameters  # noqa: E402
from catheter_control.model.scenarios import fig8_goal  # noqa: E402
from catheter_control.tools.launcher import Suite  # noqa: E402

MODES = {
    "before": {"threaded": "false", "depth": "100", "compression": "none"},
    "after": {},
}
GOAL_RATE = 1000.0  # Hz

_LINE = re.compile(r"^\s+(/\S+)\s+\S+\s+(\d+)(?:\s+\((.*)\))?$")


def parse_summary(text: str) -> dict[str, dict[str, int]]:
    """Per topic: written and, where the recorder lists them, received/dropped/failed/missed."""
    out = {}
    for line in text.splitlines():
        m = _LINE.match(line)
        if not m:
            continue
        row = {"written": int(m.group(2))}
        for part in (m.group(3) or "").split(", "):
            key, _, value = part.partition(" ")
            if value.isdigit():
                row[key] = int(value)
        out[m.group(1)] = row
    return out


def publish_goals(namespace: str, seconds: float, stop: threading.Event, result: dict) -> None:
    """Publish ``configuration_goal`` at :data:`GOAL_RATE` for ``seconds`` (deadline-paced)."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from catheter_control.ros.interface import CONFIGURATION_GOAL

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("goal_stream", namespace=namespace, context=context)
    pub = node.create_publisher(Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos)
    goal = [float(v) for v in fig8_goal(BeamConfigurationModel(default_parameters()))]
    deadline = time.monotonic() + 2.0
    while not pub.get_subscription_count() and time.monotonic() < deadline:
        time.sleep(0.01)
    n, start = 0, time.monotonic()
    while not stop.is_set() and time.monotonic() - start < seconds:
        goal[0] = 1e-6 * (n % 1000)  # a distinct, harmless goal each time
        pub.publish(Float64MultiArray(data=goal))
        n += 1
        delay = start + n / GOAL_RATE - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    result["published"] = n
    result["seconds"] = time.monotonic() - start
    node.destroy_node()
    rclpy.shutdown(context=context)


def record(suite: Suite, mode: str, parameters: dict, seconds: float, workdir: Path) -> dict:
    """Record the running suite with one recorder configuration; per-topic figures."""
    bag = workdir / f"bag_{mode}"
    name = f"recorder_{mode}"
    cmd = [
        sys.executable,
        "-m",
        "catheter_control.nodes.bag_recorder",
        "--ros-args",
        "-r",
        f"__ns:={suite.namespace}",
        "-r",
        f"__node:=bag_recorder_{mode}",
        "-p",
        f"output:={bag}",
    ]
    for key, value in parameters.items():
        cmd += ["-p", f"{key}:={value}"]
    suite.group.start(name, cmd)
    time.sleep(4.0)  # discovery, subscriptions
    result: dict = {}
    stop = threading.Event()
    publisher = threading.Thread(
        target=publish_goals, args=(suite.namespace, seconds, stop, result)
    )
    publisher.start()
    publisher.join()
    time.sleep(0.5)
    code = suite.group.stop(name, 20.0)
    log = (workdir / "logs" / f"{name}.log").read_text(errors="replace")
    rows = parse_summary(log)
    span = re.search(r"recorded for ([\d.]+) s", log)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for t in info["topics_with_message_count"]:
        rows.setdefault(t["topic_metadata"]["name"], {})["bag"] = t["message_count"]
    goal_topic = f"{suite.namespace}/configuration_goal"
    rows.setdefault(goal_topic, {})["published"] = result.get("published", 0)
    return {
        "rows": rows,
        "exit": code,
        "seconds": result.get("seconds", seconds),
        "goal_topic": goal_topic,
        "recorded": float(span.group(1)) if span else seconds,
    }


def alternate_goals(namespace: str, seconds: float) -> int:
    """Publish the Fig. 8 goal and the straight catheter alternately, every 3 s, for ``seconds``;
    goals sent."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from catheter_control.ros.interface import CONFIGURATION_GOAL

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("profile_goals", namespace=namespace, context=context)
    pub = node.create_publisher(Float64MultiArray, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos)
    goal = [float(v) for v in fig8_goal(BeamConfigurationModel(default_parameters()))]
    n, start = 0, time.monotonic()
    while time.monotonic() - start < seconds:
        pub.publish(Float64MultiArray(data=goal if n % 2 == 0 else [0.0] * len(goal)))
        n += 1
        time.sleep(min(3.0, max(0.0, start + seconds - time.monotonic())))
    node.destroy_node()
    rclpy.shutdown(context=context)
    return n


def write_throughput(bag: Path, repeats: int = 3) -> dict[str, tuple[float, float]]:
    """Rewrite ``bag``'s messages in memory through the recorder's MCAP storage, per compression:
    (MB/s, ratio)."""
    from mcap.reader import make_reader

    from catheter_control.ros.recorder import COMPRESSIONS
    from catheter_control.ros.recorder.mcap_storage import McapStorage
    from catheter_control.ros.recorder.metadata import Connection
    from catheter_control.ros.recorder.msgtypes import jazzy_typestore, message_definition

    with next(bag.glob("*.mcap")).open("rb") as f:
        reader = make_reader(f)
        messages = [
            (ch.topic, sch.name, m.log_time, m.data) for sch, ch, m in reader.iter_messages()
        ]
    raw = sum(len(m[3]) for m in messages)
    store = jazzy_typestore()
    out = {}
    for compression in COMPRESSIONS:
        best = float("inf")
        for k in range(repeats):
            with tempfile.TemporaryDirectory(prefix="bench_write_") as tmp:
                target = Path(tmp) / "bag"
                target.mkdir()
                storage = McapStorage(
                    target, compression, chunk_size=2**19
                )  # the recorder's chunk size
                channels = {}
                start = time.perf_counter()
                for topic, msgtype, stamp, data in messages:
                    if topic not in channels:
                        channels[topic] = storage.add_connection(
                            Connection(
                                topic,
                                msgtype,
                                message_definition(store, msgtype),
                                store.hash_rihs01(msgtype),
                            )
                        )
                    if storage.chunk_full(len(data)):
                        storage.commit()
                    storage.write(channels[topic], stamp, data)
                storage.close("")
                best = min(best, time.perf_counter() - start)
                size = storage.path.stat().st_size
        out[compression] = (raw / best / 1e6, raw / size)
    return out


def profiles(seconds: float) -> int:
    """Record the suite with one recorder per profile at once; print sizes and MB/min (see the
    module docstring)."""
    from catheter_control.ros.recorder import PROFILES

    with tempfile.TemporaryDirectory(prefix="bench_profiles_") as tmp:
        workdir = Path(tmp)
        suite = Suite(namespace=f"/bench_prof_{os.getpid()}", log_dir=workdir / "logs")
        rows = {}
        try:
            suite.start()
            time.sleep(8.0)  # the suite settles (the drive is activated)
            for name in PROFILES:
                cmd = [
                    sys.executable,
                    "-m",
                    "catheter_control.nodes.bag_recorder",
                    "--ros-args",
                    "-r",
                    f"__ns:={suite.namespace}",
                    "-r",
                    f"__node:=bag_recorder_{name}",
                    "-p",
                    f"output:={workdir / name}",
                    "-p",
                    f"profile:={name}",
                ]
                suite.group.start(f"recorder_{name}", cmd)
            time.sleep(5.0)  # discovery
            goals = alternate_goals(suite.namespace, seconds)
            codes = {name: suite.group.stop(f"recorder_{name}", 20.0) for name in PROFILES}
            for name in PROFILES:
                bag = workdir / name
                info = yaml.safe_load((bag / "metadata.yaml").read_text())[
                    "rosbag2_bagfile_information"
                ]
                size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
                span = info["duration"]["nanoseconds"] * 1e-9
                counts = {
                    t["topic_metadata"]["name"].split("/", 2)[-1]: t["message_count"]
                    for t in info["topics_with_message_count"]
                }
                rows[name] = (size, span, counts, codes[name])
            throughput = write_throughput(workdir / "full")
        finally:
            suite.stop()
    print(
        f"bag_recorder profiles: default suite, Fig. 8 goal / straight every 3 s ({goals} goals), "
        f"{seconds:.0f} s, ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, {os.cpu_count()} "
        "cores, zstd chunks"
    )
    print(
        f"  {'profile':<9}{'bag MB':>9}{'span s':>8}{'MB/min':>9}{'exit':>6}  messages per topic"
    )
    for name, (size, span, counts, code) in rows.items():
        per_min = size / 1e6 / span * 60 if span else float("nan")
        listed = ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))
        print(f"  {name:<9}{size / 1e6:>9.2f}{span:>8.1f}{per_min:>9.2f}{code:>6}  {listed}")
    print(
        "  write throughput of the full bag's messages through the recorder's MCAP storage "
        "(best of 3):"
    )
    for compression, (rate, ratio) in throughput.items():
        print(f"    {compression:<5} {rate:8.1f} MB/s of messages, size ratio {ratio:5.2f}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="recording time per mode [s]")
    parser.add_argument("--quick", action="store_true", help="8 s per mode")
    parser.add_argument(
        "--profiles",
        action="store_true",
        help="measure the record profiles (MB/min) and the compressions' write throughput",
    )
    args = parser.parse_args()
    seconds = 8.0 if args.quick else args.seconds
    if args.profiles:
        return profiles(seconds if args.seconds != 20.0 or args.quick else 60.0)
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        workdir = Path(tmp)
        suite = Suite(namespace=f"/bench_rec_{os.getpid()}", log_dir=workdir / "logs")
        suite.start()
        try:
            time.sleep(5.0)  # the suite settles
            results = {
                mode: record(suite, mode, params, seconds, workdir)
                for mode, params in MODES.items()
            }
        finally:
            suite.stop()
    print(
        f"bag_recorder: default suite + configuration_goal at {GOAL_RATE:.0f} Hz, {seconds:.0f} "
        "s per mode, "
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, {os.cpu_count()} cores"
    )
    for mode, r in results.items():
        params = " ".join(f"{k}:={v}" for k, v in MODES[mode].items()) or "defaults"
        print(f"\n{mode} ({params}); exit code {r['exit']}")
        print(
            "  "
            f"{'topic':<44}{'published':>10}{'received':>10}{'in bag':>9}{'lost':>7}{'missed':>8}"
            f"{'msg/s':>9}"
        )
        for topic, row in sorted(r["rows"].items()):
            written = row.get("bag", row.get("written", 0))
            received = row.get("received", row.get("written", 0))
            lost = row.get("dropped", 0) + row.get("failed", 0)
            missed = row.get("missed", 0)
            published = row.get("published", received + missed)
            short = topic.split("/", 2)[-1] if topic.count("/") > 1 else topic
            duration = r["seconds"] if topic == r["goal_topic"] else r["recorded"]
            print(
                f"  {short:<44}{published:>10d}{received:>10d}{written:>9d}{lost:>7d}{missed:>8d}"
                f"{written / duration:>9.1f}"
            )
        goal = r["rows"][r["goal_topic"]]
        share = goal.get("bag", 0) / max(1, goal["published"])
        print(
            f"  configuration_goal in the bag: {goal.get('bag', 0)} of "
            f"{goal['published']} published "
            f"({100 * share:.1f} %)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
