"""Task-space inverse: a tip goal (position, optionally tangent) -> a taut tendon command.

Over the tendon displacements ``y`` (every tendon taut, so ``q = A y``, eq. 5)::

    minimise   ||p(A y) - p*||^2 + w_t^2 ||t(A y) - t*||^2
    subject to tau_min <= C_m^-1 y <= tau_max        (eq. 4: tensions)
               y_min <= y <= y_max                    (displacement limits)
               |kappa_i| <= curvature_limit, |strain_i| <= axial_strain_limit   (of A y, every
               section)

``p``, ``t``: the constant-curvature tip position and tangent
(:func:`~catheter_control.model.tip.tip_kinematics`, analytic Jacobian).
Levenberg–Marquardt with the bounds inside: each step ``d`` solves the bounded
QP ``min ||r + J d||^2 + lambda ||d||^2`` with ``y + d`` feasible (OSQP, set up
once per catheter with a dense pattern, then ``update(Px, q, l, u)``). The
damping ``lambda ||d||^2`` is the only regularisation: it is a proximal term
around the current iterate that vanishes at convergence (``d -> 0``), so it does
not bias the reached tip. Redundancy is resolved towards the start (by default
the last solution, i.e. the current command): from there every step is the
smallest one that reduces the error, so nearby goals give nearby commands and
no jump between equivalent solutions. ``|kappa| <= curvature_limit`` (a disc)
is imposed as an inscribed 16-gon (within 2 % of the disc).

An unreachable goal returns the closest tip the iteration finds: a local
minimum of the bounded problem (the best of the start and a few restarts:
pre-tension, and each tendon pulled alone), with ``reachable`` False and a
``reason`` naming the bounds that hold it. Work is in millimetres (``y`` [mm],
residual [mm]) so that the QP's entries are of order one.

Commands are encoder displacements: ``y`` above is the model's, the command
the drive gets is ``y + tendon_zero_offsets``, and the displacement limits
bound the command (shifted per tendon into the model,
:meth:`~catheter_control.model.beam.BeamConfigurationModel.model_displacement_limits`);
``start`` is an encoder value too. Equal with the default zero offsets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from ..model.beam import BeamConfigurationModel
from ..model.checks import as_vector, instance, positive_integer
from ..model.constrained import DISPLACEMENT_BOUND_WORDS, TENSION_BOUND_WORDS, active_bounds
from ..model.schema import ParameterSpec, Schema
from ..model.tip import tip_kinematics

TASK_SPACE_SCHEMA: Schema = (
    ParameterSpec(
        "tip_tangent_weight",
        "double",
        "tip goals: weight of the tip tangent error against the position "
        "error; 0 = position only",
        "m/rad",
        0.0,
        10.0,
        read_only=False,
    ),
    ParameterSpec(
        "tip_tolerance",
        "double",
        "tip goals: a goal reached within this is reached",
        "m",
        1e-9,
        0.01,
        read_only=False,
    ),
    ParameterSpec(
        "tip_max_iterations",
        "integer",
        "tip goals: largest number of Levenberg-Marquardt iterations",
        "",
        1,
        10000,
        read_only=False,
    ),
)
TASK_SPACE_DEFAULTS: dict = {
    "tip_tangent_weight": 0.0,
    "tip_tolerance": 1e-5,
    "tip_max_iterations": 50,
}

_UNIT = 1e-3  # [m] per internal unit: displacements and residuals in mm
_POLYGON = 16  # sides of the polygon inscribed in the curvature disc
# QP bounds tightened by this relative margin: OSQP's tolerance stays inside the true bounds
_MARGIN = 1e-6
_ACTIVE = 1e-5  # a bound is reported active within this relative distance
# relative cost reduction of two accepted steps in a row below which the iteration is stationary
_FTOL = 1e-5


@dataclass(frozen=True)
class TipSolution:
    """A task-space goal and the taut command that reaches it (or comes closest).

    Attributes: ``goal_position`` (3,) [m]; ``goal_tangent`` (3,) unit or None;
    ``configuration`` (3m,) ``= A y``; ``displacements`` (n,) [m], the command (encoder values);
    ``tensions`` (n,) [N], within the bounds; ``tip_position`` (3,) [m] and ``tip_tangent``
    (3,) of ``configuration``; ``position_error`` [m] and ``tangent_error``
    [rad] (NaN without a goal tangent); ``reachable``: reached within the
    tolerance (position and, with a tangent weight, ``w_t * tangent_error``);
    ``converged``: reached or at a stationary point (False: out of iterations);
    ``iterations``; ``tension_bounds_active`` (``"tendon_2 min"``),
    ``displacement_bounds_active`` (``"tendon_1 upper"``),
    ``curvature_limits_active`` (``"section_2 curvature"``, ``"section_1 axial strain"``);
    ``reason``: empty when reached, else what limits the tip.
    """

    goal_position: np.ndarray
    goal_tangent: np.ndarray | None
    configuration: np.ndarray
    displacements: np.ndarray
    tensions: np.ndarray
    tip_position: np.ndarray
    tip_tangent: np.ndarray
    position_error: float
    tangent_error: float
    reachable: bool
    converged: bool
    iterations: int
    tension_bounds_active: tuple[str, ...]
    displacement_bounds_active: tuple[str, ...]
    curvature_limits_active: tuple[str, ...]
    reason: str


def _bound(name: str, value: object, unit: str, low: float = -math.inf) -> float:
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, float, np.integer, np.floating))
        or math.isnan(value)
        or value < low
    ):
        raise ValueError(f"{name}: expected a number >= {low} [{unit}] (inf: none), got {value!r}")
    return float(value)


class TipInverse:
    """Tip goal -> taut tendon command; the OSQP step problem set up once per catheter (module
    docstring).

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    min_tension, tension_limit : float
        ``tau_min`` (>= 0) and ``tau_max`` (> tau_min, inf: none) [N].
    displacement_limits : (float, float)
        ``(y_min, y_max)`` [m] of every tendon's command (encoder value).
    curvature_limit : float
        Largest ``|kappa|`` of a section [1/m].
    tangent_weight : float
        ``w_t`` [m/rad]: 0 = position only.
    tolerance : float
        A goal within this [m] (and ``w_t`` times the tangent error) is reached.
    max_iterations : int
        Levenberg–Marquardt iterations per start.
    axial_strain_limit : float
        Largest ``|axial strain|`` of a section [-].

    Raises
    ------
    ValueError
        On a bad argument, or bounds that no command meets on this catheter.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        min_tension: float = 0.2,
        tension_limit: float = 20.0,
        displacement_limits: tuple[float, float] = (-0.005, 0.02),
        curvature_limit: float = 100.0,
        tangent_weight: float = 0.0,
        tolerance: float = 1e-5,
        max_iterations: int = 50,
        axial_strain_limit: float = 0.2,
    ) -> None:
        self.model = instance("model", model, BeamConfigurationModel)
        self.min_tension = _bound("min_tension", min_tension, "N", 0.0)
        if not math.isfinite(self.min_tension):
            raise ValueError(
                f"min_tension: expected a finite tension >= 0 [N], got {min_tension!r}"
            )
        self.tension_limit = _bound("tension_limit", tension_limit, "N", self.min_tension)
        if self.tension_limit <= self.min_tension:
            raise ValueError(
                f"tension_limit: expected > min_tension {self.min_tension} [N], got "
                f"{tension_limit!r}"
            )
        try:
            lower, upper = (_bound("displacement_limits", v, "m") for v in displacement_limits)
        except TypeError:
            raise ValueError(
                f"displacement_limits: expected (lower, upper) [m], got {displacement_limits!r}"
            ) from None
        if not lower < upper:
            raise ValueError(
                f"displacement_limits: expected lower < upper [m], got {displacement_limits!r}"
            )
        self.displacement_limits = (lower, upper)
        self.curvature_limit = _bound("curvature_limit", curvature_limit, "1/m", 0.0)
        self.axial_strain_limit = _bound("axial_strain_limit", axial_strain_limit, "-", 0.0)
        self.tangent_weight = _bound("tangent_weight", tangent_weight, "m/rad", 0.0)
        if not math.isfinite(self.tangent_weight):
            raise ValueError(
                f"tangent_weight: expected a finite weight >= 0 [m/rad], got {tangent_weight!r}"
            )
        self.tolerance = _bound("tolerance", tolerance, "m", 0.0)
        if not 0.0 < self.tolerance < math.inf:
            raise ValueError(f"tolerance: expected a finite tolerance > 0 [m], got {tolerance!r}")
        self.max_iterations = positive_integer("max_iterations", max_iterations)

        n = model.n_tendons
        self._names = model.tendon_names
        self._build_constraints(model, lower, upper)
        self._setup_qp(n)
        self._last: np.ndarray | None = None
        # pre-tension (every tendon at min_tension), made feasible: the default start a hair above
        # the floor: strictly inside the tightened tension bounds, so no QP is needed to start from
        # it (on an ill-conditioned C_m, e.g. inextensible tendons, that projection QP is what
        # fails)
        rest = (
            model.compliance_matrix
            @ np.full(n, self.min_tension + 10.0 * _MARGIN * (1.0 + self.min_tension))
            / _UNIT
        )
        self._rest = self._project(rest)
        if self._rest is None:
            raise ValueError(
                f"bounds: no command keeps every tension in [{self.min_tension:g}, "
                f"{self.tension_limit:g}] N with "
                f"displacements in [{lower:g}, {upper:g}] m, |kappa| <= {self.curvature_limit:g} "
                "1/m and |axial "
                f"strain| <= {self.axial_strain_limit:g} on this catheter (pre-tension alone "
                "needs commands "
                f"up to {(rest * _UNIT + model.tendon_zero_offsets).max():.4g} m)"
            )
        self._make_restarts(model)

    def _build_constraints(
        self, model: BeamConfigurationModel, lower: float, upper: float
    ) -> None:
        """The QP's constraint rows ``lo <= C y <= hi`` (y in mm): tensions, displacements, each
        section's curvature polygon and axial strain; ``_lo``, ``_hi`` tightened by ``_MARGIN`` and
        clipped to OSQP's infinity."""
        m, n = model.n_sections, model.n_tendons
        self._A = model.forward_matrix * _UNIT  # configuration per mm
        H = model.tension_stiffness_matrix * _UNIT  # N per mm
        angles = np.arange(_POLYGON // 2) * (2 * np.pi / _POLYGON)
        # the limits bound the commands (encoder values); in the model's y they shift by the zero
        # offsets
        y_lower, y_upper = model.model_displacement_limits(lower, upper)
        blocks, lo, hi, self._rows = (
            [H, np.eye(n)],
            [np.full(n, self.min_tension), y_lower / _UNIT],
            [np.full(n, self.tension_limit), y_upper / _UNIT],
            [],
        )
        edge = self.curvature_limit * math.cos(math.pi / _POLYGON)
        for i in range(m):  # n_k . (kappa_x, kappa_z) within +-edge, and the strain
            kx, kz, strain = self._A[3 * i], self._A[3 * i + 1], self._A[3 * i + 2]
            blocks += [np.cos(angles)[:, None] * kx + np.sin(angles)[:, None] * kz, strain[None]]
            lo += [np.full(angles.size, -edge), [-self.axial_strain_limit]]
            hi += [np.full(angles.size, edge), [self.axial_strain_limit]]
            self._rows += [f"section_{i} curvature"] * angles.size + [f"section_{i} axial strain"]
        self._C = np.vstack(blocks)
        lo, hi = np.concatenate(lo), np.concatenate(hi)
        self._lo_true, self._hi_true = lo, hi
        big = 1e30  # OSQP's infinity
        self._lo = np.maximum(lo + _MARGIN * (1.0 + np.abs(lo)), -big)
        self._hi = np.minimum(hi - _MARGIN * (1.0 + np.abs(hi)), big)
        self._lo = np.where(np.isfinite(lo), self._lo, -big)
        self._hi = np.where(np.isfinite(hi), self._hi, big)

    def _setup_qp(self, n: int) -> None:
        """The OSQP problem over the ``n`` displacements, with a dense P pattern (any ``J^T J``
        fits)."""
        # dense upper-triangular pattern for P (explicit zeros kept), so that update(Px=...) takes
        # any J^T J
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC: column by column
        self._pattern = (rows[order], cols[order])
        indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
        P0 = sp.csc_matrix(
            (np.where(rows[order] == cols[order], 1.0, 0.0), rows[order], indptr), shape=(n, n)
        )
        self._qp = osqp.OSQP()
        self._qp.setup(
            P=P0,
            q=np.zeros(n),
            A=sp.csc_matrix(self._C),
            l=self._lo,
            u=self._hi,
            eps_abs=1e-9,
            eps_rel=1e-9,
            eps_prim_inf=1e-9,
            eps_dual_inf=1e-9,
            max_iter=4000,
            polishing=False,
            warm_starting=True,
            verbose=False,
        )

    def _make_restarts(self, model: BeamConfigurationModel) -> None:
        """Starts for unreachable goals (``_restarts``): each tendon pulled alone, projected onto
        the bounds."""
        m, n = model.n_sections, model.n_tendons
        # each tendon pulled alone towards half the curvature limit
        per_newton = np.abs(
            (model.coupling_matrix / np.diag(model.manipulator_stiffness)[:, None]).T.reshape(
                n, m, 3
            )[:, :, :2]
        ).max(axis=(1, 2))  # |kappa| per N (eq. 2)
        self._restarts = []
        for j in range(n):
            tau = np.full(n, self.min_tension)
            tau[j] = min(
                self.min_tension + 0.5 * self.curvature_limit / max(per_newton[j], 1e-300),
                0.5 * (self.min_tension + min(self.tension_limit, 1e6)),
            )
            point = self._project(model.compliance_matrix @ tau / _UNIT)
            if point is not None:
                self._restarts.append(point)

    # ------------------------------------------------------------------ API
    def reset(self) -> None:
        """Forget the last solution: the next goal without ``start`` starts from pre-tension."""
        self._last = None

    def solve(
        self, position: object, tangent: object | None = None, start: object | None = None
    ) -> TipSolution:
        """The taut command whose tip reaches ``position`` [m] (and ``tangent``, with
        ``tangent_weight`` > 0).

        Parameters
        ----------
        position : array_like, shape (3,)
            Tip goal in ``catheter_base`` [m].
        tangent : array_like, shape (3,), optional
            Tip direction goal (any non-zero length); pursued only when ``tangent_weight`` > 0.
        start : array_like, shape (n,), optional
            Command (encoder displacements) [m] to start from and stay near; default the last
            solution, else pre-tension.

        Raises
        ------
        ValueError
            On a position, tangent or start of the wrong shape, not finite, or a zero tangent.
            Never for an unreachable goal (``reachable`` False, ``reason``).
        """
        goal = as_vector("position", position, 3, unit="m")
        goal_t = None
        if tangent is not None:
            goal_t = as_vector("tangent", tangent, 3)
            norm = float(np.linalg.norm(goal_t))
            if not norm > 1e-12:
                raise ValueError(
                    f"tangent: expected a non-zero direction vector, got {goal_t.tolist()}"
                )
            goal_t = goal_t / norm
        weight = self.tangent_weight if goal_t is not None else 0.0
        if start is not None:
            x0 = (
                self.model.model_displacements(
                    self.model.check_displacements(start, "start"), "start"
                )
                / _UNIT
            )
        else:
            x0 = self._last if self._last is not None else self._rest
        x = self._project(x0)
        x = self._rest if x is None else x
        best = self._descend(x, goal, goal_t, weight)
        if not best[3]:  # unreachable from here: is there a better local minimum?
            for point in [self._rest] + self._restarts:
                if np.array_equal(point, x):
                    continue  # the start already tried
                trial = self._descend(point, goal, goal_t, weight)
                if trial[1] < best[1] * (1.0 - 1e-6) - 1e-12:
                    best = (trial[0], trial[1], best[2] + trial[2], trial[3], trial[4])
                else:
                    best = best[:2] + (best[2] + trial[2],) + best[3:]
        x, _, iterations, reached, stationary = best
        self._last = x
        return self._solution(x, goal, goal_t, weight, iterations, reached, reached or stationary)

    def workspace_limits(self) -> list[str]:
        """Each section whose tendons (they only pull) bend it into a cone of directions only,
        described.

        Direction of bending by tendon ``j`` in section ``i`` is its location ``(d_x, d_z)`` (eqs.
        2, 10); angles from +x towards +z in the section's frame.
        """
        out = []
        for i in range(self.model.n_sections):
            tendons = [
                (t.name, t.location[i]) for t in self.model.parameters.tendons if t.section >= i
            ]
            angles = sorted(
                (math.degrees(math.atan2(d[1], d[0])) % 360.0, name)
                for name, d in tendons
                if np.hypot(*d) > 0
            )
            if not angles:
                out.append(f"section {i} has no tendon with a moment arm: it does not bend")
                continue
            values = [a for a, _ in angles]
            gaps = [
                (values[(k + 1) % len(values)] - values[k]) % 360.0 or 360.0
                for k in range(len(values))
            ]
            k = int(np.argmax(gaps))
            if gaps[k] >= 180.0:  # all arms in a half plane: positive tensions span only a cone
                first, last = values[(k + 1) % len(values)], values[k]
                names = ", ".join(f"{name} at {a:.0f} deg" for a, name in angles)
                out.append(
                    f"section {i} bends only towards {first:.0f}..{last:.0f} deg "
                    f"({_axis(first)}..{_axis(last)}; tendons only pull: {names})"
                )
        return out

    # ------------------------------------------------------------ internals
    def _residual(
        self,
        x: np.ndarray,
        goal: np.ndarray,
        goal_t: np.ndarray | None,
        weight: float,
        jacobian: bool = True,
    ):
        kin = tip_kinematics(self.model, self._A @ x, jacobian)
        r = (kin.position - goal) / _UNIT
        J = kin.position_jacobian @ self._A / _UNIT if jacobian else None
        if weight > 0:
            r = np.concatenate([r, weight * (kin.tangent - goal_t) / _UNIT])
            if jacobian:
                J = np.vstack([J, weight * (kin.tangent_jacobian @ self._A) / _UNIT])
        return r, J, kin

    def _reached(self, kin, goal, goal_t, weight) -> bool:
        if np.linalg.norm(kin.position - goal) > self.tolerance:
            return False
        return weight == 0 or weight * _angle(kin.tangent, goal_t) <= self.tolerance

    def _feasible(self, x: np.ndarray) -> bool:
        c = self._C @ x
        return bool((c >= self._lo_true).all() and (c <= self._hi_true).all())

    def _step(self, P: np.ndarray, q: np.ndarray, x: np.ndarray) -> np.ndarray | None:
        """The QP step ``d``: min 1/2 d^T P d + q^T d with ``x + d`` within the (tightened)
        bounds."""
        c = self._C @ x
        self._qp.update(Px=P[self._pattern], q=q, l=self._lo - c, u=self._hi - c)
        self._qp.warm_start(
            x=np.zeros(x.size)
        )  # from d = 0: no component the objective does not ask for
        result = self._qp.solve(raise_error=False)
        if result.x is None or result.info.status_val not in (
            osqp.SolverStatus.OSQP_SOLVED,
            osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
        ):
            return None
        return np.asarray(result.x, dtype=float)

    def _project(self, x: np.ndarray) -> np.ndarray | None:
        """The feasible point nearest ``x`` (x itself if feasible), None if the bounds admit
        none."""
        if self._feasible(x):
            return x.copy()
        d = self._step(2.0 * np.eye(x.size), np.zeros(x.size), x)
        return None if d is None or not self._feasible(x + d) else x + d

    def _descend(self, x: np.ndarray, goal, goal_t, weight):
        """Levenberg–Marquardt from feasible ``x``: (x, cost [mm^2], iterations, reached,
        stationary)."""
        r, J, kin = self._residual(x, goal, goal_t, weight)
        cost = float(r @ r)
        lam, nu, creeping = None, 2.0, 0
        for k in range(self.max_iterations + 1):
            if self._reached(kin, goal, goal_t, weight):
                return x, cost, k, True, True
            if k == self.max_iterations:
                break
            G = J.T @ J
            scale = max(float(np.diag(G).max()), 1e-12)
            if lam is None:
                lam = (
                    1e-6 * scale
                )  # nearly Gauss-Newton: the ratio test raises it where the model is poor
            lam = max(lam, 1e-9 * scale)
            d = self._step(
                (2.0 / scale) * (G + lam * np.eye(x.size)), (2.0 / scale) * (J.T @ r), x
            )
            if d is None:  # the step QP failed: damp harder
                lam, nu = lam * nu, 2.0 * nu
                continue
            predicted = cost - float(np.sum((r + J @ d) ** 2))
            if predicted <= 1e-12 * max(cost, 1e-9) or np.abs(d).max() <= 1e-9:
                return (
                    x,
                    cost,
                    k,
                    False,
                    True,
                )  # no step can reduce the error: a (bounded) local minimum
            trial = x + d
            if not self._feasible(trial):  # beyond OSQP's tolerance: damp and retry
                lam, nu = lam * nu, 2.0 * nu
                continue
            r_new, J_new, kin_new = self._residual(trial, goal, goal_t, weight)
            cost_new = float(r_new @ r_new)
            rho = (cost - cost_new) / predicted
            if rho > 1e-4:  # accept; Nielsen's update of the damping
                progress = cost - cost_new
                x, r, J, kin, cost = trial, r_new, J_new, kin_new, cost_new
                creeping = creeping + 1 if progress <= _FTOL * cost else 0
                if creeping >= 2:
                    # two accepted steps in a row gain next to nothing: stationary (scipy's ftol
                    # test); a far, unreachable goal's large residual makes Gauss-Newton creep
                    # there for ever otherwise
                    return x, cost, k + 1, self._reached(kin, goal, goal_t, weight), True
                lam, nu = lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), 2.0
            else:
                lam, nu = lam * nu, 2.0 * nu
        return x, cost, self.max_iterations, False, False

    def _solution(self, x, goal, goal_t, weight, iterations, reached, converged) -> TipSolution:
        y = x * _UNIT
        q = self.model.forward_matrix @ y
        tensions = self.model.tension_stiffness_matrix @ y
        command = y + self.model.tendon_zero_offsets  # what the drive is told: the encoder value
        kin = tip_kinematics(self.model, q, jacobian=False)
        c = self._C @ x
        span = _ACTIVE * (1.0 + np.abs(np.where(np.isfinite(self._lo_true), self._lo_true, 0.0)))
        low = c <= self._lo_true + span
        high = c >= self._hi_true - _ACTIVE * (
            1.0 + np.abs(np.where(np.isfinite(self._hi_true), self._hi_true, 0))
        )
        n = self.model.n_tendons
        t_active = active_bounds(self._names, low[:n], high[:n], TENSION_BOUND_WORDS)
        y_active = active_bounds(
            self._names, low[n : 2 * n], high[n : 2 * n], DISPLACEMENT_BOUND_WORDS
        )
        k_active = tuple(
            dict.fromkeys(
                self._rows[k - 2 * n] for k in np.flatnonzero((low | high)[2 * n :]) + 2 * n
            )
        )
        error = float(np.linalg.norm(kin.position - goal))
        angle = _angle(kin.tangent, goal_t) if goal_t is not None else math.nan
        reason = (
            ""
            if reached
            else self._reason(
                error, angle, weight, tensions, t_active, y_active, k_active, converged, iterations
            )
        )
        return TipSolution(
            goal,
            goal_t,
            q,
            command,
            tensions,
            kin.position,
            kin.tangent.copy(),
            error,
            angle,
            reached,
            converged,
            iterations,
            t_active,
            y_active,
            k_active,
            reason,
        )

    def _reason(
        self, error, angle, weight, tensions, t_active, y_active, k_active, converged, iterations
    ) -> str:
        what = f"closest tip found {error * 1e3:.3g} mm from the goal" + (
            f", tangent {math.degrees(angle):.3g} deg off" if weight > 0 else ""
        )
        if not converged:
            return (
                f"{what}: not converged within tip_max_iterations {self.max_iterations} "
                "from any of "
                f"{2 + len(self._restarts)} starts ({iterations} iterations in all)"
            )
        words = [
            f"{t.split()[0]} at {'min' if t.endswith('min') else 'max'} tension "
            f"{self.min_tension if t.endswith('min') else self.tension_limit:g} N"
            for t in t_active
        ]
        words += [f"{t.split()[0]} at its {t.split()[1]} displacement limit" for t in y_active]
        words += [
            f"{r} at its limit ({self.curvature_limit:g} 1/m)"
            if r.endswith("curvature")
            else f"{r} at its limit {self.axial_strain_limit:g}"
            for r in k_active
        ]
        if not words:
            return (
                f"{what} (a local minimum of the bounded problem); no bound is active: the "
                "goal is beyond "
                f"what the sections' arcs reach"
            )
        text = f"{what} (a local minimum of the bounded problem); limited by " + ", ".join(words)
        if t_active and any(t.endswith("min") for t in t_active):
            cones = self.workspace_limits()
            if cones:
                text += "; workspace: " + "; ".join(cones)
        return text


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between unit vectors [rad], accurate near 0 and pi."""
    return float(math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b)))


def _axis(angle: float) -> str:
    """The axis name of a direction (degrees from +x towards +z) within 20 deg of one, else the
    angle."""
    for value, name in ((0, "+x"), (90, "+z"), (180, "-x"), (270, "-z"), (360, "+x")):
        if abs(angle - value) <= 20.0:
            return name
    return f"{angle:.0f} deg"
