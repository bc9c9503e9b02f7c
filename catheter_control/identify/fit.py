"""Identification of the beam configuration model: robust least squares over chosen parameter
groups.

The prediction of a sample is the paper's model end to end: the encoder
reading minus the tendon's zero offset is the measured displacement
``y_hat``; forward kinematics with slack (eqs. 7–8; ``q = A y`` with
``A = K_m^-1 D C_m^-1``, eq. 5, when every tendon is taut) gives the
configuration; the constant-curvature arcs (§II-A) give the distal end and
tangent, the tracked point lies ``tip_offset`` further along the tangent; the
registration ``x_tracker = R x_base + p`` puts it into the tracker's frame.
The residuals are predicted minus measured tip [m] (and, where measured, tip
tangent and configuration, weighted into metres).

The fit is ``scipy.optimize.least_squares`` with a soft-L1 loss (a few
outliers of a tracker do not drag the fit) whose scale ``f_scale`` is a few
times the noise: a first pass at :data:`INITIAL_F_SCALE` finds the
neighbourhood, the noise is then estimated from the residuals (MAD) and the
fit repeated at ``F_SCALE_NOISE_MULTIPLE`` times it. Stiffnesses are fitted
as logarithms (they are positive and act multiplicatively); every parameter
is bounded (:class:`ParameterEntry`). ``x_scale='jac'`` equalises parameters
measured in metres, radians and log-newtons. The Jacobian is analytic by
default (:mod:`.jacobian`: the chain rule through eqs. 2, 4, 5 and 8 with each
sample's slack set held fixed, i.e. the reduced system of its taut tendons, and
the tip kinematics' derivatives); ``FitOptions.jacobian = "2-point"`` selects
scipy's finite differences (and central differences for the covariance).

Identifiability. At the solution the covariance is ``sigma^2 (J^T J)^-1`` (``J``
the loss-weighted Jacobian, ``sigma^2`` the weighted residual variance).
Parameters the data cannot separate, a pair with ``|corr| >``
:data:`CORRELATION_LIMIT` of which one is not determined to its
:data:`RESOLUTION` anyway, or a direction with a normalised singular value
below :data:`SINGULAR_LIMIT` (bending stiffness against moment arm, tendon
stiffness against free length, ...), are fixed at their start value and the
fit redone; which one of a pair is fixed follows :data:`FIX_PRIORITY` (e.g.
a tendon location before a bending stiffness). Each fixed parameter is
reported by name with the reason.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import scipy.optimize

from ..model.checks import MAX_STRAIN, tendon_limits
from ..model.parameters import CatheterParameters
from .data import Samples, split_commands
from .options import JACOBIANS, FitOptions  # noqa: F401

# the pieces of the fit live in their own modules; their public names stay importable from here
from .parameter_map import (  # noqa: F401
    GROUPS,
    PRESETS,
    ParameterEntry,
    ParameterMap,
    articulated_length,
)
from .pruning import (  # noqa: F401
    CORRELATION_LIMIT,
    FIX_PRIORITY,
    RESOLUTION,
    SINGULAR_LIMIT,
    UNDETERMINED,
    Analysis,
    central_jacobian,
    covariance,
    robust_sigma,
    select_fixed,
)
from .registration import Registration, fit_registration  # noqa: F401
from .residuals import Residuals, predict, predict_tips  # noqa: F401

#: The former private names (test/unit uses them).
_Residuals, _select_fixed = Residuals, select_fixed

#: Weight [m] of the first (linear) pass's pull towards the start, per RESOLUTION of a parameter:
#: negligible against 1000 samples' residuals, decisive only along directions the linear model does
#: not see.
PRIOR_WEIGHT = 1e-5
#: soft-L1 scale [m] of the first pass, before the noise is known.
INITIAL_F_SCALE = 1e-3
#: f_scale = this many robust noise standard deviations in the second pass.
F_SCALE_NOISE_MULTIPLE = 3.0
#: Least span of the tracked points, as a fraction of the articulated length, a log must have: tips
#: that move less than 1 % of it (0.6 mm on a 64 mm robot) bend it by about half a degree, within a
#: tracker's noise -- nothing is identifiable from that, and it is what a log in metres read as
#: millimetres looks like.
MIN_TIP_SPAN = 0.01
#: How to read a log in other units (the message of :func:`check_plausible`).
UNITS_HINT = "a log in other units than read? catheter_identify --units m|mm"


# ------------------------------------------------------------------- the fit
@dataclass(frozen=True)
class FixedParameter:
    """A parameter the data could not determine, fixed at its start value.

    Attributes
    ----------
    name : str
        Its :attr:`ParameterEntry.name`.
    value : float
        The (start) value it was fixed at, physical units.
    reason : str
        Why: the correlation and the parameter it is confounded with, or the singular value.
    """

    name: str
    value: float
    reason: str


@dataclass
class IdentificationResult:
    """What :func:`identify` found.

    Attributes
    ----------
    parameters : CatheterParameters
        The fitted catheter.
    registration : Registration
        The fitted (or given) registration.
    start_parameters : CatheterParameters
    start_registration : Registration
        The start (given, or estimated from the start model's predictions).
    values : dict
        Name -> fitted physical value of every fitted parameter.
    start_values : dict
        Name -> start value.
    standard_errors : dict
        Name -> standard error (physical units) of every fitted parameter.
    correlations : ndarray
        Correlation matrix of the fitted parameters (order of ``values``).
    fixed : list of FixedParameter
        Parameters fixed for lack of identifiability.
    errors : dict
        ``errors[before|after][train|test]``: :func:`error_statistics` of the tip errors [m]
        (and ``configuration`` where measured).
    noise : float
        Robust (MAD) standard deviation of the tip residual components after the fit [m].
    f_scale : float
        soft-L1 scale of the final pass [m].
    n_train, n_test : int
        Samples in each set; ``train_commands``, ``test_commands`` the commands.
    evaluations : int
        Residual evaluations of all passes (a finite-difference Jacobian counted as one per
        parameter, an analytic one as one).
    seconds : float
        Wall time of the identification [s].
    per_sample : dict
        ``before``/``after`` tip error norms (N,) [m] and ``test`` mask, for the plot.
    warnings : list of str
        Fitted parameters not to trust (:func:`fit_warnings`): on a bound, or with a standard error
        larger than their value.
    """

    parameters: CatheterParameters
    registration: Registration
    start_parameters: CatheterParameters
    start_registration: Registration
    values: dict
    start_values: dict
    standard_errors: dict
    correlations: np.ndarray
    fixed: list
    errors: dict
    noise: float
    f_scale: float
    n_train: int
    n_test: int
    train_commands: int
    test_commands: int
    evaluations: int
    seconds: float
    per_sample: dict = field(default_factory=dict, repr=False)
    warnings: list = field(default_factory=list)


def parse_groups(text: str) -> tuple[str, ...]:
    """``--fit`` text: a preset name or comma-separated groups (ValueError naming an unknown
    one)."""
    text = text.strip()
    if text in PRESETS:
        return PRESETS[text]
    groups = tuple(g.strip() for g in text.split(",") if g.strip())
    if not groups:
        raise ValueError(
            f"--fit: expected a preset ({', '.join(PRESETS)}) or groups ({', '.join(GROUPS)}), "
            f"got {text!r}"
        )
    for g in groups:
        if g not in GROUPS:
            raise ValueError(
                f"--fit: unknown parameter group {g!r}; expected groups {', '.join(GROUPS)} "
                "or a preset "
                f"{', '.join(PRESETS)}"
            )
    return groups


def error_statistics(errors: np.ndarray) -> dict:
    """``mean, median, p95, max`` (and ``count``) of error norms [m]."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        return {
            "count": 0,
            "mean": float("nan"),
            "median": float("nan"),
            "p95": float("nan"),
            "max": float("nan"),
        }
    return {
        "count": int(e.size),
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        "p95": float(np.percentile(e, 95)),
        "max": float(e.max()),
    }


