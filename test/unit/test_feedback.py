"""Closed-loop tracking (issue 10 §3): the feedback controllers against plant objects, no ROS.

The loop, at the camera's 30 Hz: reference ``q* + c`` -> tension-constrained
inverse -> displacements -> spool servos (first-order lag, 30 ms) -> plant
(Cosserat rod under gravity, or the linear model) -> measured tip (Gaussian
0.2 mm, 5 % outliers of 3-5 mm) delayed by whole frames -> controller.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from catheter_control.control.feedback import (
    FEEDBACK_DEFAULTS,
    FEEDBACK_MODES,
    FEEDBACK_SCHEMA,
    ConfigurationFeedback,
    FeedbackUpdate,
    TipFeedback,
    make_feedback,
)
from catheter_control.model import (
    BeamConfigurationModel,
    TensionConstrainedInverse,
    backbone,
    default_weights,
)
from catheter_control.model.constrained import bound_rows
from catheter_control.model.parameters import CatheterParameters
from catheter_control.model.scenarios import fig8_goal, fig9_goal
from catheter_control.model.schema import check_values
from catheter_control.model.tip import tip_kinematics
from catheter_control.sim.catheter import LinearCatheter
from catheter_control.sim.rod import CosseratRod

RATE = 30.0  # camera [Hz]
DT = 1.0 / RATE
SERVO_TAU = 0.03  # spool servos' lag [s]
GRAVITY = (0.0, 0.0, -9.81)
MIN_TENSION, TENSION_LIMIT = 0.2, 20.0


class Realizer:
    """The commander's ``realize``: the tension-constrained inverse, saturated when a limit other
    than a
    tendon's pre-tension floor binds (``naive``: any bound, the floors too)."""

    def __init__(self, model, weights, tension_limit=TENSION_LIMIT, naive=False):
        self.inverse = TensionConstrainedInverse(
            model, weights, min_tension=MIN_TENSION, tension_limit=tension_limit
        )
        self.naive = naive
        self.last = None

    def __call__(self, reference):
        s = self.inverse.solve(reference)
        assert s.converged, s.status
        self.last = s
        on_bound = bound_rows(
            self.inverse.model.parameters.tendon_names,
            s.tension_bounds_active,
            s.displacement_bounds_active,
        )
        if self.naive:
            return (
                s.configuration,
                bool(s.tension_bounds_active or s.displacement_bounds_active),
                on_bound,
            )
        return (
            s.configuration,
            any(a.endswith("max") for a in s.tension_bounds_active)
            or bool(s.displacement_bounds_active),
            on_bound,
        )


class RodPlant:
    """The Cosserat rod under gravity, warm started frame to frame; the true tip."""

    def __init__(self, model):
        self.rod = CosseratRod(model.parameters)
        self.solution = None

    def __call__(self, y):
        self.solution = self.rod.solve_displacements(
            y, gravity=GRAVITY, initial_guess=self.solution
        )
        assert self.solution.converged, self.solution.status
        return self.solution.tip_position, self.solution.configuration


class LinearPlant:
    """The slack-aware linear model, its tip offset by ``bias`` [m] (a model error the loop must
    remove)."""

    def __init__(self, model, bias=(0.0, 0.0, 0.0)):
        self.model, self.plant, self.bias = (
            model,
            LinearCatheter(model),
            np.asarray(bias, dtype=float),
        )

    def __call__(self, y):
        state = self.plant.state(y)
        return backbone(
            self.model, state.configuration, 1
        ).tip_position + self.bias, state.configuration


