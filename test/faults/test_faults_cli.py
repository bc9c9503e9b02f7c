"""Fault kinds of ``catheter_model``: every bad argument form and every bad ``--params`` file.

Each kind runs the command in-process (``model_cli.main``) with warnings
turned into errors, and asserts exit status 2 (1 for an answer that is not
converged), a message naming the argument or file and what was expected, no
traceback and nothing half-printed on stdout.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest

from catheter_control.tools import model_cli

DEFAULT_YAML = Path(__file__).resolve().parents[2] / "config" / "catheter.yaml"

GOAL = "--goal=0,0,0,0,0,0,25.75,0,0"
Y = "--displacements=0,0,0,0.003"


def cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``catheter_model ARGV``; a warning fails the kind."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            code = model_cli.main(argv)
        except SystemExit as exc:  # argparse's refusal
            code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def kind(area_kind: str, *values, id: str):
    return pytest.param(*values, marks=pytest.mark.fault("cli", area_kind), id=id)


ARGUMENTS = [
    kind(
        "empty entry in a vector",
        ["inverse", "--goal=0,0,0,0,0,,0,25.75,0,0"],
        "argument --goal: entry 6 of '0,0,0,0,0,,0,25.75,0,0' is empty",
        id="empty-entry",
    ),
    kind(
        "trailing comma",
        ["solve", "--displacements=0,0,0,0.003,"],
        "argument --displacements: entry 5 of '0,0,0,0.003,' is empty",
        id="trailing-comma",
    ),
    kind(
        "text in a vector",
        ["solve", "--tensions=0,one,0,0"],
        "argument --tensions: entry 2 of '0,one,0,0' is " "not a number: 'one'",
        id="text",
    ),
    kind(
        "number with an underscore (Python's float syntax)",
        ["inverse", "--goal=0,0,0,0,0,0,25_75,0,0"],
        "argument --goal: entry 7 of '0,0,0,0,0,0,25_75,0,0' is not a number: '25_75'",
        id="underscore",
    ),
    kind(
        "NaN in a vector",
        ["inverse", "--goal=0,0,0,0,0,0,nan,0,0"],
        "argument --goal: entry 7 of " "'0,0,0,0,0,0,nan,0,0' is not finite: 'nan'",
        id="nan",
    ),
    kind(
        "infinity in a vector",
        ["solve", "--displacements=0,0,-inf,0"],
        "argument --displacements: entry 3 of " "'0,0,-inf,0' is not finite: '-inf'",
        id="inf",
    ),
    kind(
        "goal curvature of 1e300",
        ["inverse", "--goal=1e300,0,0,0,0,0,0,0,0"],
        "--goal: section 0: |kappa| = " "1e+300 1/m is beyond what the model can mean, <= 250 1/m",
        id="goal-1e300",
    ),
    kind(
        "goal axial strain beyond the model",
        ["inverse", "--goal=0,0,0.9,0,0,0,0,0,0"],
        "--goal: section 0: axial strain 0.9 is beyond what the model can mean, |strain| <= 0.5",
        id="goal-strain",
    ),
    kind(
        "wrong count of goal values",
        ["inverse", "--goal=0,0,0,0,0,0,25.75,0"],
        "--goal: expected 9 comma-separated values, got 8",
        id="goal-count",
    ),
    kind(
        "wrong count of weights",
        ["inverse", GOAL, "--weights=0,1,1"],
        "--weights: expected a vector of 9 values",
        id="weights-count",
    ),
    kind(
        "negative weight",
        ["inverse", GOAL, "--weights=0,0,0,1,-1,0,1,1,0"],
        "--weights: expected values >= 0, not all zero",
        id="weights-negative",
    ),
    kind(
        "all weights zero",
        ["inverse", GOAL, "--weights=0,0,0,0,0,0,0,0,0"],
        "--weights: expected values >= 0, not all zero",
        id="weights-zero",
    ),
    kind(
        "weights spread beyond float64",
        ["inverse", GOAL, "--weights=1e200,0,0,1,1,0,1,1,0"],
        "--weights: their spread (largest / smallest nonzero = 1e+200) is beyond what "
        "float64 resolves",
        id="spread",
    ),
    kind(
        "weights for a method that takes none",
        ["inverse", GOAL, "--method", "geometric", "--weights=1,1,1,1,1,1,1," "1,1"],
        "--weights: apply to method 'weighted_pinv' only",
        id="weights-geometric",
    ),
    kind(
        "min_norm on an underactuated catheter",
        ["inverse", GOAL, "--method", "min_norm"],
        "needs an overactuated catheter",
        id="min-norm",
    ),
    kind(
        "unknown method",
        ["inverse", GOAL, "--method", "magic"],
        "argument --method: invalid choice: 'magic'",
        id="method",
    ),
    kind(
        "negative tension",
        ["solve", "--tensions=0,-1,0,0"],
        "--tensions: expected tensions >= 0 [N]",
        id="tension-negative",
    ),
    kind(
        "tension of 1e300 on the rod",
        ["solve", "--plant", "cosserat", "--tensions=0,0,0,1e300"],
        "--tensions: tendon_3: 1e+300 N is beyond what the model can mean, |value| <= 265 N",
        id="tension-1e300",
    ),
    kind(
        "displacement of 1e300 on the linear plant",
        ["solve", "--displacements=0,0,0,1e300"],
        "--displacements: tendon_3: 1e+300 m is beyond what the model can mean",
        id="linear-y-1e300",
    ),
    kind(
        "displacement of 1e300 on the rod",
        ["solve", "--plant", "cosserat", "--displacements=0,0,0,1e300"],
        "--displacements: tendon_3: 1e+300 m is beyond what the model can mean",
        id="rod-y-1e300",
    ),
    kind(
        "wrong count of tensions",
        ["solve", "--tensions=1,1"],
        "--tensions: expected 4 comma-separated values",
        id="tension-count",
    ),
    kind(
        "both displacements and tensions",
        ["solve", Y, "--tensions=0,0,0,0"],
        "argument --tensions: not allowed with argument --displacements",
        id="both",
    ),
    kind(
        "unknown plant",
        ["solve", Y, "--plant", "rigid"],
        "argument --plant: invalid choice: 'rigid'",
        id="plant",
    ),
    kind(
        "loads with the linear plant",
        ["solve", Y, "--tip-force=0,0,1"],
        "--tip-force: external loads need --plant cosserat",
        id="loads-linear",
    ),
    kind(
        "wrong count of a load",
        ["solve", "--plant", "cosserat", Y, "--gravity=0,-9.81"],
        "--gravity: expected 3 comma-separated values, got 2",
        id="load-count",
    ),
    kind(
        "zero points per section",
        ["solve", Y, "--points-per-section", "0"],
        "--points-per-section: expected an integer >= 1, got 0",
        id="points",
    ),
]


@pytest.mark.parametrize("argv, message", ARGUMENTS)
def test_a_bad_argument_is_one_clear_message(argv, message, capsys):
    code, out, err = cli(argv, capsys)
    assert code == 2 and out == ""
    assert (
        message in err.strip().splitlines()[-1] and "Traceback" not in err
    )  # argparse: its usage, then this


@pytest.mark.fault("cli", "answer beyond the model within the input range")
def test_an_implausible_answer_is_not_converged(capsys):
    code, out, err = cli(["solve", "--displacements=0,0,0,0.3", "--json"], capsys)
    report = json.loads(out)
    assert code == 1 and report["converged"] is False and report["tip_position"] is None
    assert report["status"].startswith("implausible answer: axial strain of section 1")


@pytest.mark.fault("cli", "weights of a huge common scale")
def test_weights_of_a_huge_common_scale_are_eq9(capsys):
    code, out, _ = cli(
        ["inverse", GOAL, "--weights=0,0,0,1e308,1e308,0,1e308,1e308,0", "--json"], capsys
    )
    scaled = json.loads(out)["displacements"]
    code_ref, out_ref, _ = cli(["inverse", GOAL, "--json"], capsys)
    assert code == code_ref == 0 and scaled == pytest.approx(
        json.loads(out_ref)["displacements"], rel=1e-12
    )


def _default() -> str:
    return DEFAULT_YAML.read_text()


def _write(tmp_path: Path, content) -> Path:
    path = tmp_path / "params.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


PARAMS = [
    kind(
        "--params file missing",
        None,
        "cannot read the parameter file: No such file or directory",
        id="missing",
    ),
    kind(
        "--params is a directory",
        "DIR",
        "cannot read the parameter file: Is a directory",
        id="directory",
    ),
    kind(
        "--params binary file",
        bytes(range(128, 256)),
        "not a text (UTF-8) parameter file: byte 0",
        id="binary",
    ),
    kind(
        "--params empty file",
        "",
        "expected a ROS 2 parameter file (a mapping of node names), got NoneType",
        id="empty",
    ),
    kind("--params not YAML", "/**: {ros__parameters: [", "not valid YAML", id="not-yaml"),
    kind(
        "--params YAML list",
        "- 1\n- 2\n",
        "expected a ROS 2 parameter file (a mapping of node names), got list",
        id="list",
    ),
    kind(
        "--params wrong nesting",
        "catheter:\n  section_lengths: [0.7]\n",
        "no '/**: ros__parameters: catheter:' block",
        id="nesting",
    ),
    kind(
        "--params partial catheter",
        "/**:\n  ros__parameters:\n    catheter:\n      section_lengths: [0.7, 0.1]\n",
        "catheter.section_axial_stiffness: missing",
        id="partial",
    ),
    kind(
        "--params int where double",
        lambda: _default().replace("outer_radius: 0.002", "outer_radius: 2"),
        "catheter.outer_radius: expected a double",
        id="int-double",
    ),
    kind(
        "--params inconsistent design",
        lambda: _default().replace(
            "tendon_sections: [1, 1, 2, 2]", "tendon_sections: [1, 1, 2, 9]"
        ),
        "catheter.tendon_sections[3]",
        id="inconsistent",
    ),
    kind(
        "--params singular design",
        lambda: _default()
        .replace(
            "tendon_stiffness: [4450.0, 4450.0, 4450.0, 4450.0]",
            "tendon_stiffness: [.inf, .inf, .inf, .inf]",
        )
        .replace(
            "tendon_locations_x: [1.98e-3, 0.01e-3, -1.94e-3, -0.15e-3]",
            "tendon_locations_x: [1.0e-3, 1.0e-3, 1.0e-3, 1.0e-3]",
        )
        .replace(
            "tendon_locations_z: [-0.21e-3, -2.00e-3, 0.48e-3, 1.99e-3]",
            "tendon_locations_z: [0.0, 0.0, 0.0, " "0.0]",
        ),
        "singular",
        id="singular",
    ),
    kind(
        "--params unknown catheter field",
        lambda: _default().replace(
            "outer_radius: 0.002", "outer_radius: 0.002\n      colour: 1.0"
        ),
        "colour",
        id="unknown-field",
    ),
    kind(
        "--params wrong rod field type",
        lambda: _default().replace(
            "steps_per_section: [24, 24, 24]", "steps_per_section: [24.0, 24.0, 24.0]"
        ),
        "rod.steps_per_section",
        id="rod-type",
    ),
]


@pytest.mark.parametrize("content, message", PARAMS)
def test_a_bad_parameter_file_is_named_with_what_is_wrong(content, message, tmp_path, capsys):
    if content is None:
        path = tmp_path / "missing.yaml"
    elif content == "DIR":
        path = tmp_path
    else:
        path = _write(tmp_path, content() if callable(content) else content)
    code, out, err = cli(["solve", "--plant", "cosserat", Y, "--params", str(path)], capsys)
    assert code == 2 and out == ""
    assert err.startswith(f"catheter_model: error: {path}") or str(path) in err, err
    assert message in err and "Traceback" not in err


# -------------------------------------------------------------------------------------------
# catheter_identify Issue 16 §4: outputs that are inputs, a log in the wrong unit, malformed
# numbers, huge values, too many rows, missing output folders, killed bags, untrustworthy fitted
# parameters, shuffled rows. In-process (identify_cli.main), a small log of the 64 mm four-cable
# robot of test/system/test_identify_cli.py.
from catheter_control.tools import identify_cli  # noqa: E402

ROBOT_NOISE = 2e-4


def _log(true, n: int, seed: int = 3) -> str:
    """A tracker log (mm) of ``true`` at ``n`` random taut commands, in the tracker frame of
    test_identify_cli."""
    import numpy as np

    from catheter_control.identify import Registration
    from catheter_control.identify.synthetic import synthetic_samples, tracker_csv

    registration = Registration(np.array([0.05, -0.02, 0.1]), np.array([np.pi / 2, 0.0, 0.0]))
    s = synthetic_samples(
        true,
        registration,
        n,
        1,
        ROBOT_NOISE,
        np.random.default_rng(seed),
        tension_range=(0.2, 2.0),
    )
    return tracker_csv(s, true.tendon_names)


def _with_cell(log, tmp_path, row: int, column: int, text: str):
    """A copy of ``log`` with data row ``row`` (0-based), column ``column`` replaced by
    ``text``."""
    header, *rows = log.read_text().splitlines()
    cells = rows[row].split(",")
    cells[column] = text
    rows[row] = ",".join(cells)
    path = tmp_path / "edited.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


@pytest.fixture(scope="module")
def identify_files(tmp_path_factory):
    """(folder, start parameter file, a 150-sample log in mm) of the robot with zero offsets and a
    tip offset."""
    import dataclasses

    import numpy as np
    import yaml

    from catheter_control.identify.synthetic import four_cable_robot

    folder = tmp_path_factory.mktemp("identify_faults")
    nominal = four_cable_robot()
    true = dataclasses.replace(
        nominal, tendon_zero_offsets=np.array([0.8e-3, -0.5e-3, 1e-3, -0.3e-3]), tip_offset=0.003
    )
    start = folder / "start.yaml"
    start.write_text(
        "# the nominal robot: comments are part of what must not be overwritten\n"
        + yaml.safe_dump({"/**": {"ros__parameters": {"catheter": nominal.to_ros_parameters()}}})
    )
    log = folder / "log.csv"
    log.write_text(_log(true, 150))
    return folder, start, log


def identify_run(argv: list[str], capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``catheter_identify ARGV``, in-process."""
    try:
        code = identify_cli.main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def _refused(code: int, err: str, *needles: str) -> None:
    assert code == 2, (code, err)
    last = err.strip().splitlines()[-1]
    assert last.startswith("catheter_identify: error:"), err
    for needle in needles:
        assert needle in last, (needle, last)
    assert "Traceback" not in err


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.fault("cli", "catheter_identify --out is the --params file")
def test_identify_refuses_to_write_over_its_start_file(identify_files, capsys):
    folder, start, log = identify_files
    before = _snapshot(folder)
    code, _, err = identify_run(
        ["--csv", log, "--units", "mm", "--params", start, "--out", start], capsys
    )
    _refused(code, err, "--out:", "is the --params file", "an input")
    assert _snapshot(folder) == before  # comments and all