def check_plausible(start: CatheterParameters, samples: Samples) -> None:
    """Refuse samples that the catheter cannot have produced, as a wrong length unit gives them.

    * an encoder reading beyond what the model can mean
      (:func:`~catheter_control.model.checks.tendon_limits`:
      half the tendon's length, plus its zero offset);
    * a tracked point farther from the median of the others than the catheter can reach (twice its
      length
      at :data:`~catheter_control.model.checks.MAX_STRAIN` stretch, plus the tip offset): every
      tracked point lies within that of the base;
    * tracked points that span less than :data:`MIN_TIP_SPAN` of the articulated length.

    Raises
    ------
    ValueError
        Naming the tendon or tip column, the row (:meth:`Samples.where`) and the hint
        :data:`UNITS_HINT`.
    """
    limit = tendon_limits(start)[0] + np.abs(start.tendon_zero_offsets)
    beyond = np.abs(samples.displacements) > limit
    if beyond.any():
        k, j = (int(v[0]) for v in np.nonzero(beyond))
        raise ValueError(
            f"samples: {samples.where(k)}, tendon {start.tendon_names[j]}: encoder reading "
            f"{samples.displacements[k, j]:.4g} m is beyond what the catheter can mean, |y| <= "
            f"{limit[j]:.4g} m (half the tendon's length); {UNITS_HINT}"
        )
    if samples.tip is None:
        return
    reach = 2.0 * (sum(s.length for s in start.sections) * (1.0 + MAX_STRAIN) + start.tip_offset)
    distance = np.linalg.norm(samples.tip - np.median(samples.tip, axis=0), axis=1)
    if (distance > reach).any():
        k = int(np.argmax(distance > reach))
        raise ValueError(
            f"samples: {samples.where(k)}, tip_x,tip_y,tip_z: the tracked point is "
            f"{distance[k]:.4g} m "
            f"from the median of the others, farther than the catheter reaches ({reach:.4g} m); "
            f"{UNITS_HINT}"
        )
    span, length = float(distance.max()), articulated_length(start)
    if span < MIN_TIP_SPAN * length:
        raise ValueError(
            f"samples: the tracked points lie within {span * 1e3:.3g} mm of their "
            "median, less than "
            f"{MIN_TIP_SPAN:.0%} of the articulated length ({length * 1e3:.4g} mm): the "
            "log does not "
            f"bend the catheter measurably; {UNITS_HINT}"
        )


