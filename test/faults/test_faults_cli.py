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
    kind("empty entry in a vector", ["inverse", "--goal=0,0,0,0,0,,0,25.75,0,0"],
         "argument --goal: entry 6 of '0,0,0,0,0,,0,25.75,0,0' is empty", id="empty-entry"),
    kind("trailing comma", ["solve", "--displacements=0,0,0,0.003,"],
         "argument --displacements: entry 5 of '0,0,0,0.003,' is empty", id="trailing-comma"),
    kind("text in a vector", ["solve", "--tensions=0,one,0,0"], "argument --tensions: entry 2 of '0,one,0,0' is "
         "not a number: 'one'", id="text"),
    kind("NaN in a vector", ["inverse", "--goal=0,0,0,0,0,0,nan,0,0"], "argument --goal: entry 7 of "
         "'0,0,0,0,0,0,nan,0,0' is not finite: 'nan'", id="nan"),
    kind("infinity in a vector", ["solve", "--displacements=0,0,-inf,0"], "argument --displacements: entry 3 of "
         "'0,0,-inf,0' is not finite: '-inf'", id="inf"),
    kind("goal curvature of 1e300", ["inverse", "--goal=1e300,0,0,0,0,0,0,0,0"], "--goal: section 0: |kappa| = "
         "1e+300 1/m is beyond what the model can mean, <= 250 1/m", id="goal-1e300"),
    kind("goal axial strain beyond the model", ["inverse", "--goal=0,0,0.9,0,0,0,0,0,0"],
         "--goal: section 0: axial strain 0.9 is beyond what the model can mean, |strain| <= 0.5", id="goal-strain"),
    kind("wrong count of goal values", ["inverse", "--goal=0,0,0,0,0,0,25.75,0"],
         "--goal: expected 9 comma-separated values, got 8", id="goal-count"),
    kind("wrong count of weights", ["inverse", GOAL, "--weights=0,1,1"], "--weights: expected a vector of 9 values",
         id="weights-count"),
    kind("negative weight", ["inverse", GOAL, "--weights=0,0,0,1,-1,0,1,1,0"],
         "--weights: expected values >= 0, not all zero", id="weights-negative"),
    kind("all weights zero", ["inverse", GOAL, "--weights=0,0,0,0,0,0,0,0,0"],
         "--weights: expected values >= 0, not all zero", id="weights-zero"),
    kind("weights spread beyond float64", ["inverse", GOAL, "--weights=1e200,0,0,1,1,0,1,1,0"],
         "--weights: their spread (largest / smallest nonzero = 1e+200) is beyond what float64 resolves", id="spread"),
    kind("weights for a method that takes none", ["inverse", GOAL, "--method", "geometric", "--weights=1,1,1,1,1,1,1,"
         "1,1"], "--weights: apply to method 'weighted_pinv' only", id="weights-geometric"),
    kind("min_norm on an underactuated catheter", ["inverse", GOAL, "--method", "min_norm"],
         "needs an overactuated catheter", id="min-norm"),
    kind("unknown method", ["inverse", GOAL, "--method", "magic"], "argument --method: invalid choice: 'magic'",
         id="method"),
    kind("negative tension", ["solve", "--tensions=0,-1,0,0"], "--tensions: expected tensions >= 0 [N]",
         id="tension-negative"),
    kind("tension of 1e300 on the rod", ["solve", "--plant", "cosserat", "--tensions=0,0,0,1e300"],
         "--tensions: tendon_3: 1e+300 N is beyond what the model can mean, |value| <= 265 N", id="tension-1e300"),
    kind("displacement of 1e300 on the linear plant", ["solve", "--displacements=0,0,0,1e300"],
         "--displacements: tendon_3: 1e+300 m is beyond what the model can mean", id="linear-y-1e300"),
    kind("displacement of 1e300 on the rod", ["solve", "--plant", "cosserat", "--displacements=0,0,0,1e300"],
         "--displacements: tendon_3: 1e+300 m is beyond what the model can mean", id="rod-y-1e300"),
    kind("wrong count of tensions", ["solve", "--tensions=1,1"], "--tensions: expected 4 comma-separated values",
         id="tension-count"),
    kind("both displacements and tensions", ["solve", Y, "--tensions=0,0,0,0"],
         "argument --tensions: not allowed with argument --displacements", id="both"),
    kind("unknown plant", ["solve", Y, "--plant", "rigid"], "argument --plant: invalid choice: 'rigid'", id="plant"),
    kind("loads with the linear plant", ["solve", Y, "--tip-force=0,0,1"],
         "--tip-force: external loads need --plant cosserat", id="loads-linear"),
    kind("wrong count of a load", ["solve", "--plant", "cosserat", Y, "--gravity=0,-9.81"],
         "--gravity: expected 3 comma-separated values, got 2", id="load-count"),
    kind("zero points per section", ["solve", Y, "--points-per-section", "0"],
         "--points-per-section: expected an integer >= 1, got 0", id="points"),
]


