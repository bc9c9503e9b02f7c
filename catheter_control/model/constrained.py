"""Tension-constrained inverse kinematics: eq. 9's weighted least squares with every tendon kept taut (OSQP).

The paper's inverse (eq. 9) may ask a tendon to push; the tendon goes slack
and the catheter reaches something else (Fig. 8: the proximal section bends
~3° although commanded straight). This inverse solves instead

    minimise   ||W^1/2 (A y - q*)||^2 + eps ||y||^2
    subject to tau_min <= C_m^-1 y <= tau_max,   y_min <= y <= y_max

(eq. 5 for ``A``, eq. 4 for ``C_m``). Every command it returns keeps every
tendon at or above ``tau_min`` >= 0, so no tendon is slack and the slack-aware
model (eq. 8) predicts exactly ``A y``. With ``tau_min = 0`` and bounds that
do not bind, a slack-aware outcome of any command is itself a feasible taut
command, so its weighted configuration error is never worse than that of
eq. 9's slack-aware prediction (up to the ``eps`` term); when eq. 9's own
tensions are feasible it is eq. 9's answer (up to ``eps``).

The QP is set up once per catheter (OSQP, warm-started, polished: the active
tension bounds are solved exactly), in millimetres so that its entries are of
order one; only the linear term changes per goal.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import osqp
import scipy.optimize
import scipy.sparse as sp

from .beam import BeamConfigurationModel
from .checks import as_vector, instance, positive_number
from .inverse import default_weights

#: Length unit of the QP's variable [m]: commands of a few mm are of order one.
_UNIT = 1e-3
#: Relative weight of the regularisation, against the largest eigenvalue of A^T W A.
DEFAULT_REGULARIZATION = 1e-8
#: A tension is on its bound when within this of it [N].
BOUND_TOLERANCE = 1e-6


class ConstrainedSolution:
    """A tension-constrained command for a configuration goal.

    Attributes
    ----------
    goal : ndarray, shape (3m,)
        The configuration asked for.
    displacements : ndarray, shape (n,)
        Commanded tendon displacements ``y`` [m], within the displacement limits.
    tensions : ndarray, shape (n,)
        ``C_m^-1 y`` [N], within ``[min_tension, tension_limit]``: every tendon taut.
    configuration : ndarray, shape (3m,)
        ``A y``: what the catheter reaches (no tendon is slack, so eq. 8 gives the same).
    tension_bounds_active : tuple of str
        Tendons whose tension sits on a bound, as ``"tendon_0 min"`` / ``"tendon_2 max"``.
    displacement_bounds_active : tuple of str
        Tendons whose displacement sits on a limit (``"tendon_1 lower"`` / ``"... upper"``).
    weighted_error : float
        ``||W^1/2 (A y - q*)||`` in the units of the goal.
    converged : bool
        False if OSQP did not solve the QP (then the numbers are NaN); ``status`` says why.
    status : str
        OSQP's status.
    iterations : int
        OSQP's iterations.
    method : str
        ``"osqp"``, or ``"bvls"`` when OSQP did not converge and the
        bounded-variable least squares in the tensions answered (checked).
    """

    def __init__(self, goal, displacements, tensions, configuration, tension_bounds_active,
                 displacement_bounds_active, weighted_error, converged, status, iterations, method="osqp") -> None:
        self.goal = goal
        self.displacements = displacements
        self.tensions = tensions
        self.configuration = configuration
        self.tension_bounds_active = tension_bounds_active
        self.displacement_bounds_active = displacement_bounds_active
        self.weighted_error = weighted_error
        self.converged = converged
        self.status = status
        self.iterations = iterations
        self.method = method

    def __repr__(self) -> str:
        return (f"ConstrainedSolution(displacements={self.displacements!r}, tensions={self.tensions!r}, "
                f"tension_bounds_active={self.tension_bounds_active!r}, converged={self.converged!r})")


class TensionConstrainedInverse:
    """Configuration goal -> taut tendon displacements, the QP set up once per catheter.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    weights : sequence of float, optional
        Diagonal of ``W`` (3 per section, >= 0, not all zero); default
        :func:`~catheter_control.model.default_weights` (eq. 9's).
    min_tension : float
        ``tau_min`` [N] (>= 0): every tendon's pre-tension (0.2 N keeps them clearly taut).
    tension_limit : float
        ``tau_max`` [N] (> min_tension; ``inf`` for none).
    displacement_limits : (float, float)
        ``(y_min, y_max)`` [m] for every tendon (``-inf``/``inf`` for none).
    regularization : float
        ``eps`` relative to the largest eigenvalue of ``A^T W A`` (> 0): picks
        the smallest command among equally good ones.
    eps : float
        OSQP's absolute and relative tolerance (the answer is then polished).
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        weights: Sequence[float] | None = None,
        min_tension: float = 0.2,
        tension_limit: float = 20.0,
        displacement_limits: tuple[float, float] = (-0.005, 0.02),
        regularization: float = DEFAULT_REGULARIZATION,
        eps: float = 1e-9,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        w = default_weights(model) if weights is None else as_vector("weights", weights, model.configuration_size)
        if (w < 0).any() or not w.any():
            raise ValueError(f"weights: expected values >= 0, not all zero, got {w.tolist()}")
        self.weights = w
        if isinstance(min_tension, bool) or not isinstance(min_tension, (int, float)) or not \
                (math.isfinite(min_tension) and min_tension >= 0):
            raise ValueError(f"min_tension: expected a finite tension >= 0 [N], got {min_tension!r}")
        if isinstance(tension_limit, bool) or not isinstance(tension_limit, (int, float)) or \
                math.isnan(tension_limit) or tension_limit <= min_tension:
            raise ValueError(f"tension_limit: expected a tension > min_tension {min_tension} [N] (inf: none), "
                             f"got {tension_limit!r}")
        lower, upper = (float(v) for v in displacement_limits)
        if math.isnan(lower) or math.isnan(upper) or not lower < upper:
            raise ValueError(f"displacement_limits: expected (lower, upper) with lower < upper [m], "
                             f"got {displacement_limits!r}")
        self.min_tension, self.tension_limit = float(min_tension), float(tension_limit)
        self.displacement_limits = (lower, upper)
        positive_number("regularization", regularization)
        n = model.n_tendons
        A = model.forward_matrix * _UNIT  # [1/m or -] per mm
        H = model.tension_stiffness_matrix * _UNIT  # [N] per mm
        self._A = A
        self._WA = w[:, None] * A
        G = A.T @ self._WA
        # the objective divided by the largest eigenvalue of A^T W A (same minimiser): P of order one,
        # which OSQP's infeasibility detection needs on weakly actuated catheters
        self._objective_scale = 1.0 / max(float(np.linalg.eigvalsh(G).max()), np.finfo(float).tiny)
        G = G * self._objective_scale
        self._eps = regularization
        self._H = H
        self._names = np.array(model.tendon_names, dtype=object)
        big = osqp.constant("OSQP_INFTY") if hasattr(osqp, "constant") else 1e30
        self._l = np.concatenate([np.full(n, self.min_tension), np.full(n, lower / _UNIT)])
        self._u = np.concatenate([np.full(n, min(self.tension_limit, big)), np.full(n, min(upper / _UNIT, big))])
        self._l = np.maximum(self._l, -big)
        self._P = 2.0 * (G + self._eps * np.eye(n))
        self._C = np.vstack([H, np.eye(n)])  # constraint rows: tensions [N], displacements [mm]
        self.problem = osqp.OSQP()
        # OSQP's own polishing prints on stdout when nothing is active: the exact active-set step is ours
        self.problem.setup(P=sp.csc_matrix(np.triu(self._P)), q=np.zeros(n), A=sp.csc_matrix(self._C), l=self._l,
                           u=self._u, eps_abs=eps, eps_rel=eps, eps_prim_inf=1e-12, eps_dual_inf=1e-12,
                           max_iter=20000, polishing=False,
                           warm_starting=True, verbose=False)

    def solve(self, goal: object) -> ConstrainedSolution:
        """The taut command for configuration ``goal`` (3 values per section, SI).

        Raises
        ------
        ValueError
            If ``goal`` is not a finite vector of 3 values per section.
        """
        q = self.model.check_configuration(goal, "goal")
        linear = -2.0 * self._objective_scale * (self._WA.T @ q)
        self.problem.update(q=linear)
        result = self.problem.solve(raise_error=False)
        info = result.info
        status, iterations, method = str(info.status), int(info.iter), "osqp"
        solved = result.x is not None and info.status_val in (osqp.SolverStatus.OSQP_SOLVED,
                                                               osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        exact = False
        if solved:
            x, exact = self._exact(np.asarray(result.x, dtype=float), np.asarray(result.y, dtype=float), linear)
            # ADMM meets the bounds to its tolerance only: a command that is not taut within BOUND_TOLERANCE
            # is not given out as one
            solved = self._feasible(x)
            exact = exact and solved
        if not (exact or (solved and info.status_val == osqp.SolverStatus.OSQP_SOLVED)):
            fallback = self._bounded_least_squares(q)
            if fallback is not None:
                x, exact, method = fallback, True, "bvls"
                status = f"{status}; solved by bounded-variable least squares in the tensions"
            elif not solved:
                n = self.model.n_tendons
                nan = np.full(n, np.nan)
                return ConstrainedSolution(q, nan, nan.copy(), np.full(q.size, np.nan), (), (), math.nan, False,
                                           status, iterations, method)
        tensions = self._H @ x
        y = x * _UNIT
        configuration = self.model.forward_matrix @ y
        active_t = tuple(f"{self._names[j]} min" for j in np.flatnonzero(tensions <= self.min_tension +
                                                                          BOUND_TOLERANCE)) + \
            tuple(f"{self._names[j]} max" for j in np.flatnonzero(tensions >= self.tension_limit - BOUND_TOLERANCE))
        lower, upper = self.displacement_limits
        active_y = tuple(f"{self._names[j]} lower" for j in np.flatnonzero(y <= lower + 1e-12)) + \
            tuple(f"{self._names[j]} upper" for j in np.flatnonzero(y >= upper - 1e-12))
        return ConstrainedSolution(q, y, tensions, configuration, active_t, active_y,
                                   weighted_error(self.weights, configuration, q),
                                   exact or info.status_val == osqp.SolverStatus.OSQP_SOLVED, status, iterations,
                                   method)


    @property
    def regularization_weight(self) -> float:
        """``eps`` of the objective as written in the module docstring, with ``y`` in metres [goal units^2 / m^2]."""
        return self._eps / (self._objective_scale * _UNIT ** 2)

    def _bounded_least_squares(self, q: np.ndarray) -> np.ndarray | None:
        """The QP in the tensions ``tau = C_m^-1 y``, a box: Stark-Parker BVLS (scipy), for when OSQP stalls.

        ``y = C_m tau``; the objective is a least-squares one in ``tau``
        (``[W^1/2 A C_m; eps^1/2 C_m] tau ~ [W^1/2 q*; 0]``), whose bounds are
        the tension bounds alone. The displacement limits are checked after:
        None if the answer breaks one (then only OSQP can say).
        """
        C = self.model.compliance_matrix * (1.0 / _UNIT)  # mm per N
        root_w = np.sqrt(self.weights)
        rows = np.vstack([root_w[:, None] * (self._A @ C), math.sqrt(self._eps / self._objective_scale) * C])
        rhs = np.concatenate([root_w * q, np.zeros(C.shape[0])])
        upper = self.tension_limit if math.isfinite(self.tension_limit) else np.inf
        result = scipy.optimize.lsq_linear(rows, rhs, bounds=(self.min_tension, upper), method="bvls",
                                           tol=1e-14, lsmr_tol=None)
        if not result.success:
            return None
        x = C @ result.x
        return x if self._feasible(x) else None

    def _feasible(self, x: np.ndarray) -> bool:
        """Every tension within its bounds (BOUND_TOLERANCE) and every displacement within its limits."""
        tensions = self._H @ x
        y = x * _UNIT
        lower, upper = self.displacement_limits
        return bool((tensions >= self.min_tension - BOUND_TOLERANCE).all()
                    and (tensions <= self.tension_limit + BOUND_TOLERANCE).all()
                    and (y >= lower - 1e-12).all() and (y <= upper + 1e-12).all())

    def _exact(self, x: np.ndarray, dual: np.ndarray, linear: np.ndarray) -> tuple[np.ndarray, bool]:
        """OSQP's answer made exact on its active set (the KKT system of the bounds it holds), if that is optimal.

        ADMM meets the bounds only to its tolerance; a tension a hair below
        ``min_tension`` would be a lie of "every tendon taut". The active set
        is read from the dual signs (negative: a lower bound, positive: an
        upper one). Returns the refined point and True when it satisfies every
        bound and its multipliers keep their signs (then it is the QP's exact
        minimiser, whatever ADMM's status said), else ADMM's point and False.
        """
        n = x.size
        scale = 1e-6 * (1.0 + float(np.abs(linear).max()))
        lower, upper = dual < -scale, dual > scale
        active = np.flatnonzero(lower | upper)
        K = np.zeros((n + active.size, n + active.size))
        K[:n, :n] = self._P
        K[:n, n:] = self._C[active].T
        K[n:, :n] = self._C[active]
        rhs = np.concatenate([-linear, np.where(lower, self._l, self._u)[active]])
        try:
            solution = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:  # dependent active rows: keep ADMM's answer
            return x, False
        refined, multipliers = solution[:n], solution[n:]
        signs = np.where(lower[active], multipliers <= scale, multipliers >= -scale)
        if self._feasible(refined) and signs.all():
            return refined, True
        return x, False

def weighted_error(weights: np.ndarray, configuration: np.ndarray, goal: np.ndarray) -> float:
    """``||W^1/2 (q - q*)||`` of a reached configuration against the goal (units of the goal)."""
    return float(np.sqrt(np.sum(np.asarray(weights) * (np.asarray(configuration) - np.asarray(goal)) ** 2)))


