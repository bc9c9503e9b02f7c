"""The ``catheter_model`` and ``catheter_demo`` commands, run as a user runs them.

They run as ``python -m <module>`` of this interpreter: the console scripts of
an installed environment may be older than the tree under test.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import yaml

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    Section,
    SlackSolver,
    Tendon,
    backbone,
    default_parameters_path,
)

#: The console scripts' modules (setup.py entry points).
MODULES = {
    "catheter_model": "catheter_control.tools.model_cli",
    "catheter_demo": "catheter_control.tools.demo",
}


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [sys.executable, "-m", MODULES[args[0]], *args[1:]],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


GOAL = "--goal=0,0,0,0,0,0,25.75,0,0"

KEYS = {
    "displacements",
    "tensions",
    "slack",
    "configuration",
    "tip_position",
    "backbone",
    "converged",
}


def test_inverse_json_matches_the_library(default_model, fig8_goal):
    goal = ",".join(repr(float(v)) for v in fig8_goal)
    out = json.loads(run("catheter_model", "inverse", f"--goal={goal}", "--json").stdout)
    assert KEYS | {"pushing_tendons"} <= set(out)
    expected = InverseKinematics(default_model).solve(fig8_goal)
    assert out["converged"] is True
    assert out["displacements"] == pytest.approx(expected.displacements.tolist(), rel=1e-12)
    assert out["tensions"] == pytest.approx(expected.tensions.tolist(), rel=1e-12)
    assert out["pushing_tendons"] == list(expected.pushing_tendons)
    assert out["configuration"] == pytest.approx(
        expected.predicted.configuration.tolist(), rel=1e-9
    )
    assert out["slack_tendons"] == ["tendon_2"]
    shape = backbone(default_model, expected.predicted.configuration, 20)
    assert out["tip_position"] == pytest.approx(shape.tip_position.tolist(), rel=1e-9)
    assert np.asarray(out["backbone"]).shape == (61, 3)


def test_inverse_constrained_json_matches_the_library(default_model, fig8_goal):
    """--method constrained: today's inverse JSON plus the bounds it sits on; every tendon taut
    (issue 10 §1)."""
    from catheter_control.model import TensionConstrainedInverse

    goal = ",".join(repr(float(v)) for v in fig8_goal)
    out = json.loads(
        run(
            "catheter_model",
            "inverse",
            f"--goal={goal}",
            "--method",
            "constrained",
            "--min-tension",
            "0.3",
            "--tension-limit",
            "15",
            "--json",
        ).stdout
    )
    assert KEYS | {
        "pushing_tendons",
        "tension_bounds_active",
        "displacement_bounds_active",
        "weighted_error",
        "solver_method",
        "rank",
        "unreachable",
    } <= set(out)
    expected = TensionConstrainedInverse(default_model, min_tension=0.3, tension_limit=15.0).solve(
        fig8_goal
    )
    assert out["converged"] is True and out["method"] == "constrained"
    assert out["displacements"] == pytest.approx(expected.displacements.tolist(), rel=1e-9)
    assert out["tensions"] == pytest.approx(expected.tensions.tolist(), rel=1e-9)
    assert out["tension_bounds_active"] == list(expected.tension_bounds_active) == ["tendon_2 min"]
    assert out["displacement_bounds_active"] == []
    assert out["weighted_error"] == pytest.approx(expected.weighted_error, rel=1e-9)
    assert out["solver_method"] in ("active_set", "osqp", "bvls")
    assert min(out["tensions"]) >= 0.3 - 1e-6 and max(out["tensions"]) <= 15.0 + 1e-6
    # taut: the slack-aware prediction the JSON reports is A y, no slack tendon, proximal section
    # straight
    assert out["slack_tendons"] == [] and out["pushing_tendons"] == []
    assert out["configuration"] == pytest.approx(
        expected.configuration.tolist(), rel=1e-9, abs=1e-9
    )
    q = np.asarray(out["configuration"]).reshape(-1, 3)
    lengths = [s.length for s in default_model.parameters.sections]
    assert np.degrees(np.hypot(*q[1, :2]) * lengths[1]) <= 0.5
    assert abs(np.degrees(np.hypot(*q[2, :2]) * lengths[2]) - 90.0) <= 1.0
    assert out["rank"] == InverseKinematics(default_model).rank
    shape = backbone(default_model, expected.configuration, 20)
    assert out["tip_position"] == pytest.approx(shape.tip_position.tolist(), rel=1e-9)


def test_inverse_constrained_tables():
    out = run(
        "catheter_model", "inverse", "--goal=0,0,0,0,0,0,25.75,0,0", "--method", "constrained"
    ).stdout
    assert "tension bounds active: tendon_2 min" in out
    assert "displacement bounds active: none" in out
    assert "tension bounds [N]: 0.2 .. 20;  displacement limits [mm]: -5 .. 20" in out
    assert "weighted configuration error |W^1/2 (A y - q*)|:" in out
    assert "slack tendons: none" in out
    row = next(line for line in out.splitlines() if line.startswith("tendon_2"))
    assert row.split()[-1] == "min" and float(row.split()[2]) == pytest.approx(0.2, abs=1e-4)


def test_inverse_tip_json_matches_the_task_space_solver(default_model):
    """--tip: the same answer as TipInverse, taut (no slack in the slack-aware prediction), exit 0
    (issue 10 §2)."""
    from catheter_control.control.task_space import TipInverse

    proc = run("catheter_model", "inverse", "--tip=-0.002,0.8,0.03", "--json")
    out = json.loads(proc.stdout)
    expected = TipInverse(default_model).solve([-0.002, 0.8, 0.03])
    assert out["converged"] is True and out["reachable"] is True and out["reason"] == ""
    assert out["displacements"] == pytest.approx(
        expected.displacements.tolist(), rel=1e-9, abs=1e-12
    )
    assert out["tensions"] == pytest.approx(expected.tensions.tolist(), rel=1e-9, abs=1e-9)
    assert out["position_error"] == pytest.approx(expected.position_error, rel=1e-6, abs=1e-12)
    assert out["position_error"] <= 1e-5
    assert out["tip_position"] == pytest.approx(expected.tip_position.tolist(), abs=1e-9)
    assert out["slack_tendons"] == [] and min(out["tensions"]) >= 0.2 - 1e-6
    assert out["solver_method"] == "task_space" and "warning" not in proc.stderr
    for key in (
        "tension_bounds_active",
        "displacement_bounds_active",
        "curvature_limits_active",
        "iterations",
        "tip_tangent",
        "goal_position",
    ):
        assert key in out


def test_inverse_tip_with_a_tangent_and_an_unreachable_tip():
    out = json.loads(
        run(
            "catheter_model",
            "inverse",
            "--tip=-0.002,0.8,0.03",
            "--tangent=0,0,1",
            "--tangent-weight",
            "0.001",
            "--json",
        ).stdout
    )
    assert out["goal_tangent"] == pytest.approx([0, 0, 1]) and out["tangent_weight"] == 0.001
    assert out["tangent_error"] is not None
    # straight ahead 0.9 m: beyond the 0.825 m catheter; the closest tip, a warning naming why,
    # exit 0
    proc = run("catheter_model", "inverse", "--tip=0,0.9,0", "--json", check=False)
    out = json.loads(proc.stdout)
    assert proc.returncode == 0 and out["converged"] is True and out["reachable"] is False
    assert out["reason"] and out["position_error"] > 0.07
    assert "warning: tip goal [0.0, 0.9, 0.0] not reachable: " + out["reason"] in proc.stderr
    tables = run("catheter_model", "inverse", "--tip=0,0.9,0", check=False).stdout
    assert "reached: no" in tables and "why not: " in tables


def test_inverse_min_norm(tmp_path):
    """min_norm on an overactuated catheter (one section, six tendons) given as a parameter
    file."""
    params = CatheterParameters(
        [Section(0.05, 500.0, 5e-4)],
        [
            Tendon(
                f"t{k}",
                0,
                1.5e-3 * np.array([np.cos(k * np.pi / 3), np.sin(k * np.pi / 3)]),
                4000.0,
            )
            for k in range(6)
        ],
    )
    path = tmp_path / "six.yaml"
    path.write_text(
        yaml.safe_dump({"/**": {"ros__parameters": {"catheter": params.to_ros_parameters()}}})
    )
    out = json.loads(
        run(
            "catheter_model",
            "inverse",
            "--params",
            str(path),
            "--goal=10,-4,0.02",
            "--method",
            "min_norm",
            "--json",
        ).stdout
    )
    model = BeamConfigurationModel(params)
    assert out["displacements"] == pytest.approx(
        InverseKinematics(model, "min_norm").solve([10, -4, 0.02]).displacements.tolist(),
        rel=1e-12,
    )
    assert out["configuration"] == pytest.approx([10, -4, 0.02], rel=1e-9)


def test_inverse_weights(default_model, fig8_goal):
    goal = ",".join(repr(float(v)) for v in fig8_goal)
    weights = "0,0,0,1,1,1,1,1,1"
    out = json.loads(
        run("catheter_model", "inverse", f"--goal={goal}", f"--weights={weights}", "--json").stdout
    )
    expected = InverseKinematics(
        default_model, weights=[float(w) for w in weights.split(",")]
    ).solve(fig8_goal)
    assert out["displacements"] == pytest.approx(expected.displacements.tolist(), rel=1e-12)


def test_solve_displacements_and_tensions(default_model):
    y = [0.0, 0.0, 0.0, 0.003126]
    out = json.loads(
        run("catheter_model", "solve", "--displacements=" + ",".join(map(str, y)), "--json").stdout
    )
    expected = SlackSolver(default_model).solve(y)
    assert KEYS | {"slack_tendons"} <= set(out)
    assert out["slack_tendons"] == ["tendon_0", "tendon_2"]
    assert out["slack"] == pytest.approx(expected.slack.tolist(), rel=1e-9, abs=1e-15)
    assert out["configuration"] == pytest.approx(expected.configuration.tolist(), rel=1e-9)

    tau = [1.0, 2.0, 0.0, 3.0]
    out = json.loads(
        run(
            "catheter_model",
            "solve",
            "--plant",
            "linear",
            "--tensions=" + ",".join(map(str, tau)),
            "--json",
        ).stdout
    )
    assert out["tensions"] == pytest.approx(tau, rel=1e-9, abs=1e-12)
    assert out["configuration"] == pytest.approx(
        default_model.configuration_from_tensions(tau).tolist(), rel=1e-9
    )
    assert out["slack_tendons"] == []


def test_tables_are_readable():
    out = run("catheter_model", "inverse", "--goal=0,0,0,0,0,0,25.75,0,0").stdout
    assert "tendons that would have to push: tendon_0, tendon_2" in out
    assert "slack tendons: tendon_2" in out
    assert "tip position [mm]" in out
    out = run(
        "catheter_model", "solve", "--displacements=0,0,0,0.003126", "--points-per-section", "4"
    ).stdout
    assert "slack tendons: tendon_0, tendon_2" in out
    assert len(out.split("backbone points [mm], base to tip:")[1].strip().splitlines()) == 13


def test_json_without_convergence_is_valid_json(tmp_path):
    """An answer that did not converge is reported as null, never as NaN (invalid JSON), exit
    status 1."""
    # A catheter so ill-conditioned that nothing passes the 1e-9 complementarity check is hard to
    # build; the JSON encoder is exercised directly instead.
    from catheter_control.tools.model_cli import _json_safe

    text = json.dumps(
        _json_safe({"configuration": [float("nan"), 1.0], "objective": float("inf")}),
        allow_nan=False,
    )
    assert json.loads(text) == {"configuration": [None, 1.0], "objective": None}


@pytest.mark.parametrize(
    "args, message",
    [
        (["inverse", "--goal=0,0,0"], "--goal: expected 9 comma-separated values, got 3"),
        (
            ["inverse", "--goal=0,0,0,0,0,0,nan,0,0"],
            "argument --goal: entry 7 of '0,0,0,0,0,0,nan,0,0' is not finite",
        ),
        (
            ["inverse", "--goal=0,0,0,0,0,0,1,0,0", "--weights=1,1"],
            "weights: expected a vector of 9",
        ),
        (["inverse", "--goal=a,b"], "argument --goal: entry 1 of 'a,b' is not a number: 'a'"),
        (["solve", "--displacements=0,0,0"], "--displacements: expected 4 comma-separated values"),
        (["solve", "--tensions=0,-1,0,0"], "--tensions: expected tensions >= 0"),
        (["solve", "--displacements=0,0,0,0", "--plant", "rigid"], "invalid choice: 'rigid'"),
        (
            ["solve", "--displacements=0,0,0,0", "--params", "/nonexistent.yaml"],
            "cannot read the parameter file",
        ),
        (
            ["inverse", "--goal=0,0,0,0,0,0,1,0,0", "--method", "min_norm"],
            "needs an overactuated catheter",
        ),
        (
            ["inverse", GOAL, "--min-tension", "0.5"],
            "--min-tension: apply to --method constrained only",
        ),
        (
            ["inverse", GOAL, "--method", "geometric", "--tension-limit", "5"],
            "--tension-limit: apply to --method constrained only",
        ),
        (
            ["inverse", GOAL, "--method", "constrained", "--min-tension=-1"],
            "--min-tension: expected a finite tension >= 0 [N], got -1.0",
        ),
        (
            ["inverse", GOAL, "--method", "constrained", "--min-tension", "nan"],
            "--min-tension: expected a number",
        ),
        (
            ["inverse", GOAL, "--method", "constrained", "--tension-limit", "0.1"],
            "--tension-limit: expected a tension > min_tension 0.2 [N]",
        ),
        (
            ["inverse", GOAL, "--method", "constrained", "--displacement-limits=0.01,0"],
            "--displacement-limits: expected (lower, upper) with lower < upper [m]",
        ),
        (
            ["inverse", GOAL, "--method", "constrained", "--displacement-limits=0.01"],
            "--displacement-limits: expected 2 comma-separated values, got 1",
        ),
        (
            ["inverse", GOAL, "--method", "constrained", "--weights=1,1"],
            "--weights: expected a vector of 9",
        ),
        (["inverse", GOAL, "--method", "simplex"], "invalid choice: 'simplex'"),
        (["inverse", "--tip=0,0.8"], "--tip: expected 3 comma-separated values, got 2"),
        (["inverse", "--tip=0,0.8,nan"], "argument --tip: entry 3 of '0,0.8,nan' is not finite"),
        (["inverse", GOAL, "--tip=0,0.8,0"], "argument --tip: not allowed with argument --goal"),
        (
            ["inverse", "--tip=0,0.8,0.03", "--tangent=0,0,0", "--tangent-weight", "0.01"],
            "--tangent: expected a non-zero direction vector",
        ),
        (
            ["inverse", "--tip=0,0.8,0.03", "--tangent=0,0,1"],
            "--tangent: pursued only with --tangent-weight > 0",
        ),
        (
            ["inverse", "--tip=0,0.8,0.03", "--tangent=0,1"],
            "--tangent: expected 3 comma-separated values",
        ),
        (
            ["inverse", "--tip=0,0.8,0.03", "--tangent-weight", "1"],
            "--tangent-weight: needs a --tangent goal",
        ),
        (
            ["inverse", GOAL, "--tangent=0,0,1"],
            "--tangent: apply to a tip goal (--tip X,Y,Z) only",
        ),
        (
            ["inverse", "--tip=0,0.8,0.03", "--method", "min_norm"],
            "--method min_norm: a tip goal is solved",
        ),
        (
            ["inverse", "--tip=0,0.8,0.03", "--weights=1,1,1,1,1,1,1,1,1"],
            "--weights: apply to configuration goals",
        ),
        (["inverse", "--tip=0,0.8,0.03", "--min-tension=-1"], "--min-tension: expected"),
        (["inverse"], "one of the arguments --goal --tip is required"),
    ],
)
def test_bad_input_is_one_clear_message(args, message):
    proc = run("catheter_model", *args, check=False)
    assert proc.returncode != 0
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        # an empty entry was dropped, shifting 25.75 from section 2 kappa_x to kappa_z (issue 9)
        (
            ["inverse", "--goal=0,0,0,0,0,,0,25.75,0,0"],
            "argument --goal: entry 6 of '0,0,0,0,0,,0,25.75,0,0' is empty: expected "
            "comma-separated numbers",
        ),
        # blamed on "configuration: axial strain of section 0", after a RuntimeWarning
        (
            ["inverse", "--goal=1e300,0,0,0,0,0,0,0,0"],
            "--goal: section 0: |kappa| = 1e+300 1/m is beyond what the "
            "model can mean, <= 250 1/m",
        ),
        (
            ["inverse", "--goal=0,0,0,0,0,0,1e308,0,0"],
            "--goal: section 2: |kappa| = 1e+308 1/m is beyond",
        ),
        # an all-zero command, exit 0
        (
            ["inverse", GOAL, "--weights=1e200,0,0,1,1,0,1,1,0"],
            "--weights: their spread (largest / smallest nonzero = 1e+200) is beyond what float64 "
            "resolves in W A",
        ),
        # converged, 5e303 N (cosserat); blamed on "axial strain of section 0" (linear)
        (
            ["solve", "--plant", "cosserat", "--displacements=0,0,0,1e300"],
            "--displacements: tendon_3: 1e+300 m is beyond what the model can mean, "
            "|value| <= 0.4125 m",
        ),
        (
            ["solve", "--plant", "cosserat", "--displacements=0,0,0,1e200"],
            "--displacements: tendon_3: 1e+200 m is beyond",
        ),
        (
            ["solve", "--displacements=0,0,0,1e300"],
            "--displacements: tendon_3: 1e+300 m is beyond",
        ),
        (
            ["solve", "--plant", "cosserat", "--tensions=0,0,0,1e300"],
            "--tensions: tendon_3: 1e+300 N is beyond what "
            "the model can mean, |value| <= 265 N",
        ),
    ],
    ids=[
        "empty-entry",
        "goal-1e300",
        "goal-1e308",
        "weights-1e200",
        "cosserat-y-1e300",
        "cosserat-y-1e200",
        "linear-y-1e300",
        "cosserat-tension-1e300",
    ],
)
def test_input_beyond_the_model_is_refused_with_the_reason(args, message):
    """Issue 9: each of these exited 0 or blamed another quantity; now exit 2, one line, no
    warning."""
    proc = run("catheter_model", *args, "--json", check=False)
    assert proc.returncode == 2 and proc.stdout == ""
    assert message in proc.stderr
    assert "Warning" not in proc.stderr and "Traceback" not in proc.stderr


def test_equal_huge_or_tiny_weights_give_the_papers_command(default_model, fig8_goal):
    """Eq. 9 is invariant to a common scale of W: weights of 1e308 (W A overflowed: 'SVD did not
    converge') or
    1e-310 (subnormal: an all-zero command, exit 0) give the paper's command."""
    expected = InverseKinematics(default_model).solve(fig8_goal).displacements
    for scale in ("1e308", "1e-310"):
        weights = ",".join(scale if w else "0" for w in (0, 0, 0, 1, 1, 0, 1, 1, 0))
        proc = run(
            "catheter_model",
            "inverse",
            f"--goal={','.join(map(repr, fig8_goal.tolist()))}",
            f"--weights={weights}",
            "--json",
            check=False,
        )
        assert proc.returncode == 0 and "Warning" not in proc.stderr, proc.stderr
        assert json.loads(proc.stdout)["displacements"] == pytest.approx(
            expected, rel=1e-12, abs=1e-15
        )


def test_a_linear_answer_beyond_the_model_is_not_reported_converged():
    """0.3 m on tendon 3 (within its 0.41 m) needs 73 N + 223 N through section 1: strain 0.56 >
    0.5."""
    proc = run("catheter_model", "solve", "--displacements=0,0,0,0.3", "--json", check=False)
    out = json.loads(proc.stdout)
    assert proc.returncode == 1 and out["converged"] is False and out["tip_position"] is None
    assert out["status"].startswith("implausible answer: axial strain of section 1")


def test_a_binary_parameter_file_is_named(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(bytes(range(128, 256)) * 4)
    proc = run(
        "catheter_model", "solve", "--displacements=0,0,0,0", "--params", str(path), check=False
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        == f"catheter_model: error: {path}: not a text (UTF-8) parameter file: byte 0 is b'\\x80'"
    )


def test_inconsistent_parameter_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    text = (Path(__file__).resolve().parents[2] / "config" / "catheter.yaml").read_text()
    bad.write_text(text.replace("tendon_sections: [1, 1, 2, 2]", "tendon_sections: [1, 1, 2, 5]"))
    proc = run(
        "catheter_model", "solve", "--displacements=0,0,0,0", "--params", str(bad), check=False
    )
    assert proc.returncode == 2
    assert "tendon_sections[3]" in proc.stderr and str(bad) in proc.stderr


def test_demo_runs_the_papers_experiments_on_the_simulated_suite(tmp_path):
    """make demo's command: Figs. 8-10 through the node suite, a bag an independent reader opens,
    PNG plots."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(10 + (os.getpid() + 3) % 90),
    )
    proc = subprocess.run(
        [sys.executable, "-m", MODULES["catheter_demo"], "--output", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    for heading in ("== Fig. 8", "== Fig. 9", "== Fig. 10", "== recorded =="):
        assert heading in out
    assert out.count("tip error to the goal") == 4  # Fig. 8 decoupled, coupled, taut; Fig. 9
    assert (
        out.count("vision-measured") == 4 and "vision-measured n/a" not in out
    )  # the shape node fed every case
    # the taut command (method constrained) on the suite: proximal section straight, every tendon
    # taut
    taut = [line for line in out.splitlines() if line.strip().startswith("1       taut estimated")]
    assert taut and float(taut[0].split()[-2]) <= 0.5  # bend angle [deg]
    (run,) = list(tmp_path.iterdir())
    for name in ("fig8.png", "fig9.png", "fig10.png", "report.txt", "logs"):
        assert (run / name).exists(), name
    goals = predicted = 0
    with open(next((run / "bag").glob("*.mcap")), "rb") as f:
        for _, channel, _, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            goals += channel.topic == "/catheter/configuration_goal"
            predicted += channel.topic == "/catheter/predicted_configuration"
    # 3 Fig. 8 goals (eq. 9, geometric, taut), 1 Fig. 9 goal, 7 roll goals: every goal and every
    # prediction is in the bag
    assert goals == 11 and predicted == 11


def test_solve_with_the_cosserat_plant_and_loads(default_model):
    """The rod under gravity: keys of the linear plant kept, tip_rotation and solve_time_s added;
    loads need the rod."""
    y = [0.0, 0.0, 0.0, 0.003126]
    out = json.loads(
        run(
            "catheter_model",
            "solve",
            "--plant",
            "cosserat",
            f"--displacements={','.join(map(str, y))}",
            "--gravity=0,0,-9.81",
            "--tip-force=0,0,0.01",
            "--json",
        ).stdout
    )
    assert KEYS <= set(out) and out["converged"] and out["plant"] == "cosserat"
    rotation = np.array(out["tip_rotation"])
    assert rotation.T @ rotation == pytest.approx(np.eye(3), abs=1e-9)
    assert out["solve_time_s"] > 0
    assert min(out["tensions"]) >= 0 and min(out["slack"]) >= 0
    linear = json.loads(
        run("catheter_model", "solve", f"--displacements={','.join(map(str, y))}", "--json").stdout
    )
    assert "tip_rotation" in linear and "solve_time_s" in linear
    refused = run(
        "catheter_model", "solve", "--tensions=0,1,0,1", "--gravity=0,0,-9.81", check=False
    )
    assert (
        refused.returncode == 2
        and "--gravity: external loads need --plant cosserat" in refused.stderr
    )


def test_a_rod_that_does_not_converge_exits_non_zero(tmp_path):
    """A tip force far beyond buckling and one RK4 step per section: converged false, exit 1."""
    text = (
        Path(default_parameters_path())
        .read_text()
        .replace("steps_per_section: [24, 24, 24]", "steps_per_section: [1, 1, 1]")
    )
    params = tmp_path / "coarse.yaml"
    params.write_text(text)
    proc = run(
        "catheter_model",
        "solve",
        "--plant",
        "cosserat",
        "--params",
        str(params),
        "--tensions=0,5,0,5",
        "--tip-force=0,-500,30",
        "--json",
        check=False,
    )
    out = json.loads(proc.stdout)
    assert proc.returncode == 1 and out["converged"] is False and out["tip_position"] is None
