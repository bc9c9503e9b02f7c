"""The catheter as a Cosserat rod: the high-fidelity plant (Rucker & Webster, IEEE T-RO 2011).

A static Kirchhoff rod per section with tension-only tendons, a tip wrench and
gravity; the paper's linear model is its small-deflection limit. Pure
numpy/scipy/numba; no ROS import. Typical use::

    from catheter_control.model import default_parameters
    from catheter_control.sim.rod import CosseratRod

    rod = CosseratRod(default_parameters())
    solution = rod.solve_displacements([0.0, 3e-3, 0.0, 4e-3], gravity=[0.0, 0.0, -9.81])
    solution.tip_position, solution.tensions, solution.slack    # [m], [N], [m]
    # the next set-point, warm started on the tangent of the last solution (its displacements,
    active set, Jacobian) solution = rod.solve_displacements([0.0, 3.5e-3, 0.0, 4e-3],
    gravity=[0.0, 0.0, -9.81], initial_guess=solution)

Modules:

* :mod:`.parameters` -- the rod's parameters beyond the beam model's
  (``rod.*``: :data:`ROD_SCHEMA`, :class:`RodParameters`, :func:`load_rod_parameters`);
* :mod:`.solver` -- :class:`CosseratRod` (tension and displacement control,
  slack, continuation under loads) and its :class:`RodSolution`;
* :mod:`.plant` -- :class:`CosseratCatheter`, the rod as the simulated drive's plant;
* :mod:`.kernel` -- the numba-compiled RK4 integration of the rod (cached).
"""

from .parameters import (
    DEFAULT_LINEAR_DENSITY,
    DEFAULT_POISSON_RATIO,
    DEFAULT_STEPS,
    ROD_PARAMETER_PREFIX,
    ROD_PARAMETER_TYPES,
    ROD_SCHEMA,
    RodParameters,
    load_rod_parameters,
)
from .plant import CosseratCatheter
from .solver import COMPLEMENTARITY, MAX_TURN_PER_STEP, POSE_STIFFNESS, CosseratRod, RodSolution

__all__ = [
    "DEFAULT_LINEAR_DENSITY",
    "DEFAULT_POISSON_RATIO",
    "DEFAULT_STEPS",
    "ROD_PARAMETER_PREFIX",
    "ROD_PARAMETER_TYPES",
    "ROD_SCHEMA",
    "RodParameters",
    "load_rod_parameters",
    "COMPLEMENTARITY",
    "MAX_TURN_PER_STEP",
    "POSE_STIFFNESS",
    "CosseratRod",
    "RodSolution",
    "CosseratCatheter",
]
