"""Declaring a node's parameters from the schemas their owners carry
(:mod:`catheter_control.model.schema`).

Every parameter is declared with a descriptor built from its
:class:`~catheter_control.model.schema.ParameterSpec`: the description with
its unit and choices, ``read_only``, and the range as a
``floating_point_range``/``integer_range``, so that ROS itself refuses a live
value outside it and ``on_parameters`` callbacks need not check it again. A
bad value at start becomes one :class:`ParameterError` naming the parameter.

ROS itself accepts any override a parameter file or ``-p`` gives, declared or
not, so a misspelt safety limit would silently run at its default. Nodes are
therefore built with ``automatically_declare_parameters_from_overrides=True``
(:func:`catheter_control.ros.runner.run` does it): every given name is then a
parameter of the node, :func:`declare_parameters` re-declares the ones it
knows with their descriptors, and :func:`reject_unknown_parameters` refuses
the rest at start.
"""

from __future__ import annotations

import difflib
import math
import weakref
from typing import Any, Callable, Iterable, Mapping

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from catheter_control.model import (
    CATHETER_SCHEMA,
    OPTIONAL_PARAMETERS,
    PARAMETER_PREFIX,
    BeamConfigurationModel,
    CatheterParameters,
    default_parameters,
)
from catheter_control.model.schema import ParameterSpec
from catheter_control.ros.guard import guarded

_ROS_TYPES = {
    "bool": Parameter.Type.BOOL,
    "integer": Parameter.Type.INTEGER,
    "double": Parameter.Type.DOUBLE,
    "string": Parameter.Type.STRING,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "integer_array": Parameter.Type.INTEGER_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
}


class ParameterError(ValueError):
    """A parameter given at start-up is missing, unknown, of the wrong type or inconsistent."""


#: The parameters rclpy declares on every node itself (and the QoS overrides it reads), never ours
#: to refuse.
ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")
#: Prefix of rclpy's QoS override parameters (``qos_overrides.<topic>.publisher.<policy>``).
QOS_OVERRIDES_PREFIX = "qos_overrides."

# The names declare_parameters declared on each node (weak keys: a destroyed node takes its entry
# along).
_DECLARED: "weakref.WeakKeyDictionary[Node, set[str]]" = weakref.WeakKeyDictionary()


def declared_names(node: Node) -> frozenset[str]:
    """The full names of the parameters :func:`declare_parameters` has declared on ``node`` (from
    schemas)."""
    return frozenset(_DECLARED.get(node, ()))


