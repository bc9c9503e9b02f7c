"""Benchmark of ``bag_recorder`` under the default suite plus a 1 kHz goal stream: before/after, same run.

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

Per topic it prints what was published (goals: counted here; the suite's
topics: what the recorder received plus the gaps in the publishers' sequence
numbers it saw), received, written (``metadata.yaml``), lost (received, not
written), missed (never delivered) and the written rate [messages/s: goals over the goal stream's time, the
others over the recorder's]. The
machine is shared and noisy: nothing here asserts a timing.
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
    cmd = [sys.executable, "-m", "catheter_control.nodes.bag_recorder", "--ros-args",
           "-r", f"__ns:={suite.namespace}", "-r", f"__node:=bag_recorder_{mode}", "-p", f"output:={bag}"]
    for key, value in parameters.items():
        cmd += ["-p", f"{key}:={value}"]
    suite.group.start(name, cmd)
    time.sleep(4.0)  # discovery, subscriptions
    result: dict = {}
    stop = threading.Event()
    publisher = threading.Thread(target=publish_goals, args=(suite.namespace, seconds, stop, result))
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
    return {"rows": rows, "exit": code, "seconds": result.get("seconds", seconds), "goal_topic": goal_topic,
            "recorded": float(span.group(1)) if span else seconds}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="recording time per mode [s]")
    parser.add_argument("--quick", action="store_true", help="8 s per mode")
    args = parser.parse_args()
    seconds = 8.0 if args.quick else args.seconds
    with tempfile.TemporaryDirectory(prefix="bench_recorder_") as tmp:
        workdir = Path(tmp)
        suite = Suite(namespace=f"/bench_rec_{os.getpid()}", log_dir=workdir / "logs")
        suite.start()
        try:
            time.sleep(5.0)  # the suite settles
            results = {mode: record(suite, mode, params, seconds, workdir) for mode, params in MODES.items()}
        finally:
            suite.stop()
    print(f"bag_recorder: default suite + configuration_goal at {GOAL_RATE:.0f} Hz, {seconds:.0f} s per mode, "
          f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}, {os.cpu_count()} cores")
    for mode, r in results.items():
        params = " ".join(f"{k}:={v}" for k, v in MODES[mode].items()) or "defaults"
        print(f"\n{mode} ({params}); exit code {r['exit']}")
        print(f"  {'topic':<44}{'published':>10}{'received':>10}{'in bag':>9}{'lost':>7}{'missed':>8}{'msg/s':>9}")
        for topic, row in sorted(r["rows"].items()):
            written = row.get("bag", row.get("written", 0))
            received = row.get("received", row.get("written", 0))
            lost = row.get("dropped", 0) + row.get("failed", 0)
            missed = row.get("missed", 0)
            published = row.get("published", received + missed)
            short = topic.split("/", 2)[-1] if topic.count("/") > 1 else topic
            duration = r["seconds"] if topic == r["goal_topic"] else r["recorded"]
            print(f"  {short:<44}{published:>10d}{received:>10d}{written:>9d}{lost:>7d}{missed:>8d}"
                  f"{written / duration:>9.1f}")
        goal = r["rows"][r["goal_topic"]]
        share = goal.get("bag", 0) / max(1, goal["published"])
        print(f"  configuration_goal in the bag: {goal.get('bag', 0)} of {goal['published']} published "
              f"({100 * share:.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
