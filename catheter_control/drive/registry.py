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

import functools
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..model import BeamConfigurationModel
from ..model.schema import Schema
from .backend import TendonDriveBackend

if TYPE_CHECKING:
    from .cia402 import Cia402Scaling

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
        raise ValueError(
            f"backend: expected one of {', '.join(sorted(backends)) or 'none'} (the "
            "entry points of "
            f"{ENTRY_POINT_GROUP}), got {name!r}"
        )
    try:
        cls = backends[name].load()
    except Exception as exc:  # noqa: BLE001 - a third party's import error, reported with its name
        raise ValueError(
            f"backend {name!r}: cannot load {backends[name].value}: {exc!r}"
        ) from None
    if not (isinstance(cls, type) and issubclass(cls, TendonDriveBackend)):
        raise ValueError(
            f"backend {name!r}: {backends[name].value} is not a TendonDriveBackend subclass"
        )
    return cls


@functools.cache
def shared_schemas() -> dict[str, Schema]:
    """``{prefix: schema}`` of the parameter sets registered backends share with every node.

    Each backend's :meth:`~catheter_control.drive.backend.TendonDriveBackend.shared_schemas` (the
    ``sim`` backend's ``rod.*``, the Cosserat plant's): a parameter file gives them to every node
    under ``/**``, so every node accepts their valid names
    (:func:`catheter_control.ros.parameters.reject_unknown_parameters`). A backend that cannot be
    loaded shares nothing here (``tendon_drive`` reports its error when it is asked for).
    """
    shared: dict[str, Schema] = {}
    for entry in available_backends().values():
        try:
            cls = entry.load()
        except Exception:  # noqa: BLE001 - a third party's import error: reported where it is used
            continue
        if isinstance(cls, type) and issubclass(cls, TendonDriveBackend):
            for prefix, schema in cls.shared_schemas().items():
                shared[prefix] = tuple(shared.get(prefix, ())) + tuple(
                    s for s in schema if s.name not in {t.name for t in shared.get(prefix, ())}
                )
    return shared


def simulated_cia402_slaves(
    model: BeamConfigurationModel,
    node_ids: Sequence[int],
    scaling: "Cia402Scaling",
    interface: str,
    channel: str,
    eds: Path,
):
    """The simulated CiA 402 drives of ``canopen.simulate_slaves``, booted on ``virtual:channel``.

    The CANopen backend drives whatever answers on its bus; for this option its
    :meth:`~catheter_control.drive.canopen.CanopenDriveBackend.from_parameters` has them built here
    (by the ``sim`` backend's :func:`~catheter_control.drive.sim.start_simulated_slaves`: its
    spools and plant) and hands them in, so the hardware backend imports nothing of the simulation.

    Raises
    ------
    ValueError
        Naming the ``canopen.*`` parameter that does not allow simulated drives.
    """
    from .sim import start_simulated_slaves

    return start_simulated_slaves(model, node_ids, scaling, interface, channel, eds)