def fit_warnings(
    mapping: ParameterMap,
    free: Sequence[int],
    x: np.ndarray,
    active: dict,
    values: dict,
    standard_errors: dict,
) -> list[str]:
    """One line per fitted parameter not to trust: on a bound (least_squares' active set) or with a
    standard error larger than its value. The registration's entries are coordinates of a frame (a
    position about the tracker's arbitrary origin, a rotation increment that is 0 at the start by
    construction): near 0 they are no less determined, so only their bounds count."""
    out = []
    for k in free:
        e = mapping.entries[k]
        v, se = values[e.name], standard_errors[e.name]
        side = active.get(k, 0)
        if side:
            bound = e.value(float(mapping.lower[k] if side < 0 else mapping.upper[k]))
            out.append(
                f"{e.name} = {v:.6g} {e.unit} is on its {'lower' if side < 0 else 'upper'} bound "
                f"({bound:.6g} {e.unit}): the data pull it beyond; its standard error ({se:.3g}) "
                "means little"
            )
        elif e.group != "registration" and se > abs(v):
            out.append(
                f"{e.name} = {v:.6g} {e.unit} has a standard error ({se:.3g} {e.unit}) larger "
                "than itself: "
                f"the data do not determine it"
            )
    return out


# ------------------------------------------------------------ identify, step by step
#: Rounds of fit -> find what the data cannot separate -> fix it -> refit (it rarely takes more
#: than 2).
MAX_PRUNING_ROUNDS = 4


def _validate(start: CatheterParameters, samples: Samples, options: FitOptions) -> None:
    """Refuse samples of another catheter, an unknown Jacobian and implausible samples
    (ValueError)."""
    if samples.displacements.shape[1] != start.n_tendons:
        raise ValueError(
            f"samples: {samples.displacements.shape[1]} tendon displacements per sample, the "
            "catheter has "
            f"{start.n_tendons} tendons ({', '.join(start.tendon_names)})"
        )
    if (
        samples.configuration is not None
        and samples.configuration.shape[1] != 3 * start.n_sections
    ):
        raise ValueError(
            f"samples: configurations of {samples.configuration.shape[1]} values, expected "
            f"{3 * start.n_sections} (3 per section)"
        )
    if options.jacobian not in JACOBIANS:
        raise ValueError(
            f"jacobian: expected one of {', '.join(JACOBIANS)}, got {options.jacobian!r}"
        )
    check_plausible(start, samples)


