"""The Cosserat-rod catheter's solver: tension and displacement control (Rucker & Webster, IEEE
T-RO 2011).

A static Kirchhoff rod (bending ``K_b``, torsion ``GJ``, extension ``K_a``; no
shear) per section, tendons routed at their per-section cross-section
locations and terminating on their sections, tension-only tendons of
stiffness ``K_t``, an external tip force and moment and gravity on the rod's
linear density. Frames as docs/architecture.md §2: ``catheter_base`` at the base,
the backbone's tangent is the body ``y`` axis, ``kappa_x``/``kappa_z`` are the
body curvatures about ``x``/``z``; the paper's linear model is this rod's
small-deflection limit (same ``D``, ``K_m``, ``L_t K_t^-1`` of eqs. 4 and 10).

Numerics (chosen for the 20 ms cold / 3 ms warm budget): the rod is
integrated in its *total* wrench (rod plus tendons distal of the cut, see
:mod:`.kernel`), so a tendon's termination needs no jump condition and,
without tip force and gravity, the total moment is constant and one
integration from the base solves tension control. Under a tip force or
gravity the unknown is the tip pose (position and rotation, 6 values) and the
rod is integrated from the tip, where its wrench is known, to the base, whose
pose must come out as ``catheter_base``: shooting from the base on its moment
is ill-conditioned here, because a long stiff shaft carries soft distal
sections whose curvature is the small difference of two large moments.
Displacement control adds the taut tendons' tensions to the unknowns and the
tendon length balance (eq. 7: path shortening plus tendon stretch equals the
spool's displacement) to the residuals, with an active set for slack.
Newton steps (forward-difference Jacobian, Broyden's update on a warm start's
Jacobian, MINPACK's dogleg where the line search stalls). A warm start under
displacement control starts from the previous solution's tangent, the
first-order predictor ``x_prev + dx/dy (y - y_prev)`` (``dx/dy = -J^-1 dr/dy``
on its stored Jacobian: one linear solve, since ``y`` enters only the taut
tendons' length balance), so that a servo's step of up to 0.5 mm converges in
a few Newton steps on the stored Jacobian, where Newton from ``x_prev`` needs
tens of fresh Jacobians (the start's residual is small in force but far in the
soft directions of the distal sections); a cold solve under
loads starts from the rod under its tendons alone and steps the loads up
(secant predictor; a step is halved if the tip turns by more than 30 deg or the
corrector strays from the prediction, so the branch followed is the one of the
rod at rest; under displacement control every tendon's complementarity is a
Fischer-Burmeister equation there, so tendons may go slack along the way).
The kernel is fixed-step RK4 compiled with numba. A solve that does not reach
its tolerance is reported ``converged=False``, never as an answer; so is one
whose answer is implausible (not finite, a tension beyond what the tendon or a
section it crosses can mean, an axial strain beyond :data:`MAX_STRAIN`), and
inputs beyond the model's range (a displacement beyond ``MAX_STRAIN`` of the
tendon's length, such a tension) are refused
(:func:`~catheter_control.model.checks.tendon_limits`).

The rod's own parameters (``GJ``, density, steps) are :mod:`.parameters`'; the
rod as the simulated drive's plant is :mod:`.plant`. :class:`CosseratRod` inherits its Newton,
dogleg and continuation solves from :mod:`.newton` and the steps of displacement control from
:mod:`.displacement`; its answer, :class:`RodSolution`, is :mod:`.solution`'s (importable from
here, as are :data:`COMPLEMENTARITY` and :data:`MAX_TURN_PER_STEP`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...model import BeamConfigurationModel, CatheterParameters, SlackSolver
from ...model.checks import MAX_STRAIN, as_vector, instance, tendon_limits, within_limits
from . import kernel
from .displacement import COMPLEMENTARITY, DisplacementControl
from .newton import MAX_TURN_PER_STEP, NewtonShooting
from .parameters import RodParameters
from .solution import RodSolution

__all__ = ["COMPLEMENTARITY", "MAX_TURN_PER_STEP", "POSE_STIFFNESS", "CosseratRod", "RodSolution"]

#: Scale of the base pose's error in the shooting residual [N/m] (and [N/rad] per metre of rod): an
#: error of 1e-13 m at the solver's 1e-9 N.
POSE_STIFFNESS = 1e4


def _vector(name: str, value: object, size: int, unit: str) -> np.ndarray:
    """An optional load: zeros when not given, else a finite vector of ``size`` values
    (:func:`as_vector`)."""
    return np.zeros(size) if value is None else as_vector(name, value, size, unit=unit)


class CosseratRod(DisplacementControl, NewtonShooting):
    """The catheter as a Cosserat rod: tension control and displacement control.

    Parameters
    ----------
    catheter : CatheterParameters
        Sections, tendons (per-section locations, termination, ``K_t``).
    rod : RodParameters, optional
        Torsion, density, steps (defaults: :meth:`RodParameters.default`).
    tolerance : float
        Convergence tolerance of the scaled residuals [N] per N of the largest
        force in play (base pose error times 1e4 N/m, tendon length balance
        times the tendon's stiffness).
    max_iterations : int
        Newton iterations per load step.
    """

    def __init__(
        self,
        catheter: CatheterParameters,
        rod: RodParameters | None = None,
        *,
        tolerance: float = 1e-9,
        max_iterations: int = 30,
    ) -> None:
        self.catheter = instance("catheter", catheter, CatheterParameters)
        self.rod = (
            RodParameters.default(catheter) if rod is None else instance("rod", rod, RodParameters)
        )
        m, n = catheter.n_sections, catheter.n_tendons
        if len(self.rod.torsional_stiffness) != m:
            raise ValueError(
                f"rod: expected parameters for {m} sections, got "
                f"{len(self.rod.torsional_stiffness)}"
            )
        self.model = BeamConfigurationModel(catheter)
        self.tendon_names = catheter.tendon_names
        self.n_sections, self.n_tendons = m, n
        self._lengths = np.array([s.length for s in catheter.sections])
        self._kb = np.array([s.bending_stiffness for s in catheter.sections])
        self._ka = np.array([s.axial_stiffness for s in catheter.sections])
        self._kt = self.rod.torsional_stiffness.copy()
        self._rho = self.rod.linear_density.copy()
        self._steps = self.rod.steps_per_section.copy()
        self._locations = np.zeros((n, m, 2))
        for j, t in enumerate(catheter.tendons):
            for i in range(t.section + 1):
                self._locations[j, i] = t.location[i]
        self._terminations = np.array([t.section for t in catheter.tendons], dtype=np.int64)
        ends = np.cumsum(self._lengths)
        stiffness = np.array([t.stiffness for t in catheter.tendons], dtype=float)
        #: Undeformed tendon path lengths (base to termination) [m] and tendon compliances ``L_t /
        #: K_t`` [m/N]: displacement ``y = rest - path + compliance * tau`` for a taut tendon (eq.
        #: 7).
        self.rest_path_lengths = ends[self._terminations]
        self.tendon_compliance = np.where(
            np.isinf(stiffness), 0.0, self.rest_path_lengths / stiffness
        )
        #: Largest displacement magnitude [m] and tension [N] per tendon the rod means
        #: (``model.checks.tendon_limits``).
        self.max_displacements, self.max_tensions = tendon_limits(catheter)
        # length balance -> force scale: the linear model's diagonal tendon stiffness [N/m]
        self._length_scale = 1.0 / np.diag(self.model.compliance_matrix)
        self.tolerance = float(tolerance)
        self._tol = (
            self.tolerance
        )  # of the solve at hand: relative to its largest force (see _scale_tolerance)
        self.max_iterations = int(max_iterations)
        self._slack_solver = SlackSolver(self.model)
        self._nodes = 1 + int(self._steps.sum())
        self._arc = np.concatenate(
            [[0.0]]
            + [
                np.cumsum(np.full(k, length / k)) + s0
                for k, length, s0 in zip(self._steps, self._lengths, ends - self._lengths)
            ]
        )
        self._total_length = float(self._lengths.sum())
        self._tip_frame = np.eye(3)  # reference of the tip rotation unknown (the shooting's)
        self._last_tip = np.zeros(18 + n)
        self.integrations = 0
        # compile (or load the cache) now rather than in the first servo step
        self._integrate(np.zeros(3), np.zeros(3), np.zeros(n), np.zeros(3))
        self._integrate_back(
            np.array([0.0, self._total_length, 0.0, 0.0, 0.0, 0.0]),
            np.zeros(n),
            np.zeros(3),
            np.zeros(3),
            np.zeros(3),
        )

    # ------------------------------------------------------------------ kernel
    def _integrate(self, m0, n0, tau, gravity, record=False):
        self.integrations += 1
        trace = np.empty((self._nodes if record else 1, 18 + self.n_tendons))
        curv = np.empty((self._nodes if record else 1, 6))
        first = np.empty((self.n_sections, 6))
        tip = kernel.integrate(
            np.asarray(m0, float),
            np.asarray(n0, float),
            np.asarray(tau, float),
            np.asarray(gravity, float),
            self._lengths,
            self._kb,
            self._kt,
            self._ka,
            self._rho,
            self._steps,
            self._locations,
            self._terminations,
            record,
            trace,
            curv,
            first,
        )
        self._last_tip = tip
        return (tip, trace, curv, first) if record else tip

    def _integrate_back(self, pose, tau, f, mt, gravity, record=False):
        """From the tip pose ``[p (3), rotation vector (3) applied to the reference tip frame]`` to
        the base."""
        self.integrations += 1
        n = self.n_tendons
        state = np.zeros(18 + n)
        state[0:3] = pose[0:3]
        state[3:12] = (kernel.rotation(np.asarray(pose[3:6], float)) @ self._tip_frame).ravel()
        state[12:15] = f
        state[15:18] = mt
        self._last_tip = state
        trace = np.empty((self._nodes if record else 1, 18 + n))
        curv = np.empty((self._nodes if record else 1, 6))
        first = np.empty((self.n_sections, 6))
        base = kernel.integrate_from_tip(
            state,
            np.asarray(tau, float),
            np.asarray(gravity, float),
            self._lengths,
            self._kb,
            self._kt,
            self._ka,
            self._rho,
            self._steps,
            self._locations,
            self._terminations,
            record,
            trace,
            curv,
            first,
        )
        return (base, trace, curv, first) if record else base

    @staticmethod
    def check_loads(
        tip_force: object = None, tip_moment: object = None, gravity: object = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The external loads as the solves take them: checked, zeros where not given.

        Parameters
        ----------
        tip_force, tip_moment : array_like, shape (3,), optional
            Force [N] and moment [N m] at the tip (``catheter_base`` frame).
        gravity : array_like, shape (3,), optional
            Gravitational acceleration [m/s^2] (``catheter_base`` frame).

        Returns
        -------
        tip_force, tip_moment, gravity : ndarray, shape (3,)

        Raises
        ------
        ValueError
            Naming the load, when it is not 3 finite numbers.
        """
        f = _vector("tip_force", tip_force, 3, "N")
        mt = _vector("tip_moment", tip_moment, 3, "N m")
        g = _vector("gravity", gravity, 3, "m/s^2")
        return f, mt, g

    def _scale_tolerance(self, f, g, tau) -> None:
        """The residual tolerance of this solve: ``tolerance`` N per N of the largest force in play
        (tip force, weight, tension), so that heavy loads are solved to the same relative
        precision."""
        weight = float(self._rho @ self._lengths) * float(np.linalg.norm(g))
        self._tol = self.tolerance * max(
            1.0, float(np.linalg.norm(f)) + weight + float(np.max(tau, initial=0.0))
        )

    def _loaded(self, f, mt, g) -> bool:
        """External loads that make the total wrench vary along the rod (then the tip pose is shot
        for);
        a tip moment alone is the same total moment everywhere: no shooting."""
        return bool(np.any(f != 0) or (np.any(g != 0) and np.any(self._rho > 0)))

    # ----------------------------------------------------------- the residuals
    # Unknowns x: under external loads the tip pose (6: position [m], rotation vector [rad] on the
    # reference tip frame), then the taut tendons' tensions [N] (displacement control). Residuals
    # in N: the base pose's error (position x POSE_STIFFNESS, rotation x POSE_STIFFNESS x length),
    # then the taut tendons' length balance (eq. 7) x their linear stiffness.
    def _residual(self, x, active, y, tau_fixed, f, mt, g, loaded):
        n = self.n_tendons
        k = 6 if loaded else 0
        smooth = isinstance(
            active, str
        )  # COMPLEMENTARITY: every tension unknown, Fischer-Burmeister rows
        if active is None:
            tau = tau_fixed
        elif smooth:
            tau = x[k:].copy()
        else:
            tau = np.zeros(n)
            tau[active] = x[k:]
        parts = []
        if loaded:
            base = self._integrate_back(x[:6], tau, f, mt, g)
            R = base[3:12].reshape(3, 3)
            # the base frame's rotation vector (log map): zero only for the identity, not for a
            # half turn
            w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
            sin = math.sqrt(float(w @ w))
            angle = math.atan2(sin, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0))
            turn = (
                w * (angle / sin) if sin > 1e-12 else (w if angle < 1.0 else np.full(3, math.pi))
            )
            parts += [base[0:3] * POSE_STIFFNESS, turn * POSE_STIFFNESS * self._total_length]
            paths = -base[18:]
        else:
            paths = self._integrate(mt, f, tau, g)[18:]
        gap = None
        if active is not None:
            gap = (
                self.rest_path_lengths - paths + self.tendon_compliance * tau - y
            )  # = slack (eq. 7); 0 when taut
            if (
                smooth
            ):  # tau >= 0, slack >= 0, tau slack = 0 as one smooth-enough equation per tendon
                b = gap * self._length_scale
                parts.append(tau + b - np.sqrt(tau * tau + b * b))
            else:
                parts.append(gap[active] * self._length_scale[active])
        return (np.concatenate(parts) if parts else np.zeros(0)), tau, gap

    def _unloaded_tip(self, tau):
        """Tip pose of the rod under the tendons alone (exact: one integration): the start of the
        shooting."""
        tip = self._integrate(np.zeros(3), np.zeros(3), tau, np.zeros(3))
        self._tip_frame = tip[3:12].reshape(3, 3).copy()
        return np.concatenate([tip[0:3], np.zeros(3)])

    # ------------------------------------------------------------- public API
    def solve_tensions(
        self,
        tensions: object,
        *,
        tip_force: object = None,
        tip_moment: object = None,
        gravity: object = None,
        initial_guess: RodSolution | None = None,
    ) -> RodSolution:
        """Tension control: the rod's shape for tendon tensions ``tau`` [N] (>= 0) and external
        loads.

        Parameters
        ----------
        tensions : array_like, shape (n,)
            Tendon tensions [N].
        tip_force, tip_moment : array_like, shape (3,), optional
            External force [N] and moment [N m] at the tip (``catheter_base`` frame).
        gravity : array_like, shape (3,), optional
            Gravitational acceleration [m/s^2] (``catheter_base`` frame), acting on the linear
            density.
        initial_guess : RodSolution, optional
            A nearby solution (warm start of the shooting).
        """
        start = time.perf_counter()
        counted = self.integrations
        tau = self._checked_tensions(tensions)
        f, mt, g = self.check_loads(tip_force, tip_moment, gravity)
        self._scale_tolerance(f, g, tau)
        if not self._loaded(f, mt, g):  # the total wrench is zero: one integration is the solution
            return self._solution(
                True,
                "solved",
                None,
                tau,
                g,
                np.zeros(self.n_tendons),
                0.0,
                None,
                start,
                counted,
                (f, mt),
            )
        ok, status, x, norm, jac = False, "solved", None, math.inf, None
        if initial_guess is not None:  # warm: Newton from the nearby solution's tip pose
            x, norm, jac, ok = self._warm_tensions(initial_guess, tau, f, mt, g)
        # cold (or the warm start failed): from the rod under its tendons alone, loads stepped up
        if not ok:
            x, norm, ok, status = self._cold_tensions(tau, f, mt, g)
        return self._solution(
            ok,
            status,
            x,
            tau,
            g,
            np.zeros(self.n_tendons),
            norm,
            None,
            start,
            counted,
            (f, mt),
            jac,
        )

    def solve_displacements(
        self,
        displacements: object,
        *,
        tip_force: object = None,
        tip_moment: object = None,
        gravity: object = None,
        initial_guess: RodSolution | None = None,
        predictor: bool = True,
    ) -> RodSolution:
        """Displacement control: tensions, slack and shape for spool displacements ``y`` [m]
        (pulled = positive).

        Tendons are tension-only: a tendon whose path needs less than the spool
        gives goes slack (eq. 7), ``tau_j >= 0``, ``delta_j >= 0``, ``tau_j delta_j = 0``.

        Parameters
        ----------
        displacements : array_like, shape (n,)
            Spool displacements ``y`` [m].
        tip_force, tip_moment : array_like, shape (3,), optional
            External force [N] and moment [N m] at the tip (``catheter_base`` frame).
        gravity : array_like, shape (3,), optional
            Gravitational acceleration [m/s^2] (``catheter_base`` frame), acting on the linear
            density.
        initial_guess : RodSolution, optional
            A nearby solution (warm start).
        predictor : bool
            Warm start on the tangent: when ``initial_guess`` is a displacement-control solution
            (it carries its ``displacements``, ``active_set`` and ``jacobian``), Newton starts from
            ``x_prev + dx/dy (y - y_prev)`` (tip pose and taut tensions, ``dx/dy = -J^-1 dr/dy``:
            the residual depends on ``y`` only through the taut tendons' length balance, eq. 7)
            with the previous active set, rather than from ``x_prev``. The start's error is second
            order in the step, so steps of the servo's size converge in a few iterations; where
            that Newton stalls, the solve falls back to ``x_prev``, then to load steps from rest.
            The answer is the same either way (to the tolerance); False: the start ``x_prev`` (the
            benchmark's baseline).
        """
        start = time.perf_counter()
        counted = self.integrations
        y = self._checked_displacements(displacements)
        f, mt, g = self.check_loads(tip_force, tip_moment, gravity)
        loaded = self._loaded(f, mt, g)
        x, norm, jac, ok, active, status = self._solve_active_set(
            y, f, mt, g, loaded, initial_guess, predictor
        )
        tau, slack, jac = self._settled(x, active, y, f, mt, g, loaded, ok, jac)
        stiffness = self._tension_stiffness(jac, active, loaded) if ok else None
        return self._solution(
            ok,
            status,
            x[:6] if loaded else None,
            tau,
            g,
            slack,
            norm,
            stiffness,
            start,
            counted,
            (f, mt),
            jac,
            y,
            active,
        )

    def _checked_tensions(self, tensions: object) -> np.ndarray:
        """Tendon tensions [N] as tension control takes them: checked, within the rod's range."""
        tau = np.asarray(self.model.check_tensions(tensions), dtype=float)
        within_limits(
            "tensions",
            tau,
            self.max_tensions,
            self.tendon_names,
            "N",
            f"the tension that strains the tendon or a section it crosses by {MAX_STRAIN:g}",
        )
        return tau

    def _warm_tensions(self, initial_guess: RodSolution, tau, f, mt, g):
        """Tension control's warm start: Newton from a nearby solution's tip pose (and its
        Jacobian, if of the tip pose alone); (x, norm, jacobian, ok)."""
        self._tip_frame = initial_guess.tip_rotation.copy()
        reuse = initial_guess.jacobian
        reuse = reuse if reuse is not None and reuse.shape == (6, 6) else None
        return self._newton(
            np.concatenate([initial_guess.tip_position, np.zeros(3)]),
            None,
            None,
            tau,
            f,
            mt,
            g,
            True,
            jac=reuse,
        )

    def _cold_tensions(self, tau, f, mt, g):
        """Tension control's cold start: from the rod under its tendons alone, the loads stepped
        up; (x, norm, ok, status)."""
        x, norm, ok, steps = self._continuation(
            lambda lam, z, j: self._step(
                z, None, None, tau, lam * f, lam * mt, lam * g, True, jac=j
            ),
            self._unloaded_tip(tau),
            min(1.0, 1.0 / self._load_number(f, g)),
        )
        status = (
            (f"solved in {steps} load steps" if steps > 1 else "solved")
            if ok
            else f"did not converge (residual {norm:.3g} N)"
        )
        return x, norm, ok, status

    def _checked_displacements(self, displacements: object) -> np.ndarray:
        """Spool displacements [m] as displacement control takes them: checked, within the rod's
        range."""
        y = np.asarray(self.model.check_displacements(displacements), dtype=float)
        within_limits(
            "displacements",
            y,
            self.max_displacements,
            self.tendon_names,
            "m",
            f"{MAX_STRAIN:g} of the tendon's length",
        )
        return y

    def _implausible(self, positions, tau, q, norm) -> str:
        """Why a converged answer cannot be the rod's ('' if it can): not finite, or beyond the
        model's range."""
        if not (
            np.isfinite(positions).all()
            and np.isfinite(tau).all()
            and np.isfinite(q).all()
            and math.isfinite(norm)
        ):
            return "not finite"
        beyond = np.flatnonzero(tau > self.max_tensions)
        if beyond.size:
            j = int(beyond[0])
            return (
                f"tension of {self.tendon_names[j]} {tau[j]:.4g} N beyond "
                f"{self.max_tensions[j]:.4g} N (what "
                f"strains the tendon or a section it crosses by {MAX_STRAIN:g})"
            )
        strain = np.abs(q[2::3])
        if (strain > MAX_STRAIN).any():
            i = int(np.argmax(strain))
            return f"axial strain of section {i} {q[3 * i + 2]:.4g} beyond +-{MAX_STRAIN:g}"
        return ""

    def _solution(
        self,
        ok,
        status,
        pose,
        tau,
        g,
        slack,
        norm,
        stiffness,
        start,
        counted,
        wrench,
        jacobian=None,
        displacements=None,
        active=None,
    ) -> RodSolution:
        f, mt = wrench
        if pose is None:  # unloaded: from the base, total wrench (f = 0, mt) everywhere
            tip, trace, curv, first = self._integrate(mt, f, tau, g, record=True)
            paths = tip[18:].copy()
        else:
            base, trace, curv, first = self._integrate_back(pose, tau, f, mt, g, record=True)
            paths = -base[18:]
        positions = trace[:, 0:3].copy()
        rotations = trace[:, 3:12].reshape(-1, 3, 3).copy()
        u = curv[:, 0:3].copy()
        stretch = curv[:, 3:6].copy()[:, 1]
        q = np.zeros(3 * self.n_sections)
        node = 0
        for i, k in enumerate(self._steps):
            ui = u[node : node + k + 1].copy()
            vi = stretch[node : node + k + 1].copy()
            ui[0], vi[0] = first[i, 0:3], first[i, 4]  # its own side of the boundary
            w = np.full(k + 1, 1.0 / k)
            w[0] = w[-1] = 0.5 / k  # trapezoid over the section's nodes
            grown = float(w @ vi)  # deformed / undeformed length
            # per unit *deformed* length, as the suite's backbone draws an arc of length l0 (1 -
            # strain)
            q[3 * i] = float(w @ ui[:, 0]) / grown
            q[3 * i + 1] = float(w @ ui[:, 2]) / grown
            q[3 * i + 2] = 1.0 - grown
            node += k
        if ok:
            why = self._implausible(positions, tau, q, norm)
            if why:
                ok, status = False, f"implausible answer: {why}"
        return RodSolution(
            converged=bool(ok),
            status=status,
            tensions=tau,
            slack=slack,
            arc_length=self._arc.copy(),
            positions=positions,
            rotations=rotations,
            curvature=u,
            stretch=stretch,
            configuration=q,
            path_lengths=paths,
            residual=float(norm),
            iterations=self.integrations - counted,
            solve_time_s=time.perf_counter() - start,
            base_moment=trace[0, 15:18].copy(),
            tension_stiffness=stiffness,
            jacobian=jacobian,
            displacements=None if displacements is None else np.array(displacements, dtype=float),
            active_set=None if active is None else np.array(active, dtype=bool),
        )