def run_loop(
    model,
    controller,
    realize,
    plant,
    goals,
    duration,
    *,
    delay_frames=0,
    noise=0.2e-3,
    outlier_fraction=0.05,
    seed=0,
    mode="tip",
    pause=None,
    config_noise=0.2,
):
    """Simulate the loop; ``goals(t) -> (q*, p*)``. Returns a dict of per-frame arrays.

    ``pause = (t0, t1)``: no measurement is delivered in between (the camera paused).
    """
    rng = np.random.default_rng(seed)
    a = 1.0 - math.exp(-DT / SERVO_TAU)
    q_goal, p_goal = goals(0.0)
    realize(q_goal)
    y_cmd = realize.last.displacements.copy()
    y = y_cmd.copy()
    queue = []
    log = {
        k: []
        for k in (
            "t",
            "true_error",
            "correction",
            "accepted",
            "stale",
            "saturated",
            "tensions",
            "reason",
            "config_error",
            "windup",
        )
    }
    update = None
    weighted = controller.weighted
    for k in range(int(round(duration * RATE))):
        t = k * DT
        q_goal, p_goal = goals(t)
        y = y + a * (y_cmd - y)  # the servos between frames
        tip, q_true = plant(y)
        measured = tip + rng.normal(0.0, noise, 3)
        if rng.random() < outlier_fraction:
            d = rng.normal(size=3)
            measured = measured + d / np.linalg.norm(d) * rng.uniform(3e-3, 5e-3)
        q_measured = q_true + rng.normal(0.0, config_noise, q_true.size) * np.tile(
            [1.0, 1.0, 0.0], q_true.size // 3
        )
        q_measured[2] = np.nan  # section 0's axial strain: not observable
        queue.append((t, measured, q_measured))
        if pause is not None and pause[0] <= t < pause[1]:
            queue.clear()
        if len(queue) > delay_frames:
            stamp, z, qz = queue.pop(0)
            if mode == "tip":
                update = controller.update(q_goal, p_goal, z, stamp, t, realize)
            else:
                update = controller.update(q_goal, qz, stamp, t, realize)
        reference = controller.reference(q_goal)
        solution = realize.inverse.solve(reference)
        y_cmd = solution.displacements
        log["windup"].append(float(np.abs(solution.configuration - reference)[weighted].max()))
        log["t"].append(t)
        log["true_error"].append(float(np.linalg.norm(tip - p_goal)))
        log["config_error"].append(float(np.linalg.norm((q_true - q_goal)[weighted])))
        log["correction"].append(controller.correction.copy())
        log["accepted"].append(update.accepted if update is not None else False)
        log["stale"].append(controller.is_stale(t))
        log["saturated"].append(update.saturated if update is not None else False)
        log["tensions"].append(solution.tensions)
        log["reason"].append(update.reason if update is not None else "")
    return {k: np.array(v) if k != "reason" else v for k, v in log.items()}


def settle_time(t, error, tolerance):
    """First time after which ``error`` stays <= ``tolerance`` (inf if it never does)."""
    above = np.flatnonzero(error > tolerance)
    if not above.size:
        return float(t[0])
    return float(t[above[-1] + 1]) if above[-1] + 1 < t.size else math.inf


def tip_goal(model, goal):
    p = backbone(model, goal, 1).tip_position
    return lambda t: (goal, p)


def assert_within_limits(log, controller):
    tensions = log["tensions"]
    assert (tensions >= MIN_TENSION - 1e-6).all() and (tensions <= TENSION_LIMIT + 1e-6).all()
    bound = np.where(
        np.arange(controller.model.configuration_size) % 3 == 2,
        controller.max_strain_correction,
        controller.max_correction,
    )
    assert (np.abs(log["correction"]) <= bound + 1e-12).all()


# -------------------------------------------------------------------------------------------------
# parameters
def test_defaults_satisfy_the_schema_and_modes():
    assert check_values(FEEDBACK_SCHEMA, FEEDBACK_DEFAULTS) == FEEDBACK_DEFAULTS
    assert {s.name for s in FEEDBACK_SCHEMA} == set(FEEDBACK_DEFAULTS)
    assert all(not s.read_only for s in FEEDBACK_SCHEMA)
    assert next(s for s in FEEDBACK_SCHEMA if s.name == "feedback").choices == FEEDBACK_MODES


def test_make_feedback(default_model):
    w = default_weights(default_model)
    assert make_feedback("none", default_model, w, {}) is None
    assert isinstance(make_feedback("configuration", default_model, w, {}), ConfigurationFeedback)
    tip = make_feedback("tip", default_model, w, {"feedback_gain": 2.0})
    assert isinstance(tip, TipFeedback) and tip.gain == 2.0
    with pytest.raises(ValueError, match="feedback"):
        make_feedback("position", default_model, w, {})
    with pytest.raises(ValueError, match="feedback_gain"):
        make_feedback("tip", default_model, w, {"feedback_gain": -1.0})
    with pytest.raises(ValueError, match="feedback_typo"):
        make_feedback("tip", default_model, w, {"feedback_typo": 1.0})


def test_bad_inputs_are_named(default_model):
    w = default_weights(default_model)
    with pytest.raises(ValueError, match="weights"):
        TipFeedback(default_model, np.zeros(9))
    fb = TipFeedback(default_model, w)
    realize = Realizer(default_model, w)
    goal = fig8_goal(default_model)
    with pytest.raises(ValueError, match="measured_tip"):
        fb.update(goal, np.zeros(3), np.zeros(2), 0.0, 0.0, realize)
    with pytest.raises(ValueError, match="goal_tip"):
        fb.update(goal, [np.nan, 0, 0], np.zeros(3), 0.0, 0.0, realize)
    update = fb.update(
        goal, np.zeros(3), [np.nan, 0.0, 0.0], 0.0, 0.0, realize
    )  # sensor data: rejected, not raised
    assert not update.accepted and "not finite" in update.reason


