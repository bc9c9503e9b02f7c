"""The simulated catheter (the plant): tendon displacements in, tensions and shape out.

:class:`SimulatedCatheter` is the protocol the simulated drive and camera are
written against, so that the plant can be swapped: :class:`LinearCatheter` is
the slack-aware beam configuration model itself (Camarillo et al. 2009,
eqs. 4–8); :class:`~catheter_control.sim.rod.CosseratCatheter` implements
the same protocol to test the controller against a plant that is *not* its model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..model import BeamConfigurationModel, SlackSolver
from ..model.checks import instance


@dataclass(frozen=True)
class BackboneCurve:
    """A backbone that is not piecewise constant curvature (a rod's), for the simulated camera.

    Attributes
    ----------
    arc_length : ndarray, shape (K,)
        Deformed arc length of each node from the base [m], increasing.
    positions : ndarray, shape (K, 3)
        Nodes in ``catheter_base`` [m].
    rotations : ndarray, shape (K, 3, 3)
        Frames at the nodes (columns x, y = tangent, z).
    section_ends : ndarray, shape (m,)
        Deformed arc length of each section's distal end [m] (where its marker band ends).
    """

    arc_length: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    section_ends: np.ndarray


@dataclass(frozen=True)
class CatheterState:
    """The catheter's quasi-static response to one set of tendon displacements.

    Attributes
    ----------
    tensions : ndarray, shape (n,)
        Tendon tensions [N], >= 0 (a tendon cannot push), in the model's tendon order.
    configuration : ndarray, shape (3m,)
        ``[kappa_x [1/m], kappa_z [1/m], axial_strain [-]]`` per section, proximal
        to distal (the layout of ``configuration_goal``, docs/architecture.md §4).
    slack : ndarray, shape (n,)
        Slack ``delta >= 0`` [m] (eq. 7): how much longer than the spool says each
        tendon path is; zero for a tendon in tension.
    curve : BackboneCurve or None
        The true backbone when the plant's shape is not the constant-curvature
        arcs of ``configuration`` (the Cosserat rod); None for the linear model.
    """

    tensions: np.ndarray
    configuration: np.ndarray
    slack: np.ndarray
    curve: BackboneCurve | None = None


@runtime_checkable
class SimulatedCatheter(Protocol):
    """A simulated catheter: the plant behind the simulated drive and camera.

    The contract is quasi-static (the catheter's own dynamics are much faster
    than the spools' and are not modelled): for spool displacements ``y`` it
    returns the tensions the tendons exert on the spools and the shape.

    Attributes
    ----------
    tendon_names : tuple of str
        Tendon names, in the order of every array (proximal to distal, as the model).
    model : BeamConfigurationModel
        The catheter's *nominal* geometry: section lengths, outer radius and
        tendon order, used to draw the shape (:func:`catheter_control.model.backbone`).
        A plant that is not the beam model still reports its shape as a
        constant-curvature configuration over these sections.
    """

    tendon_names: tuple[str, ...]
    model: BeamConfigurationModel

    def state(self, displacements: np.ndarray) -> CatheterState:
        """Response to tendon displacements ``y`` [m] (positive = pulled, shape (n,)).

        Must be a pure function of ``displacements`` (it is called once per
        servo step, 1 kHz, so it should be fast), must return tensions >= 0,
        and should raise RuntimeError when it cannot produce an answer.
        """
        ...


class LinearCatheter:
    """The slack-aware beam configuration model as a plant (eqs. 4, 5, 7, 8).

    For displacements ``y`` the tensions, slack and configuration are the
    solution of eq. 8 (:class:`~catheter_control.model.SlackSolver`; one solver
    is set up once and reused, so successive calls are warm started).

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    """

    def __init__(self, model: BeamConfigurationModel) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        self.tendon_names: tuple[str, ...] = tuple(model.tendon_names)
        self._solver = SlackSolver(model)

    def state(self, displacements: np.ndarray) -> CatheterState:
        """Tensions [N], configuration and slack [m] for spool displacements ``y`` [m].

        Raises
        ------
        ValueError
            If ``displacements`` is not a finite vector of one value per tendon.
        RuntimeError
            If the slack solver does not converge (its status is in the message).
        """
        solution = self._solver.solve(displacements)
        if not solution.converged:
            raise RuntimeError(
                f"LinearCatheter: the slack solver did not converge for displacements "
                f"{np.asarray(displacements).tolist()} m: {solution.status}"
            )
        return CatheterState(solution.tensions, solution.configuration, solution.slack)
