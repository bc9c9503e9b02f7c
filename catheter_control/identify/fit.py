"""Identification of the beam configuration model: robust least squares over chosen parameter groups (issue 11 §2).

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

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import scipy.optimize
from scipy.spatial.transform import Rotation

from ..model.batch import batch_configurations, batch_tip
from ..model.beam import BeamConfigurationModel
from ..model.checks import MAX_STRAIN, tendon_limits
from ..model.parameter_files import load_yaml
from ..model.parameters import CatheterParameters, Section, Tendon
from .data import Samples, split_commands
from .jacobian import ParameterDerivatives, batch_tip_jacobians, configuration_sensitivities, \
    rotation_left_jacobian, skew


#: Parameter groups of :func:`identify` (``--fit``), in the order of the parameter vector.
GROUPS = ("Kb", "Kt", "tendon_locations", "zero_offsets", "free_lengths", "tip_offset", "registration")

#: Sensible tiers: what a tracker log usually determines well, then stiffness, then everything.
PRESETS: dict[str, tuple[str, ...]] = {
    "basic": ("zero_offsets", "tip_offset", "registration"),
    "stiffness": ("Kb", "zero_offsets", "tip_offset", "registration"),
    "full": GROUPS,
}

#: Which parameter of an inseparable pair is fixed first (higher = fixed first). The registration is never fixed:
#: a tracker frame is always needed, and a wrong one fixed would bias every other parameter.
FIX_PRIORITY = {"free_lengths": 6, "Kt": 5, "tendon_locations": 4, "tip_offset": 3, "zero_offsets": 2, "Kb": 1,
                "registration": 0}

#: A pair of parameters more correlated than this cannot be told apart by the data (variance inflation 1/(1 - 0.98^2)
#: = 25) -- when it matters: see RESOLUTION.
CORRELATION_LIMIT = 0.98
#: Standard error (fit coordinates: log for stiffnesses, m, rad) up to which a parameter counts as determined even
#: when correlated with another: with 1000 samples at 0.2 mm noise the zero offsets correlate at 0.98 with each
#: other and the registration's rotation with its translation at 0.99, and are still determined to ~0.05 mm /
#: 1 mrad; fixing them at a wrong start value would bias everything else.
RESOLUTION = {"Kb": 0.05, "Kt": 0.05, "tendon_locations": 2e-4, "zero_offsets": 2e-4, "free_lengths": 0.01,
              "tip_offset": 2e-4, "registration": 5e-3}
#: A parameter whose standard error exceeds this many times its RESOLUTION is not determined, correlated or not.
UNDETERMINED = 100.0
#: Normalised singular value (column-scaled Jacobian, relative to the largest) below which a direction is unseen.
SINGULAR_LIMIT = 1e-3
#: Weight [m] of the first (linear) pass's pull towards the start, per RESOLUTION of a parameter: negligible
#: against 1000 samples' residuals, decisive only along directions the linear model does not see.
PRIOR_WEIGHT = 1e-5
#: soft-L1 scale [m] of the first pass, before the noise is known.
INITIAL_F_SCALE = 1e-3
#: f_scale = this many robust noise standard deviations in the second pass.
F_SCALE_NOISE_MULTIPLE = 3.0
#: Least span of the tracked points, as a fraction of the articulated length, a log must have: tips that move less
#: than 1 % of it (0.6 mm on a 64 mm robot) bend it by about half a degree, within a tracker's noise -- nothing is
#: identifiable from that, and it is what a log in metres read as millimetres looks like.
MIN_TIP_SPAN = 0.01
#: How to read a log in other units (the message of :func:`check_plausible`).
UNITS_HINT = "a log in other units than read? catheter_identify --units m|mm"


# ----------------------------------------------------------------- registration
@dataclass(frozen=True)
class Registration:
    """``catheter_base`` in the tracker's frame: ``x_tracker = R x_base + position``.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Origin of ``catheter_base`` in the tracker frame [m].
    rotation_vector : ndarray, shape (3,)
        Axis-angle of ``R`` [rad].
    """

    position: np.ndarray
    rotation_vector: np.ndarray

    def __post_init__(self) -> None:
        for name in ("position", "rotation_vector"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.isfinite(v).all():
                raise ValueError(f"registration.{name}: expected 3 finite values, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)

    @classmethod
    def identity(cls) -> "Registration":
        """The tracker frame is ``catheter_base``."""
        return cls(np.zeros(3), np.zeros(3))

    @property
    def rotation(self) -> np.ndarray:
        """``R`` (3, 3)."""
        return Rotation.from_rotvec(self.rotation_vector).as_matrix()

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 3) in ``catheter_base`` -> tracker frame [m]."""
        return points @ self.rotation.T + self.position

    def to_dict(self) -> dict:
        """The YAML form (``registration:`` block) written beside the fitted parameters."""
        q = Rotation.from_rotvec(self.rotation_vector).as_quat()
        return {"registration": {
            "parent_frame": "tracker", "child_frame": "catheter_base",
            "position": [float(v) for v in self.position],
            "rotation_vector": [float(v) for v in self.rotation_vector],
            "quaternion_xyzw": [float(v) for v in q],
        }}

    @classmethod
    def from_file(cls, path: str | Path) -> "Registration":
        """Read a registration file (:meth:`to_dict`'s form; ``rotation_vector`` or ``quaternion_xyzw``).

        Raises
        ------
        ValueError
            Naming the file and the missing or malformed entry.
        """
        path = Path(path)
        document = load_yaml(path, "registration file")  # the strict reader: no aliases, bounded size and depth
        block = document.get("registration") if isinstance(document, dict) else None
        if not isinstance(block, dict):
            raise ValueError(f"{path}: expected a 'registration:' mapping with position and rotation_vector")
        try:
            position = block["position"]
            if "rotation_vector" in block:
                rotvec = block["rotation_vector"]
            elif "quaternion_xyzw" in block:
                q = np.asarray(block["quaternion_xyzw"], dtype=float)
                if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
                    raise ValueError(f"registration.quaternion_xyzw: expected 4 finite values, not all zero, "
                                     f"got {block['quaternion_xyzw']!r}")
                rotvec = Rotation.from_quat(q / np.linalg.norm(q)).as_rotvec()
            else:
                raise ValueError("registration: missing rotation_vector (or quaternion_xyzw)")
            return cls(position, rotvec)
        except KeyError:
            raise ValueError(f"{path}: registration: missing position [m]") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None