def test_default_gain_has_a_gain_margin_of_two_with_100ms_latency():
    """The sampled loop (integrator, servo lag, one pipeline frame + 100 ms = 4 frames of delay)
    stays stable
    at twice the default gain: a gain margin >= 2 (module docstring: PM 59 deg, GM 2.9 in
    continuous time)."""
    a = 1.0 - math.exp(-DT / SERVO_TAU)

    def spectral_radius(gain, delay):
        # state: c, y, and the delayed measurements y_{k-1..k-delay}
        size = 2 + delay
        T = np.zeros((size, size))
        T[0, 0] = 1.0
        T[0, 1 + delay] = -gain * DT  # c <- c - k dt y_{k-delay}
        T[1, 0], T[1, 1] = a, 1.0 - a  # y <- y + a (c - y)
        for i in range(delay):
            T[2 + i, 1 + i] = 1.0
        return float(np.abs(np.linalg.eigvals(T)).max())

    gain = FEEDBACK_DEFAULTS["feedback_gain"]
    assert spectral_radius(gain, 4) < 0.95  # decays
    assert spectral_radius(2.0 * gain, 4) < 1.0
    assert spectral_radius(12.0, 4) > 1.0  # the check can fail: a gain far too high is unstable


# -------------------------------------------------------------------------------------------------
# Cosserat plant
@pytest.mark.parametrize("scenario", ["fig8", "fig9"])
@pytest.mark.parametrize("delay_frames", [0, 3])  # 3 frames = 100 ms of added latency
def test_tip_feedback_on_the_cosserat_plant_under_gravity(default_model, scenario, delay_frames):
    goal = fig8_goal(default_model) if scenario == "fig8" else fig9_goal(default_model)
    w = default_weights(default_model)
    controller = make_feedback("tip", default_model, w, {})
    log = run_loop(
        default_model,
        controller,
        Realizer(default_model, w),
        RodPlant(default_model),
        tip_goal(default_model, goal),
        3.0,
        delay_frames=delay_frames,
    )
    t, error = log["t"], log["true_error"]
    assert error[0] > 3e-3  # open loop: several mm (gravity, large deflection)
    assert settle_time(t, error, 0.5e-3) <= 2.0
    assert error[t >= 2.0].max() <= 0.5e-3  # and keeps it
    assert controller.outliers > 0  # the 5 % outliers were seen and rejected
    assert_within_limits(log, controller)


def test_configuration_feedback_on_the_cosserat_plant(default_model):
    goal = fig9_goal(default_model)
    w = default_weights(default_model)
    controller = make_feedback("configuration", default_model, w, {})
    log = run_loop(
        default_model,
        controller,
        Realizer(default_model, w),
        RodPlant(default_model),
        tip_goal(default_model, goal),
        2.5,
        mode="configuration",
        delay_frames=3,
        config_noise=0.1,
    )
    t, error = log["t"], log["config_error"]
    open_loop = error[0]
    assert open_loop > 0.3  # [1/m]: the rod is not the linear model
    # what is left is the measurement noise (0.1 1/m per entry) filtered by the integrator
    assert error[t >= 1.5].mean() <= 0.25 * open_loop
    assert error[t >= 1.5].max() <= 0.5 * open_loop
    assert_within_limits(log, controller)


# -------------------------------------------------------------------------------------------------
# linear plant
def test_pre_tension_floor_does_not_freeze_the_loop(default_model):
    """Fig. 8 with 0.2 N pre-tension: tendon_2 sits on its floor all along; even a realize that
    calls that
    saturated (naive) leaves the loop correcting a 3 mm model error."""
    w = default_weights(default_model)
    goal = fig8_goal(default_model)
    for naive in (False, True):
        realize = Realizer(default_model, w, naive=naive)
        realize(goal)
        assert "tendon_2 min" in realize.last.tension_bounds_active
        controller = make_feedback("tip", default_model, w, {})
        log = run_loop(
            default_model,
            controller,
            realize,
            LinearPlant(default_model, (0.0, 1e-3, -3e-3)),
            tip_goal(default_model, goal),
            2.0,
            noise=0.0,
            outlier_fraction=0.0,
        )
        assert log["saturated"][1:].all() == naive
        assert log["true_error"][0] > 3e-3 and log["true_error"][-1] < 0.1e-3
        assert_within_limits(log, controller)


