"""The parameter vector of :func:`~catheter_control.identify.fit.identify`: groups, bounds, fit
coordinates.

:class:`ParameterMap` turns a fit vector into a catheter and a registration (and gives the
derivatives of the model's matrices along each entry, for the analytic Jacobian).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from ..model.beam import BeamConfigurationModel
from ..model.parameters import CatheterParameters, Section, Tendon
from .jacobian import ParameterDerivatives
from .registration import Registration


#: Parameter groups of :func:`identify` (``--fit``), in the order of the parameter vector.
GROUPS = (
    "Kb",
    "Kt",
    "tendon_locations",
    "zero_offsets",
    "free_lengths",
    "tip_offset",
    "registration",
)

#: Sensible tiers: what a tracker log usually determines well, then stiffness, then everything.
PRESETS: dict[str, tuple[str, ...]] = {
    "basic": ("zero_offsets", "tip_offset", "registration"),
    "stiffness": ("Kb", "zero_offsets", "tip_offset", "registration"),
    "full": GROUPS,
}


@dataclass(frozen=True)
class ParameterEntry:
    """One scalar of the parameter vector.

    Attributes
    ----------
    name : str
        Parameter-file style name, e.g. ``section_bending_stiffness[1]``,
        ``tendon_zero_offsets[tendon_0]``.
    group : str
        One of :data:`GROUPS`.
    origin : float
        Start value, physical units.
    lower, upper : float
        Bounds in fit coordinates.
    log : bool
        The fit coordinate is ``log(value / origin)``, else ``value - origin``.
    unit : str
        Unit of the physical value.

    Every fit coordinate is 0 at the start: least_squares' first trust region
    is sized by the start vector, and absolute coordinates (a registration
    0.2 m away, log(K_b) = -7.5) made its first step leap into a region where a
    tendon is slack in every sample and its offset has no gradient.
    """

    name: str
    group: str
    origin: float
    lower: float
    upper: float
    log: bool
    unit: str

    #: fit coordinate of the start value
    start = 0.0

    def value(self, x: float) -> float:
        """Physical value of fit coordinate ``x``."""
        return self.origin * math.exp(x) if self.log else self.origin + x


def _articulating_sections(p: CatheterParameters) -> list[int]:
    """Sections a tendon terminates on: the ones whose bending the tendons drive directly."""
    return sorted({t.section for t in p.tendons})


def articulated_length(p: CatheterParameters) -> float:
    """Length [m] from the most proximal articulating section to the tip (the '% of length' of the
    tables)."""
    first = min(t.section for t in p.tendons)
    return float(sum(s.length for s in p.sections[first:]))


def _stiffness_entries(g: str, start: CatheterParameters) -> list[ParameterEntry]:
    """The entries of a stiffness or tendon-location group ``g`` of ``start``."""
    radius = start.outer_radius
    entries: list[ParameterEntry] = []
    if g == "Kb":
        for i in _articulating_sections(start):
            k = start.sections[i].bending_stiffness
            entries.append(
                ParameterEntry(
                    f"section_bending_stiffness[{i}]",
                    g,
                    k,
                    -math.log(10),
                    math.log(10),
                    True,
                    "N m^2",
                )
            )
    elif g == "Kt":
        for t in start.tendons:
            if math.isfinite(t.stiffness):  # an inextensible tendon stays so
                entries.append(
                    ParameterEntry(
                        f"tendon_stiffness[{t.name}]",
                        g,
                        t.stiffness,
                        -math.log(100),
                        math.log(100),
                        True,
                        "N",
                    )
                )
    elif g == "tendon_locations":
        # a shift of the tendon's location in every section it passes (straight tendons:
        # its location)
        for t in start.tendons:
            for axis, k in (("x", 0), ("z", 1)):
                d = float(t.location[-1, k])
                entries.append(
                    ParameterEntry(
                        f"tendon_locations_{axis}[{t.name}]",
                        g,
                        d,
                        -radius,
                        radius,
                        False,
                        "m",
                    )
                )
    return entries


def _length_entries(g: str, start: CatheterParameters) -> list[ParameterEntry]:
    """The entries of a length group ``g`` (zero offsets, free lengths, tip offset)."""
    names = start.tendon_names
    entries: list[ParameterEntry] = []
    if g == "zero_offsets":
        for j, name in enumerate(names):
            o = float(start.tendon_zero_offsets[j])
            entries.append(
                ParameterEntry(f"tendon_zero_offsets[{name}]", g, o, -0.02, 0.02, False, "m")
            )
    elif g == "free_lengths":
        for j, name in enumerate(names):
            f = float(start.tendon_free_lengths[j])
            entries.append(
                ParameterEntry(
                    f"tendon_free_lengths[{name}]",
                    g,
                    f,
                    -f,
                    max(5.0, 2 * f) - f,
                    False,
                    "m",
                )
            )
    elif g == "tip_offset":
        tip = float(start.tip_offset)
        entries.append(
            ParameterEntry("tip_offset", g, tip, -tip, max(0.05, 2 * tip) - tip, False, "m")
        )
    return entries


def _registration_entries(g: str, pivot_position: np.ndarray) -> list[ParameterEntry]:
    """The registration entries: the pivot's tracker-frame position, a rotation increment."""
    entries: list[ParameterEntry] = []
    for axis, k in zip("xyz", range(3)):  # where the pivot is in the tracker frame
        p = float(pivot_position[k])
        entries.append(
            ParameterEntry(f"registration.position.{axis}", g, p, -1.0, 1.0, False, "m")
        )
    for axis in "xyz":  # an increment of rotation about the tracker's axes, applied on the start
        entries.append(
            ParameterEntry(
                f"registration.rotation.{axis}",
                g,
                0.0,
                -math.pi / 2,
                math.pi / 2,
                False,
                "rad",
            )
        )
    return entries


