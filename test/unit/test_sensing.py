"""Shape sensing (§IV-A): clouds generated from known configurations, the paper's shapes, every bad
cloud."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from catheter_control.model import backbone, bend_plane_angles
from catheter_control.sensing import ShapeFitError, fit_shape
from catheter_control.sim.camera import SimulatedCamera

FIG8 = np.array([0, 0, 0, 0, 0, 0, (math.pi / 2) / 0.061, 0, 0.0])
FIG9 = np.array(
    [0.0, 0.0, 0.0, 6.755, -3.406, 0.018, 10.226, 11.547, 0.009]
)  # demo's Fig. 9 goal, strains


def fit(model, q, surface=True, **camera):
    xyz, marker = SimulatedCamera(
        model, points_per_metre=3000 / 0.155, surface=surface, seed=camera.pop("seed", 3), **camera
    ).points(q)
    lengths = [s.length for s in model.parameters.sections]
    return fit_shape(
        xyz,
        marker,
        section_lengths=lengths,
        outer_radius=model.parameters.outer_radius,
        surface=surface,
    )


@pytest.mark.parametrize("q", [np.zeros(9), FIG8, FIG9], ids=["straight", "fig8", "fig9"])
def test_noise_free_backbone_points_give_the_configuration_back(default_model, q):
    f = fit(default_model, q, surface=False, noise_std=0.0)
    measured = f.configuration.reshape(-1, 3)
    assert measured[:, :2] == pytest.approx(q.reshape(-1, 3)[:, :2], rel=1e-6, abs=1e-6)
    assert measured[1:, 2] == pytest.approx(
        q.reshape(-1, 3)[1:, 2], abs=2e-3
    )  # arc length to within the band edge
    assert np.isnan(measured[0, 2])  # section 0's proximal end is out of view
    assert f.registered
    assert np.linalg.norm(f.tip_position - backbone(default_model, q).tip_position) < 1e-4


@pytest.mark.parametrize("q", [np.zeros(9), FIG8, FIG9], ids=["straight", "fig8", "fig9"])
def test_noisy_surface_clouds_meet_the_accuracy_targets(default_model, q):
    """0.2 mm noise, 5 % outliers, density +-50 %, shuffled: curvature <= 2 % of |kappa| (0.2 1/m
    near straight),
    bend plane <= 1 deg, tip <= 0.3 mm (the benchmark's targets) on the articulating sections."""
    f = fit(
        default_model,
        q,
        noise_std=0.2e-3,
        outlier_fraction=0.05,
        density_variation=0.5,
        shuffle=True,
    )
    true, measured = q.reshape(-1, 3), f.configuration.reshape(-1, 3)
    for i in (1, 2):
        k = math.hypot(*true[i, :2])
        error = math.hypot(*(measured[i, :2] - true[i, :2]))
        assert error <= max(0.02 * k, 0.2), (i, measured[i], true[i])
        if k > 1:
            plane = abs(
                (bend_plane_angles(*measured[i, :2]) - bend_plane_angles(*true[i, :2]) + math.pi)
                % (2 * math.pi)
                - math.pi
            )
            assert math.degrees(plane) <= 1.0
    assert np.linalg.norm(f.tip_position - backbone(default_model, q).tip_position) <= 0.3e-3
    assert f.n_inliers < 3000  # the outliers went


@settings(max_examples=15)
@given(
    st.lists(st.floats(0.0, 35.0), min_size=2, max_size=2),
    st.lists(st.floats(0, 2 * math.pi), min_size=2, max_size=2),
)
def test_random_shapes_over_the_workspace(default_model, magnitudes, angles):
    q = np.zeros(9)
    for i, (k, a) in enumerate(zip(magnitudes, angles), start=1):
        q[3 * i : 3 * i + 3] = [k * math.cos(a), k * math.sin(a), 0.01]
    f = fit(default_model, q, surface=False, noise_std=0.0)
    assert f.configuration.reshape(-1, 3)[1:, :2] == pytest.approx(
        q.reshape(-1, 3)[1:, :2], abs=1e-5
    )


def test_near_straight_sections_are_unbiased_in_every_direction(default_model):
    """A 0.64 1/m distal section after a bent one, surface clouds: the error is noise, not a chosen
    plane.

    Cramer-Rao for ~1200 surface points over 61 mm with 0.2 mm noise: ~0.06 1/m per component. A
    plane picked from the cloud (the circle fit alone) gave a 0.15 1/m bias and 0.19 1/m spread on
    this shape.
    """
    q = np.array([0.0, 0.0, 0.0, -9.9, 3.8, 0.01, -0.592, 0.242, -0.004])
    errors = []
    for seed in range(30):
        f = fit(
            default_model,
            q,
            noise_std=0.2e-3,
            outlier_fraction=0.05,
            density_variation=0.5,
            shuffle=True,
            seed=500 + seed,
        )
        errors.append(f.configuration[6:8] - q[6:8])
    errors = np.array(errors)
    assert np.linalg.norm(errors.mean(axis=0)) < 0.05  # 4 standard errors of the mean at the bound
    assert errors.std(axis=0).max() < 0.1


def test_three_point_arc_is_the_circle_through_unevenly_spaced_points():
    from catheter_control.sensing.fit import three_point_arc

    centre, radius = np.array([0.01, 0.02, -0.03]), 0.04
    u, v = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.6, 0.8])
    on = [centre + radius * (math.cos(a) * u + math.sin(a) * v) for a in (0.1, 0.5, 1.6)]
    arc = three_point_arc(*on)
    assert arc.k == pytest.approx(1 / radius, rel=1e-12)
    assert arc.q0 + arc.n0 / arc.k == pytest.approx(centre, abs=1e-12)
    tangent = (
        -math.sin(0.5) * u + math.cos(0.5) * v
    )  # at the middle point, running from the first to the last
    assert arc.t0 == pytest.approx(tangent, abs=1e-12)
    assert arc.at(arc.param(on[2][None]))[0] == pytest.approx(on[2], abs=1e-12)