def test_bounds_let_go_the_loop_resumes(default_model):
    """Regression (CI, issue 10's linear-plant loop test stalled at 1.4 mm of 2.2): rows the
    inverse held once stayed held while the free step pushed into them, though the inverse no
    longer sat on those bounds and the goal was reachable. Here the inverse holds everything for 10
    frames (every row reported on a bound: a drive at its limits), then lets go; the loop must
    remove the stiffer plant's 2 mm tip error."""
    w = default_weights(default_model)
    goal = fig9_goal(default_model)
    stiffer = default_model.parameters.to_ros_parameters()
    stiffer["section_bending_stiffness"] = [
        v * (1.3 if i else 1.0) for i, v in enumerate(stiffer["section_bending_stiffness"])
    ]
    plant = LinearPlant(BeamConfigurationModel(CatheterParameters.from_ros_parameters(stiffer)))
    p_goal = backbone(default_model, goal, 1).tip_position
    for report in (True, False):  # frozen with every row on a bound, or without saying which
        realize = Realizer(default_model, w)
        frozen, _, _ = realize(goal)
        rows = 2 * default_model.n_tendons
        held = (
            (lambda r: (frozen, True, np.ones(rows, bool)))
            if report
            else (lambda r: (frozen, True))
        )
        controller = make_feedback("tip", default_model, w, {})
        errors = []
        for k in range(150):
            t = (k + 1) * DT
            tip, _ = plant(realize.inverse.solve(controller.reference(goal)).displacements)
            errors.append(np.linalg.norm(tip - p_goal))
            controller.update(goal, p_goal, tip, t, t, held if k < 10 else realize)
        assert errors[0] > 2e-3 and errors[-1] < 1e-6, (report, errors[0], errors[-1])


def test_anti_windup_unreachable_goal_bounded_and_recovers(default_model):
    """Fig. 8's 90 deg needs 6.7 N; with a 4 N limit it is unreachable (saturated). The loop moves
    the tip as close as the bounded inverse can, but the reference never winds beyond what it
    realises (the request exceeds the reached configuration by the goal's own shortfall, never
    more), and once the goal is reachable the loop settles quickly."""
    w = default_weights(default_model)
    realize = Realizer(default_model, w, tension_limit=4.0)
    unreachable, reachable = fig8_goal(default_model), fig8_goal(default_model, math.pi / 4)
    shortfall = np.abs(realize(unreachable)[0] - unreachable)[w > 0].max()
    assert shortfall > 1.0  # [1/m]
    plant = LinearPlant(default_model, (0.0, 0.0, -2e-3))
    controller = make_feedback("tip", default_model, w, {})
    switch = 3.0
    goals = {
        g: (q, backbone(default_model, q, 1).tip_position)
        for g, q in (("u", unreachable), ("r", reachable))
    }
    log = run_loop(
        default_model,
        controller,
        realize,
        plant,
        lambda t: goals["u" if t < switch else "r"],
        5.0,
        noise=0.0,
        outlier_fraction=0.0,
    )
    t = log["t"]
    before = t < switch
    assert log["saturated"][before][5:].all()
    assert log["windup"].max() <= shortfall + 1e-6
    after = t >= switch
    # a new goal 45 deg away, from the correction learned at the unreachable one: within the 2 s of
    # a new goal
    assert settle_time(t[after] - switch, log["true_error"][after], 0.5e-3) <= 1.5
    assert not log["saturated"][t >= switch + 0.5].any()
    tensions = log["tensions"]
    assert (tensions >= MIN_TENSION - 1e-6).all() and (tensions <= 4.0 + 1e-6).all()
    assert (np.abs(log["correction"]) <= controller.max_correction + 1e-12).all()


def test_configuration_feedback_anti_windup(default_model):
    """An unreachable configuration goal: c only holds what the inverse realises, so it stays
    bounded and
    the reference stays what the bounded inverse can reach."""
    w = default_weights(default_model)
    realize = Realizer(default_model, w, tension_limit=4.0)
    goal = fig8_goal(default_model)
    controller = ConfigurationFeedback(default_model, w)
    reached0, saturated, _ = realize(goal)
    assert saturated
    for k in range(60):
        measured = reached0 - 1.0 * w  # a plant 1 1/m short on every weighted entry
        update = controller.update(goal, measured, k * DT, k * DT, realize)
        assert update.accepted
    assert np.abs(controller.correction).max() < controller.max_correction
    reached, _, _ = realize(controller.reference(goal))
    # the integrator holds what is realisable: its reference is within reach of the bounded inverse
    assert np.abs((realize(goal + controller.correction)[0] - reached)[w > 0]).max() < 1e-6