def _fitted_groups(samples: Samples, options: FitOptions) -> tuple[str, ...]:
    """The groups of ``options`` the samples can determine."""
    groups = tuple(options.groups)
    if options.registration is not None or samples.tip is None:
        groups = tuple(
            g for g in groups if g != "registration"
        )  # given, or nothing in a tracker frame to register
    if samples.tip is None:
        groups = tuple(g for g in groups if g != "tip_offset")
    return groups


def _register(
    start: CatheterParameters, samples: Samples, train_set: Samples, options: FitOptions
) -> tuple[Registration, np.ndarray | None]:
    """The start registration (given, Kabsch on the start model's training predictions, or the
    identity) and
    the pivot of its fit coordinates (the centroid of the predicted tracked points; None without
    tips)."""
    if options.registration is not None:
        registration0 = options.registration
    elif samples.tip is not None:
        registration0 = fit_registration(predict(start, train_set.displacements)[1], train_set.tip)
    else:
        registration0 = Registration.identity()
    pivot = (
        predict(start, train_set.displacements)[1].mean(axis=0)
        if samples.tip is not None
        else None
    )
    return registration0, pivot


def _problem(
    start: CatheterParameters, samples: Samples, train_set: Samples, options: FitOptions
) -> tuple[ParameterMap, Residuals]:
    """The parameter map and training residuals; ValueError for nothing to fit or too few
    samples."""
    registration0, pivot = _register(start, samples, train_set, options)
    mapping = ParameterMap(start, registration0, _fitted_groups(samples, options), pivot)
    if len(mapping) == 0:
        raise ValueError(
            f"fit: nothing to fit (groups {', '.join(options.groups) or 'none'}); expected "
            "at least one "
            f"of {', '.join(GROUPS)}"
        )
    residuals = Residuals(mapping, train_set, options)
    if residuals.size < 3 * len(mapping):
        raise ValueError(
            f"too few samples for the chosen parameters: {len(train_set)} training samples "
            f"({residuals.size} "
            f"residuals) for {len(mapping)} parameters ({', '.join(mapping.groups)}); "
            "need at least "
            f"{3 * len(mapping)} residuals, i.e. about "
            f"{math.ceil(len(mapping) * 1.25 / (1 - options.test_fraction))} "
            f"samples, or fit fewer groups"
        )
    return mapping, residuals


class _Passes:
    """The least-squares passes of one identification, counting residual evaluations.

    Attributes
    ----------
    evaluations : int
        Residual evaluations so far (a finite-difference Jacobian counts one per parameter).
    active : dict
        Entry -> -1/+1 on its lower/upper bound at the last pass (least_squares' active mask).
    """

    def __init__(self, residuals: Residuals, options: FitOptions, began: float) -> None:
        self.residuals, self.mapping, self.options = residuals, residuals.mapping, options
        self.analytic = options.jacobian == "analytic"
        self.began = began
        self.evaluations = 0
        self.passes = 0
        self.active: dict[int, int] = {}

    def solve(self, free_idx: list[int], x_start: np.ndarray, f_scale: float) -> np.ndarray:
        """One soft-L1 pass over the entries ``free_idx`` from ``x_start`` (the others held); the
        full vector."""
        residuals, mapping, options = self.residuals, self.mapping, self.options
        base = x_start.copy()

        def fun(xf):
            x = base.copy()
            x[free_idx] = xf
            return residuals(x)

        def jac(xf):
            x = base.copy()
            x[free_idx] = xf
            return residuals.jacobian(x)[:, free_idx]

        lo, hi = mapping.lower[free_idx], mapping.upper[free_idx]
        x0 = np.clip(x_start[free_idx], lo, hi)
        out = scipy.optimize.least_squares(
            fun,
            x0,
            jac=jac if self.analytic else options.jacobian,
            bounds=(lo, hi),
            loss="soft_l1",
            f_scale=f_scale,
            x_scale="jac",
            max_nfev=options.max_nfev,
            method="trf",
        )
        # an analytic Jacobian evaluation costs about one residual evaluation
        self.evaluations += out.nfev + out.njev * (1 if self.analytic else len(free_idx))
        self.active = {k: int(a) for k, a in zip(free_idx, out.active_mask) if a}
        self.passes += 1
        if options.progress is not None:
            options.progress(
                f"fit pass {self.passes} ({len(free_idx)} parameters, "
                f"{'slack-aware' if residuals.slack else 'linear'}, f_scale "
                f"{f_scale * 1e3:.3g} mm): "
                f"cost {out.cost:.4g}, {self.evaluations} evaluations, "
                f"{time.perf_counter() - self.began:.0f} s"
            )
        x = base.copy()
        x[free_idx] = out.x
        return x

    def count_jacobian(self, x: np.ndarray) -> None:
        """Count the evaluations of one Jacobian at ``x`` (the analytic one costs about one
        residual)."""
        self.evaluations += 1 if self.analytic else 2 * x.size + 1

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """The residuals' Jacobian at ``x``, all columns (analytic, or central differences),
        counted."""
        mapping = self.mapping
        J = (
            self.residuals.jacobian(x)
            if self.analytic
            else central_jacobian(self.residuals, x, mapping.lower, mapping.upper)
        )
        self.count_jacobian(x)
        return J


