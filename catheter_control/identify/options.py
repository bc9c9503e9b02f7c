"""The options of :func:`~catheter_control.identify.fit.identify`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

from .parameter_map import PRESETS
from .registration import Registration


@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`~catheter_control.identify.fit.identify`.

    Attributes
    ----------
    groups : sequence of str
        Parameter groups to fit (:data:`GROUPS`; see :func:`parse_groups` for presets).
    registration : Registration or None
        A known registration (then it is not fitted); None: estimated (Kabsch on
        the start model's predictions) and fitted if ``"registration"`` is in ``groups``.
    test_fraction : float
        Fraction of the commands held out for validation.
    seed : int
        Seed of the held-out split.
    tangent_weight : float
        Weight [m] of a unit-tangent residual (an angle error of 1 rad counts as this many metres).
    configuration_weight : float
        Weight of configuration residuals, which are taken as the deflection they
        cause: ``kappa l0^2 / 2`` for a curvature, ``strain l0`` for an axial strain [m].
    f_scale : float or None
        soft-L1 scale [m]; None: :data:`F_SCALE_NOISE_MULTIPLE` times the noise estimated after a
        first pass.
    fix_unidentifiable : bool
        Fix the parameters the data cannot separate (module docstring) and refit.
    max_nfev : int
        Evaluation limit of each least-squares pass.
    progress : callable or None
        Called with one line after each least-squares pass (the CLI prints it on stderr: a fit of
        many samples takes minutes).
    jacobian : str
        ``"analytic"``: the residuals' Jacobian by the chain rule (:mod:`.jacobian`; each sample's
        slack set held fixed) for the steps and the covariance; ``"2-point"`` (or ``"3-point"``):
        scipy's finite differences for the steps and central differences for the covariance (the
        default: on a poorly posed start -- a symmetric single-section robot whose offsets' common
        mode only strains it -- the analytic steps reached a worse local minimum in a test, 0.84 mm
        held out against 0.31 mm; the analytic path is 2-3 x faster and equals central differences
        to ~5e-8 where both are defined).
    """

    groups: Sequence[str] = PRESETS["basic"]
    registration: Registration | None = None
    test_fraction: float = 0.2
    seed: int = 0
    tangent_weight: float = 0.01
    configuration_weight: float = 1.0
    f_scale: float | None = None
    fix_unidentifiable: bool = True
    max_nfev: int = 200
    jacobian: str = "2-point"
    progress: Callable[[str], None] | None = None


#: Values of FitOptions.jacobian.
JACOBIANS = ("analytic", "2-point", "3-point")
