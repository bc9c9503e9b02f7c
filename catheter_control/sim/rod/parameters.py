"""The Cosserat rod's parameters beyond the beam model's: schema, checks, defaults, loading.

The rod reads the catheter's sections and tendons (``catheter.*``) and adds,
per section, the torsional stiffness ``GJ``, the linear density and the RK4
steps, under ``rod.*`` in the same ROS 2 parameter file. :data:`ROD_SCHEMA`
says once what each of them is; :data:`ROD_PARAMETER_TYPES` is derived from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ...model import CatheterParameters
from ...model.checks import numeric_array
from ...model.loading import parameter_block
from ...model.schema import ParameterSpec, Schema, schema_types

#: Prefix of the rod's extra parameters in the ROS parameter file (``rod.*`` beside
#: ``catheter.*``).
ROD_PARAMETER_PREFIX = "rod"

#: The rod's parameters (under :data:`ROD_PARAMETER_PREFIX`), one value per section, proximal to
#: distal.
ROD_SCHEMA: Schema = (
    ParameterSpec(
        "section_torsional_stiffness",
        "double_array",
        "torsional stiffness GJ per section (Cosserat plant)",
        "N m^2",
    ),
    ParameterSpec(
        "section_linear_density",
        "double_array",
        "mass per unit length per section (Cosserat plant, gravity)",
        "kg/m",
    ),
    ParameterSpec(
        "steps_per_section", "integer_array", "RK4 steps per section of the Cosserat rod", ""
    ),
)

#: Flat parameter names of the rod and their ROS types (from :data:`ROD_SCHEMA`).
ROD_PARAMETER_TYPES: dict[str, str] = schema_types(ROD_SCHEMA)

#: Poisson's ratio of the default torsional stiffness ``GJ = K_b / (1 + nu)`` (a solid round
#: polymer section).
DEFAULT_POISSON_RATIO = 0.5
#: Default linear density [kg/m]: a 4 mm polymer catheter (1200 kg/m^3).
DEFAULT_LINEAR_DENSITY = 0.015
#: Default RK4 steps per section (tip position converged to ~1e-7 m on the default catheter; see
#: the tests).
DEFAULT_STEPS = 24
#: Most RK4 steps per section accepted (a guard against a typo costing minutes per solve).
MAX_STEPS = 100_000

# parameter name -> RodParameters attribute
_ATTRIBUTES = {
    "section_torsional_stiffness": "torsional_stiffness",
    "section_linear_density": "linear_density",
    "steps_per_section": "steps_per_section",
}


@dataclass(frozen=True)
class RodParameters:
    """The rod's parameters beyond the beam model's (per section, proximal to distal;
    :data:`ROD_SCHEMA`).

    Attributes
    ----------
    torsional_stiffness : ndarray, shape (m,)
        ``GJ`` [N m^2].
    linear_density : ndarray, shape (m,)
        Mass per unit (undeformed) length [kg/m]; 0 = weightless.
    steps_per_section : ndarray of int, shape (m,)
        RK4 steps along each section.
    """

    torsional_stiffness: np.ndarray
    linear_density: np.ndarray
    steps_per_section: np.ndarray

    def __post_init__(self) -> None:
        gj = np.asarray(
            numeric_array(
                f"{ROD_PARAMETER_PREFIX}.section_torsional_stiffness",
                self.torsional_stiffness,
                "N m^2",
            ),
            dtype=float,
        ).ravel()
        rho = np.asarray(
            numeric_array(
                f"{ROD_PARAMETER_PREFIX}.section_linear_density", self.linear_density, "kg/m"
            ),
            dtype=float,
        ).ravel()
        steps = np.asarray(self.steps_per_section).ravel()
        for i, value in enumerate(gj):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"{ROD_PARAMETER_PREFIX}.section_torsional_stiffness[{i}]: expected GJ > 0 "
                    f"[N m^2], got {value}"
                )
        for i, value in enumerate(rho):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"{ROD_PARAMETER_PREFIX}.section_linear_density[{i}]: expected a density >= 0 "
                    f"[kg/m], got {value}"
                )
        if steps.dtype.kind not in "iu" or (steps < 1).any() or (steps > MAX_STEPS).any():
            raise ValueError(
                f"{ROD_PARAMETER_PREFIX}.steps_per_section: expected integers 1..{MAX_STEPS}, "
                f"got {steps.tolist()}"
            )
        if not (len(gj) == len(rho) == len(steps)):
            raise ValueError(
                f"{ROD_PARAMETER_PREFIX}: expected one value per section in each of "
                f"{', '.join(ROD_PARAMETER_TYPES)}, got {len(gj)}, {len(rho)}, {len(steps)} values"
            )
        object.__setattr__(self, "torsional_stiffness", gj)
        object.__setattr__(self, "linear_density", rho)
        object.__setattr__(self, "steps_per_section", steps.astype(np.int64))

    @classmethod
    def default(cls, catheter: CatheterParameters, steps: int = DEFAULT_STEPS) -> "RodParameters":
        """``GJ = K_b / (1 + nu)`` (``nu = 0.5``), 0.015 kg/m, ``steps`` RK4 steps per section."""
        kb = np.array([s.bending_stiffness for s in catheter.sections])
        m = catheter.n_sections
        return cls(
            kb / (1 + DEFAULT_POISSON_RATIO), np.full(m, DEFAULT_LINEAR_DENSITY), np.full(m, steps)
        )

    @classmethod
    def from_ros_parameters(
        cls, values: Mapping[str, Any], catheter: CatheterParameters
    ) -> "RodParameters":
        """From the flat ``rod.*`` parameters; a missing one takes its default (:meth:`default`).

        Raises
        ------
        ValueError
            Naming the parameter, the value and what was expected.
        """
        flat = {
            str(k).removeprefix(ROD_PARAMETER_PREFIX + "."): v for k, v in dict(values).items()
        }
        unknown = sorted(set(flat) - set(ROD_PARAMETER_TYPES))
        if unknown:
            raise ValueError(
                f"{ROD_PARAMETER_PREFIX}.{unknown[0]}: unknown parameter; expected one of "
                f"{', '.join(ROD_PARAMETER_TYPES)}"
            )
        m = catheter.n_sections
        default = cls.default(catheter)
        out = {}
        for spec in ROD_SCHEMA:
            key, attr = spec.name, _ATTRIBUTES[spec.name]
            kind = int if spec.type == "integer_array" else float
            if key not in flat:
                out[attr] = getattr(default, attr)
                continue
            value = flat[key]
            if not isinstance(value, (list, tuple)) or len(value) != m:
                raise ValueError(
                    f"{ROD_PARAMETER_PREFIX}.{key}: expected a list of {m} values (one "
                    "per section),"
                    f" got {value!r}"
                )
            # stricter than ParameterSpec.check: ROS types a YAML 1 as an integer, which a
            # double_array rejects
            if kind is int and not all(
                isinstance(x, int) and not isinstance(x, bool) for x in value
            ):
                raise ValueError(f"{ROD_PARAMETER_PREFIX}.{key}: expected integers, got {value!r}")
            if kind is float and not all(isinstance(x, float) for x in value):
                raise ValueError(
                    f"{ROD_PARAMETER_PREFIX}.{key}: expected doubles (write 1.0, not 1), "
                    f"got {value!r}"
                )
            out[attr] = np.array(value, dtype=kind)
        return cls(**out)

    def to_ros_parameters(self) -> dict[str, Any]:
        """Flat typed lists as under ``rod.`` in the parameter file."""
        return {
            "section_torsional_stiffness": self.torsional_stiffness.tolist(),
            "section_linear_density": self.linear_density.tolist(),
            "steps_per_section": [int(x) for x in self.steps_per_section],
        }


def load_rod_parameters(path: str | Path, catheter: CatheterParameters) -> RodParameters:
    """The ``rod.*`` block of a ROS 2 parameter file (``/**`` preferred); defaults where absent.

    Parameters
    ----------
    path : str or Path
        The ROS 2 parameter file (``config/catheter.yaml``).
    catheter : CatheterParameters
        The catheter the rod is (number of sections, ``K_b`` of the default ``GJ``).

    Raises
    ------
    ValueError
        When the file cannot be read or a value is invalid (file name and field in the message).
    """
    block = parameter_block(path, ROD_PARAMETER_PREFIX)
    if block is None:
        return RodParameters.default(catheter)
    try:
        return RodParameters.from_ros_parameters(block, catheter)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
