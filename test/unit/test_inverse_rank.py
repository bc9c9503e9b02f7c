"""Eq. 9 on rank-deficient W A: the rank decision, the minimum-norm command, the unreachable goal
components."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    Section,
    Tendon,
    default_weights,
)

from conftest import catheters


def _at(degrees: float, radius: float = 2e-3) -> np.ndarray:
    a = math.radians(degrees)
    return radius * np.array([math.cos(a), math.sin(a)])


@pytest.fixture(scope="module")
def deficient_model() -> BeamConfigurationModel:
    """The defect's catheter: one inextensible tendon on section 1, three on section 2, both
    sections weighted.

    Every section-2 tendon passes section 1 at the same place, so section 1's curvature is section
    2's plus the single tendon's moment: one direction of the four weighted curvatures is fixed by
    the design.
    """
    sections = [
        Section(0.7, 8890.0, 10.0),
        Section(0.064, 530.0, 5.3e-4),
        Section(0.061, 530.0, 5.3e-4),
    ]
    tendons = [Tendon("t0", 1, _at(350.0), math.inf)] + [
        Tendon(f"t{k}", 2, _at(a), math.inf) for k, a in enumerate((96.0, 93.0, 152.0), start=1)
    ]
    return BeamConfigurationModel(CatheterParameters(sections, tendons))


@pytest.fixture(scope="module")
def deficient_goal(deficient_model) -> np.ndarray:
    """The Fig. 8 goal on this catheter: distal section 90 deg towards +z, everything else
    straight."""
    goal = np.zeros(deficient_model.configuration_size)
    goal[6] = (math.pi / 2) / deficient_model.parameters.sections[2].length
    return goal


def test_rank_deficient_command_is_the_minimum_norm_least_squares_solution(
    deficient_model, deficient_goal
):
    """Before the fix the rounding-level singular value (~2.5e-15 of the largest) was inverted: y ~
    1e9 m."""
    command = InverseKinematics(deficient_model).solve(deficient_goal)
    y = command.displacements
    assert np.isfinite(y).all()
    assert np.abs(y).max() < 1e-2  # ~1e-3 m, not ~1e9 m
    w = default_weights(deficient_model)
    WA = w[:, None] * deficient_model.A
    # rank(W A) = 3 here (constructed); an rcond well above rounding and far below the genuine
    # 5e3/5.5e5
    expected = np.linalg.lstsq(WA, w * deficient_goal, rcond=1e-10)[0]
    assert np.linalg.matrix_rank(WA, tol=1e-10 * np.linalg.norm(WA, 2)) == 3
    assert y == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_rank_and_unreachable_components_are_reported(deficient_model, deficient_goal):
    """The one fixed combination is (a, -a) on section 1 and 2 curvatures, a normal to t0's moment
    arm:
    the Fig. 8 goal has a component along it in all four weighted curvatures, and no others are
    weighted."""
    ik = InverseKinematics(deficient_model)
    assert (ik.rank, ik.rank_deficient) == (3, True)
    command = ik.solve(deficient_goal)
    assert command.rank == 3
    assert command.unreachable == (
        "section 1 kappa_x",
        "section 1 kappa_z",
        "section 2 kappa_x",
        "section 2 kappa_z",
    )
    w = default_weights(deficient_model)
    # the residual is W (A y - q) of the command, and lies along the design's fixed combination
    assert command.residual == pytest.approx(
        w * (deficient_model.A @ command.displacements - deficient_goal),
        abs=1e-9 * np.abs(deficient_goal).max(),
    )
    d_x, d_z = _at(350.0)
    a = np.array([-d_x, -d_z]) / math.hypot(d_x, d_z)  # normal to the moment arm [d_z, -d_x]
    null = np.zeros(9)
    null[[3, 4]], null[[6, 7]] = a, -a
    null /= np.linalg.norm(null)
    assert command.residual == pytest.approx(
        -(null @ (w * deficient_goal)) * null, abs=1e-10 * deficient_goal[6]
    )
    # a goal along the reachable directions is reached: nothing reported although W A is rank
    # deficient
    reachable = deficient_model.A @ np.array([1e-3, 2e-3, -1e-3, 5e-4])
    assert ik.solve(reachable).unreachable == ()


def test_well_posed_catheter_is_unchanged(default_model, fig8_goal):
    """The paper's Fig. 8 command equals numpy's pinv(W A) W to rounding, full rank, nothing
    unreachable."""
    ik = InverseKinematics(default_model)
    w = default_weights(default_model)
    old = np.linalg.pinv(w[:, None] * default_model.A) @ (w * fig8_goal)
    command = ik.solve(fig8_goal)
    assert command.displacements == pytest.approx(old, rel=1e-12)
    assert (ik.rank, ik.rank_deficient, command.unreachable) == (4, False, ())
    # overdetermined but full rank: the axial strains cannot all be met, and are named
    full = InverseKinematics(default_model, weights=[0, 0, 0, 1, 1, 1, 1, 1, 1]).solve(fig8_goal)
    assert full.rank == 4 and "section 1 axial_strain" in full.unreachable


def test_rank_tolerance_option(deficient_model, deficient_goal, default_model):
    # no structural cutoff: the spurious singular value (1.4e-9) is still below W A's resolution
    # limit (9e-3)
    ik = InverseKinematics(deficient_model, rank_tolerance=0.0)
    assert ik.rank == 3 and ik.resolution_limit == pytest.approx(9.1e-3, rel=0.05)
    assert InverseKinematics(default_model, rank_tolerance=0.5).rank < 4
    assert InverseKinematics(deficient_model).rank_tolerance == pytest.approx(
        16 * 4 * np.finfo(float).eps
    )
    for bad in (-1e-3, 1.0, float("nan"), "x", True):
        with pytest.raises(ValueError, match=r"rank_tolerance: expected a number in \[0, 1\)"):
            InverseKinematics(deficient_model, rank_tolerance=bad)
    with pytest.raises(ValueError, match="rank_tolerance: applies to method 'weighted_pinv' only"):
        InverseKinematics(deficient_model, "geometric", rank_tolerance=1e-12)


def test_weighted_entry_no_tendon_reaches(default_parameters):
    """A weighted section beyond every tendon's reach: rank 0 there, command 0, the entry named
    unreachable."""
    params = CatheterParameters(
        list(default_parameters.sections) + [Section(0.02, 530.0, 5.3e-4)],
        list(default_parameters.tendons),
    )
    model = BeamConfigurationModel(params)
    w = np.zeros(12)
    w[9] = 1.0
    ik = InverseKinematics(model, weights=w)
    command = ik.solve(np.r_[np.zeros(9), 10.0, 0.0, 0.0])
    assert (ik.rank, ik.rank_deficient) == (0, True)
    assert command.displacements.tolist() == [0.0] * 4 and command.unreachable == (
        "section 3 kappa_x",
    )


# ----------------------------------------------------------- property: random, often
# rank-deficient, designs
def _exact_left_null_space(G: list[list[Fraction]]) -> list[list[Fraction]]:
    """Basis of {u : u^T G = 0} by exact rational elimination (independent of any floating-point
    rank decision)."""
    rows, cols = len(G), len(G[0])
    M = [
        [G[i][j] for i in range(rows)] for j in range(cols)
    ]  # G^T: its null space is G's left null space
    pivots, r = [], 0
    for c in range(rows):
        k = next((i for i in range(r, cols) if M[i][c] != 0), None)
        if k is None:
            continue
        M[r], M[k] = M[k], M[r]
        M[r] = [v / M[r][c] for v in M[r]]
        for i in range(cols):
            if i != r and M[i][c] != 0:
                f = M[i][c]
                M[i] = [a - f * b for a, b in zip(M[i], M[r])]
        pivots.append(c)
        r += 1
        if r == cols:
            break
    basis = []
    for free in (c for c in range(rows) if c not in pivots):
        u = [Fraction(0)] * rows
        u[free] = Fraction(1)
        for i, c in enumerate(pivots):
            u[c] = -M[i][free]
        basis.append(u)
    return basis


@st.composite
def weighted_catheters(draw):
    """Random catheters, some tendons inextensible, weights on random entries: sections weighted
    with fewer
    tendons than weighted entries (the defect's kind of design) are common."""
    params = draw(catheters(max_sections=4, max_tendons_per_section=3, inextensible=2))
    m = params.n_sections
    weights = np.array(
        [draw(st.sampled_from([0.0, 0.0, 1.0, 1.0, 1e-3, 250.0])) for _ in range(3 * m)]
    )
    if not weights.any():
        weights[3 * (m - 1)] = 1.0
    return params, weights


@st.composite
def one_tendon_sections(draw):
    """The defect's family: a stiff shaft, then sections the paper's default weights all weight,
    one of them with a single tendon terminating on it, inextensible tendons (badly conditioned
    C_m: the rounding-level singular value of W A lands above numpy's 1e-15 cutoff)."""
    floats = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
    m = draw(st.integers(2, 4))
    sections = [Section(draw(floats(0.3, 0.9)), draw(floats(5e3, 2e4)), draw(floats(1.0, 20.0)))]
    sections += [
        Section(draw(floats(0.02, 0.1)), draw(floats(200.0, 1e3)), draw(floats(2e-4, 2e-3)))
        for _ in range(m - 1)
    ]
    single = draw(st.integers(1, m - 2)) if m > 2 else 1
    tendons = []
    for i in range(1, m):
        for k in range(1 if i == single else draw(st.integers(2, 3))):
            angle = math.radians(draw(floats(0.0, 360.0)))
            radius = draw(floats(1e-3, 2.5e-3))
            stiffness = draw(st.sampled_from([math.inf, math.inf, 4450.0]))
            tendons.append(
                Tendon(
                    f"t{i}_{k}",
                    i,
                    radius * np.array([math.cos(angle), math.sin(angle)]),
                    stiffness,
                )
            )
    params = CatheterParameters(sections, tendons)
    weights = np.zeros(3 * m)
    for i in {t.section for t in tendons}:
        weights[3 * i : 3 * i + 2] = 1.0
    return params, weights


_REPRO = CatheterParameters(
    [Section(0.7, 8890.0, 10.0), Section(0.064, 530.0, 5.3e-4), Section(0.061, 530.0, 5.3e-4)],
    [Tendon("t0", 1, _at(350.0), math.inf)]
    + [Tendon(f"t{k}", 2, _at(a), math.inf) for k, a in enumerate((96.0, 93.0, 152.0), start=1)],
)


@given(st.one_of(weighted_catheters(), one_tendon_sections()), st.integers(0, 2**31 - 1))
@example((_REPRO, np.array([0, 0, 0, 1, 1, 0, 1, 1, 0], dtype=float)), 0)
def test_commands_are_bounded_on_random_designs(design, seed):
    """Goal = a reachable configuration A y0 plus, of the same size, a combination of weighted
    entries that no command produces (exact left null space of W K_m^-1 D, hence of W A).

    Eq. 9 is minimum-norm least squares, so the command is the projection of y0 on the row space of
    W A: ``|y| <= |y0|`` (C = 1 with y0 as the reference size; y0 ~ mm like the path lengths it
    produces). Before the fix the unreachable part, divided by a rounding-level singular value,
    gave |y| up to ~1e9
    |y0|.
    """
    params, w = design
    try:
        model = BeamConfigurationModel(params)
    except (
        ValueError
    ):  # inextensible tendons with dependent moment arms: C_m singular, refused by the model
        assume(False)
    rng = np.random.default_rng(seed)
    y0 = rng.uniform(-2e-3, 5e-3, model.n_tendons)
    rows = np.flatnonzero(w > 0)
    km_inv = [Fraction(1) / Fraction(k) for k in np.diag(model.K_m)]
    # exact G = W K_m^-1 D, with the documented convention that subnormal entries (moment arms
    # ~1e-310 m) are 0
    G = [
        [
            Fraction(float(w[i])) * km_inv[i] * Fraction(float(model.D[i, j]))
            if abs(w[i] / model.K_m[i, i] * model.D[i, j]) >= np.finfo(float).tiny
            else Fraction(0)
            for j in range(model.n_tendons)
        ]
        for i in rows
    ]
    null = []
    for u in _exact_left_null_space(G):
        top = max(abs(v) for v in u)
        null.append(np.array([float(v / top) for v in u]))
    wq = w[rows] * (model.A @ y0)[rows]
    u = np.zeros(len(rows))
    for basis in null:
        u += rng.normal() * basis / np.linalg.norm(basis)
    if null:
        u *= np.abs(wq).max() / np.abs(u).max()  # unreachable part as large as the reachable
    goal = model.A @ y0
    goal[rows] += u / w[rows]

    ik = InverseKinematics(model, weights=w)
    command = ik.solve(goal)
    y = command.displacements
    # Least squares loses ~cond x eps. cond over the singular values of W A above 1e-12 of the
    # largest: a rounding-level one (the defect's 2.5e-15) is left out, so the bounds stay tight
    # where it matters.
    WA = w[:, None] * model.A
    sv = np.linalg.svd(WA[rows], compute_uv=False)
    sv = sv[sv > 1e-12 * sv[0]] if sv[0] > 0 else sv[:0]
    # Least-squares perturbation bound (Golub & Van Loan 5.3): relative error ~ eps (kappa +
    # kappa^2 tan(theta)), tan(theta) ~ |residual| / (s_1 |y|), with eps x (a factor for the
    # dimensions) = 1e-14.
    kappa = sv[0] / sv[-1] if sv.size else 1.0
    tan_theta = np.linalg.norm(u) / (sv[0] * np.linalg.norm(y0)) if sv.size else 0.0
    rounding = 1e-14 * (kappa + kappa**2 * tan_theta)
    assert np.isfinite(y).all()
    assert np.linalg.norm(y) <= np.linalg.norm(y0) * (1 + 1e-6 + rounding) + 1e-15
    # The rank is the exact one, unless the geometry is dependent to ~1e-12 (structural cutoff) or
    # a direction is below what the float W A resolves (resolution_limit, near-singular C_m): then
    # that direction is dropped.
    sv_all = np.linalg.svd(WA[rows], compute_uv=False)
    dropped = ik.rank < sv_all.size and sv_all[ik.rank] <= ik.resolution_limit
    exact_rank = len(rows) - len(null)
    assert (
        ik.rank == exact_rank
        or dropped
        or ik.singular_values.min() < 1e-12 * ik.singular_values.max()
    )
    # the reachable part is reached (but for a dropped direction), the unreachable part is what is
    # reported missing
    scale = (
        np.abs(wq).max() + np.abs(u).max() if rows.size else 0.0
    )  # max norms: goals of 1e-200 are legal
    tolerance = (1e-9 + rounding) * scale + (
        ik.resolution_limit * np.linalg.norm(y0) if dropped else 0.0
    )
    assert np.abs((WA @ (y - y0))[rows]).max() <= tolerance
    assert np.abs(command.residual[rows] + u).max() <= tolerance
    if ik.rank == exact_rank:
        big = {
            f"section {i // 3} {('kappa_x', 'kappa_z', 'axial_strain')[i % 3]}"
            for i, ui in zip(rows, u)
            if abs(ui) > 1e-6 * scale
        }
        assert big <= set(command.unreachable)
