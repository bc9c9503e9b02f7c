"""Displacement control of the Cosserat rod: start, tangent predictor, active set, tangent.

:class:`DisplacementControl` holds the steps of
:meth:`~catheter_control.sim.rod.solver.CosseratRod.solve_displacements` (which
:class:`~catheter_control.sim.rod.solver.CosseratRod` inherits): its start (a warm start's
tensions and tip pose, or the linear slack solver's), the first-order predictor on the last
solution's tangent, the load steps with every tendon's complementarity (Fischer-Burmeister),
the active-set passes that flip the most violated tendon (eq. 7: ``tau >= 0``, ``delta >= 0``,
``tau delta = 0``), and the plant's tangent ``d tau / d y``.
"""

from __future__ import annotations

import math

import numpy as np

from .solution import RodSolution

#: The residual's mode with every tendon's complementarity (load steps under displacement control).
COMPLEMENTARITY = "complementarity"


class DisplacementControl:
    """The displacement-control steps of :class:`~catheter_control.sim.rod.solver.CosseratRod`
    (a mixin).

    They need of the class they are mixed into: ``_residual``, ``_jacobian``, ``_newton``,
    ``_step``, ``_continuation``, ``_load_number``, ``_unloaded_tip``, ``_scale_tolerance``,
    ``_slack_solver``, ``_length_scale``, ``_tip_frame``, ``tolerance`` and ``n_tendons``.
    """

    def _solve_active_set(
        self,
        y: np.ndarray,
        f: np.ndarray,
        mt: np.ndarray,
        g: np.ndarray,
        loaded: bool,
        initial_guess: RodSolution | None,
        predictor: bool,
    ) -> tuple:
        """The unknowns of :meth:`solve_displacements` at ``y``: its start (load steps if cold
        under loads), Newton from the tangent's prediction, then the active-set passes; returns
        (x, norm, jacobian, ok, active set, status)."""
        tau0, pose, predicted = self._displacement_start(y, f, g, loaded, initial_guess, predictor)
        how, steps = "solved", 0
        if loaded and pose is None:  # cold under loads: from the unloaded rod, the loads in steps
            pose, tau0, ok, steps = self._continue_displacements(y, tau0, f, mt, g)
            how = f"solved in {steps} load steps" if steps > 1 else "solved"
        active = tau0 > self.tolerance
        ok, norm, jac, x = False, math.inf, None, None
        reuse = initial_guess.jacobian if initial_guess is not None else None
        if predicted is not None:  # Newton from the tangent's prediction and its active set
            x, norm, jac, ok = self._newton(
                predicted[0],
                predicted[1],
                y,
                None,
                f,
                mt,
                g,
                loaded,
                jac=predicted[2],
                dogleg=False,
            )
            if ok:
                active = predicted[1].copy()
        return self._active_set_passes(
            y, f, mt, g, loaded, pose, tau0, active, (x, norm, jac, ok), reuse, steps, how
        )

    def _active_set_passes(
        self, y, f, mt, g, loaded, pose, tau0, active, solved, reuse, steps, how
    ) -> tuple:
        """Newton on the active set, flipping the most violated tendon until complementarity holds
        (a warm start that fails under loads falls back to load steps); ``solved``: (x, norm,
        jacobian, ok) of the prediction. Returns (x, norm, jacobian, ok, active set, status)."""
        x, norm, jac, ok = solved
        status = "active set did not settle"
        n = self.n_tendons
        for attempt in range(2 * n + 2):  # active-set passes: each flips the most violated tendon
            if not (
                attempt == 0 and ok
            ):  # (a converged prediction goes straight to the active-set check)
                x0 = np.concatenate([pose if loaded else np.zeros(0), tau0[active]])
                if reuse is not None and reuse.shape != (x0.size, x0.size):
                    reuse = None
                x, norm, jac, ok = self._newton(x0, active, y, None, f, mt, g, loaded, jac=reuse)
            reuse = None
            if (
                not ok and loaded and attempt == 0 and steps == 0
            ):  # a warm start that failed: load steps
                pose, tau0, ok, steps = self._continue_displacements(
                    y, self._slack_solver.solve(y).tensions, f, mt, g
                )
                how = f"solved in {steps} load steps"
                active = tau0 > self.tolerance
                if ok:
                    x0 = np.concatenate([pose, tau0[active]])
                    x, norm, jac, ok = self._newton(x0, active, y, None, f, mt, g, loaded)
            if not ok:
                status = f"did not converge (residual {norm:.3g} N)"
                break
            flipped = self._flip_most_violated(x, active, y, f, mt, g, loaded)
            if flipped is None:
                status = how
                break
            active, tau0 = flipped
            if loaded:
                pose = x[:6]
            ok = False
        return x, norm, jac, ok, active, status

    def _displacement_start(
        self,
        y: np.ndarray,
        f: np.ndarray,
        g: np.ndarray,
        loaded: bool,
        initial_guess: RodSolution | None,
        predictor: bool,
    ) -> tuple[np.ndarray, np.ndarray | None, tuple | None]:
        """Start of :meth:`solve_displacements`: tensions ``tau0`` [N], the tip pose (warm and
        loaded, else None)
        and the tangent's prediction (:meth:`_predict`, or None); the tolerance scaled to the
        loads."""
        pose, predicted = None, None
        if initial_guess is not None:
            tau0 = np.asarray(initial_guess.tensions, dtype=float).copy()
            if loaded:
                self._tip_frame = initial_guess.tip_rotation.copy()
                pose = np.concatenate([initial_guess.tip_position, np.zeros(3)])
            if predictor:
                predicted = self._predict(initial_guess, y, loaded)
        else:
            linear = self._slack_solver.solve(y)
            tau0 = linear.tensions.copy() if linear.converged else np.zeros(self.n_tendons)
        if (tau0 < 0).any():
            raise ValueError(f"initial_guess: tensions must be >= 0 [N], got {tau0.tolist()}")
        self._scale_tolerance(f, g, tau0)
        return tau0, pose, predicted

    def _flip_most_violated(
        self,
        x: np.ndarray,
        active: np.ndarray,
        y: np.ndarray,
        f: np.ndarray,
        mt: np.ndarray,
        g: np.ndarray,
        loaded: bool,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """One active-set pass's check of solution ``x``: None if no taut tendon pushes and no
        slack one is stretched (eq. 7's complementarity holds); else the active set with the most
        violated tendon flipped and the tensions [N] to start its Newton solve from."""
        _, tau, gap = self._residual(x, active, y, None, f, mt, g, loaded)
        pushing = active & (tau < -self.tolerance)
        stretched = ~active & (gap * self._length_scale < -self.tolerance)
        if not (pushing.any() or stretched.any()):
            return None
        score = np.where(pushing, -tau, 0.0) + np.where(stretched, -gap * self._length_scale, 0.0)
        j = int(np.argmax(score))
        active = active.copy()
        active[j] = not active[j]
        tau0 = np.where(active, np.maximum(tau, 0.0), 0.0)
        if active[j]:
            tau0[j] = (
                -gap[j] * self._length_scale[j]
            )  # the linear estimate of the tension it takes
        return active, tau0

    def _settled(
        self,
        x: np.ndarray,
        active: np.ndarray,
        y: np.ndarray,
        f: np.ndarray,
        mt: np.ndarray,
        g: np.ndarray,
        loaded: bool,
        ok: bool,
        jac: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Tensions [N] and slack [m] of the final active set at ``x``, and the unknowns' Jacobian
        (computed
        if the first guess converged without one); the answer's integration is the last one run."""
        args = (active, y, None, f, mt, g, loaded)
        r, tau, gap = self._residual(x, *args)
        tau = np.where(active, np.maximum(tau, 0.0), 0.0)
        slack = np.where(active, 0.0, np.maximum(gap, 0.0))
        if (
            ok and jac is None and x.size
        ):  # converged at the first guess: the tangent still needs a Jacobian
            jac = self._jacobian(x, r, args)
            self._residual(x, *args)  # the answer's integration last again
        return tau, slack, jac

    def _predict(
        self, last: RodSolution, y: np.ndarray, loaded: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The first-order prediction at ``y`` from ``last``: (unknowns, active set, their
        Jacobian), or None if ``last`` cannot give one (no displacements, active set or Jacobian of
        the unknowns at hand, singular).

        On ``last``'s Jacobian ``J``: ``J dx = -dr/dy (y - y_last)``. A taut tendon the prediction
        takes below zero tension goes slack to first order: its tension is held at 0 (``dtau_j =
        -tau_j``) and its length balance dropped, which leaves ``J`` without that row and column
        (exactly the Jacobian of the smaller set), until no predicted tension is negative. (A slack
        tendon the step pulls taut needs a row ``J`` has not got: the active-set passes add it.)
        The rotation rows of ``J`` are on ``last``'s reference tip frame, the prediction's rotation
        on ``last``'s tip frame: the same to first order in the correction ``last`` made, so the
        start's error stays of second order in the step.
        """
        if last.displacements is None or last.active_set is None or last.jacobian is None:
            return None
        active = np.asarray(last.active_set, dtype=bool).copy()
        k = 6 if loaded else 0
        taut = np.flatnonzero(active)
        size = k + taut.size
        if size == 0 or active.shape != (self.n_tendons,) or last.jacobian.shape != (size, size):
            return None
        jac = np.asarray(last.jacobian, dtype=float)
        x = np.concatenate(
            [
                np.concatenate([last.tip_position, np.zeros(3)]) if loaded else np.zeros(0),
                np.asarray(last.tensions, dtype=float)[active],
            ]
        )
        dy = y - np.asarray(last.displacements, dtype=float)
        b = np.zeros(size)  # dr/dy dy: -scale_j dy_j on the taut rows
        b[k:] = -self._length_scale[taut] * dy[taut]
        kept = np.ones(size, dtype=bool)
        for _ in range(taut.size + 1):
            dx = np.where(kept, 0.0, -x)  # a dropped tension goes to 0
            try:
                dx[kept] = np.linalg.solve(
                    jac[np.ix_(kept, kept)], -b[kept] - jac[np.ix_(kept, ~kept)] @ dx[~kept]
                )
            except np.linalg.LinAlgError:
                return None
            tensions = np.where(kept[k:], x[k:] + dx[k:], np.inf)
            if not (tensions < 0).any():
                break
            kept[k + int(np.argmin(tensions))] = False
        predicted = (x + dx)[kept]
        active[taut[~kept[k:]]] = False
        if not np.isfinite(predicted).all():
            return None
        return predicted, active, jac[np.ix_(kept, kept)]

    def _tangent(self, jac: np.ndarray, active: np.ndarray, loaded: bool) -> np.ndarray:
        """``dx/dy = -J^-1 dr/dy`` (x: tip pose and taut tensions), shape (x.size, n): the residual
        depends on ``y`` only through the taut rows' length balance, ``dr_j/dy_j = -scale_j``; a
        slack tendon's ``y`` does not enter (zero columns). One linear solve (LinAlgError if
        ``jac`` is singular)."""
        k = 6 if loaded else 0
        rhs = np.zeros((jac.shape[0], self.n_tendons))
        for c, j in enumerate(np.flatnonzero(active)):
            rhs[k + c, j] = self._length_scale[j]
        return np.linalg.solve(jac, rhs)

    def _continue_displacements(self, y, tau0, f, mt, g):
        """The external loads stepped up from none, every tendon's complementarity in the residual
        (Fischer-Burmeister: the slack set may change along the way); (tip pose, tensions, ok,
        steps)."""
        start = np.concatenate([self._unloaded_tip(np.maximum(tau0, 0.0)), tau0])
        x, norm, ok, steps = self._continuation(
            lambda lam, z, j: self._step(
                z, COMPLEMENTARITY, y, None, lam * f, lam * mt, lam * g, True, jac=j
            ),
            start,
            min(1.0, 1.0 / self._load_number(f, g)),
        )
        return x[:6], np.maximum(x[6:], 0.0), ok, steps

    def _tension_stiffness(self, jac, active, loaded) -> np.ndarray:
        """``d tau / d y`` from the converged Jacobian: the tension rows of :meth:`_tangent`."""
        n = self.n_tendons
        out = np.zeros((n, n))
        if jac is None or not active.any():
            return out
        k = 6 if loaded else 0
        idx = np.flatnonzero(active)
        out[np.ix_(idx, idx)] = self._tangent(jac, active, loaded)[k:, idx]
        return out