def test_rate_limit_and_bound(default_model):
    w = default_weights(default_model)
    realize = Realizer(default_model, w)
    goal = fig9_goal(default_model)
    controller = ConfigurationFeedback(
        default_model, w, gain=50.0, max_correction=2.0, max_rate=6.0
    )
    previous = controller.correction.copy()
    for k in range(40):
        update = controller.update(goal, goal - 10.0 * w, k * DT, k * DT, realize)
        step = np.abs(update.correction - previous)
        assert (step[w > 0] <= 6.0 * DT + 1e-9).all()
        previous = update.correction
    assert np.abs(controller.correction).max() == pytest.approx(2.0)


# -------------------------------------------------------------------------------------------------
# staleness
def test_measurements_stopping_hold_the_correction_and_report_stale(default_model):
    w = default_weights(default_model)
    realize = Realizer(default_model, w)
    goal = fig8_goal(default_model)
    p_goal = backbone(default_model, goal, 1).tip_position
    controller = TipFeedback(default_model, w)
    for k in range(10):
        update = controller.update(goal, p_goal, p_goal - [0, 0, 2e-3], k * DT, k * DT, realize)
    held = controller.correction.copy()
    assert np.abs(held).max() > 0 and not update.stale
    last = 9 * DT
    # the camera keeps delivering its last (old) frame: never used again
    for now in np.arange(last + DT, last + 2.0, DT):
        update = controller.update(goal, p_goal, p_goal - [0, 0, 2e-3], last, now, realize)
        assert not update.accepted
        np.testing.assert_array_equal(update.correction, held)
    assert update.stale and controller.is_stale(last + 2.0)
    assert "not newer" in update.reason or "stale" in update.reason
    # a frame that arrives too late
    update = controller.update(
        goal, p_goal, p_goal - [0, 0, 2e-3], last + 1.0, last + 2.0, realize
    )
    assert not update.accepted and update.reason.startswith("stale")
    np.testing.assert_array_equal(controller.correction, held)
    # fresh again after a 2 s gap: one capped step, not 2 s worth of integration
    now = last + 2.0
    update = controller.update(goal, p_goal, p_goal - [0, 0, 2e-3], now, now, realize)
    assert update.accepted and not update.stale and update.dt == pytest.approx(controller.max_step)


def test_stale_pause_on_cosserat_loop_holds(default_model):
    """The camera paused for 2 s: the correction does not move, stale is reported, and the loop is
    settled after."""
    w = default_weights(default_model)
    controller = make_feedback("tip", default_model, w, {})
    log = run_loop(
        default_model,
        controller,
        Realizer(default_model, w),
        RodPlant(default_model),
        tip_goal(default_model, fig8_goal(default_model)),
        4.5,
        pause=(1.5, 3.5),
        delay_frames=3,
    )
    t = log["t"]
    paused = (t >= 1.5 + 0.1 + 2 * DT) & (t < 3.5)  # after the frames in flight
    assert log["stale"][(t > 1.5 + 0.1 + controller.timeout + DT) & (t < 3.5)].all()
    c = log["correction"][paused]
    assert np.abs(c - c[0]).max() == 0.0
    assert log["true_error"][t >= 4.0].max() <= 0.5e-3


# -------------------------------------------------------------------------------------------------
# outliers
def test_outliers_rejected_persistent_jump_and_new_goal_accepted(default_model):
    w = default_weights(default_model)
    realize = Realizer(default_model, w)
    goal = fig8_goal(default_model)
    p_goal = backbone(default_model, goal, 1).tip_position
    controller = TipFeedback(default_model, w, outlier_distance=2e-3, outlier_count=3)
    z = p_goal - [0.0, 0.0, 1e-3]
    k = 0

    def feed(measured, goal_tip=p_goal):
        nonlocal k
        k += 1
        return controller.update(goal, goal_tip, measured, k * DT, k * DT, realize)

    for _ in range(5):
        assert feed(z).accepted
    held = controller.correction.copy()
    update = feed(z + [4e-3, 0, 0])
    assert not update.accepted and update.reason.startswith("outlier") and controller.outliers == 1
    np.testing.assert_array_equal(update.correction, held)
    assert feed(z).accepted
    # scattered outliers in a row are not a persistent jump
    for d in ([4e-3, 0, 0], [-4e-3, 0, 0], [0, 4e-3, 0]):
        assert not feed(z + d).accepted
    assert controller.outliers == 4
    # a real disturbance: the same 3 mm jump three times -> accepted on the third
    jumped = z + [0.0, 0.0, -3e-3]
    assert not feed(jumped).accepted and not feed(jumped).accepted
    update = feed(jumped)
    assert update.accepted and "persistent" in update.reason
    assert feed(jumped).accepted
    # a new goal 5 mm away: its first measurement is accepted at once
    update = feed(jumped, p_goal + [5e-3, 0, 0])
    assert update.accepted


