"""The Cosserat rod's answer: :class:`RodSolution`, one static equilibrium of the rod.

What :class:`~catheter_control.sim.rod.solver.CosseratRod`'s tension and displacement control
return: converged or not and why, the tendons' tensions and slack, the backbone (nodes, frames,
curvature, stretch), its constant-curvature equivalent configuration, and what a warm start needs
(base moment, Jacobian, displacements, active set). Importable from
:mod:`catheter_control.sim.rod.solver` as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RodSolution:
    """A static equilibrium of the rod (SI, ``catheter_base``).

    Attributes
    ----------
    converged : bool
        True when the boundary conditions (tip wrench) and, under displacement
        control, the tendon length balance and complementarity hold to the tolerance.
    status : str
        What happened (``"solved"``, ``"solved in K load steps"`` (continuation from rest), or why
        not).
    tensions : ndarray, shape (n,)
        Tendon tensions [N] (>= 0).
    slack : ndarray, shape (n,)
        Slack ``delta >= 0`` [m] (eq. 7): how much longer the tendon is than its path; 0 if taut.
        Zero under tension control.
    arc_length : ndarray, shape (K,)
        Undeformed arc length of every node [m].
    positions : ndarray, shape (K, 3)
        Backbone [m].
    rotations : ndarray, shape (K, 3, 3)
        Body frames (columns x, y = tangent, z).
    curvature : ndarray, shape (K, 3)
        Body curvature ``u`` [1/m] (x, torsion about y, z).
    stretch : ndarray, shape (K,)
        ``|p'|``: 1 + axial extension.
    configuration : ndarray, shape (3m,)
        The constant-curvature equivalent per section: the mean body curvatures
        ``kappa_x``, ``kappa_z`` per unit deformed length [1/m] and the axial strain
        ``1 - arc length / l0`` (positive = compression), so that
        :func:`catheter_control.model.backbone` draws arcs of the same turning and length.
    path_lengths : ndarray, shape (n,)
        Length of every tendon's path along the rod, base to termination [m].
    residual : float
        Largest scaled residual (tip wrench in N at the tendons' moment arm, length balance in N).
    iterations : int
        Integrations of the rod the solve took.
    solve_time_s : float
        Wall-clock time of the solve [s].
    base_moment : ndarray, shape (3,)
        Total moment at the base [N m] (the shooting unknown; a warm start).
    tension_stiffness : ndarray, shape (n, n) or None
        ``d tau / d y`` at this solution (displacement control) [N/m]: the plant's tangent.
    jacobian : ndarray or None
        The solver's last Jacobian (tip pose and taut tensions): a warm start's first one.
    displacements : ndarray, shape (n,) or None
        The spool displacements ``y`` [m] solved for (displacement control; None under tension
        control): with ``jacobian`` and ``active_set``, what a warm start's predictor needs.
    active_set : ndarray of bool, shape (n,) or None
        Displacement control: the tendons whose tension was an unknown (taut, the rows of
        ``jacobian`` after the tip pose); None under tension control.
    """

    converged: bool
    status: str
    tensions: np.ndarray
    slack: np.ndarray
    arc_length: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    curvature: np.ndarray
    stretch: np.ndarray
    configuration: np.ndarray
    path_lengths: np.ndarray
    residual: float
    iterations: int
    solve_time_s: float
    base_moment: np.ndarray
    tension_stiffness: np.ndarray | None = field(default=None)
    jacobian: np.ndarray | None = field(default=None, repr=False)
    displacements: np.ndarray | None = field(default=None)
    active_set: np.ndarray | None = field(default=None)

    @property
    def tip_position(self) -> np.ndarray:
        """Tip position [m]."""
        return self.positions[-1]

    @property
    def tip_rotation(self) -> np.ndarray:
        """Tip frame (3x3, columns x, y = tangent, z)."""
        return self.rotations[-1]
