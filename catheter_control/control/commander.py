"""The configuration commander: goal -> (task-space solve) -> (closed-loop correction) -> inverse
-> command.

A plain object (no rclpy) holding what ``configuration_command`` needs
between callbacks:

* the inverse for configuration goals: eq. 9 and its variants
  (:class:`~catheter_control.model.InverseKinematics`) or the
  tension-constrained QP (``method: constrained``,
  :class:`~catheter_control.model.TensionConstrainedInverse`);
* the task-space inverse for tip goals
  (:class:`~catheter_control.control.task_space.TipInverse`, tension bounds
  inside its loop); a tip goal's configuration is commanded through the
  tension-constrained inverse with every entry weighted, which reproduces it
  exactly (it is ``A y`` of a taut command);
* the closed-loop correction (``feedback: configuration | tip``,
  :mod:`catheter_control.control.feedback`): the configuration sent to the
  inverse is the *reference*, goal + correction;
* the current command, the goal ramp and the model tensions of the command.

Every refusal raises ValueError naming what was wrong; the state is then unchanged.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ..model import (
    BeamConfigurationModel,
    InverseKinematics,
    SlackSolver,
    TensionConstrainedInverse,
    check_goal_limits,
    default_weights,
)
from ..model.constrained import TENSION_BOUND_WORDS, bound_rows
from ..model.tip import tip_kinematics
from .commander_schema import (  # noqa: F401
    COMMAND_METHODS,
    COMMANDER_DEFAULTS,
    COMMANDER_SCHEMA,
    CommandMethod,
)
from .feedback import FEEDBACK_DEFAULTS, FEEDBACK_SCHEMA, make_feedback
from .ramp import DisplacementRamp
from .task_space import TASK_SPACE_SCHEMA, TipInverse, TipSolution

#: A reference counts as realised when the weighted configuration error is below this, relative to
#: the goal.
REALISED_TOLERANCE = 1e-6

#: Goals kept for matching a measurement to the goal active when it was captured [entries].
_HISTORY = 512
#: Encoder readings kept (2 s at the drive's 250 Hz) [entries].
_SPOOL_HISTORY = 512
#: An encoder reading pairs with a measurement when stamped within this of it [ns] (a few drive
#: periods).
SPOOL_MATCH = 20_000_000


@dataclass
class Command:
    """One solved command and what the diagnostics say about it.

    Attributes
    ----------
    reference : ndarray, shape (3m,)
        The configuration sent to the inverse (goal + closed-loop correction).
    displacements : ndarray, shape (n,)
        Commanded tendon displacements [m].
    tensions : ndarray, shape (n,)
        Tensions [N] the model predicts for them (NaN where unknown).
    predicted : ndarray, shape (3m,)
        The configuration the command reaches under the slack-aware model (eq. 8).
    saturated : bool
        A limit binds the command: a tension limit or a displacement limit (constrained inverse), a
        pushing or slack tendon or an unreachable component (eq. 9). An unused tendon on its
        pre-tension floor is not one.
    status, message : str
        Diagnostic level (``"OK"``/``"WARN"``) and why.
    values : dict
        Diagnostic key-values.
    """

    reference: np.ndarray
    displacements: np.ndarray
    tensions: np.ndarray
    predicted: np.ndarray
    saturated: bool
    status: str
    message: str
    values: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _Policy:
    """What one set of parameters builds (all or nothing)."""

    settings: dict
    inverse: InverseKinematics | TensionConstrainedInverse
    tip_command: TensionConstrainedInverse  # a tip goal's configuration -> its taut command
    tip_inverse: TipInverse


class ConfigurationCommander:
    """Configuration and tip goals to tendon displacement commands, open or closed loop.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    settings : mapping
        Values of :data:`COMMANDER_SCHEMA` (missing names take :data:`COMMANDER_DEFAULTS`;
        ``weights`` empty or missing: the model's default).
    solver : SlackSolver, optional
        The slack-aware forward kinematics (eq. 8) of the commands.

    Raises
    ------
    ValueError
        Naming the parameter whose value cannot be used.
    """

    def __init__(
        self,
        model: BeamConfigurationModel,
        settings: Mapping[str, Any] | None = None,
        solver: SlackSolver | None = None,
    ) -> None:
        self.model = model
        self.solver = solver if solver is not None else SlackSolver(model)
        self._policy = self._build({**COMMANDER_DEFAULTS, **dict(settings or {})}, None)
        self.feedback = make_feedback(
            self.settings["feedback"],
            model,
            self._weights(self.settings),
            _feedback_settings(self.settings),
        )
        self.command: np.ndarray | None = None  # current commanded displacements [m]
        self.ramp: DisplacementRamp | None = None
        self.goal_configuration: np.ndarray | None = None  # q* of the current goal
        self.goal_tip: np.ndarray | None = (
            None  # the requested tip of a tip goal (else the goal configuration's)
        )
        self.target_tip: np.ndarray | None = None  # the tip feedback aims at: reachable, of q*
        self.tip_goal_active = False
        self.last: Command | None = None
        self._history: collections.deque = collections.deque(
            maxlen=_HISTORY
        )  # (t_ns, q*, goal tip, target tip)
        self._spools: collections.deque = collections.deque(
            maxlen=_SPOOL_HISTORY
        )  # (t_ns, encoder y)
        self.slack_tendons: tuple[
            str, ...
        ] = ()  # tendons the slack estimator finds slack: the loop freezes
        self._tensions_for: np.ndarray | None = None  # the command the cached tensions belong to
        self._tensions: np.ndarray | None = None
        self._realised: tuple[bytes, Command] | None = None

    # ------------------------------------------------------------ parameters
    @property
    def settings(self) -> dict:
        """The parameter values in force."""
        return self._policy.settings

    @property
    def inverse(self) -> InverseKinematics | TensionConstrainedInverse:
        """The inverse of configuration goals."""
        return self._policy.inverse

    @property
    def tip_inverse(self) -> TipInverse:
        """The task-space inverse of tip goals."""
        return self._policy.tip_inverse

    @property
    def max_speed(self) -> float:
        """Largest tendon speed of a goal ramp [m/s] (0: steps)."""
        return float(self.settings["max_tendon_speed"])

    def configure(self, settings: Mapping[str, Any]) -> None:
        """Apply new parameter values, all or nothing (the current command, goal and correction
        stay).

        A changed feedback mode starts its correction from zero; the new
        reference is commanded at the next :meth:`measurement` or goal.

        Raises
        ------
        ValueError
            Naming the parameter; nothing is changed then.
        """
        merged = {**self.settings, **dict(settings)}
        policy = self._build(merged, self._policy)
        merged = policy.settings
        feedback = self.feedback
        feedback_keys = [spec.name for spec in FEEDBACK_SCHEMA]
        if (
            merged["feedback"] != self.settings["feedback"]
            or merged["weights"] != self.settings["weights"]
        ):
            feedback = make_feedback(
                merged["feedback"], self.model, self._weights(merged), _feedback_settings(merged)
            )
        elif feedback is not None and any(merged[k] != self.settings[k] for k in feedback_keys):
            old = feedback.correction.copy()
            feedback = make_feedback(
                merged["feedback"], self.model, self._weights(merged), _feedback_settings(merged)
            )
            feedback.correction[:] = np.clip(
                old, -merged["feedback_max_correction"], merged["feedback_max_correction"]
            )
        self._policy, self.feedback, self._realised = policy, feedback, None

    def _weights(self, settings: Mapping[str, Any]) -> np.ndarray:
        return np.asarray(settings.get("weights") or default_weights(self.model), dtype=float)

    def _build(self, s: dict, old: _Policy | None) -> _Policy:
        if s["tension_limit"] <= s["min_tension"]:
            raise ValueError(
                f"tension_limit {s['tension_limit']} N must exceed min_tension "
                f"{s['min_tension']} N"
            )
        if s["max_displacement"] <= s["min_displacement"]:
            raise ValueError(
                f"max_displacement {s['max_displacement']} m must exceed min_displacement "
                f"{s['min_displacement']} m"
            )
        s = {**s, "weights": list(s.get("weights") or default_weights(self.model).tolist())}
        bounds = dict(
            min_tension=s["min_tension"],
            tension_limit=s["tension_limit"],
            displacement_limits=(s["min_displacement"], s["max_displacement"]),
        )
        keys = (
            "method",
            "weights",
            "min_tension",
            "tension_limit",
            "min_displacement",
            "max_displacement",
        )
        same = old is not None and all(s[k] == old.settings[k] for k in keys)
        if same:
            inverse, tip_command = old.inverse, old.tip_command
        else:
            try:
                if s["method"] == CommandMethod.CONSTRAINED:
                    inverse = TensionConstrainedInverse(self.model, s["weights"], **bounds)
                else:
                    weights = s["weights"] if s["method"] == CommandMethod.WEIGHTED_PINV else None
                    inverse = InverseKinematics(self.model, s["method"], weights, self.solver)
            except ValueError as exc:
                raise ValueError(f"weights/method: {exc}") from None
            tip_command = TensionConstrainedInverse(
                self.model, np.ones(self.model.configuration_size), **bounds
            )
        task_keys = (
            keys[2:]
            + ("curvature_limit", "axial_strain_limit")
            + tuple(spec.name for spec in TASK_SPACE_SCHEMA)
        )
        if old is not None and all(s[k] == old.settings[k] for k in task_keys):
            tip_inverse = old.tip_inverse
        else:
            tip_inverse = TipInverse(
                self.model,
                curvature_limit=s["curvature_limit"],
                axial_strain_limit=s["axial_strain_limit"],
                tangent_weight=s["tip_tangent_weight"],
                tolerance=s["tip_tolerance"],
                max_iterations=s["tip_max_iterations"],
                **bounds,
            )
        return _Policy(s, inverse, tip_command, tip_inverse)

    # ----------------------------------------------------------------- goals
    @property
    def reference(self) -> np.ndarray | None:
        """The configuration sent to the inverse: the goal plus the closed-loop correction (None
        before a goal)."""
        if self.goal_configuration is None:
            return None
        if self.feedback is None:
            return self.goal_configuration.copy()
        return self.feedback.reference(self.goal_configuration)

    def goal(self, goal: object, now_ns: int, measured: np.ndarray | None = None) -> Command:
        """Command configuration ``goal`` (3 values per section) from time ``now_ns`` [ns].

        With ``max_speed`` > 0 the command ramps from the current command (or,
        before the first, from ``measured`` [m], where the spools are) to the
        reference's; otherwise it steps.

        Raises
        ------
        ValueError
            Naming the section and limit a goal (or its reference) exceeds; nothing changes then.
        """
        q = self.model.check_configuration(goal, "goal")
        check_goal_limits(q, self.settings["curvature_limit"], self.settings["axial_strain_limit"])
        target = tip_kinematics(self.model, q, jacobian=False).position
        return self._new_goal(q, target, target, False, now_ns, measured)

    def tip_goal(
        self,
        position: object,
        tangent: object | None,
        now_ns: int,
        measured: np.ndarray | None = None,
    ) -> tuple[TipSolution, Command]:
        """Command the tip to ``position`` [m] (and ``tangent``, with the tangent weight) in
        ``catheter_base``.

        The task-space inverse starts from, and resolves redundancy towards,
        the current command. An unreachable goal is answered with the closest
        reachable tip (``solution.reachable`` False, ``solution.reason`` why).

        Raises
        ------
        ValueError
            On a malformed goal (not finite, a zero tangent) or a configuration beyond the limits.
        """
        position = np.asarray(position, dtype=float)
        reach = sum(section.length for section in self.model.parameters.sections)
        if (
            position.shape == (3,)
            and np.isfinite(position).all()
            and np.abs(position).max() > 2.0 * reach
        ):
            # not a far goal but a wrong one (mm for m, another frame): refused rather than
            # answered
            raise ValueError(
                f"tip goal {position.tolist()} m: expected a tip within "
                f"twice the catheter's length {reach:.3g} m of catheter_base (in metres)"
            )
        # a stream of tip goals continues from the last task-space solution (TipInverse keeps it),
        # not from the corrected command: the closed-loop correction must not move the redundancy
        # resolution to another branch
        start = (
            None
            if self.tip_goal_active
            else (self.command if self.command is not None else measured)
        )
        solution = self.tip_inverse.solve(position, tangent, start=start)
        if not np.isfinite(solution.configuration).all():
            raise ValueError(
                f"tip goal: the task-space inverse found no command ({solution.reason})"
            )
        q = solution.configuration
        check_goal_limits(
            q,
            self.settings["curvature_limit"],
            self.settings["axial_strain_limit"],
            "tip goal's configuration",
        )
        command = self._new_goal(
            q,
            np.asarray(solution.goal_position, float),
            solution.tip_position,
            True,
            now_ns,
            measured,
        )
        return solution, command

    def _new_goal(
        self,
        q: np.ndarray,
        goal_tip: np.ndarray,
        target_tip: np.ndarray,
        tip_goal: bool,
        now_ns: int,
        measured: np.ndarray | None,
    ) -> Command:
        reference = q if self.feedback is None else self.feedback.reference(q)
        # the reference must be within the limits too: a held correction is dropped rather than
        # exceeding them
        try:
            check_goal_limits(
                reference,
                self.settings["curvature_limit"],
                self.settings["axial_strain_limit"],
                "reference",
            )
        except ValueError:
            reference = q
            if self.feedback is not None:
                self.feedback.reset()
        command = self._solve(reference, tip_goal)
        self.goal_configuration, self.goal_tip, self.target_tip = (
            q,
            np.asarray(goal_tip, float),
            target_tip,
        )
        self.tip_goal_active = tip_goal
        self._history.append((int(now_ns), q, self.goal_tip, np.asarray(target_tip, float)))
        if self.feedback is not None:
            self.feedback.goal_changed()
        self._set_command(command, now_ns, measured, ramp=True)
        return command

    def _set_command(
        self, command: Command, now_ns: int, measured: np.ndarray | None, ramp: bool
    ) -> None:
        start = self.command if self.command is not None else measured
        self.last = command
        if ramp and self.max_speed > 0.0 and start is not None:
            self.ramp = DisplacementRamp(start, command.displacements, now_ns, self.max_speed)
            self.command = np.array(start, dtype=float)
            self.step(now_ns)
        else:
            self.ramp = None
            self.command = command.displacements.copy()
            # the model's tensions of the command are already known
            self._tensions_for, self._tensions = self.command.copy(), command.tensions

    # -------------------------------------------------------------- feedback
    def goal_at(self, stamp_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(q*, goal tip, target tip)`` of the goal active at ``stamp_ns`` [ns] (the oldest kept
        if none is that old).

        The goal tip is the one asked for (a tip goal's, or the goal
        configuration's); the target tip is the reachable one the tip loop aims at.
        """
        if not self._history:
            return None
        chosen = self._history[0]
        for entry in self._history:
            if entry[0] <= stamp_ns:
                chosen = entry
            else:
                break
        return chosen[1], chosen[2], chosen[3]

    def measurement(
        self,
        now_ns: int,
        stamp_ns: int,
        configuration: np.ndarray | None = None,
        tip: np.ndarray | None = None,
        tangent: np.ndarray | None = None,
    ):
        """Feed one measurement to the closed loop; a changed correction is commanded at once.

        Latency and the plant's lag are not integrated as error (a Smith
        predictor): with the spool encoders of the capture instant known
        (:meth:`spools`), the measurement is carried to the current command
        by the model, ``m_now = m - f(y(t_c)) + f(y_now)`` (``f``: the
        slack-aware model, eq. 8, and its constant-curvature tip), and
        compared with the current goal; the loop then integrates only the
        model's error, which a moving goal (a circle) does not alias into a
        lag. Without encoders of that instant the measurement is compared
        with the goal active when it was captured. While a goal ramp runs
        nothing is integrated.

        Returns
        -------
        (FeedbackUpdate or None, Command or None)
            The controller's verdict (None: no feedback, no goal yet, or ramping)
            and the new command if the correction changed it.
        """
        fb = self.feedback
        if fb is None or self.goal_configuration is None or self.ramp is not None:
            return None, None
        goal_q, _, goal_tip = self.goal_at(stamp_ns)
        spools = self.spools_at(stamp_ns)
        if spools is not None and self.last is not None:
            then = self.solver.solve(spools).configuration
            if np.isfinite(then).all():
                goal_q, goal_tip = self.goal_configuration, self.target_tip
                if tip is not None:
                    tip = (
                        tip
                        - tip_kinematics(self.model, then, jacobian=False).position
                        + tip_kinematics(self.model, self.last.predicted, jacobian=False).position
                    )
                if configuration is not None:
                    configuration = configuration - then + self.last.predicted
        realise = self._realise_for(self.tip_goal_active)
        now_s, stamp_s = now_ns * 1e-9, stamp_ns * 1e-9
        before = fb.correction.copy()
        if self.settings["feedback"] == "tip":
            if tip is None:
                return None, None
            update = fb.update(
                goal_q, goal_tip, tip, stamp_s, now_s, realise, measured_tangent=tangent
            )
        else:
            if configuration is None:
                return None, None
            update = fb.update(goal_q, configuration, stamp_s, now_s, realise)
        if np.array_equal(before, fb.correction):
            return update, None
        reference = self.reference
        try:
            check_goal_limits(
                reference,
                self.settings["curvature_limit"],
                self.settings["axial_strain_limit"],
                "reference",
            )
        except ValueError:
            fb.correction[:] = before  # a correction never takes the reference beyond the limits
            raise
        command = self._solve(reference, self.tip_goal_active)
        self._set_command(command, now_ns, None, ramp=False)
        return update, command

    def spools(self, stamp_ns: int, displacements: np.ndarray) -> None:
        """Note the spool encoders' displacements [m] at ``stamp_ns`` [ns] (``tendon_states``), for
        :meth:`measurement`."""
        if self._spools and stamp_ns <= self._spools[-1][0]:
            return  # out of order or repeated: the history stays sorted
        self._spools.append((int(stamp_ns), np.asarray(displacements, dtype=float).copy()))

    def spools_at(self, stamp_ns: int) -> np.ndarray | None:
        """The encoder reading nearest ``stamp_ns`` [ns], if one is within :data:`SPOOL_MATCH` of
        it."""
        best, gap = None, SPOOL_MATCH
        for t, y in reversed(self._spools):
            if abs(t - stamp_ns) <= gap:
                best, gap = y, abs(t - stamp_ns)
            elif t < stamp_ns:
                break
        return best

    def _realise_for(self, tip_goal: bool) -> Callable[[np.ndarray], tuple[np.ndarray, bool]]:
        def realise(reference: np.ndarray) -> tuple[np.ndarray, bool]:
            command = self._solve(reference, tip_goal)
            return (
                command.predicted,
                command.saturated or bool(self.slack_tendons),
                self._on_bound(command),
            )

        return realise

    def _on_bound(self, command: Command) -> np.ndarray | None:
        """Rows of ``[tensions; displacements]`` a taut command sits on a bound of (None for eq.
        9's commands)."""
        tensions = command.values.get("tension_bounds_active")
        displacements = command.values.get("displacement_bounds_active")
        if tensions is None or displacements is None:
            return None
        return bound_rows(self.model.parameters.tendon_names, tensions, displacements)

    # ---------------------------------------------------------------- solves
    def _solve(self, reference: np.ndarray, tip_goal: bool) -> Command:
        key = reference.tobytes() + bytes([tip_goal])
        if self._realised is not None and self._realised[0] == key:
            return self._realised[1]
        inverse = self._policy.tip_command if tip_goal else self.inverse
        if isinstance(inverse, TensionConstrainedInverse):
            command = self._constrained(inverse, reference)
        else:
            command = self._eq9(inverse, reference)
        self._realised = (key, command)
        return command

    def _constrained(self, inverse: TensionConstrainedInverse, reference: np.ndarray) -> Command:
        solution = inverse.solve(reference)
        if not solution.converged:
            raise ValueError(f"constrained inverse: no taut command found ({solution.status})")
        scale = np.sqrt(np.sum(inverse.weights * reference**2))
        unreached = solution.weighted_error > REALISED_TOLERANCE * (1.0 + scale)
        # a limit binds: a tension limit or a displacement limit (an unused tendon on its
        # pre-tension floor is normal operation, not saturation; the closed loop's back-calculation
        # handles what it leaves)
        saturated = bool(
            solution.displacement_bounds_active
            or any(
                name.endswith(f" {TENSION_BOUND_WORDS[1]}")
                for name in solution.tension_bounds_active
            )
        )
        values = {
            "tension_bounds_active": list(solution.tension_bounds_active),
            "displacement_bounds_active": list(solution.displacement_bounds_active),
            "weighted_error": solution.weighted_error,
            "solver": solution.method,
        }
        if unreached:
            limits = (
                ", ".join(solution.tension_bounds_active + solution.displacement_bounds_active)
                or "none"
            )
            status, message = (
                "WARN",
                (
                    f"goal not reachable with every tendon taut within the limits (weighted "
                    f"error {solution.weighted_error:.3g}); bounds active: {limits}"
                ),
            )
        else:
            status, message = "OK", "goal commanded, every tendon taut"
        return Command(
            reference.copy(),
            solution.displacements,
            solution.tensions,
            solution.configuration,
            bool(saturated),
            status,
            message,
            values,
        )

    def _eq9(self, ik: InverseKinematics, reference: np.ndarray) -> Command:
        solution = ik.solve(reference)
        predicted = solution.predicted
        values = {
            "pushing_tendons": solution.pushing_tendons,
            "predicted_slack_tendons": predicted.slack_tendons,
            "rank": solution.rank,
            "rank_deficient": ik.rank_deficient,
            "unreachable_goal_components": solution.unreachable,
        }
        saturated = bool(
            solution.unreachable or solution.pushing_tendons or predicted.slack_tendons
        )
        if solution.unreachable:
            # eq. 9 is least squares: what it cannot reach (a rank-deficient W A, or more weighted
            # entries than tendons) is named, and the command is the minimum-norm one for the rest
            status, message = (
                "WARN",
                (
                    f"goal partly unreachable (rank of W A {solution.rank}): "
                    f"{', '.join(solution.unreachable)}"
                ),
            )
        elif solution.pushing_tendons:
            status, message = "WARN", "goal needs pushing tendons; slack predicted"
        else:
            status, message = "OK", "goal commanded"
        return Command(
            reference.copy(),
            solution.displacements,
            predicted.tensions,
            predicted.configuration,
            saturated,
            status,
            message,
            values,
        )

    # ------------------------------------------------------------- commands
    def step(self, now_ns: int) -> np.ndarray | None:
        """The command at ``now_ns`` [ns] (advancing a ramp), or None before the first goal."""
        if self.ramp is not None:
            self.command, arrived = self.ramp.at(now_ns)
            if arrived:
                self.ramp = None
        return self.command

    def tensions(self) -> np.ndarray:
        """Tensions [N] the slack-aware model predicts for the current command (solved once per
        distinct command)."""
        if self.command is None:
            raise ValueError("tensions: no command yet")
        if self._tensions_for is None or not np.array_equal(self._tensions_for, self.command):
            self._tensions_for, self._tensions = (
                self.command.copy(),
                self.solver.solve(self.command).tensions,
            )
        return self._tensions


def _feedback_settings(settings: Mapping[str, Any]) -> dict:
    """The closed-loop parameters among ``settings``."""
    return {name: settings[name] for name in FEEDBACK_DEFAULTS if name in settings}
