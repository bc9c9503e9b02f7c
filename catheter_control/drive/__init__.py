"""Tendon drives: the backend interface, the backend registry, the simulated backend and the safety
supervisor.

Pure Python; no ROS import. The ``tendon_drive`` node's tick, for any backend::

    from catheter_control.drive import SafetyLimits, SimDriveBackend
    from catheter_control.sim import LinearCatheter

    backend = SimDriveBackend(LinearCatheter(model))       # or a hardware TendonDriveBackend
    supervisor = SafetyLimits(tension_limit=10.0).supervisor(backend)
    supervisor.enable()
    supervisor.command(positions, now)                      # on each tendon_command
    backend.advance(1.0 / rate)                             # every tick (no-op on hardware)
    status = supervisor.update(now)                         # status.drive -> tendon_states
"""

from .backend import DriveState, TendonDriveBackend
from .registry import ENTRY_POINT_GROUP, available_backends, backend_class
from .supervisor import (
    FAULT_DRIVE,
    FAULT_ESTOP,
    FAULT_TENSION,
    CommandReport,
    DriveMode,
    DriveSupervisor,
    Level,
    SafetyLimits,
    SupervisorStatus,
)

__all__ = [
    "DriveState",
    "TendonDriveBackend",
    "SimDriveBackend",
    "FAULT_DRIVE",
    "FAULT_ESTOP",
    "FAULT_TENSION",
    "CommandReport",
    "DriveMode",
    "DriveSupervisor",
    "Level",
    "SupervisorStatus",
    "SafetyLimits",
    "ENTRY_POINT_GROUP",
    "available_backends",
    "backend_class",
]


def __getattr__(name: str):
    # SimDriveBackend on first use: drive/sim.py imports sim/, which imports the servo parameters
    # and the CiA 402 protocol from drive/; importing it here would make that a circular import.
    if name == "SimDriveBackend":
        from .sim import SimDriveBackend

        return SimDriveBackend
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
