"""The simulated drive's wall-clock budget: a plant slower than real time drops simulated time,
never the loop.

Deterministic: the slow plant advances an injected clock by its cost per call
(no sleeping), so every count below is exact; one test sleeps for real and
checks only what a sleep guarantees (it lasts at least as long as asked).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from catheter_control.drive.sim import (
    DEFAULT_MAX_ADVANCE_WALL_TIME,
    REAL_TIME_FACTOR_WINDOW,
    SimDriveBackend,
)
from catheter_control.sim.catheter import CatheterState, LinearCatheter, SimulatedCatheter
from catheter_control.drive.spool import SpoolParameters

#: Wall-clock cost of one plant call [s] and the budget [s]: binary fractions, so sums are exact.
COST = 1.0 / 64.0
BUDGET = 0.125


class FakeClock:
    """A wall clock [s] that only the slow plant moves."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class SlowCatheter:
    """A :class:`SimulatedCatheter` (the linear model) whose every :meth:`state` costs ``cost`` of
    wall time:
    on the fake clock if one is given, else by sleeping."""

    def __init__(self, model, cost: float, clock: FakeClock | None = None) -> None:
        self.plant = LinearCatheter(model)
        self.model = model
        self.tendon_names = tuple(model.tendon_names)
        self.cost, self.clock, self.calls = cost, clock, 0

    def state(self, displacements: np.ndarray) -> CatheterState:
        self.calls += 1
        if self.clock is not None:
            self.clock.now += self.cost
        else:
            time.sleep(self.cost)
        return self.plant.state(displacements)


def _slow_drive(model, budget=BUDGET):
    clock = FakeClock()
    plant = SlowCatheter(model, COST, clock)
    drive = SimDriveBackend(
        plant, SpoolParameters(), 0.0, 0.0, 0, max_advance_wall_time=budget, clock=clock
    )
    drive.enable()
    drive.write_setpoints(np.array([1e-3, 0.0, 5e-4, 2e-4]))
    return drive, plant, clock


def test_a_slow_plant_drops_the_steps_beyond_the_budget(default_model):
    drive, plant, clock = _slow_drive(default_model)
    assert isinstance(plant, SimulatedCatheter)
    rate = drive.spool_parameters.servo_rate
    start = clock()
    drive.advance(0.05)  # 50 servo steps asked for, 50 x 1/64 s of plant: 6x the budget
    wall = clock() - start
    taken = drive.servo_steps
    # a step starts only while the call is within budget: it returns within the budget plus one
    # step
    assert wall <= BUDGET + COST
    assert taken == math.floor(BUDGET / COST) + 1 == 9
    assert drive.simulated_time == taken / rate
    values = drive.status_values()
    assert values["sim_time_dropped_s"] == pytest.approx((50 - taken) / rate, abs=1e-15)
    assert drive.simulated_time_dropped == values["sim_time_dropped_s"]
    assert values["sim_overruns"] == 1 and values["max_advance_wall_time_s"] == BUDGET
    # dropped, not owed: a cheap plant afterwards integrates what is asked from now on, no catching
    # up
    plant.cost = 0.0
    drive.advance(0.01)
    assert drive.servo_steps == taken + 10
    assert drive.simulated_time_dropped == pytest.approx((50 - taken) / rate, abs=1e-15)
    assert drive.status_values()["sim_overruns"] == 1


def test_after_dropped_steps_the_spools_are_those_of_the_steps_taken(default_model):
    """The budgeted drive is step for step the one that was asked for exactly the steps it took."""
    drive, plant, _ = _slow_drive(default_model)
    reference = SimDriveBackend(
        LinearCatheter(default_model), SpoolParameters(), 0.0, 0.0, 0, max_advance_wall_time=None
    )
    reference.enable()
    reference.write_setpoints(drive.setpoints)
    for duration in (0.05, 0.002, 0.3, 0.0, 0.02):
        before = drive.servo_steps
        drive.advance(duration)
        reference.advance((drive.servo_steps - before) / reference.spool_parameters.servo_rate)
        assert reference.servo_steps == drive.servo_steps
        np.testing.assert_array_equal(drive.true_displacements(), reference.true_displacements())
        np.testing.assert_array_equal(drive.read().positions, reference.read().positions)
        np.testing.assert_array_equal(drive.read().velocities, reference.read().velocities)
        # the catheter state is the plant's at the spools' displacements (not one step stale or
        # ahead)
        np.testing.assert_array_equal(
            drive.catheter_state().tensions, plant.plant.state(drive.true_displacements()).tensions
        )
        assert drive.read().stamp == drive.simulated_time
    asked = 0.05 + 0.002 + 0.3 + 0.0 + 0.02
    assert drive.simulated_time + drive.simulated_time_dropped == pytest.approx(asked, abs=0.5e-3)