@pytest.mark.fault("cli", "catheter_identify --out is a symbolic link to the --params file")
def test_identify_refuses_an_output_linked_to_an_input(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    (tmp_path / "link.yaml").symlink_to(start)
    os_link = tmp_path / "hard.csv"
    os_link.hardlink_to(log)
    before = _snapshot(folder)
    code, _, err = identify_run(
        ["--csv", log, "--units", "mm", "--params", start, "--out", tmp_path / "link.yaml"], capsys
    )
    _refused(code, err, "--out:", "is the --params file")
    code, _, err = identify_run(
        [
            "--csv",
            log,
            "--units",
            "mm",
            "--params",
            start,
            "--out",
            tmp_path / "f.yaml",
            "--plot",
            os_link,
        ],
        capsys,
    )
    _refused(code, err, "--plot:", "is the --csv file")
    assert _snapshot(folder) == before and not (tmp_path / "f.yaml").exists()


@pytest.mark.fault("cli", "catheter_identify --out whose registration file is the --params file")
def test_identify_never_writes_its_registration_over_an_input(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    params = tmp_path / "p_registration.yaml"
    params.write_bytes(start.read_bytes())
    code, _, err = identify_run(
        ["--csv", log, "--units", "mm", "--params", params, "--out", tmp_path / "p.yaml"], capsys
    )
    _refused(
        code,
        err,
        "--out's registration file (p_registration.yaml)",
        "is the --params file",
        "another --out",
    )
    assert params.read_bytes() == start.read_bytes() and not (tmp_path / "p.yaml").exists()


@pytest.mark.fault("cli", "catheter_identify --plot into a missing folder")
def test_identify_checks_every_output_folder_before_any_work(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    code, out, err = identify_run(
        [
            "--csv",
            log,
            "--units",
            "mm",
            "--params",
            start,
            "--out",
            tmp_path / "f.yaml",
            "--plot",
            tmp_path / "missing" / "fit.png",
        ],
        capsys,
    )
    _refused(code, err, "--plot: folder", "does not exist")
    assert (
        not (tmp_path / "f.yaml").exists() and "fitting" not in out
    )  # refused before reading or fitting


@pytest.mark.fault("cli", "catheter_identify CSV in metres read with --units mm")
def test_identify_a_log_in_metres_read_as_mm_says_so(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    header, *rows = log.read_text().splitlines()
    metres = tmp_path / "metres.csv"
    metres.write_text(
        header
        + "\n"
        + "\n".join(
            r.split(",")[0] + "," + ",".join(f"{float(v) * 1e-3:.9f}" for v in r.split(",")[1:])
            for r in rows
        )
        + "\n"
    )
    code, _, err = identify_run(
        ["--csv", metres, "--units", "mm", "--params", start, "--out", tmp_path / "f.yaml"], capsys
    )
    _refused(code, err, "does not bend the catheter measurably", "--units")
    assert not (tmp_path / "f.yaml").exists()
    # and the other way round: a log in mm read as metres
    code, _, err = identify_run(
        ["--csv", log, "--units", "m", "--params", start, "--out", tmp_path / "f.yaml"], capsys
    )
    _refused(code, err, "row 2, tendon cable_0", "beyond what the catheter can mean", "--units")


@pytest.mark.fault("cli", "catheter_identify CSV with a UTF-8 byte-order mark")
def test_identify_reads_a_csv_with_a_byte_order_mark(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + log.read_bytes())
    code, out, err = identify_run(
        [
            "--csv",
            bom,
            "--units",
            "mm",
            "--params",
            start,
            "--out",
            tmp_path / "f.yaml",
            "--fit",
            "zero_offsets,registration",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    assert json.loads(out)["samples"]["train"] + json.loads(out)["samples"]["test"] == 150


@pytest.mark.parametrize(
    "row, column, text, message",
    [
        pytest.param(
            4,
            2,
            "1_5",
            "row 6, column 'cable_1': expected a number, got '1_5'",
            id="underscore",
            marks=pytest.mark.fault(
                "cli", "catheter_identify CSV cell 1_5 (Python's float syntax)"
            ),
        ),
        pytest.param(
            9,
            6,
            "1e300",
            "row 11, column 'tip_y': 1e300 mm is beyond",
            id="tip-1e300",
            marks=pytest.mark.fault("cli", "catheter_identify CSV tip of 1e300"),
        ),
    ],
)
def test_identify_names_the_row_and_column_of_a_bad_cell(
    identify_files, capsys, tmp_path, row, column, text, message
):
    folder, start, log = identify_files
    bad = _with_cell(log, tmp_path, row, column, text)
    code, _, err = identify_run(
        ["--csv", bad, "--units", "mm", "--params", start, "--out", tmp_path / "f.yaml"], capsys
    )
    _refused(code, err, message)


@pytest.mark.fault("cli", "catheter_identify CSV of more rows than the row limit")
def test_identify_refuses_more_rows_than_the_limit_naming_the_option(
    identify_files, capsys, tmp_path
):
    folder, start, log = identify_files
    code, out, err = identify_run(
        [
            "--csv",
            log,
            "--units",
            "mm",
            "--params",
            start,
            "--out",
            tmp_path / "f.yaml",
            "--max-rows",
            "100",
        ],
        capsys,
    )
    _refused(code, err, "more than 100 data rows", "--max-rows")
    assert "fitting" not in out


@pytest.mark.fault("cli", "catheter_identify a killed recorder's bag (no metadata.yaml)")
def test_identify_names_reindex_for_a_killed_bag(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    bag = _mcap_bag(tmp_path / "bag")
    (bag / "metadata.yaml").unlink()
    code, _, err = identify_run([bag, "--params", start, "--out", tmp_path / "f.yaml"], capsys)
    _refused(code, err, "not a whole bag", f"bag_recorder --reindex {bag}")


@pytest.mark.fault("cli", "catheter_identify a truncated bag")
def test_identify_names_reindex_for_a_truncated_bag(identify_files, capsys, tmp_path):
    folder, start, log = identify_files
    bag = _mcap_bag(tmp_path / "bag")
    (storage,) = bag.glob("*.mcap")
    storage.write_bytes(storage.read_bytes()[: storage.stat().st_size // 2])
    code, _, err = identify_run([bag, "--params", start, "--out", tmp_path / "f.yaml"], capsys)
    _refused(code, err, "cannot read the bag", f"bag_recorder --reindex {bag}")


def _mcap_bag(path):
    """A small MCAP bag of tendon_states (what the recorder writes)."""
    import numpy as np
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    JointState, Header, Time = (
        store.types[t]
        for t in (
            "sensor_msgs/msg/JointState",
            "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time",
        )
    )
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c = writer.add_connection(
            "/catheter/tendon_states", "sensor_msgs/msg/JointState", typestore=store
        )
        for k in range(200):
            msg = JointState(
                header=Header(stamp=Time(sec=k, nanosec=0), frame_id=""),
                name=[f"cable_{j}" for j in range(4)],
                position=np.full(4, 1e-3 * k),
                velocity=np.zeros(4),
                effort=np.zeros(4),
            )
            writer.write(c, k * 10**9, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    return path


@pytest.mark.fault("cli", "catheter_identify fitted K_b on its bound")
def test_identify_warns_of_a_parameter_on_its_bound(identify_files, capsys, tmp_path):
    import dataclasses

    import yaml

    from catheter_control.identify.synthetic import four_cable_robot
    from catheter_control.model import Section

    folder, start, _ = identify_files
    nominal = four_cable_robot()
    # the plant 30 x stiffer than the start: the fit's bound is 10 x (ParameterMap: log K_b within
    # +-log 10)
    stiff = dataclasses.replace(nominal, sections=[Section(0.064, 530.0, 30 * 5.3e-4)])
    log = tmp_path / "stiff.csv"
    log.write_text(_log(stiff, 150))
    out = tmp_path / "f.yaml"
    code, stdout, err = identify_run(
        [
            "--csv",
            log,
            "--units",
            "mm",
            "--params",
            start,
            "--out",
            out,
            "--fit",
            "Kb,registration",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    warnings = json.loads(stdout)["warnings"]
    assert any(
        w.startswith("section_bending_stiffness[0] = ") and "on its upper bound" in w
        for w in warnings
    ), warnings
    assert "WARNING: section_bending_stiffness[0]" in err
    head = [line for line in out.read_text().splitlines() if line.startswith("#")]
    assert any("WARNING: section_bending_stiffness[0]" in line for line in head), head
    assert yaml.safe_load(out.read_text())  # still a parameter file


@pytest.mark.fault("cli", "catheter_identify CSV rows shuffled")
def test_identify_a_shuffled_log_gives_the_same_fit(identify_files, capsys, tmp_path):
    import numpy as np

    folder, start, log = identify_files
    header, *rows = log.read_text().splitlines()
    shuffled = tmp_path / "shuffled.csv"
    order = np.random.default_rng(7).permutation(len(rows))
    shuffled.write_text("\n".join([header, *(rows[k] for k in order)]) + "\n")
    reports = []
    for source, name in ((log, "a.yaml"), (shuffled, "b.yaml")):
        code, out, err = identify_run(
            [
                "--csv",
                source,
                "--units",
                "mm",
                "--params",
                start,
                "--out",
                tmp_path / name,
                "--fit",
                "zero_offsets,registration",
                "--json",
            ],
            capsys,
        )
        assert code == 0, err
        reports.append(json.loads(out))
    # the reader puts the rows in time order, so both fits see the same arrays and do the same
    # arithmetic: nothing but the row order differs, so nothing may differ in the answer
    a, b = reports
    assert a["fitted"] == b["fitted"] and a["standard_errors"] == b["standard_errors"]
    assert a["errors"] == b["errors"]
