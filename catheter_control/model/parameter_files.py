"""ROS 2 parameter files read strictly, and rcl's rules for which node a section reaches.

Pure Python (PyYAML): no rclpy, so that the nodes can check their files
*before* rcl parses them, and the command-line tools read the same files the
same way.

**One strict YAML reader** (:func:`load_yaml`, :func:`compose_yaml`) for
every parameter and registration file of the package. A file larger than
:data:`MAX_FILE_BYTES` is refused before it is parsed; aliases and anchors
are refused (rcl refuses aliases too; a 3 kB alias bomb expands to
gigabytes); so are containers nested deeper than :data:`MAX_DEPTH` (the
tree is composed from the parser's events with an explicit stack, never by
recursion), duplicate keys at any level (naming both lines: YAML would keep
the last value without a word), non-scalar keys and ``<<`` merge keys
(rcl reads ``<<`` as a parameter name). Every refusal is one line naming the
file, and the line.

**rcl's matching rules**, as ``rcl_yaml_param_parser`` (Jazzy, rcl 9) and
rclpy/rclcpp apply them, checked against the installed rclpy in
``test/ros/test_parameter_file_matching.py``:

* A section's name is its node-level keys joined with ``/`` (``/fz:
  {tendon_drive: ...}`` is ``/fz/tendon_drive``) up to the first key that
  *starts* with ``ros__parameters``.
* rcl accepts ``/**``, ``/*``, and ``[/]tok/tok/.../last`` where every
  namespace token is a ROS name (letters, digits, ``_``, not starting with a
  digit), ``*`` or ``**``, and ``last`` is a node name, ``*`` or ``**``;
  anything else makes rcl refuse the whole file.
* A name without a leading ``/`` gets one: a bare ``tendon_drive:`` is the
  node ``/tendon_drive`` **in the root namespace only**, never a drive in
  ``/fz``.
* Matching is a whole-name regex where every ``/*`` becomes ``(/\\w+)``, so
  ``/*`` is one namespace level (or one node name) and ``/**`` any number,
  zero included: ``/**`` reaches every node, ``/**/tendon_drive`` every
  ``tendon_drive``, ``/fz/*`` every node directly in ``/fz``, ``/fz/**``
  every node in ``/fz`` and below (and a node ``/fz``).
* Every section that matches applies, in file order (a later one wins a
  parameter), and later files win over earlier ones.

:func:`name_matches` implements the match on name tokens (``*`` one token,
``**`` any number), which is that regex's language for every name rcl
accepts, without its exponential backtracking.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import yaml
from yaml.events import (
    AliasEvent,
    CollectionStartEvent,
    MappingEndEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
)
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

#: Largest parameter file read [bytes] (256 KiB): a hundred times the package's own (2 kB), and
#: read in about a second at most; a bigger file is refused before it is parsed (a 20 MB one took
#: minutes and gigabytes).
MAX_FILE_BYTES = 256 << 10
#: Deepest nesting of mappings and sequences in a parameter file (node namespaces,
#: ``ros__parameters``,
#: parameter namespaces and a list fit in a handful).
MAX_DEPTH = 32
#: The key rcl takes a node's parameters from; rcl takes any key that *starts* with it.
PARAMS_KEY = "ros__parameters"

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_WILDCARDS = ("*", "**")
_MERGE_TAG = "tag:yaml.org,2002:merge"
_NO_KEY = object()


class ParameterFileError(ValueError):
    """A parameter file that cannot be used, with the file and the reason (and the line) in one
    line."""


class RefusedYAMLError(yaml.composer.ComposerError):
    """Valid YAML that :class:`StrictLoader` refuses (an alias, a duplicate key, too deep), at
    ``problem_mark``."""

    def __init__(self, problem: str, mark: yaml.Mark) -> None:
        super().__init__(None, None, problem, mark)


# --------------------------------------------------------------------------------------------- the
# reader


class StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader without aliases, anchors, duplicate or merge keys, and with a depth
    bound.

    The document is composed here from the parser's events, with an explicit
    stack (PyYAML's composer recurses once per level: 100,000 nested ``[``
    raised RecursionError). PyYAML's scanner, parser and safe constructor do
    not recurse per level. (libyaml's parser, ``CSafeLoader``, is not used: it
    composes in C, beyond these checks, and on a file of the size allowed it
    saves little, the scalars being built in Python either way.)
    """

    def compose_node(self, parent: Node | None, index: object) -> Node:  # noqa: ARG002 - PyYAML's signature
        """The whole (sub)tree from the next event on, built without recursion."""
        # [container, pending mapping key or _NO_KEY, its keys as written -> line, its keys' values
        # -> line]
        stack: list[list] = []
        while True:
            event = self.get_event()
            if isinstance(event, AliasEvent):
                raise RefusedYAMLError(
                    f"an alias (*{event.anchor}) is not supported (rcl refuses aliases): write "
                    "the value out",
                    event.start_mark,
                )
            if getattr(event, "anchor", None) is not None:
                raise RefusedYAMLError(
                    f"an anchor (&{event.anchor}) is not supported (rcl refuses aliases): write "
                    "the value out",
                    event.start_mark,
                )
            if isinstance(event, (SequenceEndEvent, MappingEndEvent)):
                node = stack.pop()[0]
                node.end_mark = event.end_mark
            elif isinstance(event, ScalarEvent):
                tag = event.tag
                if tag is None or tag == "!":
                    tag = self.resolve(ScalarNode, event.value, event.implicit)
                node = ScalarNode(
                    tag, event.value, event.start_mark, event.end_mark, style=event.style
                )
            elif isinstance(event, CollectionStartEvent):
                if len(stack) >= MAX_DEPTH:
                    raise RefusedYAMLError(
                        f"nested deeper than {MAX_DEPTH} levels (a parameter file needs a "
                        "handful)",
                        event.start_mark,
                    )
                kind = SequenceNode if isinstance(event, SequenceStartEvent) else MappingNode
                tag = event.tag
                if tag is None or tag == "!":
                    tag = self.resolve(kind, None, event.implicit)
                stack.append(
                    [
                        kind(tag, [], event.start_mark, None, flow_style=event.flow_style),
                        _NO_KEY,
                        {},
                        {},
                    ]
                )
                continue
            else:  # pragma: no cover - the parser emits nothing else inside a document
                raise RefusedYAMLError(f"unexpected {type(event).__name__}", event.start_mark)
            if not stack:
                return node
            top = stack[-1]
            if isinstance(top[0], SequenceNode):
                top[0].value.append(node)
            elif top[1] is _NO_KEY:
                self._check_key(node, top[2], top[3])
                top[1] = node
            else:
                top[0].value.append((top[1], node))
                top[1] = _NO_KEY

    def _check_key(self, key: Node, written: dict[str, int], values: dict[object, int]) -> None:
        """Refuse a key that is not a scalar, a merge key, or one its mapping has already (both
        lines).

        A key is the same as an earlier one when written the same (rcl compares the text) or when
        it has the same value (PyYAML would keep one of ``1`` and ``1.0``).
        """
        line = key.start_mark.line + 1
        if not isinstance(key, ScalarNode):
            raise RefusedYAMLError(
                f"a {_kind(key)} as a key is not supported: keys are names", key.start_mark
            )
        if key.tag == _MERGE_TAG:
            raise RefusedYAMLError(
                "a merge key (<<) is not supported (rcl reads it as a parameter named <<)",
                key.start_mark,
            )
        value = self.construct_object(key)
        try:
            earlier = written.get(key.value) or values.get(value)
        except TypeError:  # pragma: no cover - every scalar the safe constructor makes is hashable
            earlier = written.get(key.value)
        if earlier is not None:
            where = (
                f"at lines {earlier} and {line}" if earlier != line else f"twice on line {line}"
            )
            raise RefusedYAMLError(
                f"duplicate key {key.value!r} {where} (YAML would keep the last value without a "
                "word): give it once",
                key.start_mark,
            )
        written[key.value] = line
        values[value] = line