def fit_registration(base_points: np.ndarray, tracker_points: np.ndarray) -> Registration:
    """Least-squares rigid transform (Kabsch) taking ``base_points`` onto ``tracker_points`` (both (N, 3) [m])."""
    a_mean, b_mean = base_points.mean(axis=0), tracker_points.mean(axis=0)
    rotation, _ = Rotation.align_vectors(tracker_points - b_mean, base_points - a_mean)
    return Registration(b_mean - rotation.apply(a_mean), rotation.as_rotvec())


# ---------------------------------------------------------------- prediction
def predict(parameters: CatheterParameters, displacements: np.ndarray,
            model: BeamConfigurationModel | None = None,
            slack: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Configurations (N, 3m), tracked points (N, 3) and unit tangents (N, 3) in ``catheter_base``.

    Parameters
    ----------
    parameters : CatheterParameters
        The catheter (zero offsets, free lengths and tip offset included).
    displacements : ndarray, shape (N, n)
        Encoder readings [m].
    model : BeamConfigurationModel, optional
        The beam model of ``parameters`` if already built.
    slack : bool
        Slack-aware (eqs. 7-8); False: ``q = A (y_enc - offset)`` (eq. 5) as if tendons could push.
    """
    model = model or BeamConfigurationModel(parameters)
    if slack:
        q = batch_configurations(model, displacements)  # eqs. 7-8, zero offsets applied
    else:
        q = model.model_displacements(displacements) @ model.forward_matrix.T
    points, tangents = batch_tip(model, q)  # the tracked point: distal end + tip_offset along the tangent
    return q, points, tangents


def predict_tips(parameters: CatheterParameters, registration: Registration,
                 displacements: np.ndarray) -> np.ndarray:
    """Predicted tracked points (N, 3) in the tracker's frame [m]."""
    return registration.apply(predict(parameters, displacements)[1])


# ------------------------------------------------------------ parameter vector
@dataclass(frozen=True)
class ParameterEntry:
    """One scalar of the parameter vector.

    Attributes
    ----------
    name : str
        Parameter-file style name, e.g. ``section_bending_stiffness[1]``, ``tendon_zero_offsets[tendon_0]``.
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
    """Length [m] from the most proximal articulating section to the tip (the '% of length' of the tables)."""
    first = min(t.section for t in p.tendons)
    return float(sum(s.length for s in p.sections[first:]))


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

    def __init__(self, start: CatheterParameters, registration: Registration, groups: Sequence[str],
                 pivot: np.ndarray | None = None) -> None:
        self.start, self.registration = start, registration
        self.pivot = np.zeros(3) if pivot is None else np.asarray(pivot, dtype=float)
        pivot_position = registration.apply(self.pivot[None, :])[0]
        unknown = [g for g in groups if g not in GROUPS]
        if unknown:
            raise ValueError(f"fit: unknown parameter group {unknown[0]!r}; expected {', '.join(GROUPS)} or a preset "
                             f"({', '.join(PRESETS)})")
        self.groups = tuple(g for g in GROUPS if g in groups)
        entries: list[ParameterEntry] = []
        names = start.tendon_names
        radius = start.outer_radius
        for g in self.groups:
            if g == "Kb":
                for i in _articulating_sections(start):
                    k = start.sections[i].bending_stiffness
                    entries.append(ParameterEntry(f"section_bending_stiffness[{i}]", g, k, -math.log(10),
                                                  math.log(10), True, "N m^2"))
            elif g == "Kt":
                for t in start.tendons:
                    if math.isfinite(t.stiffness):  # an inextensible tendon stays so
                        entries.append(ParameterEntry(f"tendon_stiffness[{t.name}]", g, t.stiffness,
                                                      -math.log(100), math.log(100), True, "N"))
            elif g == "tendon_locations":
                # a shift of the tendon's location in every section it passes (straight tendons: its location)
                for t in start.tendons:
                    for axis, k in (("x", 0), ("z", 1)):
                        d = float(t.location[-1, k])
                        entries.append(ParameterEntry(f"tendon_locations_{axis}[{t.name}]", g, d, -radius,
                                                      radius, False, "m"))
            elif g == "zero_offsets":
                for j, name in enumerate(names):
                    o = float(start.tendon_zero_offsets[j])
                    entries.append(ParameterEntry(f"tendon_zero_offsets[{name}]", g, o, -0.02, 0.02, False, "m"))
            elif g == "free_lengths":
                for j, name in enumerate(names):
                    f = float(start.tendon_free_lengths[j])
                    entries.append(ParameterEntry(f"tendon_free_lengths[{name}]", g, f, -f, max(5.0, 2 * f) - f,
                                                  False, "m"))
            elif g == "tip_offset":
                tip = float(start.tip_offset)
                entries.append(ParameterEntry("tip_offset", g, tip, -tip, max(0.05, 2 * tip) - tip, False, "m"))
            elif g == "registration":
                for axis, k in zip("xyz", range(3)):  # where the pivot is in the tracker frame
                    p = float(pivot_position[k])
                    entries.append(ParameterEntry(f"registration.position.{axis}", g, p, -1.0, 1.0, False, "m"))
                for axis in "xyz":  # an increment of rotation about the tracker's axes, applied on the start
                    entries.append(ParameterEntry(f"registration.rotation.{axis}", g, 0.0, -math.pi / 2,
                                                  math.pi / 2, False, "rad"))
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
                increment["xyz".index(e.name[-1])] = v  # origin 0: an increment on the start rotation
        sections = [Section(s.length, s.axial_stiffness, kb[i]) for i, s in enumerate(p.sections)]
        tendons = [Tendon(t.name, t.section, t.location + shifts[j], kt[j]) for j, t in enumerate(p.tendons)]
        params = dataclasses.replace(p, sections=sections, tendons=tendons, tendon_zero_offsets=offsets,
                                     tendon_free_lengths=free, tip_offset=tip_offset)
        if "registration" not in self.groups:
            return params, self.registration
        rotation = Rotation.from_rotvec(increment) * self._start_rotation
        # x_tracker = R (x - pivot) + position_pivot = R x + (position_pivot - R pivot)
        return params, Registration(position - rotation.apply(self.pivot), rotation.as_rotvec())

    def derivatives(self, x: np.ndarray, model: BeamConfigurationModel) -> ParameterDerivatives:
        """``d K_m^-1``, ``dD``, ``d L_t K_t^-1`` and ``d o`` per entry at fit vector ``x`` (model = its catheter).

        The tip offset and the registration do not enter the configuration: their rows are zero here
        (:meth:`_Residuals.jacobian` adds their direct terms).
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
                d.km_inv[k, 3 * i: 3 * i + 2] = -1.0 / km[3 * i: 3 * i + 2]
            elif e.group == "Kt":  # d(l_t/K_t)/dx = -l_t/K_t
                j = index[key]
                d.tendon_compliance[k, j] = -lt[j] / kt[j]
            elif e.group == "free_lengths":  # d(l_t/K_t)/d l_free = 1/K_t (0 if inextensible)
                j = index[key]
                d.tendon_compliance[k, j] = 1.0 / kt[j]
            elif e.group == "zero_offsets":
                d.zero_offsets[k, index[key]] = 1.0
            elif e.group == "tendon_locations":  # column j of D is [d_z, -d_x, 1] in every section passed
                j = index[key]
                for i in range(p.tendons[j].section + 1):
                    if e.name.startswith("tendon_locations_x"):
                        d.coupling[k, 3 * i + 1, j] = -1.0
                    else:
                        d.coupling[k, 3 * i, j] = 1.0
        return d

    def rotation_increment(self, x: np.ndarray) -> np.ndarray:
        """The registration's rotation increment ``w`` (3,) [rad] of fit vector ``x`` (``R = exp(w) R_start``)."""
        w = np.zeros(3)
        for e, value in zip(self.entries, x):
            if e.name.startswith("registration.rotation"):
                w["xyz".index(e.name[-1])] = value
        return w

    def physical(self, x: np.ndarray) -> np.ndarray:
        """Physical values of the entries (stiffnesses exponentiated)."""
        return np.array([e.value(float(v)) for e, v in zip(self.entries, x)])


# ------------------------------------------------------------------ residuals
@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`identify`.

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
        soft-L1 scale [m]; None: :data:`F_SCALE_NOISE_MULTIPLE` times the noise estimated after a first pass.
    fix_unidentifiable : bool
        Fix the parameters the data cannot separate (module docstring) and refit.
    max_nfev : int
        Evaluation limit of each least-squares pass.
    progress : callable or None
        Called with one line after each least-squares pass (the CLI prints it on stderr: a fit of many samples
        takes minutes).
    jacobian : str
        ``"analytic"``: the residuals' Jacobian by the chain rule (:mod:`.jacobian`; each sample's slack set held
        fixed) for the steps and the covariance; ``"2-point"`` (or ``"3-point"``): scipy's finite differences for the
        steps and central differences for the covariance (the default: on a poorly posed start -- a symmetric
        single-section robot whose offsets' common mode only strains it -- the analytic steps reached a worse local
        minimum in a test, 0.84 mm held out against 0.31 mm; the analytic path is 2-3 x faster and equals central
        differences to ~5e-8 where both are defined).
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


