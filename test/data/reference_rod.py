"""An independent reference for the Cosserat rod: scipy's adaptive integrator and root finder,
plain numpy.

Same equations as ``catheter_control.sim.rod`` (a Kirchhoff rod in the total wrench of rod plus
distal tendons), written again without its kernel, its fixed-step RK4, its Newton or its active
set: ``solve_ivp`` (DOP853, rtol 1e-10) carries the state, the strains at each point come from
``scipy.optimize.fsolve`` on the constitutive equations, the shooting from ``scipy.optimize.root``,
and the slack set under displacement control from enumerating every subset of taut tendons.
Slow (tens of seconds): ``make_rod_reference.py`` runs it once and stores its answers in
``rod_reference.json``, against which the tests check the rod. ``catheter`` is anything with
``sections`` (``length``, ``axial_stiffness``, ``bending_stiffness``), ``tendons`` (``section``,
``location[i] = [d_x, d_z]`` per section passed, ``stiffness``), ``n_sections`` and ``n_tendons``
(SI), so that the library's parameter classes are not needed either."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve, root


class ReferenceRod:
    def __init__(self, catheter, torsional_stiffness, linear_density):
        self.c = catheter
        self.lengths = np.array([s.length for s in catheter.sections])
        self.kb = np.array([s.bending_stiffness for s in catheter.sections])
        self.ka = np.array([s.axial_stiffness for s in catheter.sections])
        self.gj = np.asarray(torsional_stiffness, float)
        self.rho = np.asarray(linear_density, float)
        self.ends = np.cumsum(self.lengths)
        self.rest = self.ends[[t.section for t in catheter.tendons]]
        k_t = np.array([t.stiffness for t in catheter.tendons], float)
        self.compliance = np.where(np.isinf(k_t), 0.0, self.rest / k_t)
        self._guess = np.zeros(4)

    def _strains(self, i, R, n_tot, m_tot, tau):
        """u, v at a cut in section i: the constitutive equations with the tendons present, by
        fsolve."""
        present = [
            (j, np.array([t.location[i][0], 0.0, t.location[i][1]]))
            for j, t in enumerate(self.c.tendons)
            if t.section >= i and tau[j] != 0
        ]
        mb, nb = R.T @ m_tot, R.T @ n_tot
        k = np.array([self.kb[i], self.gj[i], self.kb[i]])
        r = np.array([p for _, p in present]).reshape(-1, 3)
        t = np.array([tau[j] for j, _ in present])

        def equations(x):
            u, e = x[:3], x[3]
            h = np.array([0.0, 1.0 + e, 0.0]) + np.cross(u, r)
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            moment = (t[:, None] * np.cross(r, h)).sum(axis=0)
            axial = float(t @ h[:, 1])
            return np.concatenate([k * u - (mb - moment), [self.ka[i] * e - (nb[1] - axial)]])

        with (
            warnings.catch_warnings()
        ):  # fsolve warns when it cannot improve on 1e-10 (roundoff): the
            warnings.simplefilter(
                "ignore", RuntimeWarning
            )  # agreement the tests assert is the check
            x = fsolve(equations, self._guess, xtol=1e-10)
        self._guess = x  # the neighbouring point's strains: a few iterations
        return x[:3], np.array([0.0, 1.0 + x[3], 0.0]), present

    def integrate(self, m0, n0, tau, gravity):
        """State at the tip: p, R, n_tot, m_tot, tendon path lengths (and the nodes for plots)."""
        n = self.c.n_tendons
        y = np.concatenate([np.zeros(3), np.eye(3).ravel(), n0, m0, np.zeros(n)])
        for i in range(self.c.n_sections):

            def rhs(s, y, i=i):
                R = y[3:12].reshape(3, 3)
                u, v, present = self._strains(i, R, y[12:15], y[15:18], tau)
                dp = R @ v
                dR = R @ np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
                dl = np.zeros(n)
                for j, t in enumerate(self.c.tendons):
                    if t.section >= i:
                        r = np.array([t.location[i][0], 0.0, t.location[i][1]])
                        dl[j] = np.linalg.norm(v + np.cross(u, r))
                return np.concatenate(
                    [dp, dR.ravel(), -self.rho[i] * gravity, -np.cross(dp, y[12:15]), dl]
                )

            y = solve_ivp(
                rhs, (0.0, self.lengths[i]), y, method="DOP853", rtol=1e-10, atol=1e-12
            ).y[:, -1]
        return y

    def solve_tensions(self, tau, tip_force, tip_moment, gravity):
        tau, f, mt, g = (np.asarray(x, float) for x in (tau, tip_force, tip_moment, gravity))
        n0 = f + float(self.rho @ self.lengths) * g
        guess = mt + np.cross([0.0, self.ends[-1], 0.0], f)
        sol = root(
            lambda m0: (self.integrate(m0, n0, tau, g)[15:18] - mt) * 1e3,
            guess,
            method="hybr",
            tol=1e-13,
        )
        assert sol.success, sol.message
        return self.integrate(sol.x, n0, tau, g), sol.x

    def solve_displacements(self, y, gravity):
        """Every subset of taut tendons; the one whose tensions and slacks are all >= 0."""
        y, g = np.asarray(y, float), np.asarray(gravity, float)
        n = self.c.n_tendons
        n0 = float(self.rho @ self.lengths) * g
        found = []
        for size in range(
            n, -1, -1
        ):  # every set, so that a second complementary solution would be seen
            for taut in itertools.combinations(range(n), size):
                taut = list(taut)

                def residual(x):
                    tau = np.zeros(n)
                    tau[taut] = x[3:]
                    tip = self.integrate(x[:3], n0, tau, g)
                    gap = self.rest - tip[18:] + self.compliance * tau - y
                    return np.concatenate([tip[15:18] * 1e3, gap[taut] * 1e4])

                sol = root(
                    residual,
                    np.concatenate([np.cross([0, self.ends[-1] / 2, 0], n0), np.ones(size)]),
                    method="hybr",
                    tol=1e-13,
                    options={"maxfev": 40},
                )  # a wrong set fails, fast
                if not sol.success:
                    continue
                tau = np.zeros(n)
                tau[taut] = sol.x[3:]
                tip = self.integrate(sol.x[:3], n0, tau, g)
                slack = self.rest - tip[18:] + self.compliance * tau - y
                if tau.min() >= -1e-9 and np.delete(slack, taut).min(initial=0.0) >= -1e-12:
                    found.append((tip, tau, np.where(tau > 0, 0.0, slack)))
        assert len(found) == 1, f"{len(found)} complementary solutions"
        return found[0]