def _read_text(path: Path, what: str) -> str:
    """The file's text, refused unread beyond :data:`MAX_FILE_BYTES` or when it is not UTF-8."""
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ParameterFileError(f"{path}: cannot read the {what}: {exc.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ParameterFileError(
            f"{path}: the {what} is larger than {MAX_FILE_BYTES // 1024} KiB "
            f"({MAX_FILE_BYTES} bytes), the most a parameter file may be"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterFileError(
            f"{path}: not a text (UTF-8) {what}: byte {exc.start} is "
            f"{exc.object[exc.start:exc.start + 1]!r}"
        ) from None


def _yaml_error(path: Path, exc: yaml.YAMLError) -> ParameterFileError:
    """One line for a YAML error (PyYAML's own are several, and may quote the file)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    context = getattr(exc, "context", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    why = " ".join(str(problem).split())
    if isinstance(exc, RefusedYAMLError):
        return ParameterFileError(f"{path}: refused{where}: {why}")
    if context:
        why = f"{' '.join(str(context).split())}: {why}"
    return ParameterFileError(f"{path}: not valid YAML{where}: {why}")


def compose_yaml(path: str | Path, what: str = "parameter file") -> Node | None:
    """The YAML tree of the file at ``path`` (None for an empty file), read by
    :class:`StrictLoader`.

    Raises
    ------
    ParameterFileError
        A ValueError naming the file (and the line): unreadable, larger than
        :data:`MAX_FILE_BYTES`, not UTF-8, not YAML, more than one document, an alias or anchor, a
        duplicate key, nesting deeper
        than :data:`MAX_DEPTH`.
    """
    path = Path(path)
    loader = StrictLoader(_read_text(path, what))
    try:
        return loader.get_single_node()
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from None
    finally:
        loader.dispose()


def load_yaml(path: str | Path, what: str = "parameter file") -> object:
    """The value of the YAML file at ``path`` (None for an empty file), read by
    :class:`StrictLoader`.

    Raises
    ------
    ParameterFileError
        As :func:`compose_yaml`, and for a value PyYAML's safe constructor refuses (an unknown
        tag).
    """
    path = Path(path)
    loader = StrictLoader(_read_text(path, what))
    try:
        node = loader.get_single_node()
        return None if node is None else loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from None
    finally:
        loader.dispose()


# ----------------------------------------------------------------------------------------------
# the rules


def absolute(name: str) -> str:
    """``name`` with the leading ``/`` rclpy gives a section name without one (``tendon_drive``:
    ``/tendon_drive``)."""
    return name if name.startswith("/") else "/" + name


def name_problem(name: str) -> str | None:
    """Why rcl refuses ``name`` as a section's node name, or None when it accepts it.

    rcl's ``_validate_name``: ``/**`` and ``/*``; otherwise every namespace token a ROS name, ``*``
    or ``**`` (no empty token: no ``//``), the last token a node name, ``*`` or ``**``.
    """
    if name in ("/**", "/*"):
        return None
    tokens = absolute(name)[1:].split("/")
    for token in tokens[:-1]:
        if not token:
            return "it has an empty namespace token (// or a trailing /)"
        if token not in _WILDCARDS and not _TOKEN.match(token):
            return (
                f"namespace token {token!r} is not a ROS name (letters, digits and _, not "
                "starting with a "
                "digit), * or **"
            )
    last = tokens[-1]
    if last not in _WILDCARDS and not _TOKEN.match(last):
        return (
            f"node name {last!r} is not a ROS node name (letters, digits and _, not starting "
            "with a digit), * or **"
        )
    return None


def name_matches(name: str, node: str) -> bool:
    """Whether the section ``name`` (as rcl accepts it) reaches the node with the fully qualified
    name ``node``.

    rclpy's rule: a leading ``/`` added, every ``/*`` replaced by ``(/\\w+)``,
    then a whole-string regex match. On tokens: ``*`` matches one token,
    ``**`` any number of tokens (zero too), anything else itself.
    """
    pattern = absolute(name)[1:].split("/")
    tokens = [t for t in node.split("/") if t]
    # reachable[j]: the pattern so far matches the first j tokens (a glob match, linear in both
    # lengths)
    reachable = [True] + [False] * len(tokens)
    for part in pattern:
        if part == "**":
            for j in range(1, len(tokens) + 1):
                reachable[j] = reachable[j] or reachable[j - 1]
        else:
            reachable = [False] + [
                reachable[j - 1] and (part == "*" or tokens[j - 1] == part)
                for j in range(1, len(tokens) + 1)
            ]
    return reachable[-1]


def rcl_pattern(name: str) -> str:
    """rclpy's own regex for the section ``name`` (``/*`` -> ``(/\\w+)``): what
    :func:`name_matches` matches."""
    return absolute(name).replace("/*", r"(/\w+)")


@dataclass
class Section:
    """One node section of a parameter file.

    Attributes
    ----------
    key : str
        The node name as written (nested keys joined with ``/`` as rcl joins them), e.g.
        ``tendon_drive``, ``/fz/tendon_drive``, ``/**``.
    line : int
        Line of its node name's (last) key (1-based).
    parameters : dict
        Its parameter names (nested keys joined with ``.``) and their lines.
    values : dict
        Its parameter names and their values, as rcl reads them.
    """

    key: str
    line: int
    parameters: dict[str, int] = field(default_factory=dict)
    values: dict[str, object] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The name rcl matches (a leading ``/`` added)."""
        return absolute(self.key)

    @property
    def node(self) -> str:
        """Its last token: a node name, ``*`` or ``**``."""
        return self.name.rsplit("/", 1)[1]

    @property
    def namespace(self) -> str:
        """What stands before the node name (``/`` for the root namespace)."""
        return self.name.rsplit("/", 1)[0] or "/"

    def matches(self, node: str) -> bool:
        """Whether this section reaches the node with the fully qualified name ``node``."""
        return name_matches(self.key, node)

    def describe(self) -> str:
        """``'key' (line N)``, for messages."""
        return f"'{self.key}' (line {self.line})"


def parameter_sections(path: str | Path) -> list[Section]:
    """The node sections of the parameter file at ``path``, in file order, as rcl reads them.

    Raises
    ------
    ParameterFileError
        For everything :func:`compose_yaml` refuses, and for what rcl would refuse or silently
        lose: a file that is not a mapping of node names, a name rcl does not accept, a node key
        with no ``ros__parameters`` under it or with a value instead, ``ros__parameters`` with no
        node name before it or misspelt after the prefix rcl checks, and a parameter given twice to
        one section (nested and dotted, or in two spellings of the section's name).
    """
    path = Path(path)
    root = compose_yaml(path)
    if root is None:
        return []
    if not isinstance(root, MappingNode):
        raise ParameterFileError(
            f"{path}: expected a ROS 2 parameter file (a mapping of node names with "
            f"ros__parameters: under each), got a {_kind(root)}"
        )
    sections: list[Section] = []
    by_name: dict[str, Section] = {}
    # (node name so far, the line of its last key, the mapping below it): no recursion however deep
    # the names
    pending = [("", 0, root)]
    while pending:
        prefix, above, mapping = pending.pop()
        below = []
        for key, value in mapping.value:
            text, line = key.value, key.start_mark.line + 1
            if not text:
                raise ParameterFileError(
                    f"{path}: an empty key at line {line}: expected a node name"
                )
            if text.startswith(PARAMS_KEY):
                if text != PARAMS_KEY:
                    raise ParameterFileError(
                        f"{path}: key {text!r} at line {line}: did you mean {PARAMS_KEY}? "
                        f"(rcl takes every key that starts with {PARAMS_KEY} for it)"
                    )
                if not prefix:
                    raise ParameterFileError(
                        f"{path}: {PARAMS_KEY} at line {line} has no node name before it "
                        "(expected '/**:' or a node name such as '/catheter/tendon_drive:')"
                    )
                problem = name_problem(prefix)
                if problem is not None:
                    raise ParameterFileError(
                        f"{path}: '{prefix}' (line {above}) is not a node name rcl accepts: "
                        f"{problem}"
                    )
                section = by_name.get(absolute(prefix))
                if section is None:
                    section = by_name[absolute(prefix)] = Section(prefix, above)
                    sections.append(section)
                _collect_parameters(path, section, value, line)
            elif isinstance(value, MappingNode) and value.value:
                joined = (
                    f"{prefix}{text}" if not prefix or prefix.endswith("/") else f"{prefix}/{text}"
                )
                below.append((joined, line, value))
            elif prefix and not _empty(value):
                raise ParameterFileError(
                    f"{path}: '{text}' (line {line}) under '{prefix}' is a value outside "
                    f"{PARAMS_KEY}, which rcl refuses (expected '{prefix}: {{{PARAMS_KEY}: "
                    f"{{{text}: ...}}}}')"
                )
            else:
                name = f"{prefix}/{text}" if prefix else text
                raise ParameterFileError(
                    f"{path}: '{name}' (line {line}) has no {PARAMS_KEY}: under it, so no "
                    f"node gets anything from it (expected '{name}: {{{PARAMS_KEY}: "
                    "{...}}')"
                )
        pending.extend(reversed(below))
    sections.sort(key=lambda s: s.line)
    return sections


def _collect_parameters(path: Path, section: Section, node: Node, line: int) -> None:
    """Add the parameters under ``ros__parameters`` (nested names joined with ``.``) to
    ``section``."""
    if _empty(node):
        return  # an empty ros__parameters: gives nothing
    if not isinstance(node, MappingNode):
        raise ParameterFileError(
            f"{path}: {PARAMS_KEY} at line {line}: expected a mapping of parameter names, "
            f"got a {_kind(node)}"
        )
    pending = [("", node)]
    while pending:
        prefix, mapping = pending.pop()
        for key, value in mapping.value:
            name = f"{prefix}.{key.value}" if prefix else key.value
            if isinstance(value, MappingNode):
                pending.append((name, value))
                continue
            here = key.start_mark.line + 1
            if name in section.parameters:
                first, second = sorted((section.parameters[name], here))
                raise ParameterFileError(
                    f"{path}: parameter {name!r} of '{section.key}' is given twice, at lines "
                    f"{first} and {second} (rcl would keep one without a word): give it once"
                )
            section.parameters[name] = here
            section.values[name] = yaml.SafeLoader("").construct_object(value, deep=True)


def node_parameters(path: str | Path, node: str) -> dict[str, object]:
    """The parameters the file at ``path`` gives the node with the fully qualified name ``node``.

    Every section that reaches the node counts, in file order, a later one's value replacing an
    earlier one's (as rcl applies them); nested names are joined with ``.``.

    Raises
    ------
    ParameterFileError
        For everything :func:`parameter_sections` refuses.
    """
    values: dict[str, object] = {}
    for section in parameter_sections(path):
        if section.matches(node):
            values.update(section.values)
    return values


def _empty(node: Node) -> bool:
    """An empty mapping or a null: a key with nothing under it."""
    return (isinstance(node, MappingNode) and not node.value) or (
        isinstance(node, ScalarNode) and node.tag == "tag:yaml.org,2002:null"
    )


def _kind(node: Node) -> str:
    return {ScalarNode: "value", SequenceNode: "list", MappingNode: "mapping"}[type(node)]


def _close(name: str, known: Iterable[str]) -> str:
    """`` (did you mean X?)`` for a close known name, else ``''``."""
    match = difflib.get_close_matches(name, sorted(set(known)), n=1, cutoff=0.75)
    return f"; did you mean {match[0]}?" if match else ""


def _fix(node: str) -> str:
    """What to write instead of ``section`` to reach ``node`` (a fully qualified name)."""
    return f"write '{node}:' (this namespace) or '/**/{node.rsplit('/', 1)[1]}:' (any namespace)"


def _elsewhere(section: Section) -> str:
    """Where a section whose node name is a node of the suite reaches instead."""
    if "/" not in section.key:
        return (
            f"has no leading /: rcl reads it as {section.name}, a node in the root namespace only"
        )
    return f"is for {section.name}"


def check_node_files(paths: Sequence[str | Path], node: str, known: Iterable[str]) -> list[str]:
    """Check the parameter files given to the node ``node`` (fully qualified) before rcl reads
    them.

    Parameters
    ----------
    paths : sequence of path
        The node's ``--params-file`` arguments, in order.
    node : str
        The node's fully qualified name (its namespace and name after remapping), e.g.
        ``/fz/tendon_drive``.
    known : iterable of str
        The node names of the suite (the node's own is added).

    Returns
    -------
    list of str
        Warnings: a file none of whose sections reaches this node (it runs on its defaults).

    Raises
    ------
    ParameterFileError
        For everything :func:`parameter_sections` refuses, a section whose node name is no node of
        the suite (with the suite's names, and a did-you-mean where close), and a file whose
        sections for this node's name reach none of them to it (another namespace's, a bare key for
        a node in a namespace): its values would be lost without a word.
    """
    own = node.rsplit("/", 1)[1]
    names = sorted({*known, own})
    warnings = []
    for path in paths:
        sections = parameter_sections(path)
        for section in sections:
            if section.node not in _WILDCARDS and section.node not in names:
                raise ParameterFileError(
                    f"{path}: section {section.describe()}: {section.node} is no node of the "
                    f"suite ({', '.join(names)}){_close(section.node, names)}"
                )
        named = [s for s in sections if s.node == own]
        if named and not any(s.matches(node) for s in named):
            section = named[0]
            raise ParameterFileError(
                f"{path}: section {section.describe()} {_elsewhere(section)}, not this node "
                f"{node}, and no section of the file names this node, so its parameters "
                f"would be lost: {_fix(node)}"
            )
        if not any(s.matches(node) for s in sections):
            listed = ", ".join(s.describe() for s in sections) or "none"
            warnings.append(
                f"{path}: no section reaches this node {node} (sections: {listed}): it "
                "runs on its "
                f"defaults; write '/**:' (every node) or '{node}:'"
            )
    return warnings


def check_suite_files(
    params_file: str | Path,
    namespace: str,
    nodes: Sequence[str],
    plant_params_file: str | Path | None = None,
    plant_node: str | None = None,
) -> None:
    """Check that every section of a suite's parameter files reaches a node of the suite in
    ``namespace``.

    Parameters
    ----------
    params_file : path
        The file every node of the suite is given.
    namespace : str
        The suite's namespace (fully qualified).
    nodes : sequence of str
        The suite's node names.
    plant_params_file : path, optional
        A file given to ``plant_node`` only: each of its sections must reach that node.
    plant_node : str, optional
        The node ``plant_params_file`` is given to.

    Raises
    ------
    ParameterFileError
        Naming the file, the section and its line, where it reaches instead, and the suite's nodes;
        or for anything :func:`parameter_sections` refuses.
    """
    base = namespace.rstrip("/")
    checks = [(params_file, [f"{base}/{n}" for n in nodes], "the suite's nodes")]
    if plant_params_file is not None:
        checks.append((plant_params_file, [f"{base}/{plant_node}"], "the node it is given to"))
    for k, (path, targets, whom) in enumerate(checks):
        sections = parameter_sections(path)
        if k and not sections:
            raise ParameterFileError(
                f"{path}: no section reaches {targets[0]}, the only node it is given to "
                "(write '/**:')"
            )
        for section in sections:
            if any(section.matches(t) for t in targets):
                continue
            if section.node in _WILDCARDS:
                hint = ""
            elif section.node in nodes:
                hint = f"; it {_elsewhere(section)}: {_fix(f'{base}/{section.node}')}"
            else:
                hint = f"; {section.node} is no node of the suite{_close(section.node, nodes)}"
            raise ParameterFileError(
                f"{path}: section {section.describe()} reaches none of {whom} in {namespace} "
                f"({', '.join(targets)}){hint}"
            )


# ------------------------------------------------------------------------------------ a node's
# arguments


#: rcl's flags that take a value (``--ros-args`` section), besides ``--params-file`` and the
#: remaps.
_VALUE_FLAGS = {
    "-p",
    "--param",
    "-e",
    "--enclave",
    "--log-level",
    "--log-file-name",
    "--log-config-file",
}


@dataclass(frozen=True)
class NodeArguments:
    """What a node's command line tells about its parameter files and its name (rcl's reading of
    ``--ros-args``).

    Attributes
    ----------
    params_files : tuple of str
        Every ``--params-file``, in order.
    name : str
        The node's name after ``-r [node:]__node:=`` (or ``__name:=``); the first rule that applies
        wins.
    namespace : str
        Its namespace after ``-r [node:]__ns:=`` (first applicable rule; ``/`` without one).
    """

    params_files: tuple[str, ...]
    name: str
    namespace: str

    @property
    def fully_qualified_name(self) -> str:
        """``<namespace>/<name>`` as rcl composes it."""
        return f"{self.namespace.rstrip('/')}/{self.name}"


def node_arguments(argv: Sequence[str], name: str, namespace: str = "/") -> NodeArguments:
    """Read the parameter files and the name remaps of the node ``name`` from its command line
    ``argv``.

    Only what stands between ``--ros-args`` and ``--`` (or the end) counts, as for rcl; a malformed
    argument is left to rcl, which refuses it.
    """
    files: list[str] = []
    rules: list[tuple[str | None, str, str]] = []  # (node prefix, __node or __ns, replacement)
    inside = False
    items = list(argv)
    k = 0
    while k < len(items):
        item = items[k]
        k += 1
        if item == "--ros-args":
            inside = True
        elif not inside:
            continue
        elif item == "--":
            inside = False
        elif item == "--params-file" and k < len(items):
            files.append(items[k])
            k += 1
        elif item in ("-r", "--remap") and k < len(items):
            rule = items[k]
            k += 1
            target, sep, replacement = rule.partition(":=")
            prefix, _, special = target.rpartition(":") if ":" in target else (None, "", target)
            if sep and special in ("__node", "__name", "__ns"):
                rules.append(
                    (prefix or None, "__ns" if special == "__ns" else "__node", replacement)
                )
        elif item in _VALUE_FLAGS:
            k += 1
    remapped = next((r for p, s, r in rules if s == "__node" and p in (None, name)), name)
    ns = next((r for p, s, r in rules if s == "__ns" and p in (None, remapped)), namespace)
    return NodeArguments(tuple(files), remapped, absolute(ns) if ns else "/")
