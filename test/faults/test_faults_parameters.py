"""Fault kinds of the parameter files (``--ros-args --params-file FILE``, ``-p`` overrides,
``--params``).

Each node kind starts a node process with the bad file and asserts that it
stops at once with exit status 2 and, as its last line, one message naming
the node and the parameter (or the file) and what was expected, without a
traceback: a node never runs on parameters it did not understand (a misspelt
tension limit ran the drive at the default 20 N) nor on a file whose section
for it reaches another node (a bare ``tendon_drive:`` key, another
namespace's section, a misspelt node name: the drive ran at 20 N too).
``catheter_sim`` checks every section of its files against the suite before
anything starts; ``catheter_model``, ``catheter_identify`` read the same files
with the same strict reader (``catheter_control.model.parameter_files``): one
line and exit 2 for an alias bomb, a file too large or nested too deep.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from catheter_control.model.parameter_files import MAX_DEPTH, MAX_FILE_BYTES
from catheter_control.tools import identify_cli, launcher, model_cli

DEFAULT_YAML = Path(__file__).resolve().parents[2] / "config" / "catheter.yaml"
NAMESPACE = "/param_faults"
BASE = DEFAULT_YAML.read_text()
#: The default file's last line: a section appended to it starts on END + 1.
END = len(BASE.splitlines())
#: A section's body: the drive's tension limit at 5 N (the 20 N default where it is lost).
LIMIT = "  ros__parameters:\n    tension_limit: 5.0\n"
#: Where 100,000 nested ``[`` are refused: the first bracket one level deeper than MAX_DEPTH.
DEEP = "/**: {ros__parameters: {a: "
DEEP_COLUMN = len(DEEP) + 1 + (MAX_DEPTH - 3)  # three mappings stand before the first bracket


def line_of(text: str, needle: str) -> int:
    """The (1-based) line of ``text`` where ``needle`` first stands."""
    return text[: text.index(needle)].count("\n") + 1


def start(node: str, params: Path | None, *overrides: str) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        "-m",
        f"catheter_control.nodes.{node}",
        "--ros-args",
        "-r",
        f"__ns:={NAMESPACE}",
    ]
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
    return BASE + f"/**/{node}:\n  ros__parameters:\n{body}"


def kind(name: str, *values, id: str):
    return pytest.param(*values, marks=pytest.mark.fault("parameter files", name), id=id)


FILES = [
    kind(
        "misspelt safety limit",
        "tendon_drive",
        own("tendon_drive", "tension_limt: 5.0"),
        "tendon_drive: error: tension_limt: not a parameter of tendon_drive (did you mean "
        "tension_limit?)",
        id="typo-limit",
    ),
    kind(
        "unknown parameter of the node",
        "shape",
        own("shape", "smoothing_factor: 2.0"),
        "shape: error: smoothing_factor: not a parameter of shape",
        id="unknown",
    ),
    kind(
        "unknown catheter field",
        "configuration_command",
        BASE.replace("outer_radius: 0.002", "outer_radius: 0.002\n      tip_mass: 0.001"),
        "configuration_command: error: catheter.tip_mass: not a parameter of "
        "configuration_command",
        id="catheter",
    ),
    kind(
        "misspelt catheter field",
        "slack_estimator",
        BASE.replace("outer_radius: 0.002", "outer_radius: 0.002\n      outer_radiu: 0.003"),
        "slack_estimator: error: catheter.outer_radiu: not a parameter of slack_estimator "
        "(did you mean "
        "catheter.outer_radius?)",
        id="catheter-typo",
    ),
    kind(
        "unknown rod field on a node without the rod",
        "sim_camera",
        BASE.replace(
            "steps_per_section: [24, 24, 24]",
            "steps_per_section: [24, 24, 24]\n" "      damping: 0.1",
        ),
        "sim_camera: error: rod.damping: not a parameter of sim_camera",
        id="rod-unknown",
    ),
    kind(
        "misspelt rod field on the drive",
        "tendon_drive",
        BASE.replace("steps_per_section: [24, 24, 24]", "step_per_section: [24, 24, 24]"),
        "tendon_drive: error: rod.step_per_section: not a parameter of tendon_drive (did you mean "
        "rod.steps_per_section?)",
        id="rod-typo",
    ),
    kind(
        "text where a number is expected",
        "tendon_drive",
        own("tendon_drive", "tension_limit: high"),
        "tendon_drive: error: tension_limit: expected a double in [1e-06, 10000.0] [N]",
        id="type",
    ),
    kind(
        "integer where a double is expected",
        "tendon_drive",
        own("tendon_drive", "publish_rate: 250"),
        "tendon_drive: error: publish_rate: expected a double in [1.0, 10000.0] [Hz]",
        id="int-double",
    ),
    kind(
        "value out of range",
        "tendon_drive",
        own("tendon_drive", "tension_limit: 1.0e6"),
        "tendon_drive: error: tension_limit: expected a value in [1e-06, 10000.0] [N], "
        "got 1000000.0",
        id="range",
    ),
    kind(
        "negative seed",
        "tendon_drive",
        own("tendon_drive", "seed: -5"),
        "tendon_drive: error: seed: expected a value in [0, ",
        id="seed",
    ),
    kind(
        "negative set-point speed",
        "tendon_drive",
        own("tendon_drive", "max_setpoint_speed: -1.0"),
        "tendon_drive: error: max_setpoint_speed: expected a value in [0.0, 10.0] [m/s], got -1.0",
        id="speed",
    ),
    kind(
        "not one of the choices",
        "tendon_drive",
        own("tendon_drive", "backend: hardware"),
        "tendon_drive: error: backend: expected one of",
        id="choice",
    ),
    kind(
        "partial catheter",
        "shape",
        "/**:\n  ros__parameters:\n    catheter:\n      section_lengths: [0.7, 0.064, 0.061]\n",
        "shape: error: catheter.section_axial_stiffness: missing from the parameter file",
        id="partial",
    ),
    kind(
        "inconsistent catheter",
        "sim_camera",
        BASE.replace("tendon_sections: [1, 1, 2, 2]", "tendon_sections: [1, 1, 2, 7]"),
        "sim_camera: error: catheter.tendon_sections[3]",
        id="inconsistent",
    ),
    kind(
        "binary parameter file",
        "slack_estimator",
        bytes(range(128, 256)) * 2,
        "slack_estimator: error: {path}: not a text (UTF-8) parameter file: byte 0 is b'\\x80'",
        id="binary",
    ),
    kind(
        "missing parameter file",
        "configuration_command",
        None,
        "configuration_command: error: {path}: cannot read the parameter file: No such file "
        "or directory",
        id="missing",
    ),
    kind(
        "parameter file a YAML list",
        "shape",
        "- 1\n- 2\n",
        "shape: error: {path}: expected a ROS 2 parameter file (a mapping of node names",
        id="list",
    ),
    # issue 16 §1: a section that reaches no node, or another node than meant, was lost without a
    # word
    kind(
        "section under a bare node name",
        "tendon_drive",
        BASE + "tendon_drive:\n  ros__parameters:\n    tension_limit: 5.0\n",
        f"tendon_drive: error: {{path}}: section 'tendon_drive' (line {END + 1}) has no leading "
        "/: rcl reads it as "
        "/tendon_drive, a node in the root namespace only, not this node "
        f"{NAMESPACE}/tendon_drive",
        id="bare",
    ),
    kind(
        "section of another namespace",
        "tendon_drive",
        BASE + "/catheter/tendon_drive:\n  ros__parameters:\n    tension_limit: 5.0\n",
        f"tendon_drive: error: {{path}}: section '/catheter/tendon_drive' (line {END + 1}) is for "
        f"/catheter/tendon_drive, not this node {NAMESPACE}/tendon_drive",
        id="namespace",
    ),
    kind(
        "section in nested keys of another namespace",
        "tendon_drive",
        BASE + "catheter:\n  tendon_drive:\n    ros__parameters:\n      tension_limit: 5.0\n",
        f"tendon_drive: error: {{path}}: section 'catheter/tendon_drive' (line {END + 2}) is for "
        "/catheter/tendon_drive",
        id="nested",
    ),
    kind(
        "misspelt node name of a section",
        "shape",
        BASE + f"{NAMESPACE}/shpae:\n  ros__parameters:\n    spacing: 0.002\n",
        f"shape: error: {{path}}: section '{NAMESPACE}/shpae' (line {END + 1}): shpae is no node "
        "of the suite "
        "(bag_recorder, configuration_command, foxglove_view, shape, sim_camera, slack_estimator, "
        "tendon_drive); "
        "did you mean shape?",
        id="node-typo",
    ),
    kind(
        "section name rcl refuses",
        "sim_camera",
        BASE + "/**/sim-camera:\n  ros__parameters:\n    rate: 10.0\n",
        f"sim_camera: error: {{path}}: '/**/sim-camera' (line {END + 1}) is not a node name rcl "
        "accepts: node name "
        "'sim-camera' is not a ROS node name",
        id="rcl-name",
    ),
    # issue 16 §1: duplicate keys took the last value without a word
    kind(
        "duplicate parameter key",
        "tendon_drive",
        own("tendon_drive", "tension_limit: 5.0\ntension_limit: 19.0"),
        f"tendon_drive: error: {{path}}: refused at line {END + 4}, column 5: duplicate key "
        "'tension_limit' at "
        f"lines {END + 3} and {END + 4}",
        id="duplicate",
    ),
    kind(
        "parameter given nested and dotted",
        "tendon_drive",
        BASE.replace("tip_offset: 0.0", "tip_offset: 0.0\n    catheter.outer_radius: 0.003"),
        f"tendon_drive: error: {{path}}: parameter 'catheter.outer_radius' of '/**' is given "
        "twice, at lines "
        f"{line_of(BASE, 'outer_radius:')} and {line_of(BASE, 'tip_offset:') + 1}",
        id="nested-dotted",
    ),
    kind(
        "duplicate node section",
        "shape",
        BASE + "/**:\n  ros__parameters:\n    spacing: 0.002\n",
        f"shape: error: {{path}}: refused at line {END + 1}, column 1: duplicate key "
        "'/**' at lines "
        f"{line_of(BASE, '/**:')} and {END + 1}",
        id="duplicate-section",
    ),
    # issue 16 §4: 100,000 nested [ gave the drive a traceback; a 20 MB file took minutes
    kind(
        "nesting 100,000 deep",
        "tendon_drive",
        DEEP + "[" * 100_000,
        f"tendon_drive: error: {{path}}: refused at line 1, column {DEEP_COLUMN}: nested deeper "
        f"than {MAX_DEPTH} "
        "levels",
        id="deep",
    ),
    kind(
        "parameter file over the size limit",
        "slack_estimator",
        BASE + "#" * MAX_FILE_BYTES + "\n",
        f"slack_estimator: error: {{path}}: the parameter file is larger than "
        f"{MAX_FILE_BYTES // 1024} KiB "
        f"({MAX_FILE_BYTES} bytes)",
        id="size",
    ),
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
    assert lines[-1].startswith(message.format(path=path)), proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.fault("parameter files", "misspelt -p override")
def test_a_misspelt_command_line_override_stops_the_node():
    proc = start("configuration_command", None, "max_tendon_sped:=0.01")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == (
        "configuration_command: error: max_tendon_sped: not a parameter "
        "of configuration_command (did you mean max_tendon_speed?)"
    )


def _console_script(name: str) -> str:
    """The installed console script ``name`` beside this interpreter (the venv's bin)."""
    path = Path(sys.executable).with_name(name)
    assert path.is_file(), f"{name} is not installed beside {sys.executable}"
    return str(path)


@pytest.mark.fault("parameter files", "misspelt node name of a section (console script)")
def test_a_drive_started_by_its_console_script_refuses_a_misspelt_section(tmp_path):
    """The issue's case: ``/ns/tendon_drvie:`` with a 5 N limit ran the drive in /ns at the 20 N
    default."""
    path = tmp_path / "limits.yaml"
    path.write_text(BASE + "/ns/tendon_drvie:\n" + LIMIT)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [
            _console_script("tendon_drive"),
            "--ros-args",
            "-r",
            "__ns:=/ns",
            "--params-file",
            str(path),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        f"tendon_drive: error: {path}: section '/ns/tendon_drvie' (line {END + 1}): tendon_drvie "
        "is no node of the "
        "suite (bag_recorder, configuration_command, foxglove_view, shape, sim_camera, "
        "slack_estimator, "
        "tendon_drive); did you mean tendon_drive?"
    ), proc.stderr


# --- catheter_sim: every section of its files must reach a node of the suite in its namespace
# (issue 16 §1)

SUITE_NODE_NAMES = (
    "/fz/tendon_drive, /fz/sim_camera, /fz/slack_estimator, /fz/shape, /fz/configuration_command, "
    "/fz/bag_recorder, /fz/foxglove_view"
)

SUITE_FILES = [
    kind(
        "suite section of another namespace",
        BASE + "/catheter/tendon_drive:\n" + LIMIT,
        None,
        f"{{path}}: section '/catheter/tendon_drive' (line {END + 1}) reaches none of the suite's "
        "nodes in /fz "
        f"({SUITE_NODE_NAMES}); it is for /catheter/tendon_drive: write '/fz/tendon_drive:' (this "
        "namespace) or "
        "'/**/tendon_drive:' (any namespace)",
        id="namespace",
    ),
    kind(
        "suite section under a bare node name",
        BASE + "tendon_drive:\n" + LIMIT,
        None,
        f"{{path}}: section 'tendon_drive' (line {END + 1}) reaches none of the suite's "
        "nodes in /fz "
        f"({SUITE_NODE_NAMES}); it has no leading /: rcl reads it as /tendon_drive, a node in the "
        "root namespace "
        "only",
        id="bare",
    ),
    kind(
        "suite section naming no node",
        BASE + "/**/tendon_drvie:\n" + LIMIT,
        None,
        "; tendon_drvie is no node of the suite; did you mean tendon_drive?",
        id="typo",
    ),
    kind(
        "suite wildcard section reaching no node",
        BASE + "/left/*:\n  ros__parameters:\n    input_timeout: 1.0\n",
        None,
        f"{{path}}: section '/left/*' (line {END + 1}) reaches none of the suite's nodes in /fz",
        id="wildcard",
    ),
    kind(
        "plant file section for another node",
        None,
        "/**/shape:\n  ros__parameters:\n    spacing: 0.002\n",
        "{plant}: section '/**/shape' (line 1) reaches none of the node it is given to in /fz "
        "(/fz/tendon_drive)",
        id="plant-node",
    ),
    kind(
        "plant file with no section",
        None,
        "# nothing\n",
        "{plant}: no section reaches /fz/tendon_drive, the only node it is given to",
        id="plant-empty",
    ),
]


@pytest.mark.parametrize("params, plant, message", SUITE_FILES)
def test_catheter_sim_refuses_a_section_that_reaches_no_node_of_the_suite(
    params, plant, message, tmp_path, capsys, monkeypatch
):
    def started(_suite):  # a suite that starts with the file has taken it: the kind fails at once
        raise AssertionError("catheter_sim started the suite with that file")

    monkeypatch.setattr(launcher.Suite, "start", started)
    paths = {}
    for name, text in (("params", params), ("plant", plant)):
        if text is not None:
            paths[name] = tmp_path / f"{name}.yaml"
            paths[name].write_text(text)
    argv = (
        ["--namespace", "/fz"]
        + (["--params", str(paths["params"])] if "params" in paths else [])
        + (["--plant-params", str(paths["plant"])] if "plant" in paths else [])
    )
    assert launcher.main(argv) == 2  # before anything started
    err = capsys.readouterr().err.strip()
    expected = message.format(path=paths.get("params"), plant=paths.get("plant"))
    assert (
        err.startswith("catheter_sim: error: ") and expected in err and len(err.splitlines()) == 1
    ), err


# --- the command-line tools' --params (issue 16 §4): one line, exit 2

#: An alias bomb of about 3 kB: the default catheter whose section lengths are nine levels of ten
#: aliases each, a billion strings once expanded (a message that shows the value needs gigabytes).
BOMB = BASE.replace(
    "  ros__parameters:\n",
    "  ros__parameters:\n    l0: &l0 [x, x, x, x, x, x, x, x, x, x]\n"
    + "".join(f"    l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 10)}]\n" for k in range(1, 10)),
    1,
).replace("section_lengths: [0.7, 0.064, 0.061]", "section_lengths: *l9")


def _model_cli(params: Path, capsys) -> tuple[int, str]:
    try:
        code = model_cli.main(["solve", "--displacements=0,0,0,0.003", "--params", str(params)])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert out == ""
    return code, err.strip()


CLI_FILES = [
    kind(
        "alias in the CLI's parameter file",
        BASE.replace(
            "tendon_stiffness: [4450.0, 4450.0, 4450.0, 4450.0]",
            "tendon_stiffness: &k [4450.0, 4450.0, 4450.0, 4450.0]"
            "\n      tendon_free_lengths_copy: *k",
        ),
        f"refused at line {line_of(BASE, 'tendon_stiffness:')}, column 25: "
        "an anchor (&k) is not supported",
        id="alias",
    ),
    kind(
        "nesting 100,000 deep in the CLI's parameter file",
        DEEP + "[" * 100_000,
        f"refused at line 1, column {DEEP_COLUMN}: nested deeper than {MAX_DEPTH} levels",
        id="deep",
    ),
    kind(
        "CLI's parameter file over the size limit",
        BASE + "#" * MAX_FILE_BYTES + "\n",
        f"the parameter file is larger than {MAX_FILE_BYTES // 1024} KiB ({MAX_FILE_BYTES} bytes)",
        id="size",
    ),
    kind(
        "duplicate catheter field in the CLI's parameter file",
        BASE.replace("outer_radius: 0.002", "outer_radius: 0.002\n      outer_radius: 0.003"),
        f"refused at line {line_of(BASE, 'outer_radius:') + 1}, column 7: duplicate key "
        "'outer_radius' at lines "
        f"{line_of(BASE, 'outer_radius:')} and {line_of(BASE, 'outer_radius:') + 1}",
        id="duplicate",
    ),
]


@pytest.mark.parametrize("content, message", CLI_FILES)
def test_catheter_model_refuses_a_hostile_parameter_file_in_one_line(
    content, message, tmp_path, capsys
):
    path = tmp_path / "params.yaml"
    path.write_text(content)
    code, err = _model_cli(path, capsys)
    assert code == 2 and err.startswith(f"catheter_model: error: {path}: {message}"), err[:1000]
    assert len(err.splitlines()) == 1 and len(err) < 500, err[:1000]


def _limit_memory() -> None:
    """In the child: at most 1 GiB of address space (catheter_model needs well under 600 MB), so
    that an alias
    bomb that is not refused fails with MemoryError instead of taking the machine's memory."""
    resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))