@pytest.mark.parametrize("argv, message", ARGUMENTS)
def test_a_bad_argument_is_one_clear_message(argv, message, capsys):
    code, out, err = cli(argv, capsys)
    assert code == 2 and out == ""
    assert message in err.strip().splitlines()[-1] and "Traceback" not in err  # argparse: its usage, then this


@pytest.mark.fault("cli", "answer beyond the model within the input range")
def test_an_implausible_answer_is_not_converged(capsys):
    code, out, err = cli(["solve", "--displacements=0,0,0,0.3", "--json"], capsys)
    report = json.loads(out)
    assert code == 1 and report["converged"] is False and report["tip_position"] is None
    assert report["status"].startswith("implausible answer: axial strain of section 1")


@pytest.mark.fault("cli", "weights of a huge common scale")
def test_weights_of_a_huge_common_scale_are_eq9(capsys):
    code, out, _ = cli(["inverse", GOAL, "--weights=0,0,0,1e308,1e308,0,1e308,1e308,0", "--json"], capsys)
    scaled = json.loads(out)["displacements"]
    code_ref, out_ref, _ = cli(["inverse", GOAL, "--json"], capsys)
    assert code == code_ref == 0 and scaled == pytest.approx(json.loads(out_ref)["displacements"], rel=1e-12)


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
    kind("--params file missing", None, "cannot read the parameter file: No such file or directory", id="missing"),
    kind("--params is a directory", "DIR", "cannot read the parameter file: Is a directory", id="directory"),
    kind("--params binary file", bytes(range(128, 256)), "not a text (UTF-8) parameter file: byte 0", id="binary"),
    kind("--params empty file", "", "expected a ROS 2 parameter file (a mapping of node names), got NoneType",
         id="empty"),
    kind("--params not YAML", "/**: {ros__parameters: [", "not valid YAML", id="not-yaml"),
    kind("--params YAML list", "- 1\n- 2\n", "expected a ROS 2 parameter file (a mapping of node names), got list",
         id="list"),
    kind("--params wrong nesting", "catheter:\n  section_lengths: [0.7]\n",
         "no '/**: ros__parameters: catheter:' block", id="nesting"),
    kind("--params partial catheter", "/**:\n  ros__parameters:\n    catheter:\n      section_lengths: [0.7, 0.1]\n",
         "catheter.section_axial_stiffness: missing", id="partial"),
    kind("--params int where double", lambda: _default().replace("outer_radius: 0.002", "outer_radius: 2"),
         "catheter.outer_radius: expected a double", id="int-double"),
    kind("--params inconsistent design", lambda: _default().replace("tendon_sections: [1, 1, 2, 2]",
                                                                    "tendon_sections: [1, 1, 2, 9]"),
         "catheter.tendon_sections[3]", id="inconsistent"),
    kind("--params singular design", lambda: _default().replace(
        "tendon_stiffness: [4450.0, 4450.0, 4450.0, 4450.0]", "tendon_stiffness: [.inf, .inf, .inf, .inf]").replace(
        "tendon_locations_x: [1.98e-3, 0.01e-3, -1.94e-3, -0.15e-3]", "tendon_locations_x: [1.0e-3, 1.0e-3, 1.0e-3, 1.0e-3]")
        .replace("tendon_locations_z: [-0.21e-3, -2.00e-3, 0.48e-3, 1.99e-3]", "tendon_locations_z: [0.0, 0.0, 0.0, "
                 "0.0]"), "singular", id="singular"),
    kind("--params unknown catheter field", lambda: _default().replace("outer_radius: 0.002",
                                                                       "outer_radius: 0.002\n      colour: 1.0"),
         "colour", id="unknown-field"),
    kind("--params wrong rod field type", lambda: _default().replace("steps_per_section: [24, 24, 24]",
                                                                     "steps_per_section: [24.0, 24.0, 24.0]"),
         "rod.steps_per_section", id="rod-type"),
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
