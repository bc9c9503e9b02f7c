"""The Cosserat-rod plant: closed forms, the linear model as its small-load limit, equilibrium,
slack, refinement."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings

from catheter_control.model import BeamConfigurationModel, CatheterParameters, Section, Tendon
from catheter_control.sim.rod import (
    CosseratCatheter,
    CosseratRod,
    RodParameters,
    load_rod_parameters,
)

from conftest import DATA, catheters

#: The independent solutions (scipy, adaptive; test/data/make_rod_reference.py) with their inputs.
ROD_REFERENCE = json.loads((DATA / "rod_reference.json").read_text())["cases"]


def one_tendon_rod(steps: int = 24, density: float = 0.0, radius: float = 2e-3):
    params = CatheterParameters(
        [Section(0.1, 500.0, 5e-4)], [Tendon("t", 0, [radius, 0.0], 4000.0)]
    )
    rod = RodParameters([5e-4 / 1.5], [density], [steps])
    return params, CosseratRod(params, rod)


def arc(kappa: float, lengths: np.ndarray) -> np.ndarray:
    """Planar arc from the origin along +y bending towards +x (curvature per deformed length)."""
    return np.column_stack(
        [
            (1 - np.cos(kappa * lengths)) / kappa,
            np.sin(kappa * lengths) / kappa,
            np.zeros_like(lengths),
        ]
    )


@pytest.mark.parametrize("tension", [0.5, 2.0, 10.0], ids=["small", "90deg", "beyond-180deg"])
def test_one_tendon_under_tension_bends_a_circular_arc_of_curvature_T_r_over_K_b(tension):
    """Straight-routed, unshearable: curvature T r / K_b per reference length, compressed by T /
    K_a."""
    params, rod = one_tendon_rod(steps=200)
    solution = rod.solve_tensions([tension])
    assert solution.converged
    u = tension * 2e-3 / 5e-4
    stretch = 1 - tension / 500.0
    expected = arc(u / stretch, solution.arc_length * stretch)
    assert np.abs(solution.positions - expected).max() < 1e-9
    assert solution.curvature[:, 2] == pytest.approx(
        -u, rel=1e-12
    )  # about -z: the tangent turns towards +x
    if tension == 10.0:
        assert u * 0.1 > math.pi  # the test reaches beyond 180 degrees of bend


def test_rk4_converges_at_fourth_order_under_step_refinement(default_parameters):
    """Tip position of a large bend under gravity: the error falls ~16x per halving of the step."""
    loads = dict(gravity=[0.0, 0.0, -9.81], tip_force=[0.0, 0.0, 0.01])
    tips = []
    for steps in (12, 24, 48, 192):
        rod = CosseratRod(
            default_parameters, RodParameters.default(default_parameters, steps=steps)
        )
        solution = rod.solve_tensions([0.0, 1.0, 0.0, 3.0], **loads)
        assert solution.converged
        tips.append(solution.tip_position)
    errors = [np.linalg.norm(t - tips[-1]) for t in tips[:-1]]
    assert (
        errors[1] < 1e-6
    )  # the default, 24 steps per section: well below the 1e-5 m of the references
    assert errors[0] / errors[1] > 10 and errors[1] / errors[2] > 10


@settings(max_examples=12, deadline=None)
@given(catheters(max_sections=3, max_tendons_per_section=3))
def test_small_loads_agree_with_the_linear_model_to_first_order(params):
    """Tensions that bend the sections by at most 1e-4 rad and strain them by at most 1e-4: the
    rod's configuration is the linear model's.

    The rod adds terms of second order (curvature over the deformed length, the tendon's tilt):
    relative differences of the order of the bend angle and of the axial strain (< 1e-4 here); 1e-3
    relative is the tolerance. Both are bounded: an axially soft catheter (the strategy draws axial
    stiffness down to 100 N) strains by 1e-3 at the tension of a 1e-4 rad bend.
    """
    model = BeamConfigurationModel(params)
    rod = CosseratRod(params, RodParameters.default(params, steps=8))
    rng = np.random.default_rng(params.n_tendons)
    tau = rng.uniform(0, 1, params.n_tendons)
    q = model.configuration_from_tensions(tau)
    bend = np.abs(q.reshape(-1, 3)[:, :2]).max(axis=1) * [s.length for s in params.sections]
    strain = np.abs(q.reshape(-1, 3)[:, 2])
    tau *= 1e-4 / max(bend.max(), strain.max())
    q = model.configuration_from_tensions(tau)
    solution = rod.solve_tensions(tau)
    assert solution.converged
    scale = np.abs(q).reshape(-1, 3).max(axis=0)
    assert np.all(
        np.abs(solution.configuration - q).reshape(-1, 3).max(axis=0) <= 1e-3 * scale + 1e-12
    )
    # and displacement control returns the tensions the linear model needs for the same
    # displacements
    back = rod.solve_displacements(model.displacements(tau))
    assert back.converged
    assert back.tensions == pytest.approx(tau, rel=2e-3, abs=2e-3 * tau.max())


def test_gravity_sag_of_a_straight_catheter_is_the_euler_bernoulli_cantilever(default_parameters):
    """Slack tendons, light enough to stay linear: tip sag = integral of M(s)/EI(s) (L - s) ds, M =
    w (L - s)^2 / 2."""
    rod_params = RodParameters.default(default_parameters)
    rod_params = RodParameters(
        rod_params.torsional_stiffness, np.full(3, 1e-4), rod_params.steps_per_section
    )
    rod = CosseratRod(default_parameters, rod_params)
    solution = rod.solve_tensions(np.zeros(4), gravity=[0.0, 0.0, -9.81])
    assert solution.converged
    lengths = np.array([s.length for s in default_parameters.sections])
    ei = np.array([s.bending_stiffness for s in default_parameters.sections])
    total = lengths.sum()
    s = np.linspace(0, total, 200_001)
    section = np.minimum(np.searchsorted(np.cumsum(lengths), s, side="right"), 2)
    integrand = 1e-4 * 9.81 * (total - s) ** 2 / 2 / ei[section] * (total - s)
    sag = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(s)))
    assert -solution.tip_position[2] == pytest.approx(
        sag, rel=1e-3
    )  # the rest: small-deflection theory


def test_equilibrium_of_the_whole_rod_under_external_loads(default_parameters):
    """At the base, the rod plus tendons carry the tip wrench and the weight: checked by
    quadrature."""
    rod = CosseratRod(default_parameters, RodParameters.default(default_parameters, steps=48))
    g = np.array([0.0, 0.0, -9.81])
    force, moment = np.array([0.02, 0.0, -0.01]), np.array([0.0, 0.0, 1e-4])
    solution = rod.solve_tensions(
        [0.0, 1.5, 0.0, 2.0], tip_force=force, tip_moment=moment, gravity=g
    )
    assert solution.converged
    rho = np.repeat(rod.rod.linear_density, rod.rod.steps_per_section)
    p, s = solution.positions, solution.arc_length
    # weight moment about the base, trapezoid over the nodes (O(h^2)), against the base moment
    # found by shooting
    mids = 0.5 * (p[1:] + p[:-1])
    weight = np.cross(mids, (rho * np.diff(s))[:, None] * g).sum(axis=0)
    expected = moment + np.cross(p[-1], force) + weight
    assert solution.base_moment == pytest.approx(expected, abs=2e-7)


def test_displacement_control_with_slack_meets_complementarity(default_model, default_parameters):
    rod = CosseratRod(default_parameters)
    y = default_model.displacements([0.0, 3.0, 0.0, 4.0])
    y[0] -= 1e-3  # pay out tendon 0: it must go slack
    solution = rod.solve_displacements(y, gravity=[0.0, 0.0, -9.81])
    assert solution.converged
    tau, delta = solution.tensions, solution.slack
    assert tau.min() >= 0 and delta.min() >= 0 and np.all(tau * delta == 0)
    assert delta[0] > 0
    taut = tau > 0
    balance = (
        rod.rest_path_lengths - solution.path_lengths + rod.tendon_compliance * tau - delta - y
    )
    assert (
        np.abs(balance).max() < 1e-12 + 1e-9 / 1000
    )  # eq. 7 for every tendon, to the solver's tolerance
    assert taut.sum() >= 2


def test_warm_start_from_a_nearby_solution_takes_fewer_integrations(
    default_model, default_parameters
):
    rod = CosseratRod(default_parameters)
    y = default_model.displacements([0.0, 3.0, 0.0, 4.0])
    cold = rod.solve_displacements(y, gravity=[0.0, 0.0, -9.81])
    warm = rod.solve_displacements(y * 1.01, gravity=[0.0, 0.0, -9.81], initial_guess=cold)
    assert cold.converged and warm.converged
    assert warm.iterations < cold.iterations


#: Two solutions under gravity with a different slack tendon each, and steps from them (m; the
#: largest component of a direction is 1) up to the 0.5 mm one servo period of the plant rate can
#: ask for at 50 mm/s, some of which make a taut tendon slack or a slack one taut.
PREDICTOR_BASES = ([0.6e-3, 0.2e-3, 0.2e-3, 3.5e-3], [2.2e-3, 0.4e-3, 1.9e-3, 3.0e-3])
PREDICTOR_DIRECTIONS = (
    [1.0, -1.0, 0.5, -0.5],
    [-1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.3, 0.5, -0.2, 1.0],
)
PREDICTOR_STEPS = (1e-6, 5e-5, 2e-4, 5e-4)


@pytest.mark.parametrize("loads", [{"gravity": [0.0, 0.0, -9.81]}, {}], ids=["gravity", "no-load"])
def test_a_warm_start_on_the_tangent_gives_the_cold_solves_answer(default_parameters, loads):
    """Warm (predictor and not) and cold solves agree on a grid of steps, across changes of the
    slack set.

    Tolerances: the residual is solved to ~3e-9 N here (1e-9 N per N of force in play), which the
    rod's Jacobian (condition ~3e4) turns into tension differences of at most ~1e-4 N in the worst
    direction; the grid shows <= 2e-10 N and 6e-11 m, so 1e-7 N and 1e-9 m leave room without
    hiding a wrong branch (whose tensions differ by mN at least).
    """
    rod = CosseratRod(default_parameters)
    changed, integrations = set(), {True: 0, False: 0}
    for base in PREDICTOR_BASES:
        last = rod.solve_displacements(base, **loads)
        assert last.converged
        np.testing.assert_array_equal(last.displacements, base)
        np.testing.assert_array_equal(last.active_set, last.tensions > 0)
        for direction in PREDICTOR_DIRECTIONS:
            for step in PREDICTOR_STEPS:
                y = np.asarray(base) + step * np.asarray(direction)
                cold = rod.solve_displacements(y, **loads)
                assert cold.converged, cold.status
                for predictor in (True, False):
                    warm = rod.solve_displacements(
                        y, initial_guess=last, predictor=predictor, **loads
                    )
                    assert warm.converged, warm.status
                    integrations[predictor] += warm.iterations
                    np.testing.assert_array_equal(warm.tensions > 0, cold.tensions > 0)
                    assert np.abs(warm.tensions - cold.tensions).max() <= 1e-7
                    assert np.abs(warm.slack - cold.slack).max() <= 1e-9
                    assert np.abs(warm.tip_position - cold.tip_position).max() <= 1e-9
                    np.testing.assert_array_equal(warm.displacements, y)
                    np.testing.assert_array_equal(warm.active_set, warm.tensions > 0)
                if not np.array_equal(cold.tensions > 0, last.tensions > 0):
                    changed.add((tuple(last.tensions > 0), tuple(cold.tensions > 0)))
    if loads:  # the grid reaches both ways of changing the slack set
        assert any(sum(a) > sum(b) for a, b in changed) and any(
            sum(a) < sum(b) for a, b in changed
        )
        # the point of the predictor: far fewer rod integrations over the grid (a count, not a
        # time)
        assert integrations[True] < integrations[False] / 4


def test_a_warm_start_from_far_away_or_other_loads_still_finds_the_cold_answer(default_parameters):
    rod = CosseratRod(default_parameters)
    gravity = {"gravity": [0.0, 0.0, -9.81]}
    a, b = np.array(PREDICTOR_BASES[0]), np.array(PREDICTOR_BASES[1])
    for start, y, start_loads in (
        (a, b, gravity),
        (b, a, gravity),
        (a, [-2e-3, 3e-3, 0.0, 0.0], gravity),
        (a, b, {"gravity": [0.0, 0.0, -9.81], "tip_force": [0.0, 0.0, 0.05]}),
        (a, b, {}),
    ):  # the last: a guess without the tip pose unknowns
        last = rod.solve_displacements(start, **start_loads)
        warm = rod.solve_displacements(y, initial_guess=last, **gravity)
        cold = rod.solve_displacements(y, **gravity)
        assert warm.converged and cold.converged, (warm.status, cold.status)
        assert np.abs(warm.tensions - cold.tensions).max() <= 1e-7
        assert np.abs(warm.tip_position - cold.tip_position).max() <= 1e-9


def test_a_tension_control_solution_carries_no_displacements(default_parameters):
    rod = CosseratRod(default_parameters)
    solution = rod.solve_tensions([0.0, 1.0, 0.0, 2.0], gravity=[0.0, 0.0, -9.81])
    assert solution.converged and solution.displacements is None and solution.active_set is None
    # as a displacement solve's guess it gives no predictor, only its pose and tensions
    y = rod.solve_displacements([0.0, 1e-3, 0.0, 2e-3], gravity=[0.0, 0.0, -9.81])
    warm = rod.solve_displacements(
        y.displacements, initial_guess=solution, gravity=[0.0, 0.0, -9.81]
    )
    assert warm.converged and np.abs(warm.tensions - y.tensions).max() <= 1e-7


def test_a_solve_that_does_not_converge_says_so(default_parameters):
    rod = CosseratRod(default_parameters, max_iterations=1)
    solution = rod.solve_tensions(
        [0.0, 1.0, 0.0, 1.0], tip_force=[0.0, -50.0, 3.0]
    )  # hard: buckling load
    assert not solution.converged
    assert "did not converge" in solution.status


def test_rod_parameters_validate_and_load_with_defaults(tmp_path, default_parameters):
    with pytest.raises(ValueError, match=r"rod.section_torsional_stiffness\[1\]: expected GJ > 0"):
        RodParameters([1.0, -1.0, 1.0], [0.0, 0.0, 0.0], [8, 8, 8])
    with pytest.raises(ValueError, match="rod.steps_per_section"):
        RodParameters([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [8, 0, 8])
    file = tmp_path / "p.yaml"
    file.write_text(
        "/**:\n  ros__parameters:\n    rod:\n      section_linear_density: [0.0, 0.01, 0.01]\n"
    )
    loaded = load_rod_parameters(file, default_parameters)
    assert loaded.linear_density.tolist() == [0.0, 0.01, 0.01]
    assert loaded.torsional_stiffness == pytest.approx(
        [s.bending_stiffness / 1.5 for s in default_parameters.sections]
    )
    file.write_text(
        "/**:\n  ros__parameters:\n    rod:\n      section_linear_density: [0, 1, 1]\n"
    )
    with pytest.raises(ValueError, match=r"p.yaml: rod.section_linear_density: expected doubles"):
        load_rod_parameters(file, default_parameters)


def test_the_rod_as_the_simulated_drives_plant(default_model):
    """Spools under PD control pull the rod (solved at 100 Hz, its tangent in between) to the
    set-points;
    the camera sees the rod's own backbone."""
    from catheter_control.drive.sim import SimDriveBackend
    from catheter_control.sim.camera import SimulatedCamera
    from catheter_control.drive.spool import SpoolParameters

    plant = CosseratCatheter(default_model, gravity=[0.0, 0.0, -9.81], solve_every=10)
    # no wall-clock budget: 1.5 s in one advance() is an offline run, every step of it wanted
    drive = SimDriveBackend(plant, SpoolParameters(), 0.0, 0.0, 0, max_advance_wall_time=None)
    drive.enable()
    y = default_model.displacements([0.0, 3.0, 0.0, 4.0])
    drive.write_setpoints(y)
    drive.advance(1.5)
    spool = SpoolParameters()
    state = drive.read()
    truth = plant.solution
    assert plant.solves == pytest.approx(1500 / 10, abs=2)  # the plant rate, not the servo rate
    assert (
        np.abs(state.positions - y).max()
        <= spool.steady_state_error(5.0) + 5 * spool.count_displacement
    )
    # the servo's tensions are the rod's (torque sensors without noise or bias), within what 10
    # servo steps move
    assert state.tensions == pytest.approx(truth.tensions, abs=0.05)
    xyz, marker = SimulatedCamera(default_model, surface=False, noise_std=0.0).points(
        drive.catheter_state().configuration, curve=drive.catheter_state().curve
    )
    from catheter_control.sensing import polyline_position

    distance = polyline_position(xyz.astype(float), truth.positions)[1]
    assert (
        distance.max() < 1e-4
    )  # on the rod's backbone: a chord between nodes 2.6 mm apart sags < 0.05 mm
    assert (
        np.linalg.norm(xyz[np.argmax(marker == 3)] - truth.tip_position) < 4e-3
    )  # the tip band at the rod's tip


def test_between_solves_the_plant_follows_its_tangent(default_model):
    plant = CosseratCatheter(default_model, solve_every=1000)
    y = default_model.displacements([0.0, 3.0, 0.0, 4.0])
    first = plant.state(y)
    step = np.array([0.0, 2e-5, 0.0, 2e-5])
    between = plant.state(y + step)  # not solved: the tangent
    exact = CosseratCatheter(default_model, solve_every=1).state(y + step)
    assert between.tensions == pytest.approx(
        exact.tensions, abs=1e-3 * np.abs(exact.tensions - first.tensions).max() + 1e-9
    )


def _reference_case(case: dict) -> tuple[CatheterParameters, RodParameters]:
    """The catheter and rod of a stored reference case (SI, as make_rod_reference.py wrote
    them)."""
    params = CatheterParameters(
        [Section(**s) for s in case["sections"]], [Tendon(**t) for t in case["tendons"]]
    )
    rod = case["rod"]
    return params, RodParameters(
        rod["section_torsional_stiffness"], rod["section_linear_density"], rod["steps_per_section"]
    )


def test_tension_control_agrees_with_an_independent_adaptive_solution():
    """Two sections, six tendons (three not routed straight), tip force, moment and gravity: the
    tip agrees
    with scipy's DOP853 + root on the same equations to 1e-7 m (the issue asks 1e-5 m of its
    references)."""
    case = ROD_REFERENCE["tension_control"]
    params, rod_params = _reference_case(case)
    solution = CosseratRod(params, rod_params).solve_tensions(case["tensions"], **case["loads"])
    assert solution.converged
    assert np.linalg.norm(solution.tip_position - case["tip_position"]) < 1e-7
    assert solution.tip_rotation == pytest.approx(np.array(case["tip_rotation"]), abs=1e-6)
    assert solution.base_moment == pytest.approx(case["base_moment"], abs=1e-9)


def test_displacement_control_with_slack_agrees_with_an_independent_enumeration():
    """One section, four tendons, gravity, one tendon paid out: tip, tensions and slack against an
    exhaustive search over the taut sets with scipy's adaptive integrator."""
    case = ROD_REFERENCE["displacement_control"]
    params, rod_params = _reference_case(case)
    tensions, slack = np.array(case["tensions"]), np.array(case["slack"])
    solution = CosseratRod(params, rod_params).solve_displacements(
        case["displacements"], **case["loads"]
    )
    assert solution.converged
    assert np.linalg.norm(solution.tip_position - case["tip_position"]) < 1e-7
    assert solution.tensions == pytest.approx(tensions, abs=1e-6)
    assert solution.slack == pytest.approx(slack, abs=1e-9)
    assert (slack > 0).any() and (tensions > 0).sum() >= 2


@pytest.mark.parametrize("force", [0.2, 1.0, 2.0])
def test_a_large_tip_force_is_followed_on_the_branch_of_the_rod_at_rest(default_parameters, force):
    """A lateral tip force on the straight catheter: the tip turns towards the force and no further
    than it
    (a looped equilibrium turns beyond 90 deg, or back); F L^2 / EI reaches 59 on the distal
    sections."""
    solution = CosseratRod(default_parameters).solve_tensions(
        np.zeros(4), tip_force=[force, 0.0, 0.0]
    )
    assert solution.converged and "load steps" in solution.status
    tangent = solution.tip_rotation[:, 1]
    angle = math.degrees(math.atan2(tangent[0], tangent[1]))
    assert 70.0 < angle <= 90.0
    assert solution.tip_position[0] > 0.09 and abs(solution.tip_position[2]) < 1e-12
    tangents = solution.rotations[:, :, 1]
    assert np.all(
        np.degrees(np.arctan2(tangents[:, 0], tangents[:, 1])) <= 90.0 + 1e-9
    )  # no loop anywhere


# ------------------------------------------------------- issue 9: inputs and answers beyond the
# model's range
def test_inputs_beyond_the_models_range_are_refused(default_parameters):
    """``solve --plant cosserat --displacements=0,0,0,1e300`` was 'converged' with 5e303 N."""
    rod = CosseratRod(default_parameters)
    # half the tendon's length (0.764 m, 0.825 m); 0.5 x the softest stiffness it meets (K_a = 530
    # N)
    assert rod.max_displacements == pytest.approx([0.382, 0.382, 0.4125, 0.4125])
    assert rod.max_tensions == pytest.approx([265.0] * 4)
    for y in (1e300, 1e200, -1.0):
        with pytest.raises(
            ValueError,
            match=r"^displacements: tendon_3: .* m is beyond what the model can mean, "
            r"\|value\| <= 0.4125 m \(0.5 of the tendon's length\)$",
        ):
            rod.solve_displacements([0.0, 0.0, 0.0, y])
    with pytest.raises(
        ValueError, match=r"^tensions: tendon_1: 1e\+300 N is beyond what the model can mean"
    ):
        rod.solve_tensions([0.0, 1e300, 0.0, 0.0])


def test_an_implausible_answer_is_not_converged(default_parameters):
    """Each tension within its tendon's 265 N, but together 400 N through section 1 (K_a 530 N):
    strain 0.75."""
    rod = CosseratRod(default_parameters)
    solution = rod.solve_tensions([0.0, 200.0, 0.0, 200.0])
    assert not solution.converged
    assert solution.status == "implausible answer: axial strain of section 1 0.7547 beyond +-0.5"
    assert rod.solve_tensions([0.0, 100.0, 0.0, 100.0]).converged  # strain 0.38: within the range