@pytest.mark.fault("parameter files", "YAML alias bomb given to catheter_model")
def test_catheter_model_refuses_an_alias_bomb_at_its_first_anchor(tmp_path):
    """Before issue 16 the 3 kB file made catheter_model print a 522 MB error, using 2 GB."""
    path = tmp_path / "bomb.yaml"
    path.write_text(BOMB)
    assert len(BOMB) < 4096
    proc = subprocess.run(
        [
            _console_script("catheter_model"),
            "solve",
            "--displacements=0,0,0,0.003",
            "--params",
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limit_memory,
    )
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr[-2000:]
    assert proc.stderr == (
        f"catheter_model: error: {path}: refused at line {line_of(BOMB, '&l0')}, column 9: an "
        "anchor (&l0) is not supported (rcl refuses aliases): write the value out\n"
    ), proc.stderr[-2000:]


@pytest.mark.fault("parameter files", "alias in catheter_identify's registration file")
def test_catheter_identify_refuses_an_alias_in_the_registration_file(tmp_path, capsys):
    registration = tmp_path / "registration.yaml"
    registration.write_text(
        "registration:\n  position: &p [0.0, 0.0, 0.0]\n  rotation_vector: *p\n"
    )
    code = identify_cli.main(
        [
            "--csv",
            str(tmp_path / "log.csv"),
            "--params",
            str(DEFAULT_YAML),
            "--out",
            str(tmp_path / "fitted.yaml"),
            "--registration",
            str(registration),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and err == (
        f"catheter_identify: error: {registration}: refused at line 2, column 13: an anchor "
        "(&p) is not supported (rcl refuses aliases): write the value out"
    ), err


@pytest.mark.fault("parameter files", "nesting 100,000 deep in catheter_identify's --params")
def test_catheter_identify_refuses_a_deeply_nested_start_file(tmp_path, capsys):
    start = tmp_path / "start.yaml"
    start.write_text(DEEP + "[" * 100_000)
    code = identify_cli.main(
        [
            "--csv",
            str(tmp_path / "log.csv"),
            "--params",
            str(start),
            "--out",
            str(tmp_path / "fitted.yaml"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert (
        code == 2
        and err.startswith(f"catheter_identify: error: {start}: refused at line 1")
        and "nested deeper than" in err
        and len(err.splitlines()) == 1
    ), err[:1000]