class ParameterMap:
    """Parameter vector <-> (CatheterParameters, Registration) for a set of groups.

    Parameters
    ----------
    start : CatheterParameters
        The start catheter (the values of everything not fitted).
    registration : Registration
        The start registration.
    groups : sequence of str
        Groups to fit (:data:`GROUPS`).
    pivot : ndarray, shape (3,), optional
        Point of ``catheter_base`` [m] the registration's fit coordinates turn
        about (the centroid of the tracked points): its tracker-frame position
        and a rotation increment about it. About the base origin instead, ~0.8 m
        behind the tip on the default catheter, a rotation and a translation
        move the tracked points almost alike (|corr| > 0.99) and the fit stalls.
    """

    def __init__(
        self,
        start: CatheterParameters,
        registration: Registration,
        groups: Sequence[str],
        pivot: np.ndarray | None = None,
    ) -> None:
        self.start, self.registration = start, registration
        self.pivot = np.zeros(3) if pivot is None else np.asarray(pivot, dtype=float)
        pivot_position = registration.apply(self.pivot[None, :])[0]
        unknown = [g for g in groups if g not in GROUPS]
        if unknown:
            raise ValueError(
                f"fit: unknown parameter group {unknown[0]!r}; expected {', '.join(GROUPS)} "
                "or a preset "
                f"({', '.join(PRESETS)})"
            )
        self.groups = tuple(g for g in GROUPS if g in groups)
        entries: list[ParameterEntry] = []
        for g in self.groups:
            if g in ("Kb", "Kt", "tendon_locations"):
                entries.extend(_stiffness_entries(g, start))
            elif g in ("zero_offsets", "free_lengths", "tip_offset"):
                entries.extend(_length_entries(g, start))
            elif g == "registration":
                entries.extend(_registration_entries(g, pivot_position))
        self.entries = tuple(entries)
        self.x0 = np.array([e.start for e in entries])
        self.lower = np.array([e.lower for e in entries])
        self.upper = np.array([e.upper for e in entries])
        self._start_rotation = Rotation.from_rotvec(registration.rotation_vector)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def build(self, x: np.ndarray) -> tuple[CatheterParameters, Registration]:
        """The catheter and registration of fit vector ``x``."""
        p = self.start
        kb = [s.bending_stiffness for s in p.sections]
        kt = [t.stiffness for t in p.tendons]
        shifts = np.zeros((p.n_tendons, 2))
        offsets = np.array(p.tendon_zero_offsets, dtype=float)
        free = np.array(p.tendon_free_lengths, dtype=float)
        tip_offset = float(p.tip_offset)
        position = self.registration.apply(self.pivot[None, :])[0]  # of the pivot
        increment = np.zeros(3)
        index = {n: j for j, n in enumerate(p.tendon_names)}
        for e, value in zip(self.entries, x):
            v = e.value(float(value))
            key = e.name.split("[")[-1].rstrip("]")
            if e.group == "Kb":
                kb[int(key)] = v
            elif e.group == "Kt":
                kt[index[key]] = v
            elif e.group == "tendon_locations":
                j, k = index[key], 0 if e.name.startswith("tendon_locations_x") else 1
                shifts[j, k] = v - p.tendons[j].location[-1, k]
            elif e.group == "zero_offsets":
                offsets[index[key]] = v
            elif e.group == "free_lengths":
                free[index[key]] = v
            elif e.group == "tip_offset":
                tip_offset = v
            elif e.name.startswith("registration.position"):
                position["xyz".index(e.name[-1])] = v
            else:
                increment["xyz".index(e.name[-1])] = (
                    v  # origin 0: an increment on the start rotation
                )
        sections = [Section(s.length, s.axial_stiffness, kb[i]) for i, s in enumerate(p.sections)]
        tendons = [
            Tendon(t.name, t.section, t.location + shifts[j], kt[j])
            for j, t in enumerate(p.tendons)
        ]
        params = dataclasses.replace(
            p,
            sections=sections,
            tendons=tendons,
            tendon_zero_offsets=offsets,
            tendon_free_lengths=free,
            tip_offset=tip_offset,
        )
        if "registration" not in self.groups:
            return params, self.registration
        rotation = Rotation.from_rotvec(increment) * self._start_rotation
        # x_tracker = R (x - pivot) + position_pivot = R x + (position_pivot - R pivot)
        return params, Registration(position - rotation.apply(self.pivot), rotation.as_rotvec())

    def derivatives(self, x: np.ndarray, model: BeamConfigurationModel) -> ParameterDerivatives:
        """``d K_m^-1``, ``dD``, ``d L_t K_t^-1`` and ``d o`` per entry at fit vector ``x`` (model
        = its catheter).

        The tip offset and the registration do not enter the configuration: their rows are zero
        here (:meth:`.residuals.Residuals.jacobian` adds their direct terms).
        """
        p = self.start
        d = ParameterDerivatives.zeros(len(self.entries), model)
        km = np.diag(model.manipulator_stiffness)
        lt, kt = np.diag(model.tendon_length_matrix), np.diag(model.tendon_stiffness)
        index = {n: j for j, n in enumerate(p.tendon_names)}
        for k, e in enumerate(self.entries):
            key = e.name.split("[")[-1].rstrip("]")
            if e.group == "Kb":  # log coordinate: d(1/K_b)/dx = -1/K_b
                i = int(key)
                d.km_inv[k, 3 * i : 3 * i + 2] = -1.0 / km[3 * i : 3 * i + 2]
            elif e.group == "Kt":  # d(l_t/K_t)/dx = -l_t/K_t
                j = index[key]
                d.tendon_compliance[k, j] = -lt[j] / kt[j]
            elif e.group == "free_lengths":  # d(l_t/K_t)/d l_free = 1/K_t (0 if inextensible)
                j = index[key]
                d.tendon_compliance[k, j] = 1.0 / kt[j]
            elif e.group == "zero_offsets":
                d.zero_offsets[k, index[key]] = 1.0
            elif (
                e.group == "tendon_locations"
            ):  # column j of D is [d_z, -d_x, 1] in every section passed
                j = index[key]
                for i in range(p.tendons[j].section + 1):
                    if e.name.startswith("tendon_locations_x"):
                        d.coupling[k, 3 * i + 1, j] = -1.0
                    else:
                        d.coupling[k, 3 * i, j] = 1.0
        return d

    def rotation_increment(self, x: np.ndarray) -> np.ndarray:
        """The registration's rotation increment ``w`` (3,) [rad] of fit vector ``x`` (``R = exp(w)
        R_start``)."""
        w = np.zeros(3)
        for e, value in zip(self.entries, x):
            if e.name.startswith("registration.rotation"):
                w["xyz".index(e.name[-1])] = value
        return w

    def physical(self, x: np.ndarray) -> np.ndarray:
        """Physical values of the entries (stiffnesses exponentiated)."""
        return np.array([e.value(float(v)) for e, v in zip(self.entries, x)])
