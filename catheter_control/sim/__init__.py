"""Simulation of the plant: the catheter, its tendon spools and the vision system.

Pure numpy/scipy; no ROS import. Typical use::

    from catheter_control.model import BeamConfigurationModel, default_parameters
    from catheter_control.sim import LinearCatheter, SimulatedCamera

    model = BeamConfigurationModel(default_parameters())
    catheter = LinearCatheter(model)                  # the slack-aware beam model as a plant
    state = catheter.state([1e-3, 0, 0, 0])           # tensions [N], configuration, slack [m]
    xyz, marker = SimulatedCamera(model).points(state.configuration)

The simulated drive that puts spools between the two is
:class:`catheter_control.drive.SimDriveBackend`.
"""

from .camera import SimulatedCamera
from .catheter import CatheterState, LinearCatheter, SimulatedCatheter
from .spool import SpoolParameters, SpoolServos

__all__ = [
    "SimulatedCamera",
    "CatheterState",
    "LinearCatheter",
    "SimulatedCatheter",
    "SpoolParameters",
    "SpoolServos",
]
