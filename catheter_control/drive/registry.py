"""Drive backends by name: the entry-point group ``catheter_control.drive_backends``.

A hardware driver is a separate distribution that declares, in its own
packaging metadata::

    [project.entry-points."catheter_control.drive_backends"]
    epos4 = "my_lab_drives.epos:Epos4Backend"

where ``Epos4Backend`` subclasses
:class:`~catheter_control.drive.backend.TendonDriveBackend` (and implements
``parameter_sets``/``from_parameters``). Then ``tendon_drive --ros-args -p
backend:=epos4`` runs on it, with no file of this project touched. The
built-in simulated drive registers the same way, as ``sim``.
"""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points

from .backend import TendonDriveBackend

#: The entry-point group drive backends register under.
ENTRY_POINT_GROUP = "catheter_control.drive_backends"


def available_backends() -> dict[str, EntryPoint]:
    """Every registered backend, by name (the entry points of :data:`ENTRY_POINT_GROUP`)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def backend_class(name: str) -> type[TendonDriveBackend]:
    """The backend class registered as ``name``.

    Raises
    ------
    ValueError
        If no backend has that name (the message lists those that are
        installed), it cannot be imported, or it is not a TendonDriveBackend.
    """
    backends = available_backends()
    if name not in backends:
        raise ValueError(f"backend: expected one of {', '.join(sorted(backends)) or 'none'} (the entry points of "
                         f"{ENTRY_POINT_GROUP}), got {name!r}")
    try:
        cls = backends[name].load()
    except Exception as exc:  # noqa: BLE001 - a third party's import error, reported with its name
        raise ValueError(f"backend {name!r}: cannot load {backends[name].value}: {exc!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, TendonDriveBackend)):
        raise ValueError(f"backend {name!r}: {backends[name].value} is not a TendonDriveBackend subclass")
    return cls
