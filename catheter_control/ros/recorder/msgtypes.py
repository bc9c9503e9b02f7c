"""Message types of a recording: topic entries, definitions and RIHS01 hashes (rosbags' type
store).

rosbags is used here, and only here, through its public type-system API
(``rosbags.typesys``: the Jazzy type store, ``get_types_from_msg``,
``generate_msgdef``, ``hash_rihs01``): the bag's schemas are the ``ros2msg``
definitions the store generates, its hashes the ones rosbag2 Jazzy stores.
"""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING, Iterable, Sequence

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from catheter_control.ros.message_types import installed_message

if TYPE_CHECKING:
    from rclpy.topic_endpoint_info import TopicEndpointInfo
    from rosbags.typesys.store import Typestore

__all__ = [
    "RIHS01",
    "ensure_in_typestore",
    "jazzy_typestore",
    "parse_topic",
    "schema_hash",
    "type_hash",
]

#: A RIHS01 type hash as rosbag2 stores it.
RIHS01 = re.compile(r"^RIHS01_[0-9a-f]{64}$")


def jazzy_typestore() -> Typestore:
    """A fresh rosbags type store of ROS 2 Jazzy (custom types are registered into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


def parse_topic(entry: str) -> tuple[str, str | None]:
    """Split ``topic`` or ``topic:pkg/msg/Type`` into the name and the normalised type (or None).

    ``pkg/Type`` is accepted for ``pkg/msg/Type``. A topic name cannot contain
    ``:``, so the first colon separates the type.

    Raises
    ------
    ValueError
        On an empty name or a type that is not of the form ``pkg/msg/Type``.
    """
    if not isinstance(entry, str):
        raise ValueError(
            f"topic entry {entry!r}: expected a string 'topic' or 'topic:pkg/msg/Type'"
        )
    name, sep, msgtype = entry.strip().partition(":")
    name, msgtype = name.strip(), msgtype.strip()
    if not name:
        raise ValueError(f"topic entry {entry!r}: empty topic name")
    if not sep:
        return name, None
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not parts[0] or not parts[2]:
        raise ValueError(
            f"topic entry {entry!r}: type {msgtype!r} is not of the form pkg/msg/Type"
        )
    return name, "/".join(parts)


def _nested_types(fielddefs) -> Iterable[str]:
    """Type names referenced by a rosbags field definition (recursing into arrays/sequences)."""

    def walk(desc):
        kind, arg = desc
        if kind.name == "NAME":
            yield arg
        elif kind.name in ("ARRAY", "SEQUENCE"):
            yield from walk(arg[0])

    for _, desc in fielddefs[1]:
        yield from walk(desc)


def ensure_in_typestore(typestore: Typestore, msgtype: str) -> None:
    """Make sure ``typestore`` can describe ``msgtype``, loading missing ``.msg`` files from the
    ament index.

    The Jazzy store knows every type of docs/architecture.md §4; a custom type (and
    the custom types it nests) is read from ``share/<pkg>/msg/<Type>.msg``.

    Raises
    ------
    ValueError
        If a definition cannot be found or parsed.
    """
    pending, seen, new = [msgtype], set(), {}
    while pending:
        name = pending.pop()
        if name in seen or name in typestore.fielddefs:
            continue
        seen.add(name)
        path = installed_message(name).share_file("msg")  # only a checked name becomes a path
        if not path.is_file():
            raise ValueError(
                f"message type {name!r}: not in the rosbags Jazzy type store and {path} "
                "does not exist"
            )
        try:
            types = get_types_from_msg(path.read_text(encoding="utf8"), name)
        except Exception as exc:  # rosbags raises its own parse errors
            raise ValueError(f"message type {name!r}: cannot parse {path}: {exc}") from None
        new.update(types)
        pending.extend(_nested_types(types[name]))
    if new:
        typestore.register(new)


def described_hash(msgtype: str) -> str | None:
    """The RIHS01 hash rosidl generated for ``msgtype`` (``share/<pkg>/msg/<Type>.json``), None if
    not installed.

    It is the hash compiled into the type support (rosidl_generator_type_description
    writes both from one description); rclpy's Python API does not expose it otherwise.
    """
    try:
        description = json.loads(
            installed_message(msgtype).share_file("json").read_text(encoding="utf8")
        )
    except (OSError, ValueError):  # not installed (MessageTypeError), unreadable, not JSON
        return None
    for entry in description.get("type_hashes", ()):
        if entry.get("type_name") == msgtype and RIHS01.match(str(entry.get("hash_string", ""))):
            return entry["hash_string"]
    return None


def announced_hashes(publishers: Sequence[TopicEndpointInfo]) -> set[str]:
    """The RIHS01 hashes the publishers announce (publishers of older distros announce none)."""
    return {h for h in (str(p.topic_type_hash) for p in publishers) if RIHS01.match(h)}


def type_hash(
    msgtype: str, typestore: Typestore, publishers: Sequence[TopicEndpointInfo] = ()
) -> str:
    """The RIHS01 type hash of ``msgtype`` as rosbag2 Jazzy stores it (``topic_type_hash``,
    ``type_description_hash``).

    rosbag2 takes the hash the publishers announce in the graph. Here: that hash if
    the publishers announce one (and agree), else the one of the installed type
    description (:func:`described_hash`), else the one rosbags computes from its
    definition.

    Returns
    -------
    str
        ``RIHS01_`` and 64 hex digits.
    """
    wire = announced_hashes(publishers)
    if len(wire) == 1:
        return wire.pop()
    return described_hash(msgtype) or typestore.hash_rihs01(msgtype)


def message_definition(typestore: Typestore, msgtype: str) -> str:
    """The ``ros2msg`` definition of ``msgtype`` (the type, then its ``MSG:`` dependencies), as
    rosbag2 stores it."""
    return typestore.generate_msgdef(msgtype, ros_version=2)[0]


def schema_hash(store: Typestore, name: str, encoding: str, data: bytes) -> str:
    """The RIHS01 hash of a schema's type: the installed description's, else the type store's or
    the schema's.

    Empty if none can be computed (a definition that does not parse).
    """
    described = described_hash(name) if name.count("/") == 2 else None
    if described:
        return described
    if name not in store.fielddefs and encoding == "ros2msg":
        try:
            store.register(_types_from_msgdef(data.decode("utf8"), name))
        except Exception:
            return ""
    try:
        return store.hash_rihs01(name)
    except Exception:
        return ""


def _types_from_msgdef(text: str, name: str) -> dict:
    """Parse a concatenated ``ros2msg`` definition (the type, then ``MSG: pkg/msg/Dep``
    sections)."""
    parts = re.split(r"^=+\s*$\n?^MSG: (\S+)\s*$", text, flags=re.MULTILINE)
    types = dict(get_types_from_msg(parts[0], name))
    for dep, body in zip(parts[1::2], parts[2::2]):
        types.update(
            get_types_from_msg(body, dep if "/msg/" in dep else dep.replace("/", "/msg/", 1))
        )
    return types
