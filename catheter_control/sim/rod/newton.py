"""The Cosserat rod's nonlinear solves: Newton, Powell's dogleg and load continuation.

:class:`NewtonShooting` holds the equation solvers of
:class:`~catheter_control.sim.rod.solver.CosseratRod` (which inherits them): Newton on a
forward-difference Jacobian kept up to date by Broyden's update, with a line search, MINPACK's
hybrid (dogleg) trust region where that stalls, and the continuation that steps the external
loads from none to full on a secant predictor, halving a step that turns the tip by more than
:data:`MAX_TURN_PER_STEP` or jumps from the prediction (so that the branch followed is the one
of the rod at rest).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize

#: Largest turn of the tip in one continuation step [rad] (see
#: :meth:`NewtonShooting._continuation`).
MAX_TURN_PER_STEP = math.radians(30.0)


class NewtonShooting:
    """The nonlinear solves of :class:`~catheter_control.sim.rod.solver.CosseratRod` (a mixin).

    They need of the class they are mixed into: ``_residual(x, *args) -> (r, tau, gap)`` (the
    scaled residuals, ``args = (active, y, tau_fixed, f, mt, g, loaded)``), the solve's
    tolerance ``_tol`` [N], ``max_iterations``, the section data ``_lengths``, ``_rho``, ``_kb``,
    the reference tip frame ``_tip_frame`` and the last integration's tip state ``_last_tip``.
    """

    def _jacobian(self, x, r, args):
        """Forward differences of the residual ``r`` at ``x``."""
        jac = np.empty((r.size, x.size))
        loaded = args[-1]
        for c in range(x.size):
            typical = (
                1e-2 if (loaded and c < 6) else 1.0
            )  # [m] or [rad] of the tip pose, [N] of a tension
            h = 1e-7 * max(abs(x[c]), typical)
            xp = x.copy()
            xp[c] += h
            jac[:, c] = (self._residual(xp, *args)[0] - r) / h
        return jac

    def _newton(self, x, *args, jac=None, dogleg=True):
        """Newton with a forward-difference Jacobian, or ``jac`` (a nearby solution's) kept up to
        date by Broyden's update while it halves the residual; line search on a fresh one;
        MINPACK's dogleg where that stalls (unless not ``dogleg``: then a stall is a failure, for a
        start that has a fallback). ``args = (active, y, tau_fixed, f, mt, g, loaded)``; returns
        (x, norm, jacobian, ok).
        """
        r = self._residual(x, *args)[0]
        norm = float(np.abs(r).max()) if r.size else 0.0
        fresh = False
        for _ in range(self.max_iterations):
            if norm <= self._tol:
                return x, norm, jac, True
            if jac is None:
                jac, fresh = self._jacobian(x, r, args), True
            try:
                step = np.linalg.solve(jac, -r)
            except np.linalg.LinAlgError:
                if fresh:
                    break
                jac = None
                continue
            t = 1.0
            while t > 1e-3:
                trial = x + t * step
                rt = self._residual(trial, *args)[0]
                nt = float(np.abs(rt).max()) if rt.size else 0.0
                if np.isfinite(nt) and (nt < 0.5 * norm or (fresh and nt < norm)):
                    dx = trial - x
                    jac = jac + np.outer((rt - r) - jac @ dx, dx) / float(dx @ dx)  # Broyden
                    x, r, norm, fresh = trial, rt, nt, False
                    break
                if (
                    not fresh
                ):  # a reused Jacobian that does not halve the residual: take a fresh one
                    break
                t *= 0.5
            else:
                break  # a fresh Jacobian and no descent: stalled
            if t > 1e-3 and norm != nt:  # the reused Jacobian failed
                jac = None
        if norm <= self._tol:
            return x, norm, jac, True
        if not dogleg:
            return x, norm, None, False
        return self._dogleg(x, args)

    def _step(self, z, *args, jac=None):
        """One continuation step's Newton: (x, norm, ok, jacobian)."""
        x, norm, jac, ok = self._newton(z, *args, jac=jac)
        return x, norm, ok, jac

    def _dogleg(self, x, args):
        """MINPACK's hybrid (Powell dogleg) trust region where line-search Newton stalls; checked
        here."""

        def residual(z):
            return self._residual(z, *args)[0]

        found = scipy.optimize.root(
            residual, x, method="hybr", options={"xtol": 1e-14, "maxfev": 40 * (x.size + 1)}
        )
        r = residual(found.x)  # also leaves the answer's integration as the last one
        norm = float(np.abs(r).max()) if r.size else 0.0
        return found.x, norm, None, bool(np.isfinite(norm) and norm <= self._tol)

    def _load_number(self, f, g) -> float:
        """``max_i (|F| d_i^2 + |rho g| d_i^3 / 2) / K_b,i`` (``d_i``: section i's start to the
        tip): ~ the bend
        [rad] the external loads alone give; the continuation's first step is its inverse."""
        ends = np.cumsum(self._lengths)
        d = ends[-1] - (ends - self._lengths)
        weight = float(np.max(self._rho) * np.linalg.norm(g))
        return float(np.max((np.linalg.norm(f) * d**2 + 0.5 * weight * d**3) / self._kb))

    def _continuation(self, solve, x, first_step=1.0):
        """External loads stepped from none to full; (x, residual, ok, steps).

        The unloaded rod is solved directly (tendons alone need no shooting);
        each step starts from the secant predictor of the last two and is
        taken if Newton converges, the tip turns by at most
        ``MAX_TURN_PER_STEP`` and the corrector moved less than 30 % of the
        step from the prediction: a step that jumps further may have landed on
        another equilibrium branch (a looped one), so it is halved, and the
        solution followed is the one connected to the unloaded rod.
        """
        lam, step, norm, steps = 0.0, first_step, math.inf, 0
        tangent = self._tip_frame[:, 1].copy()
        slope, jac = None, None
        while lam < 1.0:
            target = min(1.0, lam + step)
            guess = x if slope is None else x + slope * (target - lam)
            trial, norm, ok, trial_jac = solve(target, guess.copy(), jac)
            if ok:
                turned = self._last_tip[3:12].reshape(3, 3)[:, 1]
                ok = float(np.clip(turned @ tangent, -1.0, 1.0)) >= math.cos(MAX_TURN_PER_STEP)
                if slope is not None:
                    ok = (
                        ok and np.abs(trial - guess).max() <= 0.3 * np.abs(trial - x).max() + 1e-12
                    )
            if ok:
                slope = (trial - x) / (target - lam)
                lam, x, tangent, steps, jac = target, trial, turned, steps + 1, trial_jac
                step = min(2 * step, 0.5)
            else:
                step *= 0.5
                if step < 1.0 / 1024:
                    return x, norm, False, steps
        return x, norm, True, steps
