"""The paper's experiments (§V) as goals: Fig. 8 (one section flexed), Fig. 9 (two planes), Fig. 10
(roll).

Defined once here; the demo, the benchmarks and the tests all import them.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .beam import BeamConfigurationModel

#: Tensions [N] whose constitutive configuration (eq. 2) is the Fig. 9 goal: two planes, two
#: curvatures.
FIG9_TENSIONS = (4.0, 0.5, 3.0, 2.0)
#: Tensions [N] of the Fig. 10 base configuration, and the roll angles [deg] inside its workspace.
FIG10_TENSIONS = (2.0, 2.0, 3.0, 3.0)
FIG10_ROLL_DEG = tuple(range(-30, 31, 10))


def fig8_goal(model: BeamConfigurationModel, bend_angle: float = np.pi / 2) -> np.ndarray:
    """Fig. 8 goal: every section straight except the most distal, bent ``bend_angle`` [rad]
    towards +z.

    The most distal section's ``kappa_x = bend_angle / l0`` [1/m] (positive
    ``kappa_x`` bends towards +z, docs/architecture.md §2).
    """
    goal = np.zeros(model.configuration_size)
    goal[-3] = bend_angle / model.parameters.sections[-1].length
    return goal


def curvature_goal(model: BeamConfigurationModel, tensions: Sequence[float]) -> np.ndarray:
    """The curvatures that ``tensions`` [N] produce (eq. 2), axial strains zero (not weighted by
    W): a reachable goal."""
    goal = model.configuration_from_tensions(tensions).reshape(-1, 3)
    goal[:, 2] = 0.0
    return goal.ravel()


def fig9_goal(model: BeamConfigurationModel) -> np.ndarray:
    """Fig. 9 goal: the two articulating sections bent in different planes with different
    curvatures."""
    return curvature_goal(model, FIG9_TENSIONS)


def rolled(configuration: np.ndarray, angle: float) -> np.ndarray:
    """Every section's curvature vector ``(kappa_x, 0, kappa_z)`` rotated by ``angle`` [rad] about
    the axis y.

    The whole constant-curvature shape then turns by ``angle`` about the
    catheter axis (each section's frame turns with its proximal neighbour):
    the Fig. 10 roll.
    """
    c, s = np.cos(angle), np.sin(angle)
    q = np.asarray(configuration, dtype=float).reshape(-1, 3).copy()
    kx, kz = q[:, 0].copy(), q[:, 1].copy()
    q[:, 0], q[:, 1] = c * kx + s * kz, -s * kx + c * kz
    return q.ravel()


def roll_matrix(angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about y, consistent with :func:`rolled`."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def fig10_goals(model: BeamConfigurationModel) -> list[tuple[float, np.ndarray]]:
    """Fig. 10: ``(roll angle [rad], goal)`` for every angle of :data:`FIG10_ROLL_DEG`."""
    base = curvature_goal(model, FIG10_TENSIONS)
    return [(np.radians(a), rolled(base, np.radians(a))) for a in FIG10_ROLL_DEG]
