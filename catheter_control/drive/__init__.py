"""Tendon drives: the backend interface, the simulated backend and the safety supervisor.

Pure Python; no ROS import. The ``tendon_drive`` node's tick, for any backend::

    from catheter_control.drive import DriveSupervisor, SimDriveBackend
    from catheter_control.sim import LinearCatheter

    backend = SimDriveBackend(LinearCatheter(model))       # or a hardware TendonDriveBackend
    supervisor = DriveSupervisor(backend, lower, upper, tension_limit=10.0, command_timeout=0.5)
    supervisor.enable()
    supervisor.command(positions, now)                      # on each tendon_command
    backend.advance(1.0 / rate)                             # every tick (no-op on hardware)
    status = supervisor.update(now)                         # status.drive -> tendon_states
"""

from .backend import DriveState, TendonDriveBackend
from .sim import SimDriveBackend
from .supervisor import (
    FAULT_DRIVE,
    FAULT_ESTOP,
    FAULT_TENSION,
    CommandReport,
    DriveMode,
    DriveSupervisor,
    Level,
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
]