def test_configuration_outliers_and_unobservable(default_model):
    w = default_weights(default_model)
    realize = Realizer(default_model, w)
    goal = fig9_goal(default_model)
    controller = ConfigurationFeedback(default_model, w, outlier_curvature=5.0)
    measured = goal - 0.5 * w
    for k in range(3):
        assert controller.update(goal, measured, k * DT, k * DT, realize).accepted
    update = controller.update(goal, measured + 8.0 * w, 3 * DT, 3 * DT, realize)
    assert not update.accepted and update.reason.startswith("outlier")
    nothing = np.full(goal.size, np.nan)
    update = controller.update(goal, nothing, 4 * DT, 4 * DT, realize)
    assert not update.accepted and "observable" in update.reason
    # an unobserved entry is not corrected
    partial = measured.copy()
    partial[6:8] = np.nan
    before = controller.correction.copy()
    controller.update(goal, partial, 5 * DT, 5 * DT, realize)
    np.testing.assert_array_equal(controller.correction[6:8], before[6:8])
    assert (controller.correction[3:5] != before[3:5]).all()
    assert isinstance(update, FeedbackUpdate)


def test_reset_and_reference(default_model):
    w = default_weights(default_model)
    realize = Realizer(default_model, w)
    goal = fig9_goal(default_model)
    controller = ConfigurationFeedback(default_model, w)
    for k in range(5):
        controller.update(goal, goal - 0.5 * w, k * DT, k * DT, realize)
    np.testing.assert_allclose(controller.reference(goal), goal + controller.correction)
    assert np.abs(controller.correction).max() > 0
    controller.reset()
    assert (
        not controller.correction.any() and controller.is_stale(0.0) and controller.outliers == 0
    )


def test_tip_step_matches_finite_differences(default_model):
    """The controller's step with the model's analytic Jacobian equals the one with a
    finite-difference stand-in."""
    w = default_weights(default_model)
    q = fig9_goal(default_model)

    def fd_kinematics(model, configuration, jacobian=True):
        base = backbone(model, configuration, 1)
        J = np.zeros((3, configuration.size))
        Jt = np.zeros((3, configuration.size))
        for i in range(configuration.size):
            h = 1e-6 if i % 3 == 2 else 1e-4
            up, down = configuration.copy(), configuration.copy()
            up[i] += h
            down[i] -= h
            bu, bd = backbone(model, up, 1), backbone(model, down, 1)
            J[:, i] = (bu.tip_position - bd.tip_position) / (2 * h)
            Jt[:, i] = (bu.tip_direction - bd.tip_direction) / (2 * h)

        class Tip:
            position, position_jacobian, tangent_jacobian, tangent = (
                base.tip_position,
                J,
                Jt,
                base.tip_direction,
            )

        return Tip()

    e = np.array([1e-3, -2e-3, 0.5e-3])
    analytic = TipFeedback(default_model, w).step_direction(q, e)
    numeric = TipFeedback(default_model, w, kinematics=fd_kinematics).step_direction(q, e)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-8 * np.abs(analytic).max())


# ------------------------------------------------------------------------------- an unbiased gate
# (issue 16 §3) Zero-mean noise must never move the mean correction. The loop is made exactly
# linear (an inverse that realises every reference, a constant tip Jacobian, bounds out of reach)
# so that what is left is the gate's own doing: the correction is k * sum(dt_i * P e_i) over the
# accepted errors e_i (P = I on the observed weighted entries, P = A (J A)^+ for the tip; the rate
# limit only scales a step down, keeping its sign).


def _realise_exactly(reference):
    """An inverse that realises every reference exactly, never saturated: the loop stays linear."""
    return np.array(reference, dtype=float), False


class _ConstantJacobian:
    """``kinematics`` of :class:`TipFeedback` with the Jacobian of one configuration, whatever it
    is asked for."""

    def __init__(self, model, configuration):
        self.tip = tip_kinematics(model, configuration, jacobian=True)

    def __call__(self, model, configuration, jacobian=True):
        return self.tip