def _staged_fit(
    passes: _Passes, free: list[int], x_start: np.ndarray, options: FitOptions
) -> tuple[np.ndarray, float]:
    """Linear, slack-aware, then (noise known) rescaled passes over ``free``: the solution and its
    f_scale."""
    residuals = passes.residuals
    # first without slack (eq. 5): a nominal start often has some tendon slack in most samples,
    # where its offset has no gradient and the slack-aware fit cannot move it back. The linear
    # model cannot see some directions the slack-aware one does (the common mode of a symmetric
    # robot's zero offsets only strains it axially, until a tendon goes slack): a weak pull towards
    # the start (PRIOR_WEIGHT) keeps this first pass from wandering along them; the slack-aware
    # pass (eq. 8) after it has none.
    residuals.slack = False
    residuals.prior = np.array(
        [PRIOR_WEIGHT / RESOLUTION[e.group] for e in passes.mapping.entries]
    )
    x_fit = passes.solve(free, x_start, options.f_scale or INITIAL_F_SCALE)
    residuals.slack, residuals.prior = True, None
    x_fit = passes.solve(free, x_fit, options.f_scale or INITIAL_F_SCALE)
    f_scale = options.f_scale or INITIAL_F_SCALE
    if options.f_scale is None:
        sigma = robust_sigma(residuals.noise_rows(residuals(x_fit)))
        f_scale = F_SCALE_NOISE_MULTIPLE * max(sigma, 1e-6)
        x_fit = passes.solve(free, x_fit, f_scale)
    return x_fit, f_scale


def _fit_and_prune(
    passes: _Passes, options: FitOptions
) -> tuple[np.ndarray, list[int], list[FixedParameter], float]:
    """Fit, fix what the data cannot separate, refit: the solution, the free entries, the fixed,
    the f_scale."""
    mapping = passes.mapping
    free = list(range(len(mapping)))
    x_full = mapping.x0.copy()
    fixed: list[FixedParameter] = []
    f_scale = options.f_scale or INITIAL_F_SCALE
    for _ in range(MAX_PRUNING_ROUNDS):
        # from the previous solution, the fixed ones back at their start values: it stays in the
        # basin it found
        fixed_index = [k for k in range(len(mapping)) if k not in free]
        x_full[fixed_index] = mapping.x0[fixed_index]
        x_full, f_scale = _staged_fit(passes, free, x_full, options)
        if not options.fix_unidentifiable:
            break
        J = passes.jacobian(x_full)
        chosen = select_fixed(mapping, free, J, passes.residuals(x_full), f_scale, x_full)
        if not chosen:
            break
        for k, reason in chosen:
            e = mapping.entries[k]
            fixed.append(FixedParameter(e.name, e.value(e.start), reason))
            free.remove(k)
        if not free:
            break
    return x_full, free, fixed, f_scale


