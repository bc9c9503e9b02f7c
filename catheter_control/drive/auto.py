"""``backend: auto``: the CANopen drives when they are attached, the simulation when none is, never
half of each.

At start the configured CANopen nodes (``canopen.*``, :mod:`catheter_control.drive.canopen`)
are probed: an SDO read of each node's device type ``0x1000`` within
``auto_probe_timeout``, all nodes at once.

* **none answers** (or the bus cannot be opened, e.g. no ``can0``): the ``sim``
  backend (:class:`~catheter_control.drive.sim.SimDriveBackend`, its own
  parameters as with ``backend: sim``) runs, and says so for good: its
  :attr:`~catheter_control.drive.backend.TendonDriveBackend.notice` is
  :data:`NO_HARDWARE_NOTICE`, which the node appends to every status message
  and raises to WARN;
* **some but not all answer**: ValueError naming the node ids that answered
  and those that did not; the node refuses to start (never a half-real drive);
* **all answer**: the CANopen backend.

With ``canopen.simulate_slaves`` the simulated drives are started first, so all
answer (the CANopen backend on simulated drives, as in CI).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..model import BeamConfigurationModel
from ..model.schema import ParameterSet, ParameterSpec
from .backend import DriveState, TendonDriveBackend
from .canopen import CanopenDriveBackend
from .canopen_bus import PREFIX, check_interface, connect, eds_path, probe
from .sim import SimDriveBackend

#: The notice of the simulated fallback (WARN on /diagnostics, in every status message and the log
#: at start).
NO_HARDWARE_NOTICE = "simulated: no hardware attached"
#: The auto backend's own parameter (beside ``canopen.*`` and the sim backend's).
AUTO_SCHEMA = (
    ParameterSpec(
        "auto_probe_timeout",
        "double",
        "backend auto: how long each CANopen node has to " "answer the start-up probe",
        "s",
        1e-3,
        10.0,
    ),
)
AUTO_DEFAULTS = {"auto_probe_timeout": 0.3}


class AutoDriveBackend(TendonDriveBackend):
    """The backend :meth:`from_parameters` chose (CANopen or simulated), with why (module
    docstring).

    Every call goes to :attr:`inner`; :attr:`notice` is :data:`NO_HARDWARE_NOTICE` when it is the
    simulation.

    Parameters
    ----------
    inner : TendonDriveBackend
        The chosen backend.
    notice : str or None
        Its permanent notice.
    """

    def __init__(self, inner: TendonDriveBackend, notice: str | None = None) -> None:
        self.inner = inner
        self._notice = notice

    @property
    def chosen(self) -> str:
        """``"canopen"`` or ``"sim"``."""
        return "canopen" if isinstance(self.inner, CanopenDriveBackend) else "sim"

    @property
    def notice(self) -> str | None:
        return self._notice

    @property
    def fault(self) -> str | None:
        return self.inner.fault

    @property
    def supports_feedforward(self) -> bool:  # type: ignore[override] - the inner backend's
        return self.inner.supports_feedforward

    @property
    def tendon_names(self) -> tuple[str, ...]:
        return self.inner.tendon_names

    @property
    def enabled(self) -> bool:
        return self.inner.enabled

    def configure(self) -> None:
        self.inner.configure()

    def activate(self) -> None:
        self.inner.activate()

    def deactivate(self) -> None:
        self.inner.deactivate()

    def cleanup(self) -> None:
        self.inner.cleanup()

    def enable(self) -> None:
        self.inner.enable()

    def disable(self) -> None:
        self.inner.disable()

    def write_setpoints(self, positions_m: np.ndarray) -> None:
        self.inner.write_setpoints(positions_m)

    def write_feedforward(self, tensions_n: np.ndarray | None) -> None:
        self.inner.write_feedforward(tensions_n)

    def read(self) -> DriveState:
        return self.inner.read()

    def advance(self, duration_s: float) -> None:
        self.inner.advance(duration_s)

    def close(self) -> None:
        self.inner.close()

    def set_parameters(self, values: Mapping[str, Any]) -> None:
        self.inner.set_parameters(values)

    def status_values(self) -> dict[str, object]:
        """The chosen backend's, with ``auto_backend`` (canopen | sim) and ``notice``."""
        return {
            "auto_backend": self.chosen,
            "notice": self._notice or "none",
            **self.inner.status_values(),
        }

    def true_backbone(self):
        return self.inner.true_backbone()

    def __getattr__(self, name: str):
        # the chosen backend's extras (e.g. the sim's catheter, spool_parameters) for tools and
        # tests
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    # ------------------------------------------------ construction from parameters
    @classmethod
    def parameter_sets(cls, model: BeamConfigurationModel) -> tuple[ParameterSet, ...]:
        """``canopen.*`` (with ``canopen.auto_probe_timeout``) and the sim backend's parameters."""
        (canopen_set,) = CanopenDriveBackend.parameter_sets(model)
        merged = ParameterSet(
            PREFIX, canopen_set.schema + AUTO_SCHEMA, {**canopen_set.defaults, **AUTO_DEFAULTS}
        )
        return (merged, *SimDriveBackend.parameter_sets(model))

    @classmethod
    def from_parameters(
        cls, model: BeamConfigurationModel, values: Mapping[str, Mapping[str, Any]]
    ) -> "AutoDriveBackend":
        """Probe the CANopen nodes and build the backend they call for (module docstring).

        Raises
        ------
        ValueError
            When some but not all nodes answer (naming both), or a parameter does not make a drive.
        """
        v = values[PREFIX]
        canopen_values = {k: val for k, val in v.items() if k not in AUTO_DEFAULTS}
        if v["simulate_slaves"]:
            return cls(CanopenDriveBackend.from_parameters(model, {PREFIX: canopen_values}))
        answered, silent = probe_nodes(
            v["interface"],
            v["channel"],
            v["bitrate"],
            v["node_ids"],
            v["eds"],
            v["auto_probe_timeout"],
        )
        if not answered:
            sim_values = {prefix: vals for prefix, vals in values.items() if prefix != PREFIX}
            return cls(SimDriveBackend.from_parameters(model, sim_values), NO_HARDWARE_NOTICE)
        if silent:
            raise ValueError(
                f"{PREFIX}.node_ids: backend auto refuses a half-real drive: node(s) "
                f"{', '.join(map(str, answered))} answered on "
                f"{v['interface']}:{v['channel']}, node(s) "
                f"{', '.join(map(str, silent))} did not (within {v['auto_probe_timeout']:g} s); "
                "attach and power every drive, or fix canopen.node_ids"
            )
        return cls(CanopenDriveBackend.from_parameters(model, {PREFIX: canopen_values}))


def probe_nodes(
    interface: str, channel: str, bitrate: int, node_ids, eds: str, timeout: float
) -> tuple[list[int], list[int]]:
    """``(answered, silent)`` node ids of an SDO probe of ``0x1000``; a bus that cannot be opened:
    all silent."""
    check_interface(interface)
    path = eds_path(eds)
    try:
        network = connect(interface, channel, bitrate)
    except ValueError:
        return [], [int(i) for i in node_ids]
    try:
        answers = probe(network, [int(i) for i in node_ids], path, timeout)
    finally:
        network.disconnect()
    return [i for i, a in answers.items() if a is not None], [
        i for i, a in answers.items() if a is None
    ]