def _unbiased_rig(model, mode):
    """(controller, feed(error, k) -> FeedbackUpdate, error size, P): goal zero, so the error is
    what is fed."""
    w = default_weights(model)
    common = dict(max_correction=1e3, max_strain_correction=0.5)  # never reached: no clipping
    if mode == "configuration":
        controller = ConfigurationFeedback(model, w, **common)
        goal = np.zeros(model.configuration_size)

        def feed(error, k):  # q* - (q* - e) = e exactly with q* = 0
            return controller.update(
                goal, np.where(w > 0, -error, np.nan), k * DT, k * DT, _realise_exactly
            )

        return controller, feed, model.configuration_size, np.diag((w > 0).astype(float))
    q = fig9_goal(model)
    controller = TipFeedback(model, w, kinematics=_ConstantJacobian(model, q), **common)

    def feed(error, k):  # p* - (p* - e) = e exactly with p* = 0
        return controller.update(
            q, np.zeros(3), -np.asarray(error), k * DT, k * DT, _realise_exactly
        )

    P = np.column_stack([controller.step_direction(q, e) for e in np.eye(3)])
    return controller, feed, 3, P


def _threshold(controller) -> float:
    return controller.outlier_threshold


@pytest.mark.parametrize("mode, amplitude", [("configuration", 4.0), ("tip", 1.5e-3)])
def test_alternating_noise_just_past_the_gate_does_not_wind_up(default_model, mode, amplitude):
    """The issue's case: +-a on one entry, 2a past the outlier gate (5 1/m; 2 mm). Compared with
    the last *accepted* measurement every other sample was rejected and the correction ran to the
    bound in ~5 s. An unbiased gate takes both signs: the correction moves by one step k dt P e and
    back, never more."""
    controller, feed, size, P = _unbiased_rig(default_model, mode)
    assert 2 * amplitude > _threshold(controller) >= amplitude
    direction = np.zeros(size)
    direction[3 if mode == "configuration" else 0] = 1.0
    one_step = controller.gain * DT * np.abs(P @ (amplitude * direction))
    for k in range(int(5.0 * RATE)):
        update = feed((-1) ** k * amplitude * direction, k)
        assert update.accepted, (k, update.reason)
        assert (np.abs(controller.correction) <= one_step * (1 + 1e-9) + 1e-15).all(), (
            k,
            controller.correction,
        )


def _antiperiodic(half: np.ndarray, periods: int) -> np.ndarray:
    """``half`` then ``-half``, repeated: a zero-mean deterministic pattern, symmetric under a sign
    flip."""
    return np.tile(np.concatenate([half, -half]), (periods, 1))


@given(
    mode=st.sampled_from(["configuration", "tip"]),
    # up to the gate's threshold: a step between two levels of the pattern reaches twice the
    # threshold, past the gate; larger multi-level patterns are the known bias pinned below
    scale=st.floats(1e-3, 1.0),
    half=st.lists(st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9), min_size=1, max_size=4),
)
@example(
    mode="configuration", scale=0.8, half=[[0, 0, 0, 1.0, 0, 0, 0, 0, 0]]
)  # +-4 1/m on one entry
@example(mode="tip", scale=0.75, half=[[1.0, 0, 0, 0, 0, 0, 0, 0, 0]])  # +-1.5 mm
@example(
    mode="configuration",
    scale=0.6,
    half=[[0, 0, 0, 1.0, 0, 0, 0, 0, 0], [0, 0, 0, 1.0, 0, 0, 0, 0, 0]],
)
def test_zero_mean_patterns_of_any_amplitude_leave_the_mean_correction_where_it_was(
    default_model, mode, scale, half
):
    """A sign-symmetric pattern (any values, then the same negated, repeated) at any amplitude,
    also just past the gate: once the gate's window has filled, the correction returns to the same
    value after every period. The gate treats ``e`` and ``-e`` alike (median and MAD flip with the
    data), so the second half of a period undoes the first exactly; a biased gate drifts by the
    same amount every period. The only difference allowed is rounding, bounded by the number of
    additions times the largest correction times the machine epsilon."""
    controller, feed, size, _ = _unbiased_rig(default_model, mode)
    half = np.asarray(half)[:, :size] * scale * _threshold(controller)
    period = 2 * len(half)
    window = controller.outlier_window
    transient = 4 * (
        window + period
    )  # the window and the persistent-jump count settle within this
    periods = transient // period + 20
    errors = _antiperiodic(half, periods)
    corrections = []
    for k, e in enumerate(errors):
        feed(e, k)
        corrections.append(controller.correction.copy())
    corrections = np.array(corrections)
    ends = corrections[period - 1 :: period][
        transient // period :
    ]  # the correction at the end of each period
    largest = np.abs(corrections).max()
    rounding = 8 * len(errors) * np.finfo(float).eps * largest
    assert np.abs(ends - ends[0]).max() <= rounding, (np.abs(ends - ends[0]).max(), rounding)


