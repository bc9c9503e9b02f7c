"""Parameter schemas: each parameter set says, once, what its parameters are.

A :class:`ParameterSpec` names one parameter as it appears in a ROS 2
parameter file, with its type, unit, description and admissible values. The
dataclass that owns a parameter set (the catheter, the Cosserat rod, the spool
servos, the camera, the safety limits, ...) carries its schema, so adding a
parameter means editing that one place: ``catheter_control.ros.parameters``
declares every node's parameters from these schemas (descriptors with ranges,
read-only flags), and the loaders check files against them. No ROS import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

#: The ROS 2 parameter types a spec may have.
TYPES = ("bool", "integer", "double", "string", "double_array", "integer_array", "string_array")


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: name, ROS type, unit, description and admissible values.

    Attributes
    ----------
    name : str
        Name under the set's prefix (e.g. ``section_lengths`` of ``catheter.``).
    type : str
        One of :data:`TYPES`.
    description : str
        What it is, in the paper's language.
    unit : str
        SI unit (``""`` for dimensionless or none).
    low, high : float or None
        Inclusive range of a scalar ``integer``/``double`` (None: unbounded);
        ROS enforces it through the parameter descriptor.
    read_only : bool
        False for the parameters that may change while a node runs.
    choices : tuple of str
        The admissible values of a ``string`` (empty: any).
    """

    name: str
    type: str
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    read_only: bool = True
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(
                f"{self.name}: type: expected one of {', '.join(TYPES)}, got {self.type!r}"
            )

    @property
    def text(self) -> str:
        """The description with its unit and choices, as a parameter descriptor shows it."""
        unit = f" [{self.unit}]" if self.unit else ""
        choices = f" ({' | '.join(self.choices)})" if self.choices else ""
        return f"{self.description}{unit}{choices}"

    def check(self, value: Any, prefix: str = "") -> Any:
        """``value`` if it has this spec's type and lies in its range/choices; ValueError naming
        the parameter.

        An ``integer`` is accepted for a ``double`` (YAML's ``5`` for ``5.0``) and
        returned as float; arrays are returned as lists.
        """
        name = f"{prefix}.{self.name}" if prefix else self.name
        kind = self.type
        if kind.endswith("_array"):
            if not isinstance(value, (list, tuple, np.ndarray)):
                raise ValueError(
                    f"{name}: expected a list ({kind.replace('_', ' ')}), got {value!r}"
                )
            item_spec = ParameterSpec(
                self.name, kind[: -len("_array")], self.description, self.unit, self.low, self.high
            )
            return [item_spec._check_scalar(v, f"{name}[{i}]") for i, v in enumerate(value)]
        return self._check_scalar(value, name)

    def _check_scalar(self, value: Any, name: str) -> Any:
        kind = self.type
        if kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name}: expected true or false, got {value!r}")
            return bool(value)
        if kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"{name}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ValueError(
                    f"{name}: expected one of {', '.join(map(repr, self.choices))}, got {value!r}"
                )
            return value
        numeric = (int, np.integer) if kind == "integer" else (int, float, np.integer, np.floating)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numeric):
            raise ValueError(
                f"{name}: expected {'an integer' if kind == 'integer' else 'a number'}"
                f"{self._unit()}, got {value!r}"
            )
        number = int(value) if kind == "integer" else float(value)
        if (
            kind == "double"
            and not math.isfinite(number)
            and (self.low is not None or self.high is not None)
        ):
            raise ValueError(f"{name}: expected a finite number{self._unit()}, got {number}")
        if (self.low is not None and number < self.low) or (
            self.high is not None and number > self.high
        ):
            raise ValueError(
                f"{name}: expected a value in [{self.low}, {self.high}]{self._unit()}, "
                f"got {number}"
            )
        return number

    def _unit(self) -> str:
        return f" [{self.unit}]" if self.unit else ""


Schema = tuple[ParameterSpec, ...]


@dataclass(frozen=True)
class ParameterSet:
    """A schema with its prefix and defaults: one group of a node's parameters (e.g. a drive
    backend's).

    Attributes
    ----------
    prefix : str
        Prefix of the names (``rod`` gives ``rod.section_linear_density``); "" for none.
    schema : tuple of ParameterSpec
        The parameters.
    defaults : mapping
        Default value per name.
    """

    prefix: str
    schema: Schema
    defaults: Mapping[str, Any]


def schema_types(schema: Iterable[ParameterSpec]) -> dict[str, str]:
    """``{name: ROS type}`` of a schema."""
    return {spec.name: spec.type for spec in schema}


def check_values(
    schema: Iterable[ParameterSpec], values: Mapping[str, Any], prefix: str = ""
) -> dict[str, Any]:
    """Every value of ``values`` checked against its spec; ValueError on an unknown name or a bad
    value."""
    specs = {spec.name: spec for spec in schema}
    out = {}
    for key, value in values.items():
        if key not in specs:
            name = f"{prefix}.{key}" if prefix else key
            raise ValueError(f"{name}: unknown parameter; expected one of {', '.join(specs)}")
        out[key] = specs[key].check(value, prefix)
    return out
