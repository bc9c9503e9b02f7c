"""Excitation for identification: random tendon-space commands that keep every tendon taut.

A fit can only identify what the data excite: every articulating section is
driven over its whole reachable cone (tendons only pull, so a section bends
only between the pure pulls of its tendons), every command stays taut in the
nominal model (its slack set is known) and within the drive's limits. Used by
``catheter_demo --scenario excite`` (through the real suite) and by the
synthetic tests. Pure numpy; no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import BeamConfigurationModel

#: Every tendon's nominal-model tension of an excitation command at least this [N] (taut, with
#: margin over the commander's ``min_tension``).
EXCITE_MIN_TENSION = 0.3
#: ... and at most this [N]: a true catheter stiffer than the nominal one pulls harder (the drive
#: faults at 20 N).
EXCITE_MAX_TENSION = 8.0
#: Displacement bounds of an excitation command [m] (the drive's default limits).
EXCITE_DISPLACEMENTS = (-0.005, 0.02)


@dataclass(frozen=True)
class Excitation:
    """One excitation command: displacements, their nominal-model tensions and configuration.

    Attributes
    ----------
    displacements : ndarray, shape (n,)
        The encoder set-points [m] (``y`` plus the model's ``tendon_zero_offsets``, zero in a
        nominal model).
    tensions : ndarray, shape (n,)
        ``C_m^-1 y`` [N] (inverse of eq. 4), every one within the excitation's tension bounds.
    configuration : ndarray, shape (3m,)
        ``q = A y`` (eq. 5), the goal sent.
    """

    displacements: np.ndarray
    tensions: np.ndarray
    configuration: np.ndarray


def excitation_commands(
    model: BeamConfigurationModel,
    samples: int,
    seed: int = 0,
    min_tension: float = EXCITE_MIN_TENSION,
    max_tension: float = EXCITE_MAX_TENSION,
    min_displacement: float = EXCITE_DISPLACEMENTS[0],
    max_displacement: float = EXCITE_DISPLACEMENTS[1],
    curvature_limit: float = np.inf,
    axial_strain_limit: float = np.inf,
) -> list[Excitation]:
    """Random tendon-space commands with every tendon taut in ``model``, covering each section's
    cone.

    Drawn in tension space, where "taut" is a box: ``tau = min_tension + M e``
    with, for every articulating section, its tendons' share of ``e`` a random
    direction in the positive orthant (uniform on the unit sphere's positive
    part: every bend direction the section can reach, its cone, between the
    pure pulls of its tendons) times an independent magnitude ``sqrt(u)``
    (``u`` uniform: uniform over the cone's area). Along ``e`` every bound is
    linear in ``M`` -- ``tau <= max_tension``, ``y = C_m tau`` (eq. 4) within
    ``[min_displacement, max_displacement]``, ``q = A y`` (eq. 5) within
    ``curvature_limit`` and ``axial_strain_limit`` -- so the largest feasible
    ``M_max`` is exact, and ``M = M_max sqrt(u')``. The displacement bounds
    are on the encoder set-points, ``y`` plus the model's ``tendon_zero_offsets``.

    Parameters
    ----------
    model : BeamConfigurationModel
        The nominal model (what the commander inverts).
    samples : int
        Number of commands (>= 1).
    seed : int
        Seed of :func:`numpy.random.default_rng`: the same seed, the same commands.
    min_tension, max_tension : float
        Tension bounds [N] of every tendon, ``0 <= min_tension < max_tension``.
    min_displacement, max_displacement : float
        Displacement bounds [m].
    curvature_limit : float
        Largest ``|kappa|`` [1/m] of any section (the commander's ``curvature_limit``).
    axial_strain_limit : float
        Largest ``|axial strain|`` of any section.

    Returns
    -------
    list of Excitation

    Raises
    ------
    ValueError
        Bad bounds, or bounds that the pre-tension alone (``tau = min_tension``) already violates.
    """
    _check_arguments(samples, min_tension, max_tension, min_displacement, max_displacement)
    n, C, A = model.n_tendons, model.compliance_matrix, model.forward_matrix
    tau0, y0, q0, y_low, y_high, q_limit = _pretensioned_start(
        model, min_tension, min_displacement, max_displacement, curvature_limit, axial_strain_limit
    )
    sections = np.asarray([t.section for t in model.parameters.tendons])
    low = np.concatenate([np.full(n, -np.inf), y_low, -q_limit])
    high = np.concatenate([np.full(n, max_tension), y_high, q_limit])
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < samples:
        tau = _draw_tensions(rng, sections, tau0, y0, q0, C, A, low, high)
        if tau is None:
            continue
        y = C @ tau
        out.append(
            Excitation(
                displacements=model.encoder_displacements(y),
                tensions=model.tensions(y),
                configuration=A @ y,
            )
        )
    return out


def _draw_tensions(
    rng: np.random.Generator,
    sections: np.ndarray,
    tau0: np.ndarray,
    y0: np.ndarray,
    q0: np.ndarray,
    C: np.ndarray,
    A: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
) -> np.ndarray | None:
    """One draw ``tau = tau0 + M e`` [N] within the bounds; None if the direction is unusable."""
    e = _cone_direction(rng, sections)
    if not e.any():
        return None
    # every bound as  base + M slope  within [low, high]; the largest M >= 0 that keeps all of
    # them
    base = np.concatenate([tau0, y0, q0])
    slope = np.concatenate([e, C @ e, A @ (C @ e)])
    m_max = _largest_multiple(base, slope, low, high)
    if not np.isfinite(m_max) or m_max <= 0:
        return None
    return tau0 + m_max * np.sqrt(rng.uniform()) * e


def _pretensioned_start(
    model: BeamConfigurationModel,
    min_tension: float,
    min_displacement: float,
    max_displacement: float,
    curvature_limit: float,
    axial_strain_limit: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pre-tensioned start ``tau0, y0, q0`` and the bounds ``y_low, y_high, q_limit``.

    Raises
    ------
    ValueError
        The pre-tension alone (``tau = min_tension``) already violates the bounds.
    """
    n, C, A = model.n_tendons, model.compliance_matrix, model.forward_matrix
    curvature = np.ones(model.configuration_size, dtype=bool)
    curvature[2::3] = False
    q_limit = np.where(curvature, curvature_limit, axial_strain_limit)
    tau0 = np.full(n, float(min_tension))
    y0 = C @ tau0
    q0 = A @ y0
    y_low, y_high = model.model_displacement_limits(
        min_displacement, max_displacement
    )  # encoder -> model
    if (y0 < y_low).any() or (y0 > y_high).any() or (np.abs(q0) > q_limit).any():
        raise ValueError(
            f"min_tension: the pre-tension {min_tension:g} N on every tendon alone gives y = "
            f"{np.array2string(y0, precision=5)} m, q = "
            f"{np.array2string(q0, precision=3)}: outside "
            f"the displacement or configuration bounds"
        )
    return tau0, y0, q0, y_low, y_high, q_limit


def _check_arguments(
    samples: int,
    min_tension: float,
    max_tension: float,
    min_displacement: float,
    max_displacement: float,
) -> None:
    """ValueError for a sample count that is no integer >= 1 or bounds in the wrong order."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples: expected an integer >= 1, got {samples!r}")
    if not 0.0 <= min_tension < max_tension:
        raise ValueError(
            f"min_tension, max_tension: expected 0 <= min_tension < max_tension [N], got "
            f"{min_tension!r}, {max_tension!r}"
        )
    if not min_displacement < max_displacement:
        raise ValueError(
            "min_displacement, max_displacement: expected min < max [m], got "
            f"{min_displacement!r}, "
            f"{max_displacement!r}"
        )


def _cone_direction(rng: np.random.Generator, sections: np.ndarray) -> np.ndarray:
    """Tension increment ``e`` (n,): per articulating section a uniform direction of the positive
    orthant
    times ``sqrt(u)``, ``u`` uniform (uniform over the section's cone;
    :func:`excitation_commands`)."""
    e = np.zeros(sections.size)
    for s in np.unique(sections):
        own = sections == s
        direction = np.abs(rng.standard_normal(own.sum()))
        e[own] = direction / np.linalg.norm(direction) * np.sqrt(rng.uniform())
    return e


def _largest_multiple(
    base: np.ndarray, slope: np.ndarray, low: np.ndarray, high: np.ndarray
) -> float:
    """The largest ``M`` with ``low <= base + M slope <= high`` everywhere (inf where no bound
    binds)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(
            slope > 0, (high - base) / slope, np.where(slope < 0, (low - base) / slope, np.inf)
        )
    return float(np.min(up))
