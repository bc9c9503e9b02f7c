"""Reading the catheter from a ROS 2 parameter file, and the embedded default (the paper's Table
I).

Kept apart from :mod:`.parameters` because loading checks the design with the
beam model (a singular compliance matrix, eq. 4), which itself needs the
parameters: parameters <- beam <- loading, no cycle.
"""

from __future__ import annotations

from pathlib import Path

from .beam import BeamConfigurationModel
from .parameter_files import load_yaml
from .parameters import PARAMETER_PREFIX, CatheterParameters


def load_parameters(path: str | Path) -> CatheterParameters:
    """Load the catheter from a ROS 2 parameter file (``config/catheter.yaml``).

    The model is read from ``<node or /**>: ros__parameters: catheter:`` (several
    sections may carry it only if they carry the same block: :func:`parameter_block`).

    Raises
    ------
    ValueError
        When the file cannot be read or parsed, or holds no or an invalid model
        (including a design whose compliance matrix is singular), with the file
        name and the offending field in the message.
    """
    path = Path(path) if isinstance(path, (str, Path)) else path
    found = parameter_block(path, PARAMETER_PREFIX)
    if found is None:
        raise ValueError(
            f"{path}: no '/**: ros__parameters: catheter:' block with the catheter model"
        )
    try:
        parameters = CatheterParameters.from_ros_parameters(found)
        BeamConfigurationModel(parameters)  # the design check needs C_m (eq. 4)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return parameters


def parameter_block(path: str | Path, prefix: str) -> dict | None:
    """The ``<node or /**>: ros__parameters: <prefix>:`` mapping of a ROS 2 parameter file, or
    None.

    Several sections may carry it only if they carry the same block (ValueError otherwise, naming
    them: each node runs its own section's, so a tool that is no node cannot choose). The file is
    read by the package's strict reader (:func:`~catheter_control.model.parameter_files.load_yaml`:
    at most 256 KiB, no aliases, no duplicate keys, bounded nesting).

    Raises
    ------
    ValueError
        When the file cannot be read or parsed, is refused by the strict reader,
        is not a parameter file, or the block is not a mapping (the file name in
        the message).
    """
    if not isinstance(path, (str, Path)):
        raise ValueError(f"path: expected a parameter file path, got {path!r}")
    path = Path(path)
    document = load_yaml(path)
    if not isinstance(document, dict):
        raise ValueError(
            f"{path}: expected a ROS 2 parameter file (a mapping of node names), got "
            f"{type(document).__name__}"
        )
    found: dict[str, dict] = {}
    for key in ["/**"] + [k for k in document if k != "/**"]:
        entry = document.get(key)
        params = entry.get("ros__parameters") if isinstance(entry, dict) else None
        if isinstance(params, dict) and prefix in params:
            block = params[prefix]
            if not isinstance(block, dict):
                raise ValueError(
                    f"{path}: {key}.ros__parameters.{prefix}: expected a mapping of parameters"
                )
            found[key] = block
    if not found:
        return None
    first, *others = found
    differ = [k for k in others if found[k] != found[first]]
    if differ:
        # each node would run its own section's block (rcl applies /** first, a node's section
        # last): a tool that is no node cannot tell which one the file means
        raise ValueError(
            f"{path}: sections {first!r} and {', '.join(map(repr, differ))} give "
            f"different {prefix} "
            f"blocks; expected one {prefix} (put it under '/**', or pass a file with one section)"
        )
    return found[first]


def config_path(name: str) -> Path:
    """Path of the shipped file ``config/<name>``, installed (the package's share directory) or in
    the source tree.

    Raises
    ------
    FileNotFoundError
        If it is neither.
    """
    source = Path(__file__).resolve().parents[2] / "config" / name
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            installed = Path(get_package_share_directory("catheter_control")) / "config" / name
            if installed.is_file():
                return installed
        except (PackageNotFoundError, OSError):  # not installed, or no AMENT_PREFIX_PATH
            pass
    except ImportError:  # a notebook with only numpy/scipy/osqp
        pass
    if source.is_file():
        return source
    raise FileNotFoundError(f"config/{name} is neither installed nor in the source tree")


def default_parameters_path() -> Path:
    """Path of the default catheter (the paper's Table I), installed or in the source tree."""
    return config_path("catheter.yaml")


def default_parameters() -> CatheterParameters:
    """The paper's Table I catheter (``config/catheter.yaml``)."""
    return load_parameters(default_parameters_path())