def test_backbone_output_is_a_resampled_curve_with_frames(default_model):
    f = fit(default_model, FIG8, noise_std=0.0)
    steps = np.linalg.norm(np.diff(f.points, axis=0), axis=1)
    assert steps.max() <= 1.001e-3 and np.all(np.diff(f.arc_length) > 0)  # a joint adds a few µm
    for R in f.frames[::20]:
        assert R.T @ R == pytest.approx(np.eye(3), abs=1e-9)
    assert f.tip_direction == pytest.approx(
        [0, 0, 1], abs=0.02
    )  # 90 deg towards +z, to ~1 deg (surface fit)
    assert [s.index for s in f.sections] == [0, 1, 2]
    assert f.sections[2].radius == pytest.approx(0.061 / (math.pi / 2), rel=0.01)
    exact = fit(default_model, FIG8, surface=False, noise_std=0.0)
    assert exact.sections[1].centre is None and math.isnan(
        exact.sections[1].bend_plane
    )  # straight: no plane


def test_a_missing_band_leaves_its_sections_unmeasured(default_model):
    f = fit(default_model, FIG8, missing_bands=(2,), noise_std=0.0)
    q = f.configuration.reshape(-1, 3)
    assert np.isnan(q[1]).all() and np.isnan(q[2]).all()  # bands 1 and 3 bound two merged sections
    assert [s.index for s in f.sections] == [0]


def test_a_missing_tip_band_still_gives_the_last_curvature(default_model):
    f = fit(default_model, FIG8, missing_bands=(3,), noise_std=0.0)
    q = f.configuration.reshape(-1, 3)
    assert q[2, 0] == pytest.approx(FIG8[6], rel=0.01) and np.isnan(q[2, 2])


@pytest.mark.parametrize(
    "points, markers, message",
    [
        (np.zeros((0, 3)), np.zeros(0), "the cloud is empty"),
        (np.zeros((50, 2)), np.zeros(50), r"expected shape \(N, 3\)"),
        (np.full((50, 3), np.nan), np.zeros(50), "hold NaN or inf"),
        (np.random.default_rng(0).normal(size=(10, 3)), np.zeros(10), "too few points"),
        (np.zeros((100, 3)), np.r_[np.ones(50), 2 * np.ones(50)], "coincident"),
        (np.random.default_rng(0).normal(size=(100, 3)), np.full(100, 7.0), "integer labels 0..3"),
        (
            np.random.default_rng(0).normal(size=(100, 3)),
            np.zeros(100),
            "fewer than two marker bands",
        ),
        (np.random.default_rng(0).normal(size=(100, 3)), np.zeros(99), "one per point"),
    ],
)
def test_bad_clouds_are_refused_with_the_reason(points, markers, message):
    with pytest.raises(ShapeFitError, match=message):
        fit_shape(points, markers, section_lengths=[0.7, 0.064, 0.061], outer_radius=0.002)


# ------------------------------------------------- issue 9: clouds that crashed the fit, or cost
# unbounded work
def _fig8_cloud(model):
    return SimulatedCamera(model, seed=5).points(FIG8)


def _lengths(model):
    return [s.length for s in model.parameters.sections]


def _ordinary_looking(xyz, rng):
    half = xyz.copy()
    half[::2] = 1e30
    return {
        "millimetres": xyz * 1e3,
        "quantised to 1 cm": np.round(xyz / 0.01) * 0.01,
        "random": rng.uniform(-1.0, 1.0, xyz.shape),
        "half the points at 1e30": half,
    }


