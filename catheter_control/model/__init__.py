"""The coupled beam configuration model of Camarillo, Carlson and Salisbury (IEEE T-RO 2009).

Pure numpy/scipy/OSQP; no ROS import. Typical use::

    from catheter_control.model import (BeamConfigurationModel, InverseKinematics,
                                        default_parameters, backbone)

    model = BeamConfigurationModel(default_parameters())    # the paper's Table I catheter
    ik = InverseKinematics(model)                            # eq. 9, W = diag(0,0,0,1,1,0,1,1,0)
    command = ik.solve([0, 0, 0,  0, 0, 0,  25.75, 0, 0])     # distal section 90 deg towards +z
    command.displacements, command.tensions, command.pushing_tendons
    command.predicted.configuration                          # slack-aware prediction (eq. 8)
    backbone(model, command.predicted.configuration).tip_position

    # N encoder readings at once (identification): slack-aware configurations and the tracked tip
    q = batch_configurations(model, readings)                # (N, 3m), eq. 8 per row
    positions, tangents = batch_tip(model, q)                # (N, 3) each
"""

from .batch import BatchSlack, batch_configurations, batch_slack, batch_tip
from .beam import BeamConfigurationModel, bend_plane_angles
from .constrained import ConstrainedSolution, TensionConstrainedInverse
from .inverse import (
    METHODS,
    InverseKinematics,
    InverseSolution,
    check_goal_limits,
    default_weights,
)
from .parameters import (
    CATHETER_SCHEMA,
    OPTIONAL_PARAMETERS,
    PARAMETER_PREFIX,
    PARAMETER_TYPES,
    CatheterParameters,
    Section,
    Tendon,
)
from .loading import default_parameters, default_parameters_path, load_parameters, parameter_block
from . import scenarios
from .shape import Backbone, arc_points, backbone
from .slack import COMPLEMENTARITY_TOLERANCE, SlackSolution, SlackSolver
from .tip import TipKinematics, arc_coefficients, tip_kinematics

__all__ = [
    "BatchSlack",
    "batch_configurations",
    "batch_slack",
    "batch_tip",
    "BeamConfigurationModel",
    "bend_plane_angles",
    "ConstrainedSolution",
    "TensionConstrainedInverse",
    "METHODS",
    "InverseKinematics",
    "InverseSolution",
    "default_weights",
    "check_goal_limits",
    "CATHETER_SCHEMA",
    "OPTIONAL_PARAMETERS",
    "PARAMETER_PREFIX",
    "PARAMETER_TYPES",
    "CatheterParameters",
    "Section",
    "Tendon",
    "default_parameters",
    "default_parameters_path",
    "load_parameters",
    "parameter_block",
    "Backbone",
    "arc_points",
    "backbone",
    "COMPLEMENTARITY_TOLERANCE",
    "SlackSolution",
    "SlackSolver",
    "TipKinematics",
    "tip_kinematics",
    "arc_coefficients",
    "scenarios",
]
