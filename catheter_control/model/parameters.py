"""Catheter parameters: sections and tendons of the beam configuration model.

All values are SI (REP 103): lengths in metres, axial and tendon stiffness
(EA) in newtons, bending stiffness (EI) in N·m². The paper's Table I is in
millimetres; ``config/catheter.yaml`` gives its values converted, with the
original beside each one.

The ROS parameter form is a set of flat typed lists under ``catheter.`` (so
``ros2 param get`` can show every one of them)::

    /**:
      ros__parameters:
        catheter:
          section_lengths: [0.7, 0.064, 0.061] # l0_i [m] section_axial_stiffness: [8890.0, ...] #
          K_a,i [N] section_bending_stiffness: [10.0, ...] # K_b,i [N m^2] tendon_names: [tendon_0,
          ...] tendon_sections: [1, 1, 2, 2] # section a tendon ends on tendon_locations_x: [...] #
          d_x [m] tendon_locations_z: [...] # d_z [m] tendon_stiffness: [4450.0, ...] # K_t,j [N],
          .inf = inextensible outer_radius: 0.002 # [m] # optional (identification), default zeros:
          tendon_zero_offsets: [0.0, ...] # encoder zero per tendon [m] tendon_free_lengths: [0.0,
          ...] # tendon length outside the catheter [m] tip_offset: 0.0 # distal end -> tracked
          point [m]

``tendon_locations_x``/``_z`` hold either one value per tendon (a tendon routed
straight along the catheter) or, for tendons that are not routed straight,
``tendon_sections[j] + 1`` values per tendon, tendon by tendon: its location in
section 0, 1, ... up to the section it terminates on.

The three optional entries describe a real catheter as a drive and a tracker
see it, without changing the model of the sections (all default to zero,
which is the paper's model exactly):

``tendon_zero_offsets``
    The encoder reading of each tendon at the model's zero displacement: an
    encoder reading ``y_enc`` is the model displacement ``y = y_enc - offset``
    (:meth:`~catheter_control.model.beam.BeamConfigurationModel.model_displacements`).
``tendon_free_lengths``
    Length of each tendon outside the catheter (in the drive unit and the
    sheath), which stretches under the tension as the length inside does: it is
    added to the tendon's ``L_t`` in eq. 4's ``L_t K_t^-1`` term.
``tip_offset``
    Distance along the tip tangent from the distal end of the last section to
    the tracked point (an EM sensor, a marker band)
    (:func:`~catheter_control.model.batch.batch_tip`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .checks import instance, numeric_array, positive_number
from .schema import ParameterSpec, Schema, schema_types

#: Prefix of the model's parameters in the ROS parameter file.
PARAMETER_PREFIX = "catheter"

#: The catheter's ROS parameters (under ``catheter.``): name, type, unit, description.
CATHETER_SCHEMA: Schema = (
    ParameterSpec("section_lengths", "double_array", "l0 per section, proximal to distal", "m"),
    ParameterSpec("section_axial_stiffness", "double_array", "K_a (EA) per section", "N"),
    ParameterSpec("section_bending_stiffness", "double_array", "K_b (EI) per section", "N m^2"),
    ParameterSpec("tendon_names", "string_array", "tendon names, grouped by termination section"),
    ParameterSpec("tendon_sections", "integer_array", "section each tendon terminates on"),
    ParameterSpec(
        "tendon_locations_x",
        "double_array",
        "d_x per tendon (or per tendon and section passed)",
        "m",
    ),
    ParameterSpec(
        "tendon_locations_z",
        "double_array",
        "d_z per tendon (or per tendon and section passed)",
        "m",
    ),
    ParameterSpec(
        "tendon_stiffness", "double_array", "K_t (EA) per tendon; .inf = inextensible", "N"
    ),
    ParameterSpec("outer_radius", "double", "catheter outer radius", "m"),
    ParameterSpec(
        "tendon_zero_offsets",
        "double_array",
        "encoder reading per tendon at the model's zero "
        "displacement (model y = encoder y - offset); default zeros",
        "m",
    ),
    ParameterSpec(
        "tendon_free_lengths",
        "double_array",
        "tendon length outside the catheter per tendon, added to "
        "L_t for tendon stretch (eq. 4); >= 0, default zeros",
        "m",
        0.0,
    ),
    ParameterSpec(
        "tip_offset",
        "double",
        "distance along the tip tangent from the distal end to the tracked "
        "point; >= 0, default 0",
        "m",
        0.0,
    ),
)
#: Fields a parameter file may leave out (they have a default: outer radius 2 mm, the others zero).
OPTIONAL_PARAMETERS = ("outer_radius", "tendon_zero_offsets", "tendon_free_lengths", "tip_offset")

#: Flat parameter names and the ROS type each must have in a parameter file.
PARAMETER_TYPES: dict[str, str] = schema_types(CATHETER_SCHEMA)


@dataclass(frozen=True, eq=False)
class Section:
    """One serial section of the catheter (a row block of eq. 10).

    Parameters
    ----------
    length : float
        Undeformed section length ``l0`` [m].
    axial_stiffness : float
        Axial stiffness ``K_a`` (EA) [N].
    bending_stiffness : float
        Bending stiffness ``K_b`` (EI) [N·m²].
    """

    length: float
    axial_stiffness: float
    bending_stiffness: float

    def __post_init__(self) -> None:
        positive_number("section.length", self.length, "m")
        positive_number("section.axial_stiffness", self.axial_stiffness, "N")
        positive_number("section.bending_stiffness", self.bending_stiffness, "N m^2")


@dataclass(frozen=True, eq=False)
class Tendon:
    """One tendon: where it runs in the cross section and where it terminates.

    Parameters
    ----------
    name : str
        Unique tendon name (the ``JointState`` name on the interface).
    section : int
        Index of the section the tendon terminates on (0 = most proximal).
    location : array_like
        ``[d_x, d_z]`` [m] in the section cross section, for a tendon routed
        straight; or an array of shape ``(section + 1, 2)`` with its location
        in each section it passes through, proximal to distal.
    stiffness : float
        Tendon stiffness ``K_t`` (EA) [N]; ``math.inf`` for an inextensible tendon.
    """

    name: str
    section: int
    location: np.ndarray
    stiffness: float = math.inf

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"tendon name: expected a non-empty string, got {self.name!r}")
        if isinstance(self.section, bool) or not isinstance(self.section, (int, np.integer)):
            raise ValueError(
                f"tendon {self.name!r} section: expected an integer section index, got "
                f"{self.section!r}"
            )
        if self.section < 0:
            raise ValueError(
                f"tendon {self.name!r} section: expected a section index >= 0, got {self.section}"
            )
        loc = numeric_array(
            f"tendon {self.name!r} location", self.location, "[d_x, d_z] in metres"
        )
        if loc.shape == (2,):
            loc = np.tile(loc, (self.section + 1, 1))
        if loc.shape != (self.section + 1, 2):
            raise ValueError(
                f"tendon {self.name!r} location: expected [d_x, d_z] or one [d_x, d_z] "
                "per section "
                f"0..{self.section} (shape ({self.section + 1}, 2)), got shape {loc.shape}"
            )
        if not np.isfinite(loc).all():
            raise ValueError(
                f"tendon {self.name!r} location: expected finite values [m], got {loc.tolist()}"
            )
        loc.setflags(write=False)
        object.__setattr__(self, "location", loc)
        object.__setattr__(self, "section", int(self.section))
        stiffness = self.stiffness
        if (
            isinstance(stiffness, bool)
            or not isinstance(stiffness, (int, float, np.integer, np.floating))
            or math.isnan(stiffness)
            or stiffness <= 0
        ):
            raise ValueError(
                f"tendon {self.name!r} stiffness: expected K_t > 0 [N] (inf for an inextensible "
                f"tendon), got {self.stiffness!r}"
            )
        object.__setattr__(self, "stiffness", float(stiffness))

    @property
    def routed_straight(self) -> bool:
        """True when the tendon has the same cross-section location in every section."""
        return bool(np.all(self.location == self.location[0]))


@dataclass(frozen=True, eq=False)
class CatheterParameters:
    """A tendon-driven catheter: serial sections and the tendons that drive them.

    Tendons must be grouped by the section they terminate on, proximal to
    distal, as the paper orders ``tau`` (this makes ``D`` of eq. 10 upper
    block-triangular).

    Parameters
    ----------
    sections : sequence of Section
        Sections, proximal (0) to distal.
    tendons : sequence of Tendon
        Tendons, grouped by termination section, proximal to distal.
    outer_radius : float
        Outer radius of the catheter [m] (used by shape sensing and the simulated camera).
    tendon_zero_offsets : array_like, shape (n,), optional
        Encoder reading [m] of each tendon at the model's zero displacement:
        the model displacement is ``y = y_encoder - offset``. Default zeros.
    tendon_free_lengths : array_like, shape (n,), optional
        Length [m] (>= 0) of each tendon outside the catheter (drive unit,
        sheath), added to its ``L_t`` for the tendon stretch of eq. 4. Default zeros.
    tip_offset : float
        Distance [m] (>= 0) along the tip tangent from the distal end to the
        tracked point (sensor, marker band). Default 0.
    """

    sections: tuple[Section, ...]
    tendons: tuple[Tendon, ...]
    outer_radius: float = 0.002
    tendon_zero_offsets: np.ndarray | None = None
    tendon_free_lengths: np.ndarray | None = None
    tip_offset: float = 0.0
    _name_index: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sections", tuple(self.sections))
        object.__setattr__(self, "tendons", tuple(self.tendons))
        for i, section in enumerate(self.sections):
            instance(f"sections[{i}]", section, Section)
        for j, tendon in enumerate(self.tendons):
            instance(f"tendons[{j}]", tendon, Tendon)
        if not self.sections:
            raise ValueError("catheter.section_lengths: expected at least one section, got none")
        if not self.tendons:
            raise ValueError("catheter.tendon_names: expected at least one tendon, got none")
        m = len(self.sections)
        seen: dict[str, int] = {}
        previous = 0
        for j, tendon in enumerate(self.tendons):
            if tendon.name in seen:
                raise ValueError(
                    f"catheter.tendon_names: duplicate name {tendon.name!r} (tendons "
                    f"{seen[tendon.name]} and {j})"
                )
            seen[tendon.name] = j
            if tendon.section >= m:
                raise ValueError(
                    f"catheter.tendon_sections[{j}]: tendon {tendon.name!r} terminates on section "
                    f"{tendon.section}, but the catheter has sections 0..{m - 1}"
                )
            if tendon.section < previous:
                raise ValueError(
                    f"catheter.tendon_sections[{j}]: expected tendons grouped by "
                    "termination section, "
                    f"proximal to distal (non-decreasing), got {tendon.section} after {previous}"
                )
            previous = tendon.section
        positive_number("catheter.outer_radius", self.outer_radius, "m")
        n = len(self.tendons)
        for key in ("tendon_zero_offsets", "tendon_free_lengths"):
            object.__setattr__(
                self, key, _per_tendon(key, getattr(self, key), n, key == "tendon_free_lengths")
            )
        tip = self.tip_offset
        if (
            isinstance(tip, (bool, np.bool_))
            or not isinstance(tip, (int, float, np.integer, np.floating))
            or not math.isfinite(tip)
            or tip < 0
        ):
            raise ValueError(
                f"{PARAMETER_PREFIX}.tip_offset: expected a finite distance >= 0 [m] "
                "along the tip "
                f"tangent, got {tip!r}"
            )
        object.__setattr__(self, "tip_offset", float(tip))
        object.__setattr__(self, "_name_index", seen)

    @property
    def n_sections(self) -> int:
        """Number of sections ``m``."""
        return len(self.sections)

    @property
    def n_tendons(self) -> int:
        """Number of tendons ``n``."""
        return len(self.tendons)

    @property
    def tendon_names(self) -> tuple[str, ...]:
        """Tendon names in model order."""
        return tuple(t.name for t in self.tendons)

    def tendon_index(self, name: str) -> int:
        """Index of the tendon called ``name``; ValueError naming the known tendons otherwise."""
        try:
            return self._name_index[name]
        except KeyError:
            raise ValueError(
                f"unknown tendon {name!r}: expected one of {', '.join(self.tendon_names)}"
            ) from None

    def scaled(self, length_scale: float) -> "CatheterParameters":
        """The same catheter with every length multiplied by ``length_scale``.

        Forces are unchanged, so ``K_a`` and ``K_t`` stay and ``K_b`` scales with
        the square of the length scale. Used to check dimensional consistency.
        """
        c = positive_number("length_scale", length_scale)
        return CatheterParameters(
            sections=[
                Section(s.length * c, s.axial_stiffness, s.bending_stiffness * c * c)
                for s in self.sections
            ],
            tendons=[Tendon(t.name, t.section, t.location * c, t.stiffness) for t in self.tendons],
            outer_radius=self.outer_radius * c,
            tendon_zero_offsets=self.tendon_zero_offsets * c,
            tendon_free_lengths=self.tendon_free_lengths * c,
            tip_offset=self.tip_offset * c,
        )

    # ----------------------------------------------------------------- ROS form
    def to_ros_parameters(self) -> dict[str, Any]:
        """Flat typed lists as they appear under ``catheter.`` in the parameter file."""
        straight = all(t.routed_straight for t in self.tendons)
        locs = [t.location[:1] if straight else t.location for t in self.tendons]
        stacked = np.vstack(locs)
        return {
            "section_lengths": [float(s.length) for s in self.sections],
            "section_axial_stiffness": [float(s.axial_stiffness) for s in self.sections],
            "section_bending_stiffness": [float(s.bending_stiffness) for s in self.sections],
            "tendon_names": list(self.tendon_names),
            "tendon_sections": [t.section for t in self.tendons],
            "tendon_locations_x": stacked[:, 0].tolist(),
            "tendon_locations_z": stacked[:, 1].tolist(),
            "tendon_stiffness": [float(t.stiffness) for t in self.tendons],
            "outer_radius": float(self.outer_radius),
            "tendon_zero_offsets": [float(v) for v in self.tendon_zero_offsets],
            "tendon_free_lengths": [float(v) for v in self.tendon_free_lengths],
            "tip_offset": float(self.tip_offset),
        }

    @classmethod
    def from_ros_parameters(
        cls, values: Mapping[str, Any], *, strict_types: bool = True
    ) -> "CatheterParameters":
        """Build the catheter from the flat ``catheter.*`` parameters.

        Parameters
        ----------
        values : mapping
            Parameter name to value; names may carry the ``catheter.`` prefix.
        strict_types : bool
            Require ROS parameter types as a parameter file must have them
            (``8890.0``, not ``8890``, in a double array), so that a file that
            loads here also loads in a ROS node.

        Raises
        ------
        ValueError
            Naming the parameter, the value and what was expected.
        """
        v = _typed_values(values, strict_types)

        m = len(v["section_lengths"])
        if m == 0:
            raise ValueError(
                f"{PARAMETER_PREFIX}.section_lengths: expected at least one section, got none"
            )
        for key in ("section_axial_stiffness", "section_bending_stiffness"):
            _same_length(key, v[key], "section_lengths", m)
        n = len(v["tendon_names"])
        for key in ("tendon_sections", "tendon_stiffness"):
            _same_length(key, v[key], "tendon_names", n)
        sections = _sections(v, m)
        tendons = _tendons(v, m, n)
        for key in ("tendon_zero_offsets", "tendon_free_lengths"):
            if key in v:
                _same_length(key, v[key], "tendon_names", n)
        kwargs = {
            k: v[k]
            for k in ("outer_radius", "tendon_zero_offsets", "tendon_free_lengths", "tip_offset")
            if k in v
        }
        return cls(sections=sections, tendons=tendons, **kwargs)


# --------------------------------------------------------------------- helpers
def _typed_values(values: Mapping[str, Any], strict_types: bool) -> dict[str, Any]:
    """The ``catheter.*`` parameters without their prefix, each checked against its ROS type.

    Raises
    ------
    ValueError
        On a non-mapping, an unknown or a missing parameter, or a value of the wrong type.
    """
    if not isinstance(values, Mapping):
        raise ValueError(
            "catheter parameters: expected a mapping of parameter names to values, got "
            f"{type(values).__name__}"
        )
    flat = {str(k).removeprefix(PARAMETER_PREFIX + "."): v for k, v in values.items()}
    unknown = sorted(set(flat) - set(PARAMETER_TYPES))
    if unknown:
        raise ValueError(
            f"{PARAMETER_PREFIX}.{unknown[0]}: unknown parameter; expected one of "
            f"{', '.join(PARAMETER_TYPES)}"
        )
    missing = [k for k in PARAMETER_TYPES if k not in flat and k not in OPTIONAL_PARAMETERS]
    if missing:
        raise ValueError(
            f"{PARAMETER_PREFIX}.{missing[0]}: missing; it must be given "
            f"({PARAMETER_TYPES[missing[0]]})"
        )
    return {k: _typed(k, flat[k], strict_types) for k in flat}


def _sections(v: Mapping[str, Any], m: int) -> list[Section]:
    """The ``m`` sections of the typed parameters ``v``, each length and stiffness checked > 0.

    Raises
    ------
    ValueError
        Naming the first section value that is not a positive number.
    """
    for i in range(m):
        positive_number(f"{PARAMETER_PREFIX}.section_lengths[{i}]", v["section_lengths"][i], "m")
        positive_number(
            f"{PARAMETER_PREFIX}.section_axial_stiffness[{i}]",
            v["section_axial_stiffness"][i],
            "N",
        )
        positive_number(
            f"{PARAMETER_PREFIX}.section_bending_stiffness[{i}]",
            v["section_bending_stiffness"][i],
            "N m^2",
        )
    return [
        Section(
            v["section_lengths"][i],
            v["section_axial_stiffness"][i],
            v["section_bending_stiffness"][i],
        )
        for i in range(m)
    ]


def _tendons(v: Mapping[str, Any], m: int, n: int) -> list[Tendon]:
    """The ``n`` tendons of the typed parameters ``v``, on a catheter of ``m`` sections.

    Raises
    ------
    ValueError
        On a tendon terminating on no section of the catheter, a stiffness ``K_t`` that is not
        > 0, or bad tendon locations.
    """
    for j, s in enumerate(v["tendon_sections"]):
        if not 0 <= s < m:
            raise ValueError(
                f"{PARAMETER_PREFIX}.tendon_sections[{j}]: tendon {v['tendon_names'][j]!r} "
                "terminates on "
                f"section {s}, but the catheter has sections 0..{m - 1}"
            )
    for j, k_t in enumerate(v["tendon_stiffness"]):
        if math.isnan(k_t) or k_t <= 0:
            raise ValueError(
                f"{PARAMETER_PREFIX}.tendon_stiffness[{j}]: expected K_t > 0 [N] (.inf for an "
                f"inextensible tendon), got {k_t}"
            )
    locations = _split_locations(v, n)
    return [
        Tendon(
            v["tendon_names"][j],
            v["tendon_sections"][j],
            locations[j],
            v["tendon_stiffness"][j],
        )
        for j in range(n)
    ]


def _per_tendon(key: str, value: object, n: int, nonnegative: bool) -> np.ndarray:
    """``value`` (None: zeros) as a read-only finite vector of one length [m] per tendon, >= 0 if
    asked."""
    name = f"{PARAMETER_PREFIX}.{key}"
    if value is None:
        out = np.zeros(n)
    else:
        out = numeric_array(name, value, f"one length [m] per tendon ({n})")
        if out.shape != (n,):
            raise ValueError(
                f"{name}: expected {n} values [m] (one per tendon), got shape {out.shape}"
            )
        for j, x in enumerate(out.tolist()):
            if not math.isfinite(x) or (nonnegative and x < 0):
                raise ValueError(
                    f"{name}[{j}]: expected a finite length{' >= 0' if nonnegative else ''} [m], "
                    f"got {x}"
                )
        out = out + 0.0  # -0.0 -> 0.0: a round trip through the file gives the same numbers
    out.setflags(write=False)
    return out


def _same_length(key: str, values: Sequence, reference: str, expected: int) -> None:
    if len(values) != expected:
        raise ValueError(
            f"{PARAMETER_PREFIX}.{key}: expected {expected} values (one per entry of "
            f"{PARAMETER_PREFIX}.{reference}), got {len(values)}"
        )


def _typed(key: str, value: Any, strict: bool) -> Any:
    kind = PARAMETER_TYPES[key]
    name = f"{PARAMETER_PREFIX}.{key}"
    if kind == "double":
        if _is_double(value, strict):
            return float(value)
        raise ValueError(f"{name}: expected a double (e.g. 0.002), got {value!r}")
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{name}: expected a list ({kind}), got {value!r}")
    for i, item in enumerate(value):
        ok = {
            "double_array": lambda x: _is_double(x, strict),
            "integer_array": lambda x: isinstance(x, (int, np.integer))
            and not isinstance(x, bool),
            "string_array": lambda x: isinstance(x, str),
        }[kind](item)
        if not ok:
            hint = (
                " (write it as a float, e.g. 8890.0)"
                if kind == "double_array" and isinstance(item, int)
                else ""
            )
            raise ValueError(f"{name}[{i}]: expected a {kind.split('_')[0]}, got {item!r}{hint}")
    return [float(x) for x in value] if kind == "double_array" else list(value)


def _is_double(x: Any, strict: bool) -> bool:
    if isinstance(x, bool):
        return False
    if strict:
        return isinstance(x, (float, np.floating))
    return isinstance(x, (int, float, np.integer, np.floating))


def _split_locations(v: Mapping[str, Any], n: int) -> list[np.ndarray]:
    xs, zs = v["tendon_locations_x"], v["tendon_locations_z"]
    if len(xs) != len(zs):
        raise ValueError(
            f"{PARAMETER_PREFIX}.tendon_locations_z: expected as many values as "
            "tendon_locations_x "
            f"({len(xs)}), got {len(zs)}"
        )
    per_section = [s + 1 for s in v["tendon_sections"]]
    total = sum(per_section)
    for name, values in (("tendon_locations_x", xs), ("tendon_locations_z", zs)):
        for i, x in enumerate(values):
            if not math.isfinite(x):
                raise ValueError(
                    f"{PARAMETER_PREFIX}.{name}[{i}]: expected a finite location [m], got {x}"
                )
    if len(xs) == n:
        return [np.array([xs[j], zs[j]]) for j in range(n)]
    if len(xs) == total:
        out, start = [], 0
        for count in per_section:
            out.append(np.column_stack([xs[start : start + count], zs[start : start + count]]))
            start += count
        return out
    raise ValueError(
        f"{PARAMETER_PREFIX}.tendon_locations_x: expected {n} values (one per tendon, "
        "routed straight) "
        f"or {total} (one per tendon and section it passes, sum of tendon_sections + 1), "
        f"got {len(xs)}"
    )