@pytest.mark.xfail(
    strict=True,
    reason="known bias: the persistent-jump reset of the gate's window lets an antiperiodic "
    "multi-level pattern at 2x the threshold settle into an asymmetric orbit (accepted "
    "e3, e4, -e4 per period), so the correction drifts; found by hypothesis",
)
def test_a_multi_level_pattern_at_twice_the_gate_leaves_the_mean_correction_where_it_was(
    default_model,
):
    """The pattern hypothesis found (tip mode, four levels at twice the outlier threshold): the
    gate rejects ``e1, e2`` and ``-e1, -e2, -e3`` but accepts ``e3`` (the third consistent jump,
    after which the window restarts from the jumps), so one half of the period is integrated more
    than the other."""
    controller, feed, size, _ = _unbiased_rig(default_model, "tip")
    levels = [
        [1.0, 0.0, 0.875],
        [0.1171875, 0.0, 0.90625],
        [0.0, 0.0, 0.90625],
        [0.0, 0.0, 0.90625],
    ]
    half = np.array(levels) * 2.0 * _threshold(controller)
    period = 2 * len(half)
    errors = _antiperiodic(half, 40)
    corrections = []
    for k, e in enumerate(errors):
        feed(e, k)
        corrections.append(controller.correction.copy())
    ends = np.array(corrections)[period - 1 :: period][20:]
    rounding = 8 * len(errors) * np.finfo(float).eps * np.abs(corrections).max()
    assert np.abs(ends - ends[0]).max() <= rounding


@given(
    mode=st.sampled_from(["configuration", "tip"]),
    sigma_scale=st.floats(1e-2, 10.0),
    outliers=st.sampled_from([0.0, 0.05]),
    seed=st.integers(0, 2**32 - 1),
)
@example(mode="configuration", sigma_scale=0.8, outliers=0.0, seed=0)
@example(mode="tip", sigma_scale=0.75, outliers=0.0, seed=0)
def test_symmetric_random_noise_of_any_amplitude_does_not_move_the_correction(
    default_model, mode, sigma_scale, outliers, seed
):
    """Gaussian noise (sigma from 1 % to 10 times the gate), optionally with 5 % symmetric outliers
    of 10-20 sigma.

    Every sample the gate takes adds ``k dt P e`` and the gate treats ``e`` and ``-e`` alike, so
    the correction is a sum of N independent zero-mean steps: each component ``j`` has standard
    deviation at most ``k dt sigma_total sqrt(N) |P_j|`` (rejections and the rate limit only remove
    or shrink steps). It stays within 5 of those (a chance of 6e-7 per component to exceed it). A
    gate that follows its own last accepted sample accepts a slowly wandering chain instead, and
    wanders with it.
    """
    controller, feed, size, P = _unbiased_rig(default_model, mode)
    rng = np.random.default_rng(seed)
    sigma = sigma_scale * _threshold(controller) / math.sqrt(size)
    n = 600
    e = rng.normal(0.0, sigma, (n, size))
    wild = rng.random(n) < outliers
    e[wild] = rng.choice([-1.0, 1.0], (wild.sum(), size)) * rng.uniform(
        10 * sigma, 20 * sigma, (wild.sum(), size)
    )
    total = math.sqrt(
        sigma**2 + outliers * (15 * sigma) ** 2 * 1.02
    )  # rms of the mixture per component
    for k in range(n):
        feed(e[k], k)
    bound = 5.0 * controller.gain * DT * total * math.sqrt(n) * np.linalg.norm(P, axis=1)
    assert (np.abs(controller.correction) <= bound + 1e-15).all(), (controller.correction, bound)


def test_a_single_spike_is_still_refused_among_noise(default_model):
    """The robust gate keeps rejecting what is not noise: a 10-sigma spike inside 0.2 mm noise is
    refused,
    and so is a 3 mm jump (past the 2 mm gate) while the noise is small."""
    controller, feed, _, _ = _unbiased_rig(default_model, "tip")
    rng = np.random.default_rng(4)
    for k in range(20):
        assert feed(rng.normal(0.0, 0.2e-3, 3), k).accepted
    update = feed(np.array([3e-3, 0.0, 0.0]), 20)
    assert not update.accepted and update.reason.startswith("outlier")
    assert feed(rng.normal(0.0, 0.2e-3, 3), 21).accepted
