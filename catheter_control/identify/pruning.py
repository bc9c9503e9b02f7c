"""Identifiability at a solution: covariance, correlations, and which parameters to fix.

At the solution the covariance is ``sigma^2 (J^T J)^-1`` (``J`` the loss-weighted Jacobian,
``sigma`` the robust noise). Parameters the data cannot separate are chosen one at a time
(:func:`select_fixed`) for
:func:`~catheter_control.identify.fit.identify` to fix at their start values and refit.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .parameter_map import ParameterEntry, ParameterMap


#: Which parameter of an inseparable pair is fixed first (higher = fixed first). The registration
#: is never fixed: a tracker frame is always needed, and a wrong one fixed would bias every other
#: parameter.
FIX_PRIORITY = {
    "free_lengths": 6,
    "Kt": 5,
    "tendon_locations": 4,
    "tip_offset": 3,
    "zero_offsets": 2,
    "Kb": 1,
    "registration": 0,
}

#: A pair of parameters more correlated than this cannot be told apart by the data (variance
#: inflation 1/(1 - 0.98^2) = 25) -- when it matters: see RESOLUTION.
CORRELATION_LIMIT = 0.98
#: Standard error (fit coordinates: log for stiffnesses, m, rad) up to which a parameter counts as
#: determined even when correlated with another: with 1000 samples at 0.2 mm noise the zero offsets
#: correlate at 0.98 with each other and the registration's rotation with its translation at 0.99,
#: and are still determined to ~0.05 mm / 1 mrad; fixing them at a wrong start value would bias
#: everything else.
RESOLUTION = {
    "Kb": 0.05,
    "Kt": 0.05,
    "tendon_locations": 2e-4,
    "zero_offsets": 2e-4,
    "free_lengths": 0.01,
    "tip_offset": 2e-4,
    "registration": 5e-3,
}
#: A parameter whose standard error exceeds this many times its RESOLUTION is not determined,
#: correlated or not.
UNDETERMINED = 100.0
#: Normalised singular value (column-scaled Jacobian, relative to the largest) below which a
#: direction is unseen.
SINGULAR_LIMIT = 1e-3


def robust_sigma(r: np.ndarray) -> float:
    """Normal-consistent MAD of residual components [m]."""
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) if r.size else 0.0


def central_jacobian(fun, x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian, one-sided at a bound (for the covariance at the solution)."""
    f0 = fun(x)
    J = np.empty((f0.size, x.size))
    for k in range(x.size):
        h = 1e-6 * max(1.0, abs(x[k])) if x[k] != 0 else 1e-7
        lo, hi = max(x[k] - h, lower[k]), min(x[k] + h, upper[k])
        xa, xb = x.copy(), x.copy()
        xa[k], xb[k] = lo, hi
        J[:, k] = (fun(xb) - fun(xa)) / (hi - lo)
    return J