class _Residuals:
    """Residual vector of a sample set for fit vectors of a :class:`ParameterMap`."""

    def __init__(self, mapping: ParameterMap, samples: Samples, options: FitOptions) -> None:
        self.mapping, self.samples = mapping, samples
        self.slack = True
        self.prior: np.ndarray | None = None  # weights [m per fit unit] of rows pulling x towards the start
        self.tangent_rows = None
        if samples.tangent is not None:
            rows = np.isfinite(samples.tangent).all(axis=1)
            self.tangent_rows = rows if rows.any() else None
        self.tangent_weight = options.tangent_weight
        self.q_mask = None
        if samples.configuration is not None:
            lengths = np.repeat([s.length for s in mapping.start.sections], 3)
            per = np.tile([0.5, 0.5, 1.0], mapping.start.n_sections)
            self.q_weight = options.configuration_weight * per * lengths ** np.tile([2, 2, 1], mapping.start.n_sections)
            # the articulating sections' curvatures only (the entries eq. 9 weighs): the shaft is seen over its
            # last few cm only and its fitted arc is dominated by what the camera cannot see; strains are tiny
            articulating = np.zeros(3 * mapping.start.n_sections, dtype=bool)
            for i in {t.section for t in mapping.start.tendons}:
                articulating[3 * i: 3 * i + 2] = True
            self.q_mask = np.isfinite(samples.configuration) & articulating
            self.q_measured = np.where(self.q_mask, samples.configuration, 0.0)

    def parts(self, x: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """Tip residuals (N, 3) [m] in the tracker frame (None without tips), configurations, tangents (base frame)."""
        params, registration = self.mapping.build(x)
        q, points, tangents = predict(params, self.samples.displacements, slack=self.slack)
        tip = None if self.samples.tip is None else registration.apply(points) - self.samples.tip
        return tip, q, tangents @ registration.rotation.T

    def __call__(self, x: np.ndarray) -> np.ndarray:
        try:
            tip, q, tangents = self.parts(x)
        except ValueError:  # a trial step outside the model's domain (singular C_m): a large, finite residual
            return np.full(self.size, 1.0)
        out = []
        if tip is not None:
            out.append(tip.ravel())
        if self.tangent_rows is not None:
            rows = self.tangent_rows
            out.append(self.tangent_weight * (tangents[rows] - self.samples.tangent[rows]).ravel())
        if self.q_mask is not None:
            out.append(((q - self.q_measured) * self.q_weight)[self.q_mask])
        if self.prior is not None:
            out.append(self.prior * (x - self.mapping.x0))
        r = np.concatenate(out)
        return np.where(np.isfinite(r), r, 1.0)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Analytic Jacobian (rows of :meth:`__call__`, columns of ``x``) by the chain rule (:mod:`.jacobian`).

        x -> (K_m, D, L_t K_t^-1, o) -> q (eqs. 2, 4, 5, 8; each sample's slack set fixed, the reduced system
        of its taut tendons) -> tracked point ``P(q) + tip_offset t(q)`` (model.tip's derivatives) -> tracker frame
        ``R (P - pivot) + position``, ``R = exp(w) R_start``: ``d(R u)/dw = -[R u]x J_l(w)``.
        """
        mapping = self.mapping
        P = len(mapping)
        try:
            params, registration = mapping.build(x)
            model = BeamConfigurationModel(params)
            q, dq = configuration_sensitivities(model, self.samples.displacements, mapping.derivatives(x, model),
                                                slack=self.slack)
            end, t, Jp, Jt = batch_tip_jacobians(model, q)
        except ValueError:  # the residual is a constant there (see __call__)
            return np.zeros((self.size, P))
        R = registration.rotation
        groups = [e.group for e in mapping.entries]
        tip_col = [k for k, g in enumerate(groups) if g == "tip_offset"]
        pos_cols = [k for k, e in enumerate(mapping.entries) if e.name.startswith("registration.position")]
        rot_cols = [k for k, e in enumerate(mapping.entries) if e.name.startswith("registration.rotation")]
        Jl = rotation_left_jacobian(mapping.rotation_increment(x)) if rot_cols else None
        dt = np.matmul(Jt, dq)  # (N, 3, P) base frame
        out = []
        if self.samples.tip is not None:
            d_point = np.matmul(Jp, dq) + params.tip_offset * dt
            if tip_col:
                d_point[:, :, tip_col[0]] += t
            d_tip = np.einsum("ij,njp->nip", R, d_point)
            if pos_cols:
                for axis, k in zip("xyz", pos_cols):
                    d_tip[:, "xyz".index(mapping.entries[k].name[-1]), k] += 1.0
            if rot_cols:
                lever = (end + params.tip_offset * t - mapping.pivot) @ R.T  # R (P - pivot), P the tracked point
                d_rot = -np.matmul(skew(lever), Jl)  # (N, 3, 3) columns w_x, w_y, w_z
                for k in rot_cols:
                    d_tip[:, :, k] += d_rot[:, :, "xyz".index(mapping.entries[k].name[-1])]
            out.append(d_tip.reshape(-1, P))
        if self.tangent_rows is not None:
            rows = self.tangent_rows
            d_tan = np.einsum("ij,njp->nip", R, dt[rows])
            if rot_cols:
                d_rot = -np.matmul(skew(t[rows] @ R.T), Jl)
                for k in rot_cols:
                    d_tan[:, :, k] += d_rot[:, :, "xyz".index(mapping.entries[k].name[-1])]
            out.append(self.tangent_weight * d_tan.reshape(-1, P))
        if self.q_mask is not None:
            out.append((dq * self.q_weight[None, :, None])[self.q_mask])
        if self.prior is not None:
            out.append(np.diag(self.prior))
        J = np.concatenate(out)
        return np.where(np.isfinite(J), J, 0.0)

    def noise_rows(self, r: np.ndarray) -> np.ndarray:
        """The tip rows of residual vector ``r`` (all of it without tips): where the noise is estimated."""
        return r[: 3 * len(self.samples)] if self.samples.tip is not None else r

    @property
    def size(self) -> int:
        n = 0 if self.samples.tip is None else 3 * len(self.samples)
        n += 0 if self.tangent_rows is None else 3 * int(self.tangent_rows.sum())
        n += 0 if self.q_mask is None else int(self.q_mask.sum())
        return n + (0 if self.prior is None else self.prior.size)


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
        Residual evaluations of all passes (a finite-difference Jacobian counted as one per parameter, an analytic one
        as one).
    seconds : float
        Wall time of the identification [s].
    per_sample : dict
        ``before``/``after`` tip error norms (N,) [m] and ``test`` mask, for the plot.
    warnings : list of str
        Fitted parameters not to trust (:func:`fit_warnings`): on a bound, or with a standard error larger than
        their value.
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
    """``--fit`` text: a preset name or comma-separated groups (ValueError naming an unknown one)."""
    text = text.strip()
    if text in PRESETS:
        return PRESETS[text]
    groups = tuple(g.strip() for g in text.split(",") if g.strip())
    if not groups:
        raise ValueError(f"--fit: expected a preset ({', '.join(PRESETS)}) or groups ({', '.join(GROUPS)}), got {text!r}")
    for g in groups:
        if g not in GROUPS:
            raise ValueError(f"--fit: unknown parameter group {g!r}; expected groups {', '.join(GROUPS)} or a preset "
                             f"{', '.join(PRESETS)}")
    return groups


def error_statistics(errors: np.ndarray) -> dict:
    """``mean, median, p95, max`` (and ``count``) of error norms [m]."""
    e = np.asarray(errors, dtype=float)
    if e.size == 0:
        return {"count": 0, "mean": float("nan"), "median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"count": int(e.size), "mean": float(e.mean()), "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def _robust_sigma(r: np.ndarray) -> float:
    """Normal-consistent MAD of residual components [m]."""
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) if r.size else 0.0


def _jacobian(fun, x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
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


def _covariance(J: np.ndarray, r: np.ndarray, f_scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sigma^2 (J_w^T J_w)^-1`` with soft-L1 IRLS weights; also the column-normalised singular values
    (relative to the largest) and right singular vectors (rows).

    ``sigma`` is the MAD of the residuals: the weighted residual variance would
    still count each gross outlier with ~sqrt(f_scale / |r|) of its size, and a
    1 % of 10 mm outliers at 0.2 mm noise inflates it ~5 times.
    """
    z = (r / f_scale) ** 2
    w = (1.0 + z) ** -0.25  # sqrt(rho'(z)) of soft_l1: rho'(z) = (1 + z)^-1/2
    Jw = J * w[:, None]
    sigma2 = _robust_sigma(r) ** 2
    norms = np.linalg.norm(Jw, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Jn = Jw / norms
    _, s, vt = np.linalg.svd(Jn, full_matrices=False)
    # (J^T J)^-1 = N^-1 (Jn^T Jn)^-1 N^-1 through the SVD; an unseen direction gets a huge (not zero) variance
    inv_s2 = 1.0 / np.maximum(s, s[0] * 1e-12) ** 2
    cov_n = (vt.T * inv_s2) @ vt
    cov = sigma2 * cov_n / np.outer(norms, norms)
    return cov, s / s[0], vt


class _Analysis:
    def __init__(self, cov: np.ndarray, singular: np.ndarray) -> None:
        self.cov, self.singular = cov, singular
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        self.se = se
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(se, se)
        self.corr = np.where(np.isfinite(corr), corr, 0.0)
        np.fill_diagonal(self.corr, 1.0)


def _select_fixed(mapping: ParameterMap, free: list[int], J: np.ndarray, r: np.ndarray, f_scale: float,
                  x: np.ndarray) -> list[tuple[int, str]]:
    """Indices (into ``mapping.entries``) to fix, with the reason, by removing columns until the rest is separable."""
    chosen: list[tuple[int, str]] = []
    free = list(free)
    entries = mapping.entries
    while len(free) > 1:
        cols = J[:, free]
        cov, singular, vt = _covariance(cols, r, f_scale)
        a = _Analysis(cov, singular)
        off = np.abs(a.corr) - np.eye(len(free))
        # pairs that are correlated AND not determined to the resolution anyway
        ratio = a.se / np.array([RESOLUTION[entries[k].group] for k in free])
        # candidates: a parameter not determined to its resolution, not the registration, correlated with another
        fixable = np.array([entries[k].group != "registration" for k in free])
        candidate = (ratio > 1.0) & fixable
        off = np.where(candidate[:, None], off, 0.0)
        i, j = np.unravel_index(np.argmax(off), off.shape)
        if off[i, j] > CORRELATION_LIMIT:
            # of the candidates correlated beyond the limit: the one of the highest priority, then the loosest
            rows = np.flatnonzero(off.max(axis=1) > CORRELATION_LIMIT)
            pick = max(rows, key=lambda k: (FIX_PRIORITY[entries[free[k]].group], ratio[k]))
            other = int(np.argmax(off[pick]))
            reason = (f"|corr| = {off[pick, other]:.4f} > {CORRELATION_LIMIT} with {entries[free[other]].name} and "
                      f"standard error {a.se[pick]:.3g} > {RESOLUTION[entries[free[pick]].group]:g}"
                      f"{' (log)' if entries[free[pick]].log else ''}: the data cannot separate them")
        elif (ratio[fixable] > UNDETERMINED).any():
            pick = max(np.flatnonzero(fixable & (ratio > UNDETERMINED)),
                       key=lambda k: (FIX_PRIORITY[entries[free[k]].group], ratio[k]))
            e = entries[free[pick]]
            reason = (f"standard error {a.se[pick]:.3g}{' (log)' if e.log else ''} > {UNDETERMINED:g} x "
                      f"{RESOLUTION[e.group]:g}: the data do not determine it (a tendon slack in every sample, a "
                      f"displacement the tip does not see)")
        elif singular[-1] < SINGULAR_LIMIT:
            v = np.where(fixable, vt[-1], 0.0)
            if not (np.abs(v) > 0.5 * np.abs(vt[-1]).max()).any():
                # the unseen direction is the registration's own (it is never fixed): nothing to fix helps
                weak = [entries[free[k]].name for k in np.flatnonzero(np.abs(vt[-1]) > 0.5 * np.abs(vt[-1]).max())]
                # the measured tips did move (check_plausible): the model's do not, at these parameters
                raise ValueError(f"fit: the registration is not determined at the parameters the fit reached "
                                 f"(normalised singular value {singular[-1]:.2e} < {SINGULAR_LIMIT} along "
                                 f"{', '.join(weak)}): the model's tracked points barely move over the samples there "
                                 f"(e.g. zero offsets at which the tendons are slack in every sample); give a known "
                                 f"registration (--registration), fit fewer groups (--fit) or hold out other commands "
                                 f"(--seed)")
            big = np.flatnonzero(np.abs(v) > 0.5 * np.abs(v).max())
            pick = max(big, key=lambda k: (FIX_PRIORITY[entries[free[k]].group], abs(v[k])))
            partners = [entries[free[k]].name for k in big if k != pick]
            reason = (f"normalised singular value {singular[-1]:.2e} < {SINGULAR_LIMIT}: the tip data barely see it"
                      + (f" (together with {', '.join(partners)})" if partners else ""))
        else:
            break
        chosen.append((free[pick], reason))
        del free[pick]
    return chosen


def check_plausible(start: CatheterParameters, samples: Samples) -> None:
    """Refuse samples that the catheter cannot have produced, as a wrong length unit gives them.

    * an encoder reading beyond what the model can mean (:func:`~catheter_control.model.checks.tendon_limits`:
      half the tendon's length, plus its zero offset);
    * a tracked point farther from the median of the others than the catheter can reach (twice its length
      at :data:`~catheter_control.model.checks.MAX_STRAIN` stretch, plus the tip offset): every tracked point lies
      within that of the base;
    * tracked points that span less than :data:`MIN_TIP_SPAN` of the articulated length.

    Raises
    ------
    ValueError
        Naming the tendon or tip column, the row (:meth:`Samples.where`) and the hint :data:`UNITS_HINT`.
    """
    limit = tendon_limits(start)[0] + np.abs(start.tendon_zero_offsets)
    beyond = np.abs(samples.displacements) > limit
    if beyond.any():
        k, j = (int(v[0]) for v in np.nonzero(beyond))
        raise ValueError(f"samples: {samples.where(k)}, tendon {start.tendon_names[j]}: encoder reading "
                         f"{samples.displacements[k, j]:.4g} m is beyond what the catheter can mean, |y| <= "
                         f"{limit[j]:.4g} m (half the tendon's length); {UNITS_HINT}")
    if samples.tip is None:
        return
    reach = 2.0 * (sum(s.length for s in start.sections) * (1.0 + MAX_STRAIN) + start.tip_offset)
    distance = np.linalg.norm(samples.tip - np.median(samples.tip, axis=0), axis=1)
    if (distance > reach).any():
        k = int(np.argmax(distance > reach))
        raise ValueError(f"samples: {samples.where(k)}, tip_x,tip_y,tip_z: the tracked point is {distance[k]:.4g} m "
                         f"from the median of the others, farther than the catheter reaches ({reach:.4g} m); "
                         f"{UNITS_HINT}")
    span, length = float(distance.max()), articulated_length(start)
    if span < MIN_TIP_SPAN * length:
        raise ValueError(f"samples: the tracked points lie within {span * 1e3:.3g} mm of their median, less than "
                         f"{MIN_TIP_SPAN:.0%} of the articulated length ({length * 1e3:.4g} mm): the log does not "
                         f"bend the catheter measurably; {UNITS_HINT}")


def fit_warnings(mapping: ParameterMap, free: Sequence[int], x: np.ndarray, active: dict, values: dict,
                 standard_errors: dict) -> list[str]:
    """One line per fitted parameter not to trust: on a bound (least_squares' active set) or with a standard error
    larger than its value. The registration's entries are coordinates of a frame (a position about the tracker's
    arbitrary origin, a rotation increment that is 0 at the start by construction): near 0 they are no less
    determined, so only their bounds count."""
    out = []
    for k in free:
        e = mapping.entries[k]
        v, se = values[e.name], standard_errors[e.name]
        side = active.get(k, 0)
        if side:
            bound = e.value(float(mapping.lower[k] if side < 0 else mapping.upper[k]))
            out.append(f"{e.name} = {v:.6g} {e.unit} is on its {'lower' if side < 0 else 'upper'} bound "
                       f"({bound:.6g} {e.unit}): the data pull it beyond; its standard error ({se:.3g}) means little")
        elif e.group != "registration" and se > abs(v):
            out.append(f"{e.name} = {v:.6g} {e.unit} has a standard error ({se:.3g} {e.unit}) larger than itself: "
                       f"the data do not determine it")
    return out


def identify(start: CatheterParameters, samples: Samples, options: FitOptions | None = None) -> IdentificationResult:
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
        For samples of another catheter, too few samples or commands for the chosen parameters (naming them).
    """
    began = time.perf_counter()
    options = options or FitOptions()
    if samples.displacements.shape[1] != start.n_tendons:
        raise ValueError(f"samples: {samples.displacements.shape[1]} tendon displacements per sample, the catheter has "
                         f"{start.n_tendons} tendons ({', '.join(start.tendon_names)})")
    if samples.configuration is not None and samples.configuration.shape[1] != 3 * start.n_sections:
        raise ValueError(f"samples: configurations of {samples.configuration.shape[1]} values, expected "
                         f"{3 * start.n_sections} (3 per section)")
    if options.jacobian not in JACOBIANS:
        raise ValueError(f"jacobian: expected one of {', '.join(JACOBIANS)}, got {options.jacobian!r}")
    check_plausible(start, samples)
    analytic = options.jacobian == "analytic"
    groups = tuple(options.groups)
    if options.registration is not None or samples.tip is None:
        groups = tuple(g for g in groups if g != "registration")  # given, or nothing in a tracker frame to register
    if samples.tip is None:
        groups = tuple(g for g in groups if g != "tip_offset")
    train, test = split_commands(samples, options.test_fraction, options.seed)
    train_set, test_set = samples.subset(train), samples.subset(test)

    if options.registration is not None:
        registration0 = options.registration
    elif samples.tip is not None:
        registration0 = fit_registration(predict(start, train_set.displacements)[1], train_set.tip)
    else:
        registration0 = Registration.identity()
    pivot = predict(start, train_set.displacements)[1].mean(axis=0) if samples.tip is not None else None
    mapping = ParameterMap(start, registration0, groups, pivot)
    if len(mapping) == 0:
        raise ValueError(f"fit: nothing to fit (groups {', '.join(options.groups) or 'none'}); expected at least one "
                         f"of {', '.join(GROUPS)}")
    residuals = _Residuals(mapping, train_set, options)
    if residuals.size < 3 * len(mapping):
        raise ValueError(
            f"too few samples for the chosen parameters: {len(train_set)} training samples ({residuals.size} "
            f"residuals) for {len(mapping)} parameters ({', '.join(mapping.groups)}); need at least "
            f"{3 * len(mapping)} residuals, i.e. about {math.ceil(len(mapping) * 1.25 / (1 - options.test_fraction))} "
            f"samples, or fit fewer groups")

    evaluations = 0
    free = list(range(len(mapping)))
    x_full = mapping.x0.copy()
    active: dict[int, int] = {}  # entry -> -1/+1 on its lower/upper bound at the last pass (least_squares' mask)
    passes = 0

    def solve(free_idx: list[int], x_start: np.ndarray, f_scale: float) -> np.ndarray:
        nonlocal evaluations, active, passes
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
        out = scipy.optimize.least_squares(fun, x0, jac=jac if analytic else options.jacobian, bounds=(lo, hi),
                                           loss="soft_l1", f_scale=f_scale, x_scale="jac",
                                           max_nfev=options.max_nfev, method="trf")
        # an analytic Jacobian evaluation costs about one residual evaluation
        evaluations += out.nfev + out.njev * (1 if analytic else len(free_idx))
        active = {k: int(a) for k, a in zip(free_idx, out.active_mask) if a}
        passes += 1
        if options.progress is not None:
            options.progress(f"fit pass {passes} ({len(free_idx)} parameters, "
                             f"{'slack-aware' if residuals.slack else 'linear'}, f_scale {f_scale * 1e3:.3g} mm): "
                             f"cost {out.cost:.4g}, {evaluations} evaluations, {time.perf_counter() - began:.0f} s")
        x = base.copy()
        x[free_idx] = out.x
        return x

    fixed: list[FixedParameter] = []
    f_scale = options.f_scale or INITIAL_F_SCALE
    for _ in range(4):  # fit, find what the data cannot separate, fix it, refit (it rarely takes more than 2)
        # from the previous solution, the fixed ones back at their start values: it stays in the basin it found
        fixed_index = [k for k in range(len(mapping)) if k not in free]
        x_full[fixed_index] = mapping.x0[fixed_index]
        # first without slack (eq. 5): a nominal start often has some tendon slack in most samples, where its
        # offset has no gradient and the slack-aware fit cannot move it back; then slack-aware (eq. 8)
        # offset has no gradient and the slack-aware fit cannot move it back. The linear model cannot see some
        # directions the slack-aware one does (the common mode of a symmetric robot's zero offsets only strains it
        # axially, until a tendon goes slack): a weak pull towards the start (PRIOR_WEIGHT) keeps this first pass
        # from wandering along them; the slack-aware pass after it has none.
        residuals.slack = False
        residuals.prior = np.array([PRIOR_WEIGHT / RESOLUTION[e.group] for e in mapping.entries])
        x_fit = solve(free, x_full, options.f_scale or INITIAL_F_SCALE)
        residuals.slack, residuals.prior = True, None
        x_fit = solve(free, x_fit, options.f_scale or INITIAL_F_SCALE)
        if options.f_scale is None:
            sigma = _robust_sigma(residuals.noise_rows(residuals(x_fit)))
            f_scale = F_SCALE_NOISE_MULTIPLE * max(sigma, 1e-6)
            x_fit = solve(free, x_fit, f_scale)
        x_full = x_fit
        if not options.fix_unidentifiable:
            break
        J = residuals.jacobian(x_full) if analytic else _jacobian(residuals, x_full, mapping.lower, mapping.upper)
        evaluations += 1 if analytic else 2 * x_full.size + 1
        chosen = _select_fixed(mapping, free, J, residuals(x_full), f_scale, x_full)
        if not chosen:
            break
        for k, reason in chosen:
            e = mapping.entries[k]
            fixed.append(FixedParameter(e.name, e.value(e.start), reason))
            free.remove(k)
        if not free:
            break

    r = residuals(x_full)
    if not free:
        J = np.zeros((r.size, 0))
    elif analytic:
        J = residuals.jacobian(x_full)[:, free]
    else:
        J = _jacobian(residuals, x_full, mapping.lower, mapping.upper)[:, free]
    evaluations += 1 if analytic else 2 * x_full.size + 1
    if free:
        cov, _, _ = _covariance(J, r, f_scale)
        analysis = _Analysis(cov, np.ones(len(free)))
    params, registration = mapping.build(x_full)
    values, start_values, standard_errors = {}, {}, {}
    for pos, k in enumerate(free):
        e = mapping.entries[k]
        v = e.value(float(x_full[k]))
        values[e.name] = v
        start_values[e.name] = e.value(e.start)
        se = float(analysis.se[pos])
        standard_errors[e.name] = v * se if e.log else se  # d exp(x) = exp(x) dx

    per_sample: dict = {"test": test}
    errors: dict = {}
    for label, (p, reg) in (("before", (start, registration0)), ("after", (params, registration))):
        q, points, _ = predict(p, samples.displacements)
        stats = {}
        if samples.tip is not None:
            e_tip = np.linalg.norm(reg.apply(points) - samples.tip, axis=1)
            per_sample[label] = e_tip
            stats = {"train": error_statistics(e_tip[train]), "test": error_statistics(e_tip[test])}
        if samples.configuration is not None:
            d = np.where(np.isfinite(samples.configuration), q - samples.configuration, 0.0)
            e_q = np.linalg.norm(d, axis=1)
            stats["configuration"] = {"train": error_statistics(e_q[train]), "test": error_statistics(e_q[test])}
        errors[label] = stats
    tip_rows = r[: 3 * len(train_set)] if samples.tip is not None else r
    return IdentificationResult(
        parameters=params, registration=registration, start_parameters=start, start_registration=registration0,
        values=values, start_values=start_values, standard_errors=standard_errors,
        correlations=analysis.corr if free else np.zeros((0, 0)), fixed=fixed, errors=errors,
        noise=_robust_sigma(tip_rows), f_scale=f_scale, n_train=int(train.sum()), n_test=int(test.sum()),
        train_commands=int(np.unique(samples.command[train]).size),
        test_commands=int(np.unique(samples.command[test]).size),
        evaluations=evaluations, seconds=time.perf_counter() - began, per_sample=per_sample,
        warnings=fit_warnings(mapping, free, x_full, active, values, standard_errors))