def test_the_real_time_factor_is_simulated_per_wall_clock_time(default_model):
    drive, plant, clock = _slow_drive(
        default_model, budget=None
    )  # no budget: every step, at 1/64 s each
    assert math.isnan(drive.status_values()["real_time_factor"])
    while clock() < 3 * REAL_TIME_FACTOR_WINDOW:
        drive.advance(0.01)
    # 1 ms simulated per 1/64 s of wall: 0.064 (nothing else moves the fake clock)
    assert drive.status_values()["real_time_factor"] == pytest.approx(1e-3 / COST, rel=1e-12)
    assert drive.status_values()["sim_time_dropped_s"] == 0.0
    assert drive.status_values()["max_advance_wall_time_s"] == math.inf
    plant.cost = COST / 4  # 4x faster: 0.256 once a whole window has passed at that speed
    while clock() < 6 * REAL_TIME_FACTOR_WINDOW:
        drive.advance(0.01)
    assert drive.real_time_factor == pytest.approx(4e-3 / COST, rel=1e-12)


def test_with_a_sleeping_plant_advance_returns_after_at_most_one_step_beyond_the_budget(
    default_model,
):
    """Real time: each step sleeps >= 5 ms, so no more than budget / 5 ms + 1 steps fit in the
    budget."""
    cost, budget = 5e-3, 0.03
    plant = SlowCatheter(default_model, cost)
    drive = SimDriveBackend(plant, SpoolParameters(), 0.0, 0.0, 0, max_advance_wall_time=budget)
    drive.enable()
    drive.advance(0.5)  # 500 steps asked for: 2.5 s of plant
    assert 1 <= drive.servo_steps <= math.floor(budget / cost) + 1
    assert drive.simulated_time_dropped == pytest.approx(0.5 - drive.simulated_time, abs=1e-12)
    assert drive.status_values()["sim_overruns"] == 1


def test_without_a_budget_every_step_is_integrated(default_model):
    drive, _, clock = _slow_drive(default_model, budget=None)
    start = clock()
    drive.advance(0.05)
    assert drive.servo_steps == 50 and drive.simulated_time_dropped == 0.0
    assert clock() - start == 50 * COST


@pytest.mark.parametrize("bad", [0.0, -0.1, math.nan, True, "0.1", [0.1]])
def test_a_bad_budget_is_refused_naming_it(default_model, bad):
    with pytest.raises(
        ValueError, match=r"max_advance_wall_time: expected a wall-clock budget > 0 \[s\] or None"
    ):
        SimDriveBackend(LinearCatheter(default_model), max_advance_wall_time=bad)


def test_the_budget_is_a_parameter_of_the_sim_backend(default_model):
    sets = SimDriveBackend.parameter_sets(default_model)
    own = sets[0]
    spec = {s.name: s for s in own.schema}["max_advance_wall_time"]
    assert (
        spec.unit == "s" and own.defaults["max_advance_wall_time"] == DEFAULT_MAX_ADVANCE_WALL_TIME
    )
    from catheter_control.nodes.tendon_drive import DEFAULTS  # (imports rclpy: only here)

    assert (
        DEFAULT_MAX_ADVANCE_WALL_TIME < DEFAULTS["loop_timeout"]
    )  # below the drive node's default loop_timeout
    values = {s.prefix: dict(s.defaults) for s in sets}
    assert (
        SimDriveBackend.from_parameters(default_model, values).max_advance_wall_time
        == DEFAULT_MAX_ADVANCE_WALL_TIME
    )
    values[""]["max_advance_wall_time"] = 0.02
    assert SimDriveBackend.from_parameters(default_model, values).max_advance_wall_time == 0.02
