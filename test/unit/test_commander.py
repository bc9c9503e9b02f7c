"""The configuration commander (no ROS): methods, tip goals, parameters all-or-nothing, the closed
loop it hosts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from catheter_control.control import COMMANDER_DEFAULTS, ConfigurationCommander
from catheter_control.model import BeamConfigurationModel, SlackSolver, backbone
from catheter_control.model.scenarios import fig8_goal, fig9_goal

MS = 1_000_000  # ns per ms


def commander(model, **settings) -> ConfigurationCommander:
    return ConfigurationCommander(model, settings)


def test_constrained_and_eq9_commands_of_fig8(default_model):
    goal = fig8_goal(default_model)
    eq9 = commander(default_model).goal(goal, 0)
    assert eq9.status == "WARN" and eq9.values["pushing_tendons"] and eq9.saturated
    taut = commander(default_model, method="constrained").goal(goal, 0)
    assert taut.tensions.min() >= 0.2 - 1e-6
    assert "tendon_2 min" in taut.values["tension_bounds_active"]
    # what the slack-aware model predicts for the taut command is the command's own A y
    assert np.allclose(
        SlackSolver(default_model).solve(taut.displacements).configuration,
        taut.predicted,
        atol=1e-9,
    )


def test_a_refused_configuration_changes_nothing(default_model):
    c = commander(default_model, method="constrained")
    c.goal(fig9_goal(default_model), 0)
    before = (dict(c.settings), c.inverse, c.tip_inverse, c.command.copy())
    for bad in (
        {"min_tension": 25.0},
        {"max_displacement": -0.01},
        {"method": "min_norm"},
        {"weights": [1.0, 2.0]},
        {"feedback": "tip", "feedback_gain": -1.0},
    ):
        with pytest.raises(ValueError):
            c.configure(bad)
        assert (dict(c.settings), c.inverse, c.tip_inverse) == before[:3] and c.feedback is None
        assert np.array_equal(c.command, before[3])
    c.configure({"feedback": "tip"})
    assert (
        c.feedback is not None and c.inverse is before[1]
    )  # nothing the change does not touch is rebuilt


def test_tip_goal_reaches_a_reachable_tip_taut(default_model):
    c = commander(default_model)
    target = backbone(default_model, fig9_goal(default_model)).tip_position
    solution, command = c.tip_goal(target, None, 0)
    assert solution.reachable and command.tensions.min() >= 0.2 - 1e-6
    reached = backbone(default_model, command.predicted).tip_position
    assert np.linalg.norm(reached - target) <= c.settings["tip_tolerance"] * 1.01
    # the tip goal's configuration is A y of a taut command: commanded exactly
    assert np.allclose(command.predicted, solution.configuration, atol=1e-9)
    assert np.allclose(command.displacements, solution.displacements, atol=1e-9)


def test_an_unreachable_tip_goal_gets_the_closest_tip_within_every_limit(default_model):
    c = commander(default_model)
    solution, command = c.tip_goal([0.0, -0.2, 0.0], None, 0)  # behind the base
    assert not solution.reachable and solution.reason
    assert command.tensions.min() >= 0.2 - 1e-6 and command.tensions.max() <= 20.0 + 1e-6
    assert command.displacements.min() >= -0.005 and command.displacements.max() <= 0.02


def test_goal_at_gives_the_goal_active_when_a_measurement_was_captured(default_model):
    c = commander(default_model)
    first, second = fig9_goal(default_model), fig8_goal(default_model)
    c.goal(first, 1000 * MS)
    c.goal(second, 2000 * MS)
    assert np.array_equal(c.goal_at(1500 * MS)[0], first)
    assert np.array_equal(c.goal_at(2500 * MS)[0], second)
    assert np.array_equal(c.goal_at(10 * MS)[0], first)  # older than every goal kept: the oldest


def test_nothing_is_integrated_while_a_goal_ramps(default_model):
    c = commander(
        default_model, method="constrained", feedback="configuration", max_tendon_speed=0.001
    )
    goal = fig9_goal(default_model)
    c.goal(goal, 0, measured=np.zeros(4))
    assert c.ramp is not None
    update, command = c.measurement(100 * MS, 100 * MS, configuration=goal - 1.0)
    assert update is None and command is None and not c.feedback.correction.any()


def test_a_correction_never_takes_the_reference_beyond_the_curvature_limit(default_model):
    goal = fig8_goal(default_model)
    c = commander(
        default_model,
        method="constrained",
        feedback="configuration",
        curvature_limit=float(goal[6]) + 0.05,
    )
    c.goal(goal, 0)
    measured = goal.copy()
    measured[6] -= 2.0  # the distal section bends 2 1/m short: the loop asks for more
    measured[2] = np.nan  # not observable
    with pytest.raises(ValueError, match="curvature_limit"):
        for k in range(1, 30):
            c.measurement(k * 33 * MS, k * 33 * MS, configuration=measured)
    reference = c.reference
    assert np.hypot(reference[6], reference[7]) <= c.settings["curvature_limit"]


def test_configuration_feedback_removes_a_stiffness_mismatch(default_model):
    """Closed loop through the commander: the plant's sections are 30 % stiffer than the model
    (linear plant)."""
    p = default_model.parameters
    plant = SlackSolver(
        BeamConfigurationModel(
            dataclasses.replace(
                p,
                sections=tuple(
                    s
                    if i == 0
                    else dataclasses.replace(s, bending_stiffness=1.3 * s.bending_stiffness)
                    for i, s in enumerate(p.sections)
                ),
            )
        )
    )
    c = commander(default_model, method="constrained", feedback="configuration")
    goal = fig9_goal(default_model)
    c.goal(goal, 0)
    weighted = c.settings["weights"] and np.asarray(c.settings["weights"]) > 0

    def error() -> float:
        return float(np.abs(plant.solve(c.command).configuration - goal)[weighted].max())

    open_loop = error()
    assert open_loop > 1.0  # 1/m
    for k in range(1, 91):  # 3 s at 30 Hz
        measured = plant.solve(c.command).configuration
        measured[2] = np.nan  # section 0's axial strain is not observable
        c.measurement(k * 33 * MS, k * 33 * MS, configuration=measured)
        assert c.last.tensions.min() >= 0.2 - 1e-6 and c.last.tensions.max() <= 20.0 + 1e-6
    assert error() <= 1e-3 * open_loop
    assert COMMANDER_DEFAULTS["feedback_gain"] > 0


@pytest.mark.parametrize("encoders", [True, False])
def test_the_loop_does_not_integrate_the_plants_lag_as_error(default_model, encoders):
    """An exact model, a plant 100 ms behind its command, a camera 50 ms behind the plant, a moving
    goal.

    With the encoders of the capture instant (a Smith predictor) there is no model error to
    integrate and the correction stays at zero; comparing with the goal of the capture instant
    instead integrates the lag.
    """
    c = commander(default_model, method="constrained", feedback="configuration")
    solver = SlackSolver(default_model)
    base = fig9_goal(default_model)
    period, lag, latency = 33 * MS, 100 * MS, 50 * MS
    commands = []  # (t_ns, command)
    for k in range(120):  # 4 s
        now = k * period
        c.goal(base * (1.0 + 0.3 * np.sin(2 * np.pi * now * 1e-9 / 4.0)), now)
        commands.append((now, c.command.copy()))

        def plant(t):  # the command 100 ms before t
            return next((y for s, y in reversed(commands) if s <= t - lag), commands[0][1])

        if encoders:
            c.spools(now - latency, plant(now - latency))
        measured = solver.solve(plant(now - latency)).configuration
        measured[2] = np.nan
        if k > 3:
            c.measurement(now, now - latency, configuration=measured)
    weighted = np.asarray(c.settings["weights"]) > 0
    if encoders:
        assert np.abs(c.feedback.correction[weighted]).max() <= 1e-6
    else:
        assert np.abs(c.feedback.correction[weighted]).max() > 0.05  # 1/m: the lag, integrated
