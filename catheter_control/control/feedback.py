"""Closed-loop tracking from measurements: integral correction of the configuration reference.

The paper's commands are open loop: the linear model's error (gravity, large
deflections, the shaft's own bending) stays in the tip. These controllers
close the loop around the commander's inverse kinematics. They hold a
*correction* ``c`` in configuration space (3 values per section, SI) and the
commander sends the *reference*

    q_ref = q* + c

to its (tension-constrained) inverse instead of the goal ``q*``. Each accepted
measurement integrates the error:

* :class:`ConfigurationFeedback` (``feedback: configuration``): ``c += k dt
  (q* - q_measured)`` on the weighted entries (``W``'s diagonal > 0) that the
  measurement observes (``configuration_measured`` is NaN where the vision fit
  cannot see, e.g. section 0's axial strain);
* :class:`TipFeedback` (``feedback: tip``): ``c += k dt A (J_p A)^+_damped e_p``
  with ``e_p = p* - p_measured`` (``tip_measured``), ``A`` the forward matrix
  (eq. 5) and ``J_p = dp/dq`` the constant-curvature tip Jacobian
  (:func:`catheter_control.model.tip.tip_kinematics`): the step is a tendon
  displacement change ``dy`` (damped least squares), so ``c`` stays in the
  range of ``A``, i.e. realisable by tendons; optionally with the tip tangent
  weighted by ``tangent_weight`` [m].

Around the integrator (the same for both):

* **bounds**: ``|c_i| <= max_correction`` [1/m] on curvatures,
  ``<= max_strain_correction`` on axial strains;
* **rate limit**: ``|dc_i/dt| <= max_rate`` [1/(m s)] on curvatures (on
  strains scaled by ``max_strain_correction / max_correction``, so that each
  bound takes the same time to cross);
* **anti-windup by back-calculation through the bounded inverse**: the
  commander passes ``realize(reference) -> (reached, saturated)`` (its
  tension-constrained inverse: what the command reaches in the model, and
  whether a limit other than an unused tendon's pre-tension floor binds).
  On the weighted entries the integrator keeps only what the inverse
  *realises* of its step, ``c <- c + (reached(q* + c + dc) - reached(q* + c))``,
  so ``q* + c`` never winds beyond what the bounded inverse can reach: while
  saturated the correction stops growing into the limit and still moves along
  it, and an unreachable goal leaves ``c`` where it was (its own shortfall is
  never integrated), so the loop recovers as soon as the goal is reachable.
  Entries the inverse ignores (weight 0) are frozen while saturated.
  An unused tendon sitting on its ``min_tension`` floor (normal operation with
  pre-tension) does not freeze anything: the realised step is the step;
* **stale measurements**: a measurement older than ``timeout`` [s] (its stamp
  against ``now``), stamped in the future beyond it, or not newer than the
  last accepted one is not used; the correction is held (never ramps on old
  data) and :meth:`is_stale` says so, for the node's WARN. The time step
  between accepted measurements is capped at ``max_step`` [s], so a gap never
  gives one large step;
* **outlier rejection**: a measurement whose error lies further than
  ``outlier_distance`` [m] (tip) / ``outlier_curvature`` [1/m] (configuration,
  per section) from the *median of the recent errors* (per component, the last
  ``outlier_window`` fresh measurements, rejected ones included, the one tested
  too) is rejected and counted; the gate widens to :data:`NOISE_WIDTH` robust
  standard deviations (``1.4826 MAD`` per component) of the same window, so noise
  is never an outlier whatever its amplitude. Median and MAD flip with the data,
  so the gate treats ``e`` and ``-e`` alike and cannot bias the loop: zero-mean
  noise of any amplitude leaves the mean correction where it was. (Comparing with
  the last *accepted* error did: with jumps just past the gate every other sample
  was rejected and the correction ran to its bound.) A single spike is still
  refused; fewer than :data:`MIN_GATE_SAMPLES` samples cannot tell one, and are
  accepted. ``outlier_count`` consecutive jumps that agree with each other (a new
  goal, a real disturbance) are accepted, the k-th re-anchoring the window on
  them. A goal change (:meth:`goal_changed`, or a goal that moves by more than
  the threshold between updates) empties the window.

Default gain ``k = 3 1/s`` (integral gain, plant gain ~1 since the
reference is realised by the inverse): the loop ``L(s) = k e^{-sT}/s`` crosses
over at ``k`` rad/s; with ``T`` = 100 ms camera latency + one frame at 30 Hz
(33 ms, pipeline) + half a frame (17 ms, hold) + ~30 ms spool lag = 0.18 s the
phase margin is ``90 deg - k T = 59 deg`` and the gain margin ``pi / (2 k T) =
2.9``; the error decays as ``exp(-k t)``: 6 mm -> 0.5 mm in ``ln 12 / k = 0.83 s``
plus the delay, within 2 s. The sampled loop (``k dt = 0.1`` per frame) is
stable up to ``k dt ~ 0.35`` with 4 frames of delay. With 0.2 mm noise per frame
the integrator's own jitter is ``0.2 mm sqrt(k dt / 2) ~ 0.05 mm``.

Plain objects, no rclpy; numpy (and scipy's normal quantile) only.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

import numpy as np

from ..model.beam import BeamConfigurationModel
from ..model.checks import as_vector
from ..model.schema import check_values
from ..model.tip import tip_kinematics
from .feedback_integrator import (  # noqa: F401
    FUTURE,
    NOT_FINITE,
    NOT_NEWER,
    STALE,
    UNOBSERVABLE,
    FeedbackUpdate,
    IntegralFeedback,
    Realize,
    finite_number,
)
from .feedback_schema import (  # noqa: F401
    FEEDBACK_DEFAULTS,
    FEEDBACK_MODES,
    FEEDBACK_SCHEMA,
    FeedbackMode,
)
from .outlier_gate import MAD_TO_SIGMA, MIN_GATE_SAMPLES, NOISE_WIDTH, OUTLIER, OutlierGate  # noqa: F401


class ConfigurationFeedback(IntegralFeedback):
    """Integral feedback on the measured configuration (``feedback: configuration``).

    ``c += k dt (q* - q_measured)`` on the entries that are weighted (``W``'s
    diagonal > 0) and observed (finite in the measurement); see the module
    docstring for the bounds, rate limit, anti-windup, staleness and outliers.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    weights : array_like, shape (3m,)
        Diagonal of the inverse's ``W`` (>= 0, not all zero): the entries corrected.
    gain : float
        Integral gain ``k`` [1/s] (>= 0).
    max_correction : float
        Largest ``|c|`` of a curvature entry [1/m] (>= 0).
    max_rate : float
        Largest ``|dc/dt|`` of a curvature entry [1/(m s)] (>= 0).
    timeout : float
        Largest age of a usable measurement [s] (> 0).
    outlier_curvature : float
        Largest distance of a section's curvature error ``|(d kappa_x, d kappa_z)|`` [1/m]
        from the median of the recent errors (> 0; widened to the recent noise).
    max_strain_correction : float
        Largest ``|c|`` of an axial strain entry (>= 0).
    max_step : float
        Largest time step integrated between accepted measurements [s] (> 0).
    outlier_count : int
        Consecutive consistent jumps accepted as real (>= 1).
    outlier_window : int
        Recent errors (rejected ones included) whose median and MAD the gate compares with (>= 3).
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        weights: object,
        gain: float = 3.0,
        max_correction: float = 10.0,
        max_rate: float = 30.0,
        timeout: float = 0.5,
        outlier_curvature: float = 5.0,
        *,
        max_strain_correction: float = 0.01,
        max_step: float = 0.1,
        outlier_count: int = 3,
        outlier_window: int = 15,
    ) -> None:
        super().__init__(
            model,
            weights,
            gain,
            max_correction,
            max_rate,
            timeout,
            outlier_curvature,
            max_strain_correction=max_strain_correction,
            max_step=max_step,
            outlier_count=outlier_count,
            outlier_distance=_section_curvature_jump,
            outlier_window=outlier_window,
        )

    def update(
        self, goal: object, measured: object, stamp_s: float, now_s: float, realize: Realize
    ) -> FeedbackUpdate:
        """Integrate one ``configuration_measured`` (3 per section, NaN where unobserved) stamped
        ``stamp_s`` [s].

        Parameters
        ----------
        goal : array_like, shape (3m,)
            ``q*``, the configuration goal.
        measured : array_like, shape (3m,)
            The measured configuration; NaN (or inf) entries are unobserved.
        stamp_s, now_s : float
            The measurement's capture time and the current time [s], same clock.
        realize : callable
            ``realize(reference) -> (reached (3m,), saturated)``: the commander's bounded inverse.

        Raises
        ------
        ValueError
            If ``goal`` is not a finite configuration or ``measured`` has the wrong size.
        """
        q = self.model.check_configuration(goal, "goal")
        z = _measurement("measured", measured, q.size)
        stamp_s, now_s = _time("stamp_s", stamp_s), _time("now_s", now_s)
        observed = self.weighted & np.isfinite(z)
        error = np.where(observed, q - np.where(observed, z, 0.0), np.nan)
        self._note_goal(
            q, _section_curvature_jump(q, self._goal_key) if self._goal_key is not None else 0.0
        )
        why = self._freshness(stamp_s, now_s)
        if why:
            return self._rejected(why, error, now_s)
        if not observed.any():
            return self._rejected(
                f"{UNOBSERVABLE} (no weighted entry is finite in the measurement)", error, now_s
            )
        accept, gate = self._gate_check(error, stamp_s)
        if not accept:
            return self._rejected(gate, error, now_s)
        dt = self._accept(error, stamp_s)
        old = self.correction
        candidate = self._limited(old, np.where(observed, self.gain * dt * error, 0.0), dt)
        reached_old, saturated = self._realize(realize, q + old)
        if np.array_equal(candidate, old):
            self.saturated = saturated
        else:
            reached_new, saturated = self._realize(realize, q + candidate)
            gate = self._commit(q, old, candidate, reached_old, reached_new, saturated, gate)
        return self._update(error, gate, now_s, dt)


