"""The Cosserat rod as the plant of the simulated drive: solved at the plant rate, its tangent in
between.

:class:`CosseratCatheter` is a :class:`~catheter_control.sim.SimulatedCatheter`
(the interface :class:`~catheter_control.drive.SimDriveBackend` drives): the
spool servos ask for the tendon tensions at every servo step, the rod
(:class:`~.solver.CosseratRod`, displacement control) is solved only at the
plant rate, and the simulated camera sees the rod's own backbone.
"""

from __future__ import annotations

import numpy as np

from ...model import BeamConfigurationModel
from ...model.checks import instance
from ..catheter import BackboneCurve, CatheterState
from .parameters import RodParameters
from .solver import CosseratRod, RodSolution


class CosseratCatheter:
    """The Cosserat rod as the plant of the simulated drive (a
    :class:`~catheter_control.sim.SimulatedCatheter`).

    The servo loop asks for the tensions at every step (1 kHz); the rod is
    solved (displacement control, warm started from the previous solution on
    its tangent, :meth:`~.solver.CosseratRod.solve_displacements`' predictor:
    a few milliseconds for the 0.5 mm a 50 mm/s slew moves in 10 ms; a cold
    solve if that fails) on every ``solve_every``-th call — the plant rate — and in between the
    tensions follow the rod's tangent ``d tau / d y`` at the last solution
    (tension-only: clipped at zero, a slack tendon's slack shrinks by what
    its spool takes in), while the shape is held. So it is a pure function of
    the displacements only at the plant rate; between solves it is the
    local linearisation, exact to first order in the displacement change.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (nominal sections and tendons: the rod uses the same parameters).
    rod : RodParameters, optional
        The rod's extra parameters (default :meth:`RodParameters.default`).
    gravity, tip_force, tip_moment : array_like, shape (3,), optional
        External loads in ``catheter_base`` (SI).
    solve_every : int
        Calls of :meth:`state` per rod solve (servo rate / plant rate).
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        rod: RodParameters | None = None,
        *,
        gravity: object = (0.0, 0.0, 0.0),
        tip_force: object = None,
        tip_moment: object = None,
        solve_every: int = 10,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        self.tendon_names: tuple[str, ...] = tuple(model.tendon_names)
        self.rod = CosseratRod(model.parameters, rod)
        force, moment, g = CosseratRod.check_loads(
            tip_force, tip_moment, gravity
        )  # errors now, not at 1 kHz
        self._loads = {"gravity": g, "tip_force": force, "tip_moment": moment}
        if (
            isinstance(solve_every, bool)
            or not isinstance(solve_every, (int, np.integer))
            or solve_every < 1
        ):
            raise ValueError(
                "solve_every: expected an integer >= 1 (servo steps per rod solve), got "
                f"{solve_every!r}"
            )
        self.solve_every = int(solve_every)
        self._calls = 0
        self._solution: RodSolution | None = None
        self._at: np.ndarray | None = None
        self._curve: BackboneCurve | None = None
        self.solves = 0

    @property
    def solution(self) -> RodSolution | None:
        """The last rod solution (ground truth of the shape), None before the first call."""
        return self._solution

    def state(self, displacements: np.ndarray) -> CatheterState:
        """Tensions [N], configuration and slack [m] for spool displacements ``y`` [m], and the
        rod's backbone.

        The spools' displacements are encoder readings: the tendons sit at them minus
        ``catheter.tendon_zero_offsets``, as in the linear plant. The rod does not model
        ``catheter.tendon_free_lengths`` (tendon stretch outside the catheter).

        Raises
        ------
        RuntimeError
            If the rod does not converge (its status is in the message).
        """
        y = self.model.model_displacements(
            np.asarray(self.model.check_displacements(displacements), dtype=float)
        )
        due = self._solution is None or self._calls % self.solve_every == 0
        self._calls += 1
        if due:
            solution = self.rod.solve_displacements(y, initial_guess=self._solution, **self._loads)
            if (
                not solution.converged and self._solution is not None
            ):  # a cold start before giving up
                solution = self.rod.solve_displacements(y, **self._loads)
            if not solution.converged:
                raise RuntimeError(
                    "CosseratCatheter: the rod did not converge for displacements "
                    f"{y.tolist()} m: "
                    f"{solution.status}"
                )
            # the shape is held until the next solve: its curve is built once, not at every servo
            # step
            self._solution, self._at, self._curve = (
                solution,
                y,
                _backbone_curve(solution, self.rod),
            )
            self.solves += 1
            return CatheterState(
                solution.tensions, solution.configuration, solution.slack, curve=self._curve
            )
        last, dy = self._solution, y - self._at
        tensions, slack = _tangent_step(last, dy)
        return CatheterState(tensions, last.configuration, slack, curve=self._curve)


def _tangent_step(last: RodSolution, dy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tensions and slack after a displacement change ``dy`` from ``last``, on its tangent ``d tau
    / d y``.

    Tension-only to first order: a taut tendon whose tension the tangent
    takes below zero goes slack (its tension held at 0, its effective
    displacement free: the Schur complement of the tangent), until none does.
    """
    n = len(dy)
    stiffness = last.tension_stiffness if last.tension_stiffness is not None else np.zeros((n, n))
    taut = last.tensions > 0
    going = np.zeros(n, dtype=bool)
    effective = dy.copy()
    tensions = last.tensions + stiffness @ dy
    for _ in range(n):
        kept = taut & ~going
        if (
            going.any()
        ):  # tendons going slack carry no tension: solve for their effective displacement
            b = np.flatnonzero(going)
            a = np.flatnonzero(kept)
            rhs = last.tensions[b] + stiffness[np.ix_(b, a)] @ dy[a]
            effective[b] = -np.linalg.lstsq(stiffness[np.ix_(b, b)], rhs, rcond=None)[0]
            effective[a] = dy[a]
            tensions = last.tensions + stiffness @ np.where(taut, effective, 0.0)
            tensions[b] = 0.0
        negative = kept & (tensions < 0)
        if not negative.any():
            break
        going |= negative
    tensions = np.where(taut, np.maximum(tensions, 0.0), 0.0)
    slack = np.where(
        taut,
        np.where(going, np.maximum(effective - dy, 0.0), 0.0),
        np.maximum(last.slack - dy, 0.0),
    )
    return tensions, slack


def _backbone_curve(solution: RodSolution, rod: CosseratRod) -> BackboneCurve:
    """The backbone for the simulated camera: deformed arc length, points, frames, section ends."""
    steps = rod.rod.steps_per_section
    ds = np.linalg.norm(np.diff(solution.positions, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    ends = s[np.cumsum(steps)]
    return BackboneCurve(s, solution.positions, solution.rotations, ends)
