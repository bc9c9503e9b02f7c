"""Simulated plant: the catheter, the spool servos and the camera (no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from catheter_control.model import SlackSolver, backbone
from catheter_control.sim import (
    CatheterState,
    LinearCatheter,
    SimulatedCamera,
    SimulatedCatheter,
    SpoolParameters,
    SpoolServos,
)


# ------------------------------------------------------------------ catheter
def test_linear_catheter_is_the_slack_solver(default_model):
    catheter = LinearCatheter(default_model)
    reference = SlackSolver(default_model)
    assert isinstance(catheter, SimulatedCatheter)
    assert catheter.tendon_names == default_model.tendon_names
    rng = np.random.default_rng(1)
    cases = [np.zeros(4), np.full(4, 1e-3), np.array([2e-3, -1e-3, 0.5e-3, 0.0])]
    cases += list(rng.uniform(-2e-3, 3e-3, (20, 4)))
    for y in cases:
        state = catheter.state(y)
        expected = reference.solve(y)
        assert isinstance(state, CatheterState)
        np.testing.assert_allclose(state.tensions, expected.tensions, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            state.configuration, expected.configuration, rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(state.slack, expected.slack, rtol=1e-12, atol=1e-15)
        assert (state.tensions >= 0).all() and (state.slack >= 0).all()
    assert any(catheter.state(y).slack.max() > 0 for y in cases)  # slack cases were exercised


def test_linear_catheter_raises_when_the_solver_fails(default_model, monkeypatch):
    catheter = LinearCatheter(default_model)

    def failing(self, y):
        return type("S", (), {"converged": False, "status": "OSQP did not converge: max iter"})()

    monkeypatch.setattr(
        SlackSolver, "solve", failing
    )  # the plant's solver is a SlackSolver (public)
    with pytest.raises(RuntimeError, match="max iter"):
        catheter.state(np.zeros(4))
    with pytest.raises(ValueError, match="model"):
        LinearCatheter("not a model")


# --------------------------------------------------------------------- spool
@pytest.mark.parametrize(
    "field, value",
    [
        ("spool_radius", 0.0),
        ("rotor_inertia", -1.0),
        ("viscous_friction", -1e-3),
        ("torque_limit", math.nan),
        ("encoder_counts_per_rev", 1.5),
        ("kp", 0.0),
        ("kd", -0.1),
        ("servo_rate", math.inf),
        ("velocity_cutoff", 600.0),
        ("tension_feedforward", 1),
    ],
)
def test_spool_parameters_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        SpoolParameters(**{field: value})


def _step_response(
    model,
    step: float,
    duration: float = 0.1,
    parameters: SpoolParameters = SpoolParameters(),
    feedforward=None,
):
    catheter = LinearCatheter(model)
    spools = SpoolServos(model.n_tendons, parameters)
    setpoints = np.full(model.n_tendons, step)
    y, u, tau = [], [], []
    for _ in range(int(round(duration * parameters.servo_rate))):
        tensions = catheter.state(spools.true_displacements).tensions
        spools.step(setpoints, tensions, feedforward=feedforward)
        y.append(spools.true_displacements)
        u.append(spools.motor_torques)
        tau.append(catheter.state(spools.true_displacements).tensions)
    t = np.arange(1, len(y) + 1) / parameters.servo_rate
    return t, np.array(y), np.array(u), np.array(tau), setpoints


def test_spool_step_response_settles_to_the_derived_steady_state(default_model):
    """1 mm step on every tendon: well damped, settled in 50 ms to y_d - r^2 T / kp within one
    count."""
    p = SpoolParameters()
    t, y, u, tau, y_d = _step_response(default_model, 1e-3)
    count = p.count_displacement  # encoder resolution, 1.9 µm
    # At rest kp (theta_d - theta_enc) = r T with |theta - theta_enc| <= half a count, hence
    # y = y_d - r^2 T(y) / kp to within half a count; one count allows for the quantization dither.
    predicted = y_d - p.steady_state_error(tau)
    settled = t >= 0.05
    assert np.abs(y[settled] - predicted[settled]).max() <= count
    # the error is the load's (14 µm per newton), not zero: the PD servo has no integrator
    assert (p.steady_state_error(tau[-1]) > 3 * count).all()
    # critically damped: overshoot of the final value below 0.5 % of the step plus one count,
    # and never past the set-point
    final = y[settled].mean(axis=0)
    assert (y.max(axis=0) - final <= 0.005 * 1e-3 + count).all()
    assert (y <= y_d).all()
    # 2 % settling well within 50 ms (the design value is ~20 ms)
    outside = np.abs(y - final).max(axis=1) > 0.02 * 1e-3
    assert t[np.flatnonzero(outside)[-1]] < 0.035
    # linear: a 1 mm step asks for kp * 0.2 rad = 0.36 N m, inside the limit
    assert np.abs(u).max() <= p.torque_limit
    assert np.abs(u).max() == pytest.approx(p.kp * 1e-3 / p.spool_radius, rel=0.02)


def test_spool_torque_saturates_on_a_large_step(default_model):
    p = SpoolParameters()
    t, y, u, tau, y_d = _step_response(default_model, 8e-3, duration=0.15)
    assert np.abs(u).max() <= p.torque_limit
    assert np.isclose(np.abs(u).max(), p.torque_limit)  # it did saturate
    settled = t >= 0.12
    predicted = y_d - p.steady_state_error(tau)
    assert np.abs(y[settled] - predicted[settled]).max() <= p.count_displacement


def test_spool_disabled_gives_no_torque_and_encoder_is_quantized():
    p = SpoolParameters()
    spools = SpoolServos(2, p)
    spools.theta[:] = [0.3 * p.count_angle, 0.7 * p.count_angle]
    assert spools.encoder_displacements.tolist() == [0.0, pytest.approx(p.count_displacement)]
    spools.step([1e-3, 1e-3], [0.5, 0.0], enabled=False)
    assert (spools.motor_torques == 0).all()
    assert (
        spools.omega[0] < 0 and spools.omega[1] == 0
    )  # the tension back-drives the unpowered spool
    with pytest.raises(ValueError, match="setpoints"):
        spools.step([1e-3], [0.0, 0.0])
    with pytest.raises(ValueError, match="tensions"):
        spools.step([0.0, 0.0], [0.0, math.nan])


def test_tension_feedforward_removes_the_pd_droop(default_model):
    """u_ff = r T of the catheter's own tension at the set-point: the servo settles on the
    set-point itself."""
    p = SpoolParameters()
    step = 4e-3  # every tendon 4 mm: 2.3-4.0 N, i.e. 31-56 um of PD droop
    tension = LinearCatheter(default_model).state(np.full(default_model.n_tendons, step)).tensions
    assert (
        p.steady_state_error(tension) > 15 * p.count_displacement
    ).all()  # the droop ff must remove
    t, y, u, tau, y_d = _step_response(
        default_model, step, duration=0.15, feedforward=p.spool_radius * tension
    )
    settled = t >= 0.1
    # the residual is r^2 (T(y) - T_ff) / kp plus the encoder's count: T(y) = T_ff at y = y_d
    assert np.abs(y[settled] - y_d).max() <= p.count_displacement
    assert p.steady_state_error(tension, tension) == pytest.approx(0.0, abs=0)
    # off (the same feed-forward given, parameter off): the PD droop again
    off = SpoolParameters(tension_feedforward=False)
    t, y, u, tau, y_d = _step_response(
        default_model, step, duration=0.15, parameters=off, feedforward=p.spool_radius * tension
    )
    assert (
        np.abs(y[t >= 0.1] - (y_d - off.steady_state_error(tau[t >= 0.1], tension))).max()
        <= p.count_displacement
    )
    assert (y_d - y[-1] > 15 * p.count_displacement).all()


def test_tension_feedforward_is_bounded_by_the_torque_limit_and_off_when_disabled():
    p = SpoolParameters()
    spools = SpoolServos(2, p)
    spools.step([0.0, 0.0], [0.0, 0.0], feedforward=[10.0, 0.01])  # 10 N m: 20 x the motor's limit
    assert spools.motor_torques[0] == pytest.approx(p.torque_limit)
    assert spools.motor_torques[1] == pytest.approx(0.01)
    spools.step([0.0, 0.0], [0.0, 0.0], feedforward=[10.0, 0.01], enabled=False)
    assert (spools.motor_torques == 0).all()  # amplifiers off: no feed-forward either
    with pytest.raises(ValueError, match="feedforward"):
        spools.step([0.0, 0.0], [0.0, 0.0], feedforward=[0.0, math.nan])
    assert p.feedforward_tension_limit == pytest.approx(p.torque_limit / p.spool_radius)


# -------------------------------------------------------------------- camera
def _bent(model):
    q = np.zeros(model.configuration_size)
    q[0:3] = [0.3, -0.2, 1e-4]  # a gently bent shaft
    q[3:6] = [-8.0, 12.0, 2e-3]  # proximal articulating section
    q[6:9] = [25.75, 5.0, 1e-3]  # distal section, ~90 deg
    return q


def test_camera_labels_counts_and_visible_part_straight(default_model):
    camera = SimulatedCamera(default_model, noise_std=0.0, surface=False, points_per_metre=20_000)
    q = np.zeros(default_model.configuration_size)
    xyz, marker = camera.points(q)
    assert xyz.dtype == np.float32 and marker.dtype == np.float32
    assert xyz.shape == (camera.n_points(q), 3) and marker.shape == (len(xyz),)
    assert len(xyz) == round(20_000 * (0.064 + 0.061 + 0.03))
    # straight: the backbone is the y axis, arc length = y
    np.testing.assert_allclose(xyz[:, [0, 2]], 0.0, atol=1e-9)
    s = xyz[:, 1].astype(float)
    assert s.min() >= 0.7 - 0.03 - 1e-6 and s.max() <= 0.825 + 1e-6
    ends = np.cumsum([0.7, 0.064, 0.061])
    expected = np.zeros(len(s))
    for i, end in enumerate(ends):
        expected[(s >= end - 3e-3 + 1e-7) & (s <= end + 1e-7)] = i + 1
    unsure = (
        np.min(np.abs(s[:, None] - np.concatenate([ends, ends - 3e-3])[None, :]), axis=1) < 1e-6
    )
    np.testing.assert_array_equal(marker[~unsure], expected[~unsure])
    # each band: 3 mm at 20 points/mm
    for band in (1, 2, 3):
        assert abs(np.count_nonzero(marker == band) - 60) <= 1


@pytest.mark.parametrize("shape", ["straight", "bent"])
def test_camera_surface_points_lie_at_the_outer_radius(default_model, shape):
    q = np.zeros(default_model.configuration_size) if shape == "straight" else _bent(default_model)
    camera = SimulatedCamera(default_model, noise_std=0.0, seed=3)
    xyz, marker = camera.points(q)
    curve = backbone(default_model, q, points_per_section=20_000)
    distance, nearest = cKDTree(curve.points).query(xyz.astype(float))
    # nearest backbone sample (spacing <= 35 µm) to within float32 rounding and sampling error
    np.testing.assert_allclose(distance, default_model.parameters.outer_radius, atol=2e-6)
    # labels from the nearest backbone point's arc length and section
    s = curve.arc_length[nearest]
    section = curve.section_index[nearest]
    section_end = np.cumsum(
        [sec.length for sec in default_model.parameters.sections] * (1 - q.reshape(-1, 3)[:, 2])
    )
    sure = (
        np.abs(s[:, None] - np.concatenate([section_end, section_end - 3e-3])[None, :]).min(axis=1)
        > 1e-4
    )
    expected = np.where(s >= section_end[section] - 3e-3, section + 1, 0)
    np.testing.assert_array_equal(marker[sure], expected[sure])
    # the tip band sits at the tip
    tip = xyz[marker == default_model.n_sections].astype(float)
    assert len(tip) > 0
    assert np.linalg.norm(tip - curve.tip_position, axis=1).max() <= np.hypot(3e-3, 2e-3) + 1e-5
    # points go all the way around the tube: their offsets from the backbone average out
    # (all on one side they would average to the 2 mm radius)
    mean_offset = np.linalg.norm((xyz - curve.points[nearest]).mean(axis=0))
    assert mean_offset < 0.25e-3


def test_camera_noise_statistics_and_backbone_mode(default_model):
    q = _bent(default_model)
    sigma = 0.2e-3
    curve = backbone(default_model, q, points_per_section=20_000)
    surface = SimulatedCamera(default_model, noise_std=sigma, points_per_metre=40_000, seed=5)
    xyz, _ = surface.points(q)
    distance, _ = cKDTree(curve.points).query(xyz.astype(float))
    radial = distance - default_model.parameters.outer_radius
    # radial noise ~ N(sigma^2 / 2R, sigma); ~6000 points: mean and std to a few standard errors
    assert abs(radial.mean()) < 3e-5
    assert 0.85 * sigma < radial.std() < 1.15 * sigma
    on_backbone = SimulatedCamera(default_model, noise_std=0.0, surface=False).points(q)[0]
    spacing = np.linalg.norm(np.diff(curve.points, axis=0), axis=1).max()  # 35 µm, on the shaft
    assert cKDTree(curve.points).query(on_backbone.astype(float))[0].max() < 0.5 * spacing + 1e-6
    # same seed, same cloud
    a = SimulatedCamera(default_model, seed=7).points(q)
    b = SimulatedCamera(default_model, seed=7).points(q)
    np.testing.assert_array_equal(a[0], b[0])


def test_camera_point_count_and_validation(default_model):
    # (its speed is a benchmark figure, not a timed assertion: the machine is shared)
    camera = SimulatedCamera(default_model, points_per_metre=3000 / 0.155)
    q = _bent(default_model)
    assert abs(camera.n_points(q) - 3000) < 10
    for kwargs, field in [
        ({"noise_std": -1.0}, "noise_std"),
        ({"band_width": 0.0}, "band_width"),
        ({"band_width": 0.07}, "band_width"),
        ({"proximal_margin": math.nan}, "proximal_margin"),
        ({"outer_radius": -1.0}, "outer_radius"),
        ({"points_per_metre": 0}, "points_per_metre"),
    ]:
        with pytest.raises(ValueError, match=field):
            SimulatedCamera(default_model, **kwargs)
    with pytest.raises(ValueError, match="configuration"):
        camera.points(np.zeros(5))


def test_camera_realism_options(default_model):
    """Options for realistic synthetic clouds: shuffled, outliers, missing bands, gaps, uneven
    density."""
    q = _bent(default_model)
    base = SimulatedCamera(default_model, seed=1).points(q)
    shuffled = SimulatedCamera(default_model, seed=1, shuffle=True).points(q)
    np.testing.assert_array_equal(np.sort(base[0], axis=0), np.sort(shuffled[0], axis=0))
    assert not np.array_equal(base[0], shuffled[0])
    outliers = SimulatedCamera(default_model, seed=1, outlier_fraction=0.05).points(q)[0]
    backbone_points = backbone(default_model, q, 400).points
    far = (
        cKDTree(backbone_points).query(outliers.astype(float))[0]
        > default_model.parameters.outer_radius + 2e-3
    )
    assert (
        len(outliers) == len(base[0]) and 0.02 <= far.mean() <= 0.05
    )  # replaced, not added; most land off the tube
    assert set(
        np.unique(SimulatedCamera(default_model, seed=1, missing_bands=(2,)).points(q)[1])
    ) == {0.0, 1.0, 3.0}
    visible = SimulatedCamera(default_model, seed=1, gaps=((0.72, 0.73),)).points(q)[0]
    assert len(visible) < len(base[0])
    with pytest.raises(ValueError, match="missing_bands"):
        SimulatedCamera(default_model, missing_bands=(7,))


def test_delay_line_releases_in_capture_order_after_the_latency():
    from catheter_control.sim.camera import DelayLine

    line = DelayLine()
    assert line.next_release is None and line.pop_due(1e9) == []
    assert line.push(0.0, "a", 0.1) == pytest.approx(0.1)
    assert line.push(0.033, "b", 0.1) == pytest.approx(0.133)
    assert line.push(0.066, "c", 0.0) == pytest.approx(0.133)  # latency lowered: not before b
    assert line.pop_due(0.0999) == [] and line.next_release == pytest.approx(0.1)
    assert line.pop_due(0.1) == [(0.0, "a")]
    assert line.pop_due(0.2) == [(0.033, "b"), (0.066, "c")] and len(line) == 0
    line.push(1.0, "d", 0.5)
    assert line.clear() == 1 and line.pop_due(10.0) == []
    for bad in (-0.1, math.nan, True):
        with pytest.raises(ValueError, match="latency"):
            line.push(0.0, "x", bad)
