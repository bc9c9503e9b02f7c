"""Regenerate ``test/data/identify_bag/`` (+ ``identify_bag.json``): an excitation bag on a "true"
catheter.

The simulated plant (``tendon_drive``, linear plant) runs a catheter unlike the
nominal one: both articulating sections' bending stiffness x1.2 and tendon
zero offsets of [0.5, -0.5, 0.3, 0] mm (the plant's ``catheter.tendon_zero_offsets``:
the tendons sit at the encoder reading minus them); every other node, and the commands, use the
nominal ``config/catheter.yaml``. ``catheter_demo --scenario excite`` sends 20 random
taut commands (seed 11), each settled and held 0.5 s, and the bag keeps only
``tendon_states``, ``tip_measured``, ``configuration_measured`` and
``tendon_command``. ``identify_bag.json`` holds the true parameters (the plant's
complete ``catheter.*`` block and the zero offsets), the run's command line and
the commands with their settled windows (ROS times), for the identification's tests.

Run from the repository root (~40 s; replaces the bag)::

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=<free id> PYTHONPATH=. \\
        .venv/bin/python test/data/make_identify_bag.py
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from catheter_control.model import default_parameters, default_parameters_path

HERE = Path(__file__).resolve().parent
BAG = HERE / "identify_bag"
META = HERE / "identify_bag.json"
#: The true catheter's differences from the nominal one.
BENDING_STIFFNESS_FACTOR = 1.2  # articulating sections (1 and 2)
ZERO_OFFSETS = [0.5e-3, -0.5e-3, 0.3e-3, 0.0]  # [m], the plant's catheter.tendon_zero_offsets
SAMPLES, SEED = 20, 11
TOPICS = ("tendon_states", "tip_measured", "configuration_measured", "tendon_command")


def true_catheter() -> dict:
    """The plant's complete ``catheter.*`` block: the nominal one with the articulating sections
    stiffer."""
    values = default_parameters().to_ros_parameters()
    stiffness = list(values["section_bending_stiffness"])
    values["section_bending_stiffness"] = [stiffness[0]] + [
        k * BENDING_STIFFNESS_FACTOR for k in stiffness[1:]
    ]
    values["tendon_zero_offsets"] = list(ZERO_OFFSETS)
    return values


def main() -> int:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
    catheter = true_catheter()
    with tempfile.TemporaryDirectory() as tmp:
        plant = Path(tmp) / "true_catheter.yaml"
        plant.write_text(
            yaml.safe_dump({"/**": {"ros__parameters": {"catheter": catheter}}}, sort_keys=False)
        )
        args = [
            "--scenario",
            "excite",
            "--samples",
            str(SAMPLES),
            "--seed",
            str(SEED),
            "--plant",
            "linear",
            "--plant-params",
            "<true_catheter.yaml>",
            "--record-topics",
            ",".join(TOPICS),
        ]
        command = [sys.executable, "-m", "catheter_control.tools.demo"] + [
            str(plant) if a.startswith("<") else a for a in args
        ]
        proc = subprocess.run(
            command + ["--output", str(Path(tmp) / "out")],
            env=env,
            text=True,
            capture_output=True,
            timeout=600,
        )
        print(proc.stdout[-4000:], proc.stderr[-2000:], sep="\n")
        if proc.returncode != 0:
            return proc.returncode
        (run,) = list((Path(tmp) / "out").iterdir())
        with open(run / "excite.csv", newline="") as f:
            commands = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
        if BAG.exists():
            shutil.rmtree(BAG)
        shutil.copytree(run / "bag", BAG)
    META.write_text(
        json.dumps(
            {
                "description": "excitation bag on a simulated catheter unlike the nominal one "
                "(test/data/make_identify_bag.py)",
                "nominal_parameters": str(default_parameters_path().name),
                "true_catheter": catheter,
                "tendon_zero_offsets": ZERO_OFFSETS,
                "bending_stiffness_factor": BENDING_STIFFNESS_FACTOR,
                "plant": "linear",
                "namespace": "/catheter",
                "topics": list(TOPICS),
                "demo_arguments": args,
                "commands": commands,
            },
            indent=1,
        )
        + "\n"
    )
    size = sum(p.stat().st_size for p in BAG.rglob("*") if p.is_file())
    print(f"wrote {BAG} ({size / 1e6:.2f} MB) and {META}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
