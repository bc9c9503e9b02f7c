"""Forward kinematics with slack (Camarillo et al. 2009, §II-C, eqs. 7–8), solved with OSQP.

For measured (encoder) displacements ``y_hat`` the slack ``delta`` solves

    minimize    delta^T C_m^-1 (y_hat + delta)
    subject to  C_m^-1 (y_hat + delta) >= 0,   delta >= 0              (eq. 8)

whose optimum (objective zero) is the unique solution of the linear
complementarity problem ``tau = C_m^-1 (y_hat + delta) >= 0, delta >= 0,
delta_j tau_j = 0`` (``C_m^-1`` is symmetric positive definite). The effective
displacement is ``y = y_hat + delta`` (eq. 7) and the configuration ``q = A y``.

The same complementarity conditions are the KKT conditions of the minimum of
the elastic energy ``1/2 y^T C_m^-1 y`` over effective displacements
``y >= y_hat`` (a slack tendon lets its path grow longer than the spool
says; the multiplier of ``y_j >= y_hat_j`` is the tension ``tau_j``). That
QP has the same unique solution, only bound constraints, and is what OSQP
solves by default (``formulation="energy"``): on ill-conditioned catheters
ADMM converges on it where it stalls on eq. 8 as written, which stays
available as ``formulation="eq8"``.

OSQP solves the QP in dimensionless, diagonally equilibrated form. With
``H = C_m^-1`` and the Jacobi scaling ``D = diag(H_jj^-1/2)`` [m/N^1/2], the
variable is ``x = D^-1 y / s`` (energy) or ``x = D^-1 delta / s`` (eq. 8), with
``s = max_j |y_hat_j / D_jj|`` [N^1/2], and the matrix is ``M = D H D``, which
has a unit diagonal:

    energy:  minimize 1/2 x^T M x          subject to  x >= l
    eq. 8:   minimize x^T M x + x^T M l    subject to  M x >= -M l,  x >= 0

where ``l = D^-1 y_hat / s`` (the eq. 8 rows are scaled by ``D / s`` too). Each
tendon's displacement is then measured in units of the displacement its own
stiffness turns into a unit of tension, so OSQP's tolerances weigh every
tendon alike; without it (``equilibrate=False``: ``D = I / max_j H_jj^1/2``,
``s = max |y_hat|``) the tensions of the compliant tendons of a catheter with
inextensible ones (``H_jj`` spread over several decades) sit below the
tolerance, and OSQP reports convergence with a wrong slack set. The scaling
is computed once per catheter, so OSQP's matrices are set up once and only
vectors change per call (warm started).
OSQP's answer fixes which tendons are slack; the slack is then the exact
solution of that slack set's linear system, and the complementarity conditions
are checked before anything is returned. If OSQP does not converge, or its
answer fails the check, the status says so and the answer comes from
Lawson–Hanson non-negative least squares on the same problem (also checked),
or, with ``fallback=None``, ``converged`` is False and the numbers are NaN.

Encoder readings. :meth:`SlackSolver.solve` takes what the drive's encoders
read; eq. 8's ``y_hat`` is the model displacement
``y_enc - tendon_zero_offsets``
(:meth:`~catheter_control.model.beam.BeamConfigurationModel.model_displacements`),
the same with the default zero offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.optimize
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrf as _dpotrf, dpotrs as _dpotrs

from .checks import choice, instance, positive_integer, positive_number
from .beam import BeamConfigurationModel

#: Relative tolerance of the complementarity check (tensions, slack, their product).
COMPLEMENTARITY_TOLERANCE = 1e-9

_SOLVED = osqp.SolverStatus.OSQP_SOLVED

_MAX_CACHED_SLACK_SETS = 4096

#: QPs that OSQP can be given; both have eq. 8's solution.
FORMULATIONS = ("energy", "eq8")


@dataclass(frozen=True, slots=True)
class SlackSolution:
    """Result of forward kinematics with slack (eqs. 7–8).

    Attributes
    ----------
    measured_displacements : ndarray, shape (n,)
        The input: encoder readings [m]; eq. 8's ``y_hat`` is these minus the
        tendon zero offsets (equal to them with zero offsets).
    slack : ndarray, shape (n,)
        Slack displacement ``delta >= 0`` [m] (eq. 7).
    effective_displacements : ndarray, shape (n,)
        ``y = y_hat + delta`` [m], the model displacements that do work.
    tensions : ndarray, shape (n,)
        ``tau = C_m^-1 y >= 0`` [N].
    configuration : ndarray, shape (3m,)
        ``q = A y``: ``[kappa_x, kappa_z, axial_strain]`` per section.
    slack_tendons : tuple of str
        Names of the tendons with positive slack.
    objective : float
        ``delta^T tau`` [J], the objective of eq. 8 (zero at the solution).
    converged : bool
        True when the answer passed the complementarity check.
    status : str
        ``"no slack"`` when every tendon was in tension, OSQP's status otherwise,
        or the reason the answer was rejected.
    iterations : int
        OSQP iterations (0 when no QP had to be solved).
    method : str
        What found the slack set: ``"taut"`` (none slack), ``"reused"`` (the
        previous call's), ``"osqp"``, ``"nnls"`` (the fallback after OSQP
        failed), or ``"none"`` when no answer passed the check.
    """

    measured_displacements: np.ndarray
    slack: np.ndarray
    effective_displacements: np.ndarray
    tensions: np.ndarray
    configuration: np.ndarray
    slack_tendons: tuple[str, ...]
    objective: float
    converged: bool
    status: str
    iterations: int
    method: str


class SlackSolver:
    """Slack-aware forward kinematics of one catheter, with one OSQP problem set up once.

    Because eq. 8 has a unique solution and the complementarity conditions
    identify it, a candidate slack set that passes the check is the answer. A
    call first tries the empty set and the slack set of the previous call
    (successive encoder readings rarely change which tendons are slack); only
    when neither passes does it run OSQP, warm started from its last solution.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter's beam configuration model.
    formulation : {"energy", "eq8"}
        QP given to OSQP (module docstring); both have the same solution.
    eps : float
        OSQP's absolute and relative tolerance on the dimensionless problem; it
        only has to identify the slack tendons, the slack itself is solved exactly.
    max_iter : int
        OSQP iteration limit per call.
    reuse_slack_set : bool
        Try the previous call's slack set before running OSQP (default True).
    fallback : {"nnls", None}
        What answers when OSQP fails: scipy's Lawson–Hanson NNLS, or nothing (NaN).
    check_termination : int
        OSQP checks its termination criteria every this many iterations.
    equilibrate : bool
        Give OSQP the Jacobi-equilibrated QP (module docstring; default True).
        False gives it the QP scaled by scalars only, as before; the answers
        are the same either way, only how often OSQP finds them differs.

    Attributes
    ----------
    equilibration : ndarray, shape (n,)
        The diagonal of ``D`` [m/N^1/2]: OSQP's variable is ``x = D^-1 y / s``
        (module docstring). All entries equal ``max_j H_jj^-1/2`` when
        ``equilibrate`` is False.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        *,
        formulation: str = "energy",
        eps: float = 1e-7,
        max_iter: int = 4000,
        reuse_slack_set: bool = True,
        fallback: str | None = "nnls",
        check_termination: int = 25,
        equilibrate: bool = True,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        self.formulation = choice("formulation", formulation, FORMULATIONS)
        self.fallback = choice("fallback", fallback, (None, "nnls"))
        eps = positive_number("eps", eps)
        max_iter = positive_integer("max_iter", max_iter)
        check_termination = positive_integer("check_termination", check_termination)
        n = model.n_tendons
        H = model.tension_stiffness_matrix
        self._H = H
        self._n = n
        self.equilibrate = instance("equilibrate", equilibrate, bool)
        h = np.diag(H)
        if self.equilibrate:
            # Jacobi scaling (eq. 8's matrix is SPD): within a factor n of the best diagonal
            # scaling (van der Sluis).
            self._inv_d = np.sqrt(h)  # D^-1, applied to every reading
            self._Hn = (H / self._inv_d[:, None]) / self._inv_d  # M = D H D, unit diagonal
        else:
            self._inv_d = None
            self._Hn = H / float(np.max(h))  # M = H / max H_jj
        self.equilibration = (
            np.full(n, 1.0 / np.sqrt(h.max())) if self._inv_d is None else 1.0 / self._inv_d
        )
        self.equilibration.flags.writeable = False
        self._A_fk = model.forward_matrix
        self._offset = bool(
            np.any(model.tendon_zero_offsets != 0.0)
        )  # else the readings are eq. 8's y_hat as they are
        # Rounding error of a tension is relative to the terms summed into it: |H| |y| <= rowsum *
        # max|y|.
        self._tension_tolerance = COMPLEMENTARITY_TOLERANCE * float(np.abs(H).sum(axis=1).max())
        self._names = np.array(model.tendon_names, dtype=object)
        self._zeros = np.zeros(n)
        self._slack_sets: dict[bytes, tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = {}
        self._previous: tuple[np.ndarray, np.ndarray, tuple[str, ...]] | None = None
        self._reuse = reuse_slack_set
        self._check_every = check_termination
        self._cholesky: np.ndarray | None = None
        if self.formulation == "energy":
            # x = D^-1 y / s:  minimize 1/2 x^T M x  subject to  x >= l
            P, A, self._lower = self._Hn, np.eye(n), np.zeros(n)
        else:
            # x = D^-1 delta / s:  minimize x^T M x + x^T M l  s.t.  M x >= -M l,  x >= 0
            P, A, self._lower = 2.0 * self._Hn, np.vstack([self._Hn, np.eye(n)]), np.zeros(2 * n)
        self.problem = osqp.OSQP()
        self.problem.setup(
            P=sp.csc_matrix(np.triu(P)),
            q=np.zeros(n),
            A=sp.csc_matrix(A),
            l=self._lower.copy(),
            u=np.full(A.shape[0], np.inf),
            eps_abs=eps,
            eps_rel=eps,
            max_iter=max_iter,
            polishing=False,
            check_termination=self._check_every,
            warm_starting=True,
            verbose=False,
        )

    def solve(self, measured_displacements: object) -> SlackSolution:
        """Forward kinematics with slack for measured (encoder) displacements [m] (eqs. 7–8).

        Parameters
        ----------
        measured_displacements : array_like, shape (n,)
            Encoder readings [m]; ``y_hat`` of eq. 8 is them minus the tendon zero offsets.

        Returns
        -------
        SlackSolution
            ``converged`` is False (and the numbers NaN) when no answer passed
            the complementarity check.

        Raises
        ------
        ValueError
            If ``measured_displacements`` is not a finite vector of one value per tendon.
        """
        measured = self.model.check_displacements(measured_displacements, "measured_displacements")
        y_hat = self.model.model_displacements(measured) if self._offset else measured
        tau_hat = self._H @ y_hat
        scale = abs(y_hat).max()
        tension_tol = self._tension_tolerance * scale
        if tau_hat.min() >= -tension_tol:
            return self._taut(measured, y_hat, tau_hat)
        check = self._check
        if self._reuse and self._previous is not None:
            answer = check(
                self._previous,
                measured,
                y_hat,
                tau_hat,
                scale,
                tension_tol,
                "solved (slack set reused)",
                0,
                "reused",
            )
            if answer is not None:
                return answer

        if self._inv_d is None:
            status, iterations, mask = self._run_osqp(y_hat / scale)
        else:
            y_scaled = y_hat * self._inv_d  # D^-1 y_hat [N^1/2]
            status, iterations, mask = self._run_osqp(y_scaled / abs(y_scaled).max())
        if mask is not None:
            slack_set = self._slack_set(mask)
            answer = check(
                slack_set, measured, y_hat, tau_hat, scale, tension_tol, status, iterations, "osqp"
            )
            if answer is not None:
                self._previous = slack_set
                return answer
            status = f"OSQP answer failed the complementarity check ({status})"
        if self.fallback == "nnls":
            answer = self._nnls_fallback(
                measured, y_hat, tau_hat, scale, tension_tol, status, iterations
            )
            if answer is not None:
                return answer
            status += "; NNLS answer failed the complementarity check"
        return self._failed(measured, status, iterations)

    def _taut(self, measured: np.ndarray, y_hat: np.ndarray, tau_hat: np.ndarray) -> SlackSolution:
        """The answer when every tendon is taut: no slack, the slack-free forward kinematics."""
        return SlackSolution(
            measured,
            self._zeros.copy(),
            y_hat,
            tau_hat,
            self._A_fk @ y_hat,
            (),
            0.0,
            True,
            "no slack",
            0,
            "taut",
        )

    def _nnls_fallback(
        self,
        measured: np.ndarray,
        y_hat: np.ndarray,
        tau_hat: np.ndarray,
        scale: float,
        tension_tol: float,
        status: str,
        iterations: int,
    ) -> SlackSolution | None:
        """Pick the slack set by NNLS and check it; None when it fails the complementarity check.

        A passing slack set is remembered for reuse, as one found by OSQP is.
        """
        slack_set = self._slack_set(self._nnls(y_hat) > 0)
        answer = self._check(
            slack_set,
            measured,
            y_hat,
            tau_hat,
            scale,
            tension_tol,
            f"{status}; solved by NNLS",
            iterations,
            "nnls",
        )
        if answer is not None:
            self._previous = slack_set
        return answer

    def _run_osqp(self, y_scaled: np.ndarray) -> tuple[str, int, np.ndarray | None]:
        """Solve the scaled QP for bounds ``l = y_scaled``; return OSQP's status, iterations and
        the slack mask.

        The mask is None when OSQP did not converge. It only picks the slack
        set; the slack itself is solved, and checked, in SI units.
        """
        if self.formulation == "energy":
            self.problem.update(l=y_scaled)
        else:
            b = self._Hn @ y_scaled
            self._lower[: self._n] = -b
            self.problem.update(q=b, l=self._lower)
        result = self.problem.solve(raise_error=False)
        info = result.info
        if info.status_val != _SOLVED:
            return f"OSQP did not converge: {info.status}", info.iter, None
        x = result.x
        # Slack where the gap to the bound exceeds the (scaled) tension: complementarity picks the
        # larger. Both are in the same units, D^-1 y / s and D tau / s, so the comparison is fair
        # for every tendon.
        if self.formulation == "energy":
            mask = x - y_scaled > self._Hn @ x
        else:
            mask = x > self._Hn @ x + b
        return info.status, info.iter, mask

    def _nnls(self, y_hat: np.ndarray) -> np.ndarray:
        """Slack by Lawson–Hanson: minimize ||R delta + R y_hat|| over delta >= 0, with H = R^T
        R."""
        if self._cholesky is None:
            self._cholesky = np.linalg.cholesky(self._H).T
        R = self._cholesky
        delta, _ = scipy.optimize.nnls(R, -(R @ y_hat))
        return delta

    def _slack_set(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        """Indices, Cholesky factor of ``H_SS`` and names of a slack set, computed once per set."""
        key = mask.tobytes()
        entry = self._slack_sets.get(key)
        if entry is None:
            index = np.flatnonzero(mask)
            factor, info = (
                _dpotrf(self._H.take(index, 0).take(index, 1)) if index.size else (None, 0)
            )
            if info != 0:  # H is SPD, so is every principal submatrix; this is numerical breakdown
                factor = None
            entry = (index, factor, tuple(self._names[index]))
            if (
                len(self._slack_sets) >= _MAX_CACHED_SLACK_SETS
            ):  # 2^n sets exist; keep memory bounded
                self._slack_sets.clear()
            self._slack_sets[key] = entry
        return entry

    def _check(
        self, slack_set, measured, y_hat, tau_hat, scale, tension_tol, status, iterations, method
    ) -> SlackSolution | None:
        """The solution with ``slack_set`` slack if it satisfies complementarity, else None."""
        index, factor, names = slack_set
        delta = np.zeros(self._n)
        if index.size:
            if factor is None:
                return None
            # Slack tendons carry no tension: H_SS delta_S = -tau_hat_S.
            delta[index] = -_dpotrs(factor, tau_hat[index])[0]
        y = y_hat + delta
        tau = self._H @ y
        if delta.min() < -COMPLEMENTARITY_TOLERANCE * scale or tau.min() < -tension_tol:
            return None
        objective = float(delta @ tau)  # eq. 8's objective, zero up to rounding
        tau[index] = 0.0  # exactly, not rounding noise around it
        return SlackSolution(
            measured,
            delta,
            y,
            tau,
            self._A_fk @ y,
            names,
            objective,
            True,
            status,
            iterations,
            method,
        )

    def _failed(self, y_hat: np.ndarray, status: str, iterations: int) -> SlackSolution:
        nan_n = np.full(self._n, np.nan)
        return SlackSolution(
            y_hat,
            nan_n,
            nan_n.copy(),
            nan_n.copy(),
            np.full(self.model.configuration_size, np.nan),
            (),
            float("nan"),
            False,
            status,
            iterations,
            "none",
        )