class TipFeedback(IntegralFeedback):
    """Integral feedback on the measured tip position through the task-space Jacobian (``feedback:
    tip``).

    ``c += k dt A (J A)^+_damped e`` with ``e = p* - p_measured`` [m] (and,
    with ``tangent_weight`` > 0 and both tangents given, ``tangent_weight (t* -
    t_measured)`` stacked under it, ``J`` then stacking ``tangent_weight
    J_t``); ``J = dp/dq`` at the configuration the inverse reaches for the
    current reference. The damped pseudo-inverse ``V diag(s / (s^2 + lambda^2))
    U^T`` with ``lambda = damping * s_max`` bounds the step near singular
    shapes (a straight catheter cannot move its tip along its axis).

    Parameters
    ----------
    model, weights, gain, max_correction, max_rate, timeout
        As :class:`ConfigurationFeedback`.
    outlier_distance : float
        Largest distance of the tip error from the median of the recent errors [m] (> 0; widened to
        the recent noise).
    max_strain_correction, max_step, outlier_count, outlier_window
        As :class:`ConfigurationFeedback`.
    tangent_weight : float
        Weight of the tangent error [m] (>= 0; 0 = position only).
    damping : float
        ``lambda / s_max`` of the damped least squares (> 0).
    kinematics : callable, optional
        ``kinematics(model, configuration, jacobian=True)`` returning an object with
        ``position`` (3,), ``tangent`` (3,), ``position_jacobian`` (3, 3m) and
        ``tangent_jacobian`` (3, 3m); default
        :func:`catheter_control.model.tip.tip_kinematics`.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        weights: object,
        gain: float = 3.0,
        max_correction: float = 10.0,
        max_rate: float = 30.0,
        timeout: float = 0.5,
        outlier_distance: float = 2e-3,
        *,
        max_strain_correction: float = 0.01,
        max_step: float = 0.1,
        outlier_count: int = 3,
        outlier_window: int = 15,
        tangent_weight: float = 0.0,
        damping: float = 0.01,
        kinematics: Callable | None = None,
    ) -> None:
        super().__init__(
            model,
            weights,
            gain,
            max_correction,
            max_rate,
            timeout,
            outlier_distance,
            max_strain_correction=max_strain_correction,
            max_step=max_step,
            outlier_count=outlier_count,
            outlier_distance=_euclidean,
            outlier_window=outlier_window,
        )
        self.tangent_weight = finite_number("tangent_weight", tangent_weight, "m", 0.0)
        self.damping = finite_number("damping", damping, "", 0.0, strict=True)
        kinematics = tip_kinematics if kinematics is None else kinematics
        if not callable(kinematics):
            raise ValueError(
                f"kinematics: expected a callable (model, configuration, jacobian=True), "
                f"got {kinematics!r}"
            )
        self.kinematics = kinematics
        self._A = model.forward_matrix
        self._A_pinv = np.linalg.pinv(
            self._A
        )  # reached configurations are A y: y back from them exactly
        n = model.n_tendons
        self._G = np.vstack(
            [model.tension_stiffness_matrix, np.eye(n)]
        )  # constraint rows: tensions, displacements
        self._blocked: dict[
            int, float
        ] = {}  # rows the inverse held on a bound at the last step: direction into it

    def reset(self) -> None:
        super().reset()
        self._blocked = {}

    def step_direction(
        self, configuration: object, error: object, tangent_error: object = None
    ) -> np.ndarray:
        """``A (J A)^+_damped e``: the configuration change per unit gain and time for a tip error
        ``e`` [m].

        ``configuration`` (3 per section) is where the Jacobian is taken; ``tangent_error`` (3,) is
        used with ``tangent_weight`` > 0.
        """
        q = self.model.check_configuration(configuration)
        e = as_vector("error", error, 3, unit="m")
        t = None if tangent_error is None else as_vector("tangent_error", tangent_error, 3)
        M, e = self._task(q, e, t)
        return self._A @ self._damped_step(M, e, {})

    def _task(
        self, configuration: np.ndarray, error: np.ndarray, tangent_error: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(J A, e)``: the tip's motion per tendon displacement [m/m] (tangent rows weighted) and
        the error."""
        tip = self.kinematics(self.model, configuration, jacobian=True)
        J = np.asarray(tip.position_jacobian, dtype=float)
        if tangent_error is not None and self.tangent_weight > 0.0:
            J = np.vstack([J, self.tangent_weight * np.asarray(tip.tangent_jacobian, dtype=float)])
            error = np.concatenate([error, self.tangent_weight * tangent_error])
        return J @ self._A, error

    def _damped_step(
        self, M: np.ndarray, e: np.ndarray, blocked: Mapping[int, float]
    ) -> np.ndarray:
        """Damped least-squares tendon step ``dy`` [m] for ``M dy = e``, with the ``blocked``
        constraint rows
        (of ``[C_m^-1; I]``: tensions, displacements on a bound) held: ``dy`` in their null
        space."""
        n = M.shape[1]
        s_max = float(np.linalg.norm(M, 2)) if M.size else 0.0
        if s_max <= 0.0:
            return np.zeros(n)
        N = np.eye(n)
        if blocked:
            _, sv, Vt = np.linalg.svd(self._G[list(blocked)])
            rank = int((sv > 1e-12 * sv[0]).sum())
            N = Vt[rank:].T
            if N.shape[1] == 0:
                return np.zeros(n)
        U, s, Vt = np.linalg.svd(M @ N, full_matrices=False)
        lam = self.damping * s_max
        return N @ (Vt.T @ ((s / (s * s + lam * lam)) * (U.T @ e)))

    def _release(self, M: np.ndarray, e: np.ndarray, free: np.ndarray) -> dict[int, float]:
        """The rows of the last step's active set that still bind for the error ``e``.

        A held row ``j`` is released when the inverse no longer reports it on a bound (if
        ``realize`` reports that), or when the step without it (the others held) no longer pushes
        into its bound: its multiplier has the wrong sign. Testing against the free step only would
        keep a row held while the free step pushes into it even when the others' step would not,
        and the loop stalls short of a goal it can reach (two floors held where one binds).
        """
        G, on_bound = self._G, self._on_bound()  # the realize of the current reference ran last
        blocked = {
            j: sign
            for j, sign in self._blocked.items()
            if float(G[j] @ free) * sign > 0.0
            and (on_bound is None or j >= on_bound.size or on_bound[j])
        }
        while blocked:
            for j, sign in blocked.items():
                rest = {k: v for k, v in blocked.items() if k != j}
                dy = self._damped_step(M, e, rest) if rest else free
                if float(G[j] @ dy) * sign <= 0.0:
                    del blocked[j]
                    break
            else:
                break
        return blocked

    def _tangent_error(self, measured_tangent: object, goal_tangent: object) -> np.ndarray | None:
        """``t* - t`` of the unit tangents when tangents count (``tangent_weight`` > 0) and both
        are given."""
        if self.tangent_weight > 0.0 and measured_tangent is not None and goal_tangent is not None:
            t = _unit("measured_tangent", measured_tangent)
            t_goal = _unit("goal_tangent", goal_tangent)
            if t is not None and t_goal is not None:
                return t_goal - t
        return None

    def _held_row(
        self, asked: np.ndarray, got: np.ndarray, blocked: Mapping[int, float]
    ) -> int | None:
        """The row of ``[C_m^-1 y; y]`` the inverse held most (asked to move, it did not), not yet
        ``blocked``;
        None if none is held."""
        n = self.model.n_tendons
        scale = np.concatenate(
            [np.full(n, np.abs(asked[:n]).max()), np.full(n, np.abs(asked[n:]).max())]
        )
        # a row the inverse held on its bound: asked to move, did not (the QP keeps it exactly
        # there)
        held = (np.abs(asked) > 1e-3 * scale) & (np.abs(got) <= 1e-2 * np.abs(asked))
        on_bound = self._on_bound()
        if on_bound is not None and on_bound.shape == held.shape:
            # a row the inverse moved less for another reason is not held: it would freeze
            held &= on_bound
        held[list(blocked)] = False
        if not held.any():
            return None
        return int(np.argmax(np.where(held, np.abs(asked) / scale, 0.0)))

    def _held_step(
        self,
        M: np.ndarray,
        e: np.ndarray,
        q: np.ndarray,
        old: np.ndarray,
        reached_old: np.ndarray,
        saturated: bool,
        realize: Realize,
        dt: float,
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """The correction step with the rows the inverse holds on a bound held (active set).

        Starting from the last step's rows that still bind (:meth:`_release`), each pass takes the
        damped step ``dy`` in the held rows' null space, rate-limits and bounds
        ``c + k dt A dy``, asks the inverse what it realises and holds the row it held most
        (:meth:`_held_row`), until no further row is held. The held rows are kept for the next
        step.

        Returns
        -------
        candidate : ndarray, shape (3m,)
            The new correction before back-calculation (``old`` if the step is nothing).
        reached_new : ndarray, shape (3m,)
            What the inverse reaches for ``q + candidate``.
        saturated : bool
            As ``realize`` reported for the last request.
        """
        free = self._damped_step(M, e, {})
        G = self._G
        blocked = self._release(M, e, free)
        candidate, reached_new = old, reached_old
        for _ in range(len(G) + 1):  # active set: each pass holds the row the inverse held most
            dy = self._damped_step(M, e, blocked) if blocked else free
            candidate = self._limited(old, self.gain * dt * (self._A @ dy), dt)
            if np.array_equal(candidate, old):
                break
            reached_new, saturated = self._realize(realize, q + candidate)
            asked = G @ (self._A_pinv @ (candidate - old))
            got = G @ (self._A_pinv @ (reached_new - reached_old))
            j = self._held_row(asked, got, blocked)
            if j is None:
                break
            blocked[j] = float(np.sign(asked[j]))
        self._blocked = blocked
        return candidate, reached_new, saturated

    def update(
        self,
        goal_configuration: object,
        goal_tip: object,
        measured_tip: object,
        stamp_s: float,
        now_s: float,
        realize: Realize,
        measured_tangent: object = None,
        goal_tangent: object = None,
    ) -> FeedbackUpdate:
        """Integrate one ``tip_measured`` position [m] (and tangent) stamped ``stamp_s`` [s].

        Parameters
        ----------
        goal_configuration : array_like, shape (3m,)
            ``q*``: the configuration of the goal (the task-space solve's, or the configuration
            goal).
        goal_tip : array_like, shape (3,)
            ``p*``: the goal tip position in ``catheter_base`` [m].
        measured_tip : array_like, shape (3,)
            The measured tip position [m]; a non-finite one is rejected.
        stamp_s, now_s : float
            Capture time and current time [s], same clock.
        realize : callable
            ``realize(reference) -> (reached (3m,), saturated)``.
        measured_tangent, goal_tangent : array_like, shape (3,), optional
            Tip tangents (normalised here); used when both are given and ``tangent_weight`` > 0.

        Raises
        ------
        ValueError
            On a goal that is not finite or of the wrong size, or a measurement of the wrong size.
        """
        q = self.model.check_configuration(goal_configuration, "goal_configuration")
        p_goal = as_vector("goal_tip", goal_tip, 3, unit="m")
        p = _measurement("measured_tip", measured_tip, 3)
        stamp_s, now_s = _time("stamp_s", stamp_s), _time("now_s", now_s)
        error = p_goal - p
        self._note_goal(
            p_goal, _euclidean(p_goal, self._goal_key) if self._goal_key is not None else 0.0
        )
        why = self._freshness(stamp_s, now_s)
        if why:
            return self._rejected(why, error, now_s)
        if not np.isfinite(p).all():
            return self._rejected(f"{NOT_FINITE} (measured_tip {p.tolist()})", error, now_s)
        tangent_error = self._tangent_error(measured_tangent, goal_tangent)
        accept, gate = self._gate_check(error, stamp_s)
        if not accept:
            return self._rejected(gate, error, now_s)
        dt = self._accept(error, stamp_s)
        old = self.correction
        reached_old, saturated = self._realize(realize, q + old)
        if dt == 0.0:
            self.saturated = saturated
            return self._update(error, gate, now_s, dt)
        # the Jacobian where the inverse puts the catheter for the current reference (taken at the
        # goal alone the step would not depend on past noise at all, but a large correction, a
        # 30 % stiffer plant, then converges several times slower; the correction's own
        # second-order drift under noise is what the loop removes)
        M, e = self._task(reached_old, error, tangent_error)
        candidate, reached_new, saturated = self._held_step(
            M, e, q, old, reached_old, saturated, realize, dt
        )
        if np.array_equal(candidate, old):
            self.saturated = saturated
        else:
            gate = self._commit(q, old, candidate, reached_old, reached_new, saturated, gate)
        return self._update(error, gate, now_s, dt)


def make_feedback(
    mode: str,
    model: BeamConfigurationModel,
    weights: object,
    settings: Mapping | None = None,
    **kwargs,
) -> ConfigurationFeedback | TipFeedback | None:
    """The controller of ``mode`` (:data:`FEEDBACK_MODES`) from parameter ``settings`` (names of
    :data:`FEEDBACK_SCHEMA`; missing ones take :data:`FEEDBACK_DEFAULTS`); None for ``"none"``.

    ``kwargs`` go to the constructor (e.g. ``kinematics`` of :class:`TipFeedback`).

    Raises
    ------
    ValueError
        On an unknown mode, an unknown setting or a value out of its range (naming it).
    """
    values = dict(FEEDBACK_DEFAULTS)
    values.update(check_values(FEEDBACK_SCHEMA, dict(settings or {})))
    values["feedback"] = mode
    values = check_values(FEEDBACK_SCHEMA, values)
    mode = values["feedback"]
    if mode == "none":
        return None
    common = dict(
        gain=values["feedback_gain"],
        max_correction=values["feedback_max_correction"],
        max_rate=values["feedback_max_rate"],
        timeout=values["feedback_timeout"],
        max_strain_correction=values["feedback_max_strain_correction"],
        max_step=values["feedback_max_step"],
        outlier_count=values["feedback_outlier_count"],
        outlier_window=values["feedback_outlier_window"],
    )
    if mode == "configuration":
        return ConfigurationFeedback(
            model,
            weights,
            outlier_curvature=values["feedback_outlier_curvature"],
            **common,
            **kwargs,
        )
    return TipFeedback(
        model,
        weights,
        outlier_distance=values["feedback_outlier_distance"],
        tangent_weight=values["feedback_tangent_weight"],
        damping=values["feedback_damping"],
        **common,
        **kwargs,
    )


# ---------------------------------------------------------------------- helpers
def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a else b


def _euclidean(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def _section_curvature_jump(a: np.ndarray, b: np.ndarray) -> float:
    """Largest ``|(d kappa_x, d kappa_z)|`` of a section over the entries finite in both [1/m]."""
    d = (np.asarray(a, dtype=float) - np.asarray(b, dtype=float)).reshape(-1, 3)[:, :2]
    d = np.where(np.isfinite(d), d, 0.0)
    return float(np.hypot(d[:, 0], d[:, 1]).max()) if d.size else 0.0


def _time(name: str, value: object) -> float:
    return finite_number(name, value, "s", -math.inf)


def _measurement(name: str, value: object, size: int) -> np.ndarray:
    """A measurement vector of ``size`` floats; NaN allowed (unobserved), wrong size refused."""
    try:
        z = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {size} numbers, got {value!r}") from exc
    if z.shape != (size,):
        raise ValueError(f"{name}: expected a vector of {size} values, got shape {z.shape}")
    return z


def _unit(name: str, value: object) -> np.ndarray | None:
    """``value`` normalised, or None if it is not a finite non-zero 3-vector (a tangent not
    measured)."""
    t = _measurement(name, value, 3)
    norm = float(np.linalg.norm(t))
    if not np.isfinite(t).all() or norm == 0.0:
        return None
    return t / norm
