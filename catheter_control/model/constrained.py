"""Tension-constrained inverse kinematics: eq. 9's weighted least squares with every tendon kept
taut (OSQP).

The paper's inverse (eq. 9) may ask a tendon to push; the tendon goes slack
and the catheter reaches something else (Fig. 8: the proximal section bends
~3° although commanded straight). This inverse solves instead

    minimise   ||W^1/2 (A y - q*)||^2 + eps ||y||^2
    subject to tau_min <= C_m^-1 y <= tau_max,   y_min <= y <= y_max

(eq. 5 for ``A``, eq. 4 for ``C_m``). ``y`` is the model displacement; the
displacement limits bound the command the drive gets, the encoder value
``y + tendon_zero_offsets``, so in the model they are shifted per tendon
(:meth:`~catheter_control.model.beam.BeamConfigurationModel.model_displacement_limits`),
and the returned command is the encoder value. Every command it returns keeps every
tendon at or above ``tau_min`` >= 0, so no tendon is slack and the slack-aware
model (eq. 8) predicts exactly ``A y``. With ``tau_min = 0`` and bounds that
do not bind, a slack-aware outcome of any command is itself a feasible taut
command, so its weighted configuration error is never worse than that of
eq. 9's slack-aware prediction (up to the ``eps`` term); when eq. 9's own
tensions are feasible it is eq. 9's answer (up to ``eps``).

The QP is set up once per catheter (OSQP, warm-started, polished: the active
tension bounds are solved exactly), in millimetres so that its entries are of
order one; only the linear term changes per goal.

Warm active set. A stream of nearby goals keeps the same bounds active, and
for a given active set the KKT system is linear: its solution is an affine
function of the goal, factorised once per active set and cached. Each call
first solves the previous call's active set exactly for the new goal (a few
small matrix-vector products); when the answer meets every bound and its
multipliers keep their signs it *is* the QP's unique minimiser (the QP is
strictly convex), and OSQP is not run. Otherwise up to
``ACTIVE_SET_STEPS - 1`` primal-dual active-set steps (drop bounds whose
multipliers have the wrong sign, add the bounds the point breaks) are tried,
each checked the same way, before OSQP answers. A fresh solver starts from no
active bound (eq. 9's own answer, regularised).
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
#: Active sets tried exactly per call (the previous one, then primal-dual steps from it) before
#: OSQP runs.
ACTIVE_SET_STEPS = 3
#: A guessed active set counts as optimal when no multiplier has the wrong sign by more than this,
#: relative to the linear term; stricter than OSQP's refinement (1e-6), since a guess from history
#: may be a degenerate one.
MULTIPLIER_TOLERANCE = 1e-9
#: Active sets whose KKT factorisation is kept per solver (3^(2n) exist; a stream visits a few).
FACTOR_CACHE_SIZE = 512
#: Constraint states in an active-set key: free, on its lower bound, on its upper bound.
_FREE, _LOWER, _UPPER = 0, 1, 2


#: How a tendon on its tension bounds / displacement limits is named in ``*_bounds_active``
#: (``"tendon_2 min"``).
TENSION_BOUND_WORDS = ("min", "max")
DISPLACEMENT_BOUND_WORDS = ("lower", "upper")


def active_bounds(names, at_lower, at_upper, words: tuple[str, str]) -> tuple[str, ...]:
    """``"<tendon> <word>"`` for every tendon on its lower bound, then every one on its upper
    bound.

    The one spelling of the active bounds of a taut command, read by the commander (a ``" max"``
    tension bound is saturation) and the task-space inverse's reasons.
    """
    return tuple(
        [f"{names[j]} {words[0]}" for j, on in enumerate(at_lower) if on]
        + [f"{names[j]} {words[1]}" for j, on in enumerate(at_upper) if on]
    )


def bound_rows(names, tension_bounds_active, displacement_bounds_active) -> np.ndarray:
    """Which rows of ``[C_m^-1 y; y]`` (tensions, then displacements; ``names`` order) sit on a
    bound, from the
    names :func:`active_bounds` gives: the mask tip feedback holds rows by (``realize``'s
    ``on_bound``)."""
    tensions, displacements = set(tension_bounds_active), set(displacement_bounds_active)
    return np.array(
        [any(f"{n} {w}" in tensions for w in TENSION_BOUND_WORDS) for n in names]
        + [any(f"{n} {w}" in displacements for w in DISPLACEMENT_BOUND_WORDS) for n in names]
    )


class ConstrainedSolution:
    """A tension-constrained command for a configuration goal.

    Attributes
    ----------
    goal : ndarray, shape (3m,)
        The configuration asked for.
    displacements : ndarray, shape (n,)
        Commanded tendon displacements [m] as the drive's encoders count them (model ``y`` plus the
        tendon zero offsets), within the displacement limits.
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
        What answered: ``"active_set"`` (an active set solved exactly and
        checked optimal, OSQP not run: the previous call's, or a few
        primal-dual steps from it), ``"osqp"``, or ``"bvls"`` when OSQP did
        not converge and the bounded-variable least squares in the tensions
        answered (checked).
    """

    def __init__(
        self,
        goal,
        displacements,
        tensions,
        configuration,
        tension_bounds_active,
        displacement_bounds_active,
        weighted_error,
        converged,
        status,
        iterations,
        method="osqp",
    ) -> None:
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
        return (
            f"ConstrainedSolution(displacements={self.displacements!r}, "
            f"tensions={self.tensions!r}, "
            f"tension_bounds_active={self.tension_bounds_active!r}, converged={self.converged!r})"
        )


def _check_tensions(min_tension: object, tension_limit: object) -> None:
    """Check the tension bounds ``0 <= tau_min < tau_max`` [N] (``tau_max`` may be inf).

    Raises
    ------
    ValueError
        Naming the bound, its value and what was expected.
    """
    if (
        isinstance(min_tension, bool)
        or not isinstance(min_tension, (int, float))
        or not (math.isfinite(min_tension) and min_tension >= 0)
    ):
        raise ValueError(f"min_tension: expected a finite tension >= 0 [N], got {min_tension!r}")
    if (
        isinstance(tension_limit, bool)
        or not isinstance(tension_limit, (int, float))
        or math.isnan(tension_limit)
        or tension_limit <= min_tension
    ):
        raise ValueError(
            f"tension_limit: expected a tension > min_tension {min_tension} [N] (inf: none), "
            f"got {tension_limit!r}"
        )


def _check_displacement_limits(displacement_limits: tuple[float, float]) -> tuple[float, float]:
    """The displacement limits ``(y_min, y_max)`` [m] as floats, checked ``y_min < y_max``.

    Raises
    ------
    ValueError
        If a limit is NaN or they are not in increasing order.
    """
    lower, upper = (float(v) for v in displacement_limits)
    if math.isnan(lower) or math.isnan(upper) or not lower < upper:
        raise ValueError(
            f"displacement_limits: expected (lower, upper) with lower < upper [m], "
            f"got {displacement_limits!r}"
        )
    return lower, upper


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
        ``(y_min, y_max)`` [m] of every tendon's command (encoder value; ``-inf``/``inf`` for
        none).
    regularization : float
        ``eps`` relative to the largest eigenvalue of ``A^T W A`` (> 0): picks
        the smallest command among equally good ones.
    eps : float
        OSQP's absolute and relative tolerance (the answer is then polished).
    reuse_active_set : bool
        Try the previous call's active set (solved exactly, checked optimal)
        before OSQP (module docstring; default True). False: OSQP every call.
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
        reuse_active_set: bool = True,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        w = (
            default_weights(model)
            if weights is None
            else as_vector("weights", weights, model.configuration_size)
        )
        if (w < 0).any() or not w.any():
            raise ValueError(f"weights: expected values >= 0, not all zero, got {w.tolist()}")
        self.weights = w
        _check_tensions(min_tension, tension_limit)
        lower, upper = _check_displacement_limits(displacement_limits)
        self.min_tension, self.tension_limit = float(min_tension), float(tension_limit)
        self.displacement_limits = (lower, upper)
        positive_number("regularization", regularization)
        n = model.n_tendons
        A = model.forward_matrix * _UNIT  # [1/m or -] per mm
        H = model.tension_stiffness_matrix * _UNIT  # [N] per mm
        self._A = A
        self._WA = w[:, None] * A
        G = A.T @ self._WA
        # the objective divided by the largest eigenvalue of A^T W A (same minimiser): P of order
        # one, which OSQP's infeasibility detection needs on weakly actuated catheters
        self._objective_scale = 1.0 / max(float(np.linalg.eigvalsh(G).max()), np.finfo(float).tiny)
        G = G * self._objective_scale
        self._eps = regularization
        self._H = H
        self._names = np.array(model.tendon_names, dtype=object)
        big = osqp.constant("OSQP_INFTY") if hasattr(osqp, "constant") else 1e30
        # the limits are on the commands (encoder values): in the model's y they are shifted by the
        # zero offsets
        y_lower, y_upper = model.model_displacement_limits(lower, upper)
        self._offsets = model.tendon_zero_offsets
        self._l = np.concatenate([np.full(n, self.min_tension), y_lower / _UNIT])
        self._u = np.concatenate(
            [np.full(n, min(self.tension_limit, big)), np.minimum(y_upper / _UNIT, big)]
        )
        self._l = np.maximum(self._l, -big)
        self._P = 2.0 * (G + self._eps * np.eye(n))
        self._C = np.vstack([H, np.eye(n)])  # constraint rows: tensions [N], displacements [mm]
        self.problem = self._osqp_problem(eps)
        self._reuse = bool(reuse_active_set)
        self._B = 2.0 * self._objective_scale * self._WA.T  # -linear = B q
        # per row: [N], [mm]
        self._bound = np.where(np.arange(2 * n) < n, BOUND_TOLERANCE, 1e-12 / _UNIT)
        # the warm path checks C x as R q + r, which differs from H x by rounding: a hair stricter
        # than _feasible, so that what it accepts is feasible as reported
        self._l_check = self._l - 0.999 * self._bound
        self._u_check = self._u + 0.999 * self._bound
        # ADMM's point meets its bounds to about its tolerance, scaled by the bound's size
        self._osqp_bound = 1e3 * eps * (1.0 + np.minimum(np.abs(self._l), np.abs(self._u)))
        # active-set key -> affine KKT solution (or None: singular)
        self._factors: dict[bytes, tuple | None] = {}
        # a fresh solver starts from no active bound
        self._previous = np.zeros(2 * n, dtype=np.int8)

    def _osqp_problem(self, eps: float) -> osqp.OSQP:
        """The OSQP problem of ``P``, ``C`` and the bounds ``l``, ``u``, set up once per catheter.

        Parameters
        ----------
        eps : float
            OSQP's absolute and relative tolerance.
        """
        problem = osqp.OSQP()
        # OSQP's own polishing prints on stdout when nothing is active: the exact active-set step
        # is ours
        problem.setup(
            P=sp.csc_matrix(np.triu(self._P)),
            q=np.zeros(self._P.shape[0]),
            A=sp.csc_matrix(self._C),
            l=self._l,
            u=self._u,
            eps_abs=eps,
            eps_rel=eps,
            eps_prim_inf=1e-12,
            eps_dual_inf=1e-12,
            max_iter=20000,
            polishing=False,
            warm_starting=True,
            verbose=False,
        )
        return problem

    def solve(self, goal: object) -> ConstrainedSolution:
        """The taut command for configuration ``goal`` (3 values per section, SI).

        Raises
        ------
        ValueError
            If ``goal`` is not a finite vector of 3 values per section.
        """
        q = self.model.check_configuration(goal, "goal")
        if self._reuse:
            x = self._active_set(q, self._previous)
            if x is not None:
                return self._solution(q, x, True, "solved (active set, exact)", 0, "active_set")
        linear = -2.0 * self._objective_scale * (self._WA.T @ q)
        self.problem.update(q=linear)
        x, solved, exact, fully, status, iterations, method = self._osqp(q)
        if not exact:
            # OSQP's warm start is the previous goal's iterate, which on degenerate catheters can
            # keep ADMM from converging where a cold start does: one retry from zero before the
            # fallback
            n = self.model.n_tendons
            self.problem.warm_start(x=np.zeros(n), y=np.zeros(2 * n))
            retry = self._osqp(q)
            iterations += retry[5]
            if retry[2] or (retry[1] and not solved):
                x, solved, exact, fully, status, _, method = retry
                status = f"{status} (cold restart)"
        if not (exact or (solved and fully)):
            fallback = self._bounded_least_squares(q)
            if fallback is not None:
                x, exact, method = fallback, True, "bvls"
                status = f"{status}; solved by bounded-variable least squares in the tensions"
            elif not solved:
                n = self.model.n_tendons
                nan = np.full(n, np.nan)
                return ConstrainedSolution(
                    q,
                    nan,
                    nan.copy(),
                    np.full(q.size, np.nan),
                    (),
                    (),
                    math.nan,
                    False,
                    status,
                    iterations,
                    method,
                )
        # the next call starts from the bounds this answer sits on (a guess: verified before it is
        # used)
        self._previous = self._states(x)
        return self._solution(q, x, exact or fully, status, iterations, method)

    def _osqp(self, q: np.ndarray) -> tuple:
        """OSQP on the set-up problem (linear term already updated), made exact where it can be.

        Returns ``(x [mm] or None, solved, exact, fully, status, iterations, method)``: ``solved``
        a point within every bound (BOUND_TOLERANCE), ``exact`` the QP's exact minimiser (checked
        KKT), ``fully`` OSQP's own status was "solved".
        """
        result = self.problem.solve(raise_error=False)
        info = result.info
        status, iterations, method = str(info.status), int(info.iter), "osqp"
        fully = info.status_val == osqp.SolverStatus.OSQP_SOLVED
        solved = result.x is not None and (
            fully or info.status_val == osqp.SolverStatus.OSQP_SOLVED_INACCURATE
        )
        exact, x = False, None
        if solved:
            x, exact = self._exact(
                np.asarray(result.x, dtype=float), np.asarray(result.y, dtype=float), q
            )
            # ADMM meets the bounds to its tolerance only: a command that is not taut within
            # BOUND_TOLERANCE is not given out as one
            solved = self._feasible(x)
            exact = exact and solved
        if not exact and result.x is not None and np.isfinite(result.x).all():
            # ADMM stopped short (or its refinement failed): active-set steps from the bounds its
            # point holds often finish the job exactly, where the fallback may break a displacement
            # limit
            guess = self._states(np.asarray(result.x, dtype=float), self._osqp_bound)
            stepped = self._active_set(q, guess, steps=2 * self.model.n_tendons + ACTIVE_SET_STEPS)
            if stepped is not None:
                x, solved, exact, method = stepped, True, True, "active_set"
                status = f"{status}; solved exactly by active-set steps from OSQP's point"
        return x, solved, exact, fully, status, iterations, method

    def _solution(
        self,
        q: np.ndarray,
        x: np.ndarray,
        converged: bool,
        status: str,
        iterations: int,
        method: str,
    ) -> ConstrainedSolution:
        """The solution for command ``x`` [mm]: tensions, ``A y``, the bounds it sits on."""
        tensions = self._H @ x
        y = x * _UNIT + self._offsets  # the command: encoder value
        configuration = self._A @ x  # A y
        # plain floats: for a handful of tendons, cheaper than numpy masks (this is the hot path)
        t, d, names = tensions.tolist(), y.tolist(), self._names
        t_min, t_max = self.min_tension + BOUND_TOLERANCE, self.tension_limit - BOUND_TOLERANCE
        y_min, y_max = self.displacement_limits[0] + 1e-12, self.displacement_limits[1] - 1e-12
        active_t = active_bounds(
            names, [v <= t_min for v in t], [v >= t_max for v in t], TENSION_BOUND_WORDS
        )
        active_y = active_bounds(
            names, [v <= y_min for v in d], [v >= y_max for v in d], DISPLACEMENT_BOUND_WORDS
        )
        residual = configuration - q
        error = math.sqrt(float(self.weights @ (residual * residual)))
        return ConstrainedSolution(
            q,
            y,
            tensions,
            configuration,
            active_t,
            active_y,
            error,
            converged,
            status,
            iterations,
            method,
        )

    def _states(self, x: np.ndarray, bound: np.ndarray | None = None) -> np.ndarray:
        """Active-set key of a command ``x`` [mm]: the bounds it sits on or breaks, within
        ``bound`` per row
        (default: the tolerances of the reported bounds)."""
        bound = self._bound if bound is None else bound
        g = self._C @ x
        states = np.zeros(g.size, dtype=np.int8)
        states[g <= self._l + bound] = _LOWER
        states[g >= self._u - bound] = _UPPER
        return states

    def _factor(self, states: np.ndarray) -> tuple | None:
        """The KKT solution of active set ``states`` as an affine map of the goal, cached per set.

        With the rows ``C_S`` of the active bounds held at their values
        ``b_S``, the stationarity and activity conditions

            [P    C_S^T] [x ]   [B q]
            [C_S  0    ] [mu] = [b_S]      (B q = -linear term)

        give ``[C x; B q; mu] = R q + r`` (``B q`` sets the multipliers'
        tolerance). Returns ``(R, r, expected multiplier signs, active rows)``,
        or None when the active rows are dependent (more than n, or rank
        deficient): such a set is never a guess. At most FACTOR_CACHE_SIZE
        sets are kept.
        """
        key = states.tobytes()
        if key in self._factors:
            return self._factors[key]
        n = self.model.n_tendons
        active = np.flatnonzero(states)
        k = active.size
        factor = None
        rows = self._C[active]
        if k <= n and (k == 0 or np.linalg.matrix_rank(rows) == k):
            K = np.zeros((n + k, n + k))
            K[:n, :n] = self._P
            K[:n, n:] = rows.T
            K[n:, :n] = rows
            rhs = np.zeros((n + k, self._B.shape[1] + 1))
            rhs[:n, :-1] = self._B
            rhs[n:, -1] = np.where(states[active] == _LOWER, self._l[active], self._u[active])
            try:
                Z = np.linalg.solve(K, rhs)
            except np.linalg.LinAlgError:
                Z = None
            if Z is not None and np.isfinite(Z).all():
                # rows: C x (bounds), B q (the linear term, for the multipliers' tolerance), mu
                R = np.vstack([self._C @ Z[:n, :-1], self._B, Z[n:, :-1]])
                r = np.concatenate([self._C @ Z[:n, -1], np.zeros(n), Z[n:, -1]])
                # lower bounds have multipliers <= 0, upper ones >= 0 (OSQP's sign convention)
                sign = np.where(states[active] == _LOWER, -1.0, 1.0)
                factor = (R, r, sign, active)
        if len(self._factors) < FACTOR_CACHE_SIZE:
            self._factors[key] = factor
        return factor

    def _active_set(
        self, q: np.ndarray, states: np.ndarray, steps: int = ACTIVE_SET_STEPS
    ) -> np.ndarray | None:
        """The exact minimiser for goal ``q`` from active set ``states`` and up to ``steps - 1``
        primal-dual
        steps from it (module docstring), as the command [mm]; None when none of them is
        optimal."""
        n = self.model.n_tendons
        n2 = 2 * n
        for _ in range(steps):
            factor = self._factor(states)
            if factor is None:
                return None
            R, r, sign, active = factor
            v = R @ q + r  # [C x; -linear; mu]: one product
            g, mu = v[:n2], v[n2 + n :]
            tolerance = MULTIPLIER_TOLERANCE * (1.0 + float(np.abs(v[n2 : n2 + n]).max()))
            broken = (g < self._l_check) | (g > self._u_check)
            wrong = sign * mu < -tolerance
            if not (broken.any() or wrong.any()):
                self._previous = states
                return g[n:].copy()  # the identity rows of C: the command itself [mm]
            # a primal-dual step: free the bounds that pull the wrong way, hold the ones broken
            states = states.copy()
            states[active[wrong]] = _FREE
            states[g < self._l_check] = _LOWER
            states[g > self._u_check] = _UPPER
        return None

    @property
    def regularization_weight(self) -> float:
        """``eps`` of the objective as written in the module docstring, with ``y`` in metres [goal
        units^2 / m^2]."""
        return self._eps / (self._objective_scale * _UNIT**2)

    def _bounded_least_squares(self, q: np.ndarray) -> np.ndarray | None:
        """The QP in the tensions ``tau = C_m^-1 y``, a box: Stark-Parker BVLS (scipy), for when
        OSQP stalls.

        ``y = C_m tau``; the objective is a least-squares one in ``tau``
        (``[W^1/2 A C_m; eps^1/2 C_m] tau ~ [W^1/2 q*; 0]``), whose bounds are
        the tension bounds alone. The displacement limits are checked after:
        None if the answer breaks one (then only OSQP can say).
        """
        C = self.model.compliance_matrix * (1.0 / _UNIT)  # mm per N
        root_w = np.sqrt(self.weights)
        rows = np.vstack(
            [root_w[:, None] * (self._A @ C), math.sqrt(self._eps / self._objective_scale) * C]
        )
        rhs = np.concatenate([root_w * q, np.zeros(C.shape[0])])
        upper = self.tension_limit if math.isfinite(self.tension_limit) else np.inf
        result = scipy.optimize.lsq_linear(
            rows, rhs, bounds=(self.min_tension, upper), method="bvls", tol=1e-14, lsmr_tol=None
        )
        if not result.success:
            return None
        x = C @ result.x
        return x if self._feasible(x) else None

    def _feasible(self, x: np.ndarray) -> bool:
        """Every tension within its bounds (BOUND_TOLERANCE) and every displacement within its
        limits."""
        tensions = self._H @ x
        y = x * _UNIT + self._offsets  # the limits are on the commands
        lower, upper = self.displacement_limits
        return bool(
            (tensions >= self.min_tension - BOUND_TOLERANCE).all()
            and (tensions <= self.tension_limit + BOUND_TOLERANCE).all()
            and (y >= lower - 1e-12).all()
            and (y <= upper + 1e-12).all()
        )

    def _exact(self, x: np.ndarray, dual: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, bool]:
        """OSQP's answer made exact on its active set (the KKT system of the bounds it holds), if
        that is optimal.

        ADMM meets the bounds only to its tolerance; a tension a hair below
        ``min_tension`` would be a lie of "every tendon taut". The active set
        is read from the dual signs (negative: a lower bound, positive: an
        upper one) and solved exactly for goal ``q`` (:meth:`_factor`,
        cached). Returns the refined point and True when it satisfies every
        bound and its multipliers keep their signs (then it is the QP's exact
        minimiser, whatever ADMM's status said), else ADMM's point and False.
        """
        n = x.size
        linear = self._B @ q
        scale = 1e-6 * (1.0 + float(np.abs(linear).max()))
        states = np.zeros(dual.size, dtype=np.int8)
        states[dual < -scale] = _LOWER
        states[dual > scale] = _UPPER
        factor = self._factor(states)
        if factor is None:  # dependent active rows: keep ADMM's answer
            return x, False
        R, r, sign, _ = factor
        v = R @ q + r
        refined, multipliers = v[n : 2 * n].copy(), v[3 * n :]
        if self._feasible(refined) and (sign * multipliers >= -scale).all():
            return refined, True
        return x, False


def weighted_error(weights: np.ndarray, configuration: np.ndarray, goal: np.ndarray) -> float:
    """``||W^1/2 (q - q*)||`` of a reached configuration against the goal (units of the goal)."""
    return float(
        np.sqrt(np.sum(np.asarray(weights) * (np.asarray(configuration) - np.asarray(goal)) ** 2))
    )