@pytest.mark.parametrize(
    "kind", ["millimetres", "quantised to 1 cm", "random", "half the points at 1e30"]
)
@pytest.mark.parametrize("max_extent", [None, 1e3], ids=["default bounds", "extent bound lifted"])
def test_ordinary_looking_clouds_are_refused_not_crashed(default_model, kind, max_extent):
    """Each of these raised IndexError (the shape node died); they are refused, with the reason,
    whatever the bounds."""
    xyz, marker = _fig8_cloud(default_model)
    cloud = _ordinary_looking(xyz, np.random.default_rng(0))[kind]
    bounds = {} if max_extent is None else {"max_extent": max_extent}
    with pytest.raises(ShapeFitError) as caught:
        fit_shape(
            cloud,
            marker,
            section_lengths=_lengths(default_model),
            outer_radius=default_model.parameters.outer_radius,
            **bounds,
        )
    assert str(caught.value).split(":")[0] in ("points", "markers") or str(
        caught.value
    ).startswith("section ")


def test_a_cloud_in_millimetres_is_refused_by_its_extent_before_the_fit(default_model):
    xyz, marker = _fig8_cloud(default_model)
    with pytest.raises(
        ShapeFitError, match=r"cloud extent 1\d\d\.\d m, expected at most 1\.65 m \(max_extent"
    ):
        fit_shape(
            xyz * 1e3,
            marker,
            section_lengths=_lengths(default_model),
            outer_radius=default_model.parameters.outer_radius,
        )


@pytest.mark.parametrize("stretch", [1e4, 1e5], ids=["x1e4", "x1e5"])
def test_a_stretched_cloud_is_refused_before_any_backbone_is_built(default_model, stretch):
    """x1e4 along y built a 1.3-million-point backbone, 'fitted' with axial strain -1e4; x1e5 ran
    out of memory."""
    xyz, marker = _fig8_cloud(default_model)
    with pytest.raises(ShapeFitError, match="max_extent"):
        fit_shape(
            xyz * [1.0, stretch, 1.0],
            marker,
            section_lengths=_lengths(default_model),
            outer_radius=default_model.parameters.outer_radius,
        )


def test_an_implausible_fit_is_refused_not_reported_fitted(default_model):
    """Within the extent bound, a cloud stretched x2 along y fits sections twice their length:
    refused by strain."""
    xyz, marker = _fig8_cloud(default_model)
    with pytest.raises(ShapeFitError, match=r"section \d: fitted length .* \(max_axial_strain\)"):
        fit_shape(
            xyz * [1.0, 2.0, 1.0],
            marker,
            section_lengths=_lengths(default_model),
            outer_radius=default_model.parameters.outer_radius,
        )
    with pytest.raises(
        ShapeFitError, match=r"section 2: fitted curvature 25\.\d+ 1/m, expected at most 10 1/m"
    ):
        fit_shape(
            xyz,
            marker,
            section_lengths=_lengths(default_model),
            outer_radius=default_model.parameters.outer_radius,
            max_curvature=10.0,
        )
    # the same cloud within the bounds is the ordinary fit
    f = fit_shape(
        xyz,
        marker,
        section_lengths=_lengths(default_model),
        outer_radius=default_model.parameters.outer_radius,
    )
    assert f.configuration[6] == pytest.approx(FIG8[6], rel=0.02)


def test_too_many_points_are_refused_before_the_cloud_is_copied(default_model):
    xyz, marker = _fig8_cloud(default_model)
    with pytest.raises(
        ShapeFitError, match=rf"{len(xyz)} points, expected at most 100 \(max_points\)"
    ):
        fit_shape(
            xyz,
            marker,
            section_lengths=_lengths(default_model),
            outer_radius=default_model.parameters.outer_radius,
            max_points=100,
        )


def test_fit_defaults_follow_the_catheter():
    from catheter_control.sensing import FIT_SCHEMA, fit_defaults

    d = fit_defaults([0.7, 0.064, 0.061], 0.002)
    assert d["max_extent"] == pytest.approx(1.65) and d["max_curvature"] == pytest.approx(250.0)
    assert set(d) == {spec.name for spec in FIT_SCHEMA}
    for spec in FIT_SCHEMA:
        spec.check(d[spec.name])  # every default within its own range


@settings(max_examples=60, deadline=None)
@given(st.integers(6, 400), st.sampled_from([1e-3, 0.05, 0.3]), st.integers(0, 2**32 - 1))
def test_random_clouds_are_fitted_within_bounds_or_refused(default_model, n, size, seed):
    """Whatever the cloud: a ShapeFitError, or a fit inside the plausibility bounds (never another
    exception)."""
    rng = np.random.default_rng(seed)
    cloud, labels = rng.uniform(-size, size, (n, 3)), rng.integers(0, 4, n)
    try:
        f = fit_shape(
            cloud,
            labels,
            section_lengths=_lengths(default_model),
            outer_radius=0.002,
            min_points=6,
        )
    except ShapeFitError:
        return
    q = f.configuration.reshape(-1, 3)
    fitted = [s.index for s in f.sections]
    assert np.all(np.hypot(q[fitted, 0], q[fitted, 1]) <= 250.0)
    assert np.all(np.isfinite(f.points)) and len(f.points) <= 2 * 1.5 * 0.825 / 1e-3 + 10
