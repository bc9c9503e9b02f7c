"""Shared fixtures: the default catheter, random catheters (hypothesis), the Fig. 8 goal."""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from catheter_control.model import (
    BeamConfigurationModel,
    CatheterParameters,
    InverseKinematics,
    Section,
    SlackSolver,
    Tendon,
    load_parameters,
)

#: The fault-injection suite's markers, table and --all-faults (test/fault_suite.py).
pytest_plugins = ("fault_suite",)

# DDS never leaves loopback, whatever a test starts (docs/architecture.md §6).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
DEFAULT_YAML = REPO / "config" / "catheter.yaml"

# CI runs the same examples every time (derandomize); "thorough" explores at random, for a
# developer.
settings.register_profile(
    "default",
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "thorough", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="session")
def default_parameters() -> CatheterParameters:
    return load_parameters(DEFAULT_YAML)


@pytest.fixture(scope="session")
def default_model(default_parameters) -> BeamConfigurationModel:
    return BeamConfigurationModel(default_parameters)


@pytest.fixture(scope="session")
def fig8_goal(default_model) -> np.ndarray:
    """Proximal articulating section straight, distal section 90° towards +z (§V)."""
    goal = np.zeros(default_model.configuration_size)
    goal[6] = (math.pi / 2) / default_model.parameters.sections[2].length
    return goal


@pytest.fixture(scope="session")
def fig8_command(default_model, fig8_goal):
    return InverseKinematics(default_model).solve(fig8_goal)


@pytest.fixture
def slack_solver(default_model) -> SlackSolver:
    return SlackSolver(default_model)


@pytest.fixture
def harness():
    """In-process ROS: a private context with one executor (test/ros_helpers.py), closed after the
    test."""
    from ros_helpers import RosHarness  # rclpy only for the tests that ask for it

    h = RosHarness()
    yield h
    h.close()


# ------------------------------------------------------------ random catheters
@st.composite
def catheters(
    draw,
    max_sections: int = 8,
    max_tendons_per_section: int = 6,
    finite_tendons: bool = True,
    routed: bool = False,
    inextensible: int = 0,
):
    """Random catheters: 1–8 sections, 1–6 tendons per section, random geometry and stiffness (SI).

    ``routed`` gives tendons a different location in every section they pass;
    ``inextensible`` makes up to that many tendons inextensible (K_t = inf).
    """
    m = draw(st.integers(1, max_sections))
    floats = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)  # noqa: E731
    sections = [
        Section(draw(floats(0.01, 0.3)), draw(floats(100.0, 1e4)), draw(floats(1e-4, 1e-1)))
        for _ in range(m)
    ]
    tendons = []
    for i in range(m):
        for k in range(draw(st.integers(1, max_tendons_per_section))):
            radius = draw(floats(0.3e-3, 3e-3))
            angle = draw(floats(0.0, 2 * math.pi))
            stiffness = draw(floats(500.0, 2e4)) if finite_tendons else math.inf
            location = np.array([radius * math.cos(angle), radius * math.sin(angle)])
            if routed:
                turns = np.array([draw(floats(-0.5, 0.5)) for _ in range(i + 1)])
                location = radius * np.column_stack([np.cos(angle + turns), np.sin(angle + turns)])
            tendons.append(Tendon(f"t{i}_{k}", i, location, stiffness))
    for j in draw(st.lists(st.integers(0, len(tendons) - 1), max_size=inextensible, unique=True)):
        t = tendons[j]
        tendons[j] = Tendon(t.name, t.section, t.location, math.inf)
    return CatheterParameters(sections, tendons)


def compliance_from_parameters(params: CatheterParameters) -> np.ndarray:
    """C_m of eq. 4 written out term by term from the parameters (independent of the library's
    matrices).

    C_jk = sum over sections i the two tendons pass of l0_i (m_j . m_k / K_b,i + 1 / K_a,i), with
    m = [d_z, -d_x] the moment arm in section i, plus l_t,j / K_t,j on the diagonal.
    """
    n = params.n_tendons
    C = np.zeros((n, n))
    for j, tj in enumerate(params.tendons):
        for k, tk in enumerate(params.tendons):
            for i in range(min(tj.section, tk.section) + 1):
                s = params.sections[i]
                arm = tj.location[i] @ tk.location[i]  # d_x d_x + d_z d_z = m_j . m_k
                C[j, k] += s.length * (arm / s.bending_stiffness + 1.0 / s.axial_stiffness)
        C[j, j] += sum(sec.length for sec in params.sections[: tj.section + 1]) / tj.stiffness
    return C


def exhaustive_slack(H: np.ndarray, y_hat: np.ndarray, tol: float = 1e-10):
    """Solve eq. 8 by enumerating every slack set: the reference for OSQP (independent method).

    Returns ``(delta, tau)`` for the unique set with ``delta >= 0``, ``tau >= 0``,
    ``delta_j tau_j = 0``.
    """
    n = len(y_hat)
    tau_hat = H @ y_hat
    scale = np.abs(H).sum(axis=1).max() * max(np.abs(y_hat).max(), 1e-300)
    found = []
    for size in range(n + 1):
        for subset in itertools.combinations(range(n), size):
            s = list(subset)
            delta = np.zeros(n)
            if s:
                delta[s] = np.linalg.solve(H[np.ix_(s, s)], -tau_hat[s])
            tau = H @ (y_hat + delta)
            if delta.min() >= -tol * np.abs(y_hat).max() and tau.min() >= -tol * scale:
                found.append((delta, tau))
    assert found, "no complementary solution found"
    return found[0]


# ------------------------------------------------------------------ markers
def pytest_addoption(parser):
    parser.addoption(
        "--all-faults",
        action="store_true",
        default=False,
        help="also run the slow kinds of the fault-injection suite (test/faults, "
        "marked slow_fault)",
    )


_LAYERS = {"unit": "unit", "ros": "ros", "system": "system"}


def pytest_collection_modifyitems(config, items):
    """Mark every test by its folder: unit (no ROS), ros (in-process nodes), system (processes)."""
    for item in items:
        layer = Path(str(item.fspath)).parent.name
        if layer in _LAYERS:
            item.add_marker(getattr(pytest.mark, _LAYERS[layer]))
