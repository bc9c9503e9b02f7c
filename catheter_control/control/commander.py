"""The configuration commander: goal -> inverse kinematics -> tendon command, stepped or ramped.

A plain object (no rclpy) holding what ``configuration_command`` needs
between callbacks: the inverse kinematics (eq. 9 or another method), the
current command, the goal ramp and the tensions the slack-aware model
(eq. 8) predicts for the command, computed once per distinct command.
"""

from __future__ import annotations


import numpy as np

from ..model import METHODS, InverseKinematics, InverseSolution, SlackSolver, check_goal_limits
from ..model.checks import instance
from ..model.schema import ParameterSpec, Schema
from .ramp import DisplacementRamp

#: ``configuration_command``'s parameters (all live). ``weights`` defaults to the model's own
#: (:func:`catheter_control.model.default_weights`).
COMMANDER_SCHEMA: Schema = (
    ParameterSpec("method", "string", "inverse kinematics (geometric: y = D^T L0 q, the paper's uncompensated "
                  "baseline)", read_only=False, choices=METHODS),
    ParameterSpec("weights", "double_array", "diagonal of W for weighted_pinv (eq. 9), 3 per section; default: "
                  "curvatures of articulating sections", read_only=False),
    ParameterSpec("curvature_limit", "double", "largest |kappa| of a goal section", "1/m", 0.0, 1e4, read_only=False),
    ParameterSpec("axial_strain_limit", "double", "largest |axial strain| of a goal section", "", 0.0, 0.99,
                  read_only=False),
    ParameterSpec("max_tendon_speed", "double", "largest tendon speed of a goal ramp; 0 = step to each goal", "m/s",
                  0.0, 10.0, read_only=False),
    ParameterSpec("command_rate", "double", "rate of ramp steps and of re-publishing the current command", "Hz",
                  1.0, 1e4, read_only=False),
)
#: Defaults of :data:`COMMANDER_SCHEMA` but ``weights``.
COMMANDER_DEFAULTS = {"method": "weighted_pinv", "curvature_limit": 100.0, "axial_strain_limit": 0.2,
                      "max_tendon_speed": 0.0, "command_rate": 100.0}


class ConfigurationCommander:
    """Configuration goals to tendon displacement commands.

    Parameters
    ----------
    ik : InverseKinematics
        The inverse (its slack solver also gives the command's tensions).
    curvature_limit : float
        Largest ``|kappa|`` of a goal section [1/m]; goals beyond are refused.
    axial_strain_limit : float
        Largest ``|axial strain|`` of a goal section; goals beyond are refused.
    max_speed : float
        Largest tendon speed of a goal ramp [m/s]; 0 steps to each goal.
    """

    def __init__(self, ik: InverseKinematics, curvature_limit: float = 100.0, axial_strain_limit: float = 0.2,
                 max_speed: float = 0.0) -> None:
        self.ik = instance("ik", ik, InverseKinematics)
        self.curvature_limit = float(curvature_limit)
        self.axial_strain_limit = float(axial_strain_limit)
        self.max_speed = float(max_speed)
        self.command: np.ndarray | None = None  # current commanded displacements [m]
        self.ramp: DisplacementRamp | None = None
        self._tensions_for: np.ndarray | None = None  # the command the cached tensions belong to
        self._tensions: np.ndarray | None = None

    @property
    def solver(self) -> SlackSolver:
        """The slack-aware forward kinematics (eq. 8) of the commands."""
        return self.ik.slack_solver

    def goal(self, goal: np.ndarray, now_ns: int, measured: np.ndarray | None = None) -> InverseSolution:
        """Command ``goal`` (3 values per section) from time ``now_ns`` [ns].

        With ``max_speed`` > 0 the command ramps from the current command (or,
        before the first, from ``measured`` [m], where the spools are) to the
        goal's; otherwise it steps.

        Raises
        ------
        ValueError
            Naming the section and limit a goal exceeds; the command is then unchanged.
        """
        q = self.ik.model.check_configuration(goal, "goal")
        check_goal_limits(q, self.curvature_limit, self.axial_strain_limit)
        solution = self.ik.solve(q)
        start = self.command if self.command is not None else measured
        if self.max_speed > 0.0 and start is not None:
            self.ramp = DisplacementRamp(start, solution.displacements, now_ns, self.max_speed)
            self.command = np.array(start, dtype=float)
            self.step(now_ns)
        else:
            self.ramp = None
            self.command = solution.displacements
            # the model's tensions of the goal's own command are already known
            self._tensions_for, self._tensions = self.command.copy(), solution.predicted.tensions
        return solution

    def step(self, now_ns: int) -> np.ndarray | None:
        """The command at ``now_ns`` [ns] (advancing a ramp), or None before the first goal."""
        if self.ramp is not None:
            self.command, arrived = self.ramp.at(now_ns)
            if arrived:
                self.ramp = None
        return self.command

    def tensions(self) -> np.ndarray:
        """Tensions [N] the slack-aware model predicts for the current command (solved once per distinct command)."""
        if self.command is None:
            raise ValueError("tensions: no command yet")
        if self._tensions_for is None or not np.array_equal(self._tensions_for, self.command):
            self._tensions_for, self._tensions = self.command.copy(), self.solver.solve(self.command).tensions
        return self._tensions