def covariance(
    J: np.ndarray, r: np.ndarray, f_scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sigma^2 (J_w^T J_w)^-1`` with soft-L1 IRLS weights; also the column-normalised singular
    values (relative to the largest) and right singular vectors (rows).

    ``sigma`` is the MAD of the residuals: the weighted residual variance would
    still count each gross outlier with ~sqrt(f_scale / |r|) of its size, and a
    1 % of 10 mm outliers at 0.2 mm noise inflates it ~5 times.
    """
    z = (r / f_scale) ** 2
    w = (1.0 + z) ** -0.25  # sqrt(rho'(z)) of soft_l1: rho'(z) = (1 + z)^-1/2
    Jw = J * w[:, None]
    sigma2 = robust_sigma(r) ** 2
    norms = np.linalg.norm(Jw, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Jn = Jw / norms
    _, s, vt = np.linalg.svd(Jn, full_matrices=False)
    # (J^T J)^-1 = N^-1 (Jn^T Jn)^-1 N^-1 through the SVD; an unseen direction gets a huge (not
    # zero) variance
    inv_s2 = 1.0 / np.maximum(s, s[0] * 1e-12) ** 2
    cov_n = (vt.T * inv_s2) @ vt
    cov = sigma2 * cov_n / np.outer(norms, norms)
    return cov, s / s[0], vt


class Analysis:
    """Standard errors ``se`` and correlations ``corr`` of a covariance ``cov`` (fit coordinates).

    ``singular`` are the column-normalised singular values of :func:`covariance` (ones where
    unused).
    """

    def __init__(self, cov: np.ndarray, singular: np.ndarray) -> None:
        self.cov, self.singular = cov, singular
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        self.se = se
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(se, se)
        self.corr = np.where(np.isfinite(corr), corr, 0.0)
        np.fill_diagonal(self.corr, 1.0)


def _unseen_direction_pick(
    entries: Sequence[ParameterEntry],
    free: list[int],
    fixable: np.ndarray,
    singular: np.ndarray,
    vt: np.ndarray,
) -> tuple[int, str]:
    """The free column to fix along the direction the tip data barely see, with the reason.

    Raises
    ------
    ValueError
        The unseen direction is the registration's own (it is never fixed).
    """
    v = np.where(fixable, vt[-1], 0.0)
    if not (np.abs(v) > 0.5 * np.abs(vt[-1]).max()).any():
        # the unseen direction is the registration's own (it is never fixed): nothing to
        # fix helps
        weak = [
            entries[free[k]].name
            for k in np.flatnonzero(np.abs(vt[-1]) > 0.5 * np.abs(vt[-1]).max())
        ]
        # the measured tips did move (check_plausible): the model's do not, at these
        # parameters
        raise ValueError(
            f"fit: the registration is not determined at the parameters the fit reached "
            f"(normalised singular value {singular[-1]:.2e} < {SINGULAR_LIMIT} along "
            f"{', '.join(weak)}): the model's tracked points barely move over the "
            "samples there "
            f"(e.g. zero offsets at which the tendons are slack in every sample); "
            f"give a known "
            f"registration (--registration), fit fewer groups (--fit) or hold out "
            f"other commands "
            f"(--seed)"
        )
    big = np.flatnonzero(np.abs(v) > 0.5 * np.abs(v).max())
    pick = max(big, key=lambda k: (FIX_PRIORITY[entries[free[k]].group], abs(v[k])))
    partners = [entries[free[k]].name for k in big if k != pick]
    reason = (
        f"normalised singular value {singular[-1]:.2e} < {SINGULAR_LIMIT}: the tip data "
        "barely see it" + (f" (together with {', '.join(partners)})" if partners else "")
    )
    return pick, reason


def select_fixed(
    mapping: ParameterMap,
    free: list[int],
    J: np.ndarray,
    r: np.ndarray,
    f_scale: float,
    x: np.ndarray,
) -> list[tuple[int, str]]:
    """Indices (into ``mapping.entries``) to fix, with the reason, by removing columns until the
    rest is separable."""
    chosen: list[tuple[int, str]] = []
    free = list(free)
    entries = mapping.entries
    while len(free) > 1:
        cols = J[:, free]
        cov, singular, vt = covariance(cols, r, f_scale)
        a = Analysis(cov, singular)
        off = np.abs(a.corr) - np.eye(len(free))
        # pairs that are correlated AND not determined to the resolution anyway
        ratio = a.se / np.array([RESOLUTION[entries[k].group] for k in free])
        # candidates: a parameter not determined to its resolution, not the registration,
        # correlated with another
        fixable = np.array([entries[k].group != "registration" for k in free])
        candidate = (ratio > 1.0) & fixable
        off = np.where(candidate[:, None], off, 0.0)
        i, j = np.unravel_index(np.argmax(off), off.shape)
        if off[i, j] > CORRELATION_LIMIT:
            # of the candidates correlated beyond the limit: the one of the highest priority, then
            # the loosest
            rows = np.flatnonzero(off.max(axis=1) > CORRELATION_LIMIT)
            pick = max(rows, key=lambda k: (FIX_PRIORITY[entries[free[k]].group], ratio[k]))
            other = int(np.argmax(off[pick]))
            reason = (
                f"|corr| = {off[pick, other]:.4f} > {CORRELATION_LIMIT} with "
                f"{entries[free[other]].name} and "
                f"standard error {a.se[pick]:.3g} > {RESOLUTION[entries[free[pick]].group]:g}"
                f"{' (log)' if entries[free[pick]].log else ''}: the data cannot separate them"
            )
        elif (ratio[fixable] > UNDETERMINED).any():
            pick = max(
                np.flatnonzero(fixable & (ratio > UNDETERMINED)),
                key=lambda k: (FIX_PRIORITY[entries[free[k]].group], ratio[k]),
            )
            e = entries[free[pick]]
            reason = (
                f"standard error {a.se[pick]:.3g}{' (log)' if e.log else ''} > {UNDETERMINED:g} x "
                f"{RESOLUTION[e.group]:g}: the data do not determine it (a tendon slack in "
                "every sample, a "
                f"displacement the tip does not see)"
            )
        elif singular[-1] < SINGULAR_LIMIT:
            pick, reason = _unseen_direction_pick(entries, free, fixable, singular, vt)
        else:
            break
        chosen.append((free[pick], reason))
        del free[pick]
    return chosen