def parameter_descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The ROS descriptor of ``spec``: description with unit and choices, read-only flag, range."""
    d = ParameterDescriptor(
        description=spec.text, read_only=spec.read_only, type=_ROS_TYPES[spec.type].value
    )
    if spec.type in ("double", "integer") and (spec.low is not None or spec.high is not None):
        low = -math.inf if spec.low is None else spec.low
        high = math.inf if spec.high is None else spec.high
        if spec.type == "double":
            d.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high))
            ]
        else:
            big = (1 << 63) - 1
            d.integer_range = [
                IntegerRange(from_value=int(max(low, -big)), to_value=int(min(high, big)), step=1)
            ]
    if spec.choices:
        d.additional_constraints = f"one of: {', '.join(spec.choices)}"
    return d


def declare_parameters(
    node: Node, schema: Iterable[ParameterSpec], defaults: Mapping[str, Any], prefix: str = ""
) -> tuple[dict[str, Any], set[str]]:
    """Declare every parameter of ``schema`` on ``node``; return their values and the names that
    were given.

    A parameter given on the command line or in a parameter file takes its
    value from there, the others ``defaults[name]``. The given ones are found
    through rclpy's public API: each is first declared typed and unset, which
    only an override initialises, then declared for good with its descriptor.

    Parameters
    ----------
    node : Node
        The node to declare on.
    schema : iterable of ParameterSpec
        The parameter set's schema.
    defaults : mapping
        Default value per name (every name of ``schema``).
    prefix : str
        Prefix of the set (``catheter`` gives ``catheter.section_lengths``); "" for none.

    Returns
    -------
    values : dict
        ``{name (without prefix): value}``; arrays as lists.
    given : set of str
        The names (without prefix) whose value came from an override.

    Raises
    ------
    ParameterError
        Naming the parameter: wrong type, outside its range, not one of its choices.
    """
    values, given = {}, set()
    declared = _DECLARED.setdefault(node, set())
    for spec in schema:
        name = f"{prefix}.{spec.name}" if prefix else spec.name
        if name not in declared and node.has_parameter(name):
            # declared from its override (automatically_declare_parameters_from_overrides), untyped
            # and without descriptor: the override is still there, so the probe below finds it as
            # given
            node.undeclare_parameter(name)
        try:
            probe = node.declare_parameter(name, _ROS_TYPES[spec.type])
            if probe.type_ == Parameter.Type.NOT_SET:
                value = defaults[spec.name]
            else:
                value = probe.value
                given.add(spec.name)
            node.undeclare_parameter(name)
            if spec.type == "double" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            spec.check(
                value, prefix
            )  # choices and ranges, with the parameter's name in the message
            value = node.declare_parameter(
                name, value, parameter_descriptor(spec), ignore_override=True
            ).value
            declared.add(name)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ParameterError(
                f"{name}: expected {_expected(spec)} ({_first_line(exc)})"
            ) from None
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        values[spec.name] = list(value) if spec.type.endswith("_array") else value
    return values, given


def declare_catheter(node: Node) -> BeamConfigurationModel:
    """Declare the read-only ``catheter.*`` parameters on ``node`` and build the model from them.

    With no ``catheter.*`` parameter given (no parameter file) the node runs on
    the embedded default catheter (``config/catheter.yaml``, the paper's Table I).
    A parameter file that gives some fields must give all of them: a partial
    catheter would silently mix two designs.

    Raises
    ------
    ParameterError
        Naming the field and what was expected.
    """
    values, given = declare_parameters(
        node, CATHETER_SCHEMA, default_parameters().to_ros_parameters(), PARAMETER_PREFIX
    )
    if given:
        missing = [
            s.name
            for s in CATHETER_SCHEMA
            if s.name not in given and s.name not in OPTIONAL_PARAMETERS
        ]
        if missing:
            raise ParameterError(
                f"{PARAMETER_PREFIX}.{missing[0]}: missing from the parameter file; a catheter "
                "given in a file "
                f"needs all of {', '.join(s.name for s in CATHETER_SCHEMA)} "
                f"({', '.join(OPTIONAL_PARAMETERS)} "
                f"optional)"
            )
        # an optional field the file leaves out takes its own default (sized for the file's
        # tendons), not the embedded catheter's
        values = {k: v for k, v in values.items() if k in given or k not in OPTIONAL_PARAMETERS}
    try:
        return BeamConfigurationModel(CatheterParameters.from_ros_parameters(values))
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


def reject_unknown_parameters(node: Node, name: str | None = None) -> None:
    """Refuse every parameter given to ``node`` that it does not declare from a schema.

    Call it once the node has declared all its parameters, on a node built with
    ``automatically_declare_parameters_from_overrides=True`` (every override a
    parameter of it). Accepted besides the node's own: rclpy's
    (:data:`ROS_PARAMETERS`, ``qos_overrides.*``) and the valid fields of the
    shared sets: ``catheter.*`` and those the drive backends share
    (:func:`catheter_control.drive.registry.shared_schemas`, e.g. the ``sim``
    backend's ``rod.*``): a parameter file gives them to every node under
    ``/**``; a node that does not use them has them undeclared again, so that
    a live set on it cannot pretend to change anything. An unknown
    ``catheter.foo`` (or ``rod.foo``) is refused by every node.

    Parameters
    ----------
    node : Node
        The node, after its constructor.
    name : str, optional
        Name used in the message (default ``node.get_name()``).

    Raises
    ------
    ParameterError
        One line naming every unknown parameter, with the closest known name where there is one.
    """
    from catheter_control.drive.registry import (
        shared_schemas,
    )  # the backends' (through their contract)

    who = node.get_name() if name is None else name
    own = declared_names(node)
    shared = {f"{PARAMETER_PREFIX}.{s.name}" for s in CATHETER_SCHEMA} | {
        f"{prefix}.{s.name}" for prefix, schema in shared_schemas().items() for s in schema
    }
    problems, unused = [], []
    for full in sorted(node.list_parameters([], 0).names):
        if full in own or full in ROS_PARAMETERS or full.startswith(QOS_OVERRIDES_PREFIX):
            continue
        if full in shared:
            unused.append(full)
            continue
        hint = _did_you_mean(full, own | shared)
        problems.append(f"{full}: not a parameter of {who}{hint}")
    if problems:
        raise ParameterError("; ".join(problems))
    for full in unused:
        node.undeclare_parameter(full)


def changed_values(parameters: Iterable[Parameter]) -> dict[str, Any]:
    """``{name: value}`` of a parameter change (arrays as lists), for ``on_parameters``
    callbacks."""
    out = {}
    for p in parameters:
        value = p.value
        out[p.name] = (
            list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else value
        )
    return out


def reject(reason: str) -> SetParametersResult:
    """A refused parameter change with its reason (nothing of it is applied)."""
    return SetParametersResult(successful=False, reason=reason)


ACCEPT = SetParametersResult(successful=True)


def guard_parameter_changes(
    node: Node, diagnostics: Any, callback: Callable[[list], SetParametersResult]
) -> None:
    """Register ``callback`` as ``node``'s parameter callback, unable to kill the node.

    A callback that raises refuses the whole change (nothing of it is applied), is logged and is
    reported on ``/diagnostics`` as "parameters" (:func:`catheter_control.ros.guard.guarded`).
    """
    refuse = lambda exc: reject(  # noqa: E731
        f"parameters: refused, nothing applied ({type(exc).__name__}: {exc})"
    )
    node.add_on_set_parameters_callback(
        guarded(node, diagnostics, "parameters", fallback=refuse)(callback)
    )


def _did_you_mean(name: str, known: Iterable[str]) -> str:
    """`` (did you mean X?)`` for the closest known name under the same prefix, '' if none is
    close."""
    prefix, _, field = name.rpartition(".")
    fields = {k.rpartition(".")[2]: k for k in known if k.rpartition(".")[0] == prefix}
    close = difflib.get_close_matches(field, sorted(fields), n=1)
    return f" (did you mean {fields[close[0]]}?)" if close else ""


def _expected(spec: ParameterSpec) -> str:
    kind = spec.type.replace("_", " ")
    unit = f" [{spec.unit}]" if spec.unit else ""
    if spec.low is not None or spec.high is not None:
        return f"a {kind} in [{spec.low}, {spec.high}]{unit}"
    return f"a {kind}{unit}"


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
