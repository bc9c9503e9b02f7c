"""Fault kinds of the nodes' parameter files (``--ros-args --params-file FILE``) and ``-p`` overrides.

Each kind starts a node process with the bad file and asserts that it stops
at once with exit status 2 and, as its last line, one message naming the node
and the parameter (or the file) and what was expected, without a traceback: a
node never runs on parameters it did not understand (a misspelt tension limit
ran the drive at the default 20 N).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

DEFAULT_YAML = Path(__file__).resolve().parents[2] / "config" / "catheter.yaml"


def start(node: str, params: Path | None, *overrides: str) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", f"catheter_control.nodes.{node}", "--ros-args", "-r", "__ns:=/param_faults"]
    if params is not None:
        command += ["--params-file", str(params)]
    for item in overrides:
        command += ["-p", item]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    # a node that wrongly accepts the file keeps running: the timeout ends the kind as a failure
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)


def own(node: str, text: str) -> str:
    """The default file plus ``text`` under ``node``'s own section (in any namespace)."""
    body = "".join(f"    {line}\n" for line in text.splitlines())
    return DEFAULT_YAML.read_text() + f"/**/{node}:\n  ros__parameters:\n{body}"


def kind(name: str, *values, id: str):
    return pytest.param(*values, marks=pytest.mark.fault("parameter files", name), id=id)


FILES = [
    kind("misspelt safety limit", "tendon_drive", own("tendon_drive", "tension_limt: 5.0"),
         "tendon_drive: error: tension_limt: not a parameter of tendon_drive (did you mean tension_limit?)",
         id="typo-limit"),
    kind("unknown parameter of the node", "shape", own("shape", "smoothing_factor: 2.0"),
         "shape: error: smoothing_factor: not a parameter of shape", id="unknown"),
    kind("unknown catheter field", "configuration_command",
         DEFAULT_YAML.read_text().replace("outer_radius: 0.002", "outer_radius: 0.002\n      tip_mass: 0.001"),
         "configuration_command: error: catheter.tip_mass: not a parameter of configuration_command", id="catheter"),
    kind("misspelt catheter field", "slack_estimator",
         DEFAULT_YAML.read_text().replace("outer_radius: 0.002", "outer_radius: 0.002\n      outer_radiu: 0.003"),
         "slack_estimator: error: catheter.outer_radiu: not a parameter of slack_estimator (did you mean "
         "catheter.outer_radius?)", id="catheter-typo"),
    kind("unknown rod field on a node without the rod", "sim_camera",
         DEFAULT_YAML.read_text().replace("steps_per_section: [24, 24, 24]", "steps_per_section: [24, 24, 24]\n"
                                          "      damping: 0.1"),
         "sim_camera: error: rod.damping: not a parameter of sim_camera", id="rod-unknown"),
    kind("misspelt rod field on the drive", "tendon_drive",
         DEFAULT_YAML.read_text().replace("steps_per_section: [24, 24, 24]", "step_per_section: [24, 24, 24]"),
         "tendon_drive: error: rod.step_per_section: not a parameter of tendon_drive (did you mean "
         "rod.steps_per_section?)", id="rod-typo"),
    kind("text where a number is expected", "tendon_drive", own("tendon_drive", "tension_limit: high"),
         "tendon_drive: error: tension_limit: expected a double in [1e-06, 10000.0] [N]", id="type"),
    kind("integer where a double is expected", "tendon_drive", own("tendon_drive", "publish_rate: 250"),
         "tendon_drive: error: publish_rate: expected a double in [1.0, 10000.0] [Hz]", id="int-double"),
    kind("value out of range", "tendon_drive", own("tendon_drive", "tension_limit: 1.0e6"),
         "tendon_drive: error: tension_limit: expected a value in [1e-06, 10000.0] [N], got 1000000.0", id="range"),
    kind("negative seed", "tendon_drive", own("tendon_drive", "seed: -5"),
         "tendon_drive: error: seed: expected a value in [0, ", id="seed"),
    kind("negative set-point speed", "tendon_drive", own("tendon_drive", "max_setpoint_speed: -1.0"),
         "tendon_drive: error: max_setpoint_speed: expected a value in [0.0, 10.0] [m/s], got -1.0", id="speed"),
    kind("not one of the choices", "tendon_drive", own("tendon_drive", "backend: hardware"),
         "tendon_drive: error: backend: expected one of", id="choice"),
    kind("partial catheter", "shape",
         "/**:\n  ros__parameters:\n    catheter:\n      section_lengths: [0.7, 0.064, 0.061]\n",
         "shape: error: catheter.section_axial_stiffness: missing from the parameter file", id="partial"),
    kind("inconsistent catheter", "sim_camera",
         DEFAULT_YAML.read_text().replace("tendon_sections: [1, 1, 2, 2]", "tendon_sections: [1, 1, 2, 7]"),
         "sim_camera: error: catheter.tendon_sections[3]", id="inconsistent"),
    kind("binary parameter file", "slack_estimator", bytes(range(128, 256)) * 2,
         "slack_estimator: error: failed to initialize rcl: Couldn't parse params file", id="binary"),
    kind("missing parameter file", "configuration_command", None,
         "configuration_command: error: failed to initialize rcl: Couldn't parse params file", id="missing"),
    kind("parameter file a YAML list", "shape", "- 1\n- 2\n",
         "shape: error: failed to initialize rcl: Couldn't parse params file", id="list"),
]


@pytest.mark.parametrize("node, content, message", FILES)
def test_a_bad_parameter_file_stops_the_node_with_one_message(node, content, message, tmp_path):
    path = tmp_path / "missing.yaml"
    if isinstance(content, bytes):
        path = tmp_path / "binary.yaml"
        path.write_bytes(content)
    elif content is not None:
        path = tmp_path / "params.yaml"
        path.write_text(content)
    proc = start(node, path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert lines[-1].startswith(message), proc.stderr
    assert "Traceback" not in proc.stderr
    if content is None or isinstance(content, (bytes,)) or message.endswith("params file"):
        assert str(path) in lines[-1]  # rcl's refusal names the file


@pytest.mark.fault("parameter files", "misspelt -p override")
def test_a_misspelt_command_line_override_stops_the_node():
    proc = start("configuration_command", None, "max_tendon_sped:=0.01")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == ("configuration_command: error: max_tendon_sped: not a parameter "
                                                    "of configuration_command (did you mean max_tendon_speed?)")
