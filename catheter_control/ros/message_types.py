"""Message types by name (``pkg/msg/Name``), resolved only from installed ROS interface packages.

A type name reaches the suite from users (``bag_recorder``'s ``topics``) and
from the graph (the type string a publisher advertises: any participant can
advertise any string). Turning such a name into a class by
``importlib.import_module(f"{pkg}.msg")`` runs whatever module of that name
comes first on ``sys.path``, and ``python -m`` puts the working directory
first: ``a:fuzzmod/msg/X`` ran ``./fuzzmod.py``. (Upstream ``rosidl_runtime_py``'s
``get_message``, which ``ros2 topic`` uses, imports the same way; it is not
in the venv, and rclpy has no resolver of type names.)

So a name is accepted only if (:func:`installed_message`)

* it is a valid ROS message type name: ``pkg/msg/Name`` with the package and
  message names of rosidl's rules (``rosidl_adapter.parser``: a package is
  lower case letters, digits and single underscores, starting with a letter;
  a message is CamelCase letters and digits);
* the ament index (``AMENT_PREFIX_PATH``; the venv is one, see
  :mod:`catheter_control`) registers the package as an interface package
  (resource ``rosidl_interfaces``) in an absolute prefix, and lists
  ``msg/Name`` among its interfaces;

and a class is imported (:func:`message_class`) only from the Python package
of that name that lies inside that same prefix: a module of the same name
elsewhere on ``sys.path`` (the working directory) is refused before anything of
it runs, even when it would shadow the installed one.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from rosidl_adapter.parser import is_valid_message_name, is_valid_package_name

__all__ = ["InstalledMessage", "MessageTypeError", "installed_message", "message_class"]

#: The ament resource type under which rosidl registers a package's interfaces.
INTERFACES_RESOURCE = "rosidl_interfaces"


class MessageTypeError(ValueError):
    """A type name that is not an installed message type (the message says which rule it
    breaks)."""


@dataclass(frozen=True)
class InstalledMessage:
    """A message type of an installed interface package.

    Attributes
    ----------
    name : str
        ``pkg/msg/Name``.
    package, message : str
        Its two names.
    prefix : Path
        The ament prefix that installs the package (absolute).
    """

    name: str
    package: str
    message: str
    prefix: Path

    def share_file(self, suffix: str) -> Path:
        """``<prefix>/share/<pkg>/msg/<Name>.<suffix>`` (``msg``: the definition; ``json``: the
        type description)."""
        return self.prefix / "share" / self.package / "msg" / f"{self.message}.{suffix}"


def installed_message(msgtype: str) -> InstalledMessage:
    """Check that ``msgtype`` names a message of an installed interface package; imports nothing.

    Raises
    ------
    MessageTypeError
        If the name is not a valid ROS message type name, its package is not an
        interface package in the ament index, or the package has no such message.
    """
    parts = msgtype.split("/") if isinstance(msgtype, str) else []
    if (
        len(parts) != 3
        or parts[1] != "msg"
        or not is_valid_package_name(parts[0])
        or not is_valid_message_name(parts[2])
    ):
        raise MessageTypeError(
            f"message type {msgtype!r} is not a valid ROS message type name (expected "
            "pkg/msg/Name: "
            "the package lower case letters, digits and single underscores, the message "
            "CamelCase letters and digits)"
        )
    pkg, _, cls = parts
    from ament_index_python.resources import get_resource

    try:
        content, prefix = get_resource(INTERFACES_RESOURCE, pkg)
    except LookupError:
        raise MessageTypeError(
            f"message type {msgtype!r}: package '{pkg}' is not an installed ROS interface package "
            f"(no {INTERFACES_RESOURCE} entry in the ament index of AMENT_PREFIX_PATH="
            f"{os.environ.get('AMENT_PREFIX_PATH', '')})"
        ) from None
    except OSError as exc:  # no AMENT_PREFIX_PATH (EnvironmentError), an unreadable entry
        raise MessageTypeError(
            f"message type {msgtype!r}: package '{pkg}' is not an installed ROS interface package "
            f"({exc})"
        ) from None
    if not os.path.isabs(
        prefix
    ):  # a relative AMENT_PREFIX_PATH entry would be the working directory's
        raise MessageTypeError(
            f"message type {msgtype!r}: package '{pkg}' is not an installed ROS interface package "
            f"(registered in the relative ament prefix {prefix!r})"
        )
    listed = {line.strip() for line in content.splitlines()}
    if not listed & {f"msg/{cls}.msg", f"msg/{cls}.idl"}:
        raise MessageTypeError(
            f"message type {msgtype!r}: interface package '{pkg}' has no message '{cls}'"
        )
    return InstalledMessage(msgtype, pkg, cls, Path(prefix))


def _inside(locations, root: str) -> bool:
    """Whether every path of ``locations`` is a real path inside ``root`` (a real path)."""
    locations = [loc for loc in locations if loc]
    return bool(locations) and all(
        os.path.commonpath([os.path.realpath(loc), root]) == root for loc in locations
    )


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``msgtype``, imported from its installed interface package only.

    The package's Python module is located first (``importlib.util.find_spec``
    of a top-level name runs nothing) and imported only if it lies inside the
    ament prefix that registers the interface package; its ``msg`` module is
    then found in that package's own directory.

    Raises
    ------
    MessageTypeError
        As :func:`installed_message`; or if the Python package of that name is
        not the installed one (e.g. a module in the working directory, first on
        ``sys.path``), or it has no message class with type support of that name.
    """
    installed = installed_message(msgtype)
    pkg, cls = installed.package, installed.message
    root = os.path.realpath(installed.prefix)
    try:
        spec = importlib.util.find_spec(pkg)  # the one in sys.modules if imported already
    except (ImportError, ValueError) as exc:
        spec, reason = None, str(exc)
    else:
        reason = "no Python module of that name"
    if spec is None:
        raise MessageTypeError(
            f"message type {msgtype!r}: interface package '{pkg}' has no Python type support "
            f"({reason})"
        )
    locations = list(spec.submodule_search_locations or ()) or [spec.origin]
    if spec.origin is None or not _inside(locations + [spec.origin], root):
        where = ", ".join(str(loc) for loc in locations if loc) or "a namespace package"
        raise MessageTypeError(
            f"message type {msgtype!r}: the Python module '{pkg}' first on sys.path ({where}) is "
            f"not an installed ROS interface package (the installed one is in {root}); "
            "not importing it"
        )
    try:
        if pkg not in sys.modules:
            # importlib's own recipe for importing from a found spec: what runs is what was checked
            module = importlib.util.module_from_spec(spec)
            sys.modules[pkg] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                sys.modules.pop(pkg, None)
                raise
        module = importlib.import_module(
            f"{pkg}.msg"
        )  # searched in the checked package's __path__ only
    except (
        Exception
    ) as exc:  # a broken installation: a reason, never an exception out of a graph poll
        raise MessageTypeError(
            f"message type {msgtype!r}: interface package '{pkg}' cannot be imported " f"({exc!r})"
        ) from None
    msg_class = getattr(module, cls, None)
    if (
        not isinstance(msg_class, type)
        or not hasattr(msg_class, "_TYPE_SUPPORT")
        or not _inside([getattr(module, "__file__", None)], root)
    ):
        raise MessageTypeError(f"message type {msgtype!r}: '{pkg}.msg' has no message '{cls}'")
    return msg_class