def _estimates(
    passes: _Passes, free: list[int], x_full: np.ndarray, r: np.ndarray, f_scale: float
) -> tuple[dict, dict, dict, np.ndarray]:
    """Fitted values, start values, standard errors (physical units) and correlations of the free
    entries."""
    mapping = passes.mapping
    if free:
        J = passes.jacobian(x_full)[:, free]
        cov, _, _ = covariance(J, r, f_scale)
        analysis = Analysis(cov, np.ones(len(free)))
    else:
        passes.count_jacobian(x_full)  # counted as before, though nothing is left to differentiate
    values, start_values, standard_errors = {}, {}, {}
    for pos, k in enumerate(free):
        e = mapping.entries[k]
        v = e.value(float(x_full[k]))
        values[e.name] = v
        start_values[e.name] = e.value(e.start)
        se = float(analysis.se[pos])
        standard_errors[e.name] = v * se if e.log else se  # d exp(x) = exp(x) dx
    correlations = analysis.corr if free else np.zeros((0, 0))
    return values, start_values, standard_errors, correlations


def _error_report(
    samples: Samples,
    train: np.ndarray,
    test: np.ndarray,
    models: dict[str, tuple[CatheterParameters, Registration]],
) -> tuple[dict, dict]:
    """``errors[label][train|test]`` (:func:`error_statistics`) and the per-sample tip errors of
    each model."""
    per_sample: dict = {"test": test}
    errors: dict = {}
    for label, (p, reg) in models.items():
        q, points, _ = predict(p, samples.displacements)
        stats = {}
        if samples.tip is not None:
            e_tip = np.linalg.norm(reg.apply(points) - samples.tip, axis=1)
            per_sample[label] = e_tip
            stats = {
                "train": error_statistics(e_tip[train]),
                "test": error_statistics(e_tip[test]),
            }
        if samples.configuration is not None:
            d = np.where(np.isfinite(samples.configuration), q - samples.configuration, 0.0)
            e_q = np.linalg.norm(d, axis=1)
            stats["configuration"] = {
                "train": error_statistics(e_q[train]),
                "test": error_statistics(e_q[test]),
            }
        errors[label] = stats
    return errors, per_sample


def identify(
    start: CatheterParameters, samples: Samples, options: FitOptions | None = None
) -> IdentificationResult:
    """Fit the chosen parameter groups of ``start`` to ``samples`` (module docstring).

    Parameters
    ----------
    start : CatheterParameters
        The nominal catheter the fit starts from.
    samples : Samples
        Encoder readings with the measured tips (tracker frame) and/or configurations.
    options : FitOptions, optional

    Returns
    -------
    IdentificationResult

    Raises
    ------
    ValueError
        For samples of another catheter, too few samples or commands for the chosen parameters
        (naming them).
    """
    began = time.perf_counter()
    options = options or FitOptions()
    _validate(start, samples, options)
    train, test = split_commands(samples, options.test_fraction, options.seed)
    train_set = samples.subset(train)
    mapping, residuals = _problem(start, samples, train_set, options)
    passes = _Passes(residuals, options, began)
    x_full, free, fixed, f_scale = _fit_and_prune(passes, options)
    r = residuals(x_full)
    values, start_values, standard_errors, correlations = _estimates(
        passes, free, x_full, r, f_scale
    )
    params, registration = mapping.build(x_full)
    errors, per_sample = _error_report(
        samples,
        train,
        test,
        {"before": (start, mapping.registration), "after": (params, registration)},
    )
    tip_rows = r[: 3 * len(train_set)] if samples.tip is not None else r
    return IdentificationResult(
        parameters=params,
        registration=registration,
        start_parameters=start,
        start_registration=mapping.registration,
        values=values,
        start_values=start_values,
        standard_errors=standard_errors,
        correlations=correlations,
        fixed=fixed,
        errors=errors,
        noise=robust_sigma(tip_rows),
        f_scale=f_scale,
        n_train=int(train.sum()),
        n_test=int(test.sum()),
        train_commands=int(np.unique(samples.command[train]).size),
        test_commands=int(np.unique(samples.command[test]).size),
        evaluations=passes.evaluations,
        seconds=time.perf_counter() - began,
        per_sample=per_sample,
        warnings=fit_warnings(mapping, free, x_full, passes.active, values, standard_errors),
    )
