"""What :class:`~catheter_control.ros.client.CatheterClient` reads from the suite, as plain SI
values.

No ROS in here: tendon readings, service answers, window averages and tip poses are
dataclasses of numpy arrays (the client converts the messages).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TendonReading:
    """One JointState of the tendons (``tendon_command``, ``tendon_states`` or ``slack``), in SI.

    Attributes
    ----------
    names : tuple of str
        Tendon names, in the order of the arrays.
    position : ndarray
        Displacement [m] (command, encoder or slack delta, by topic).
    velocity : ndarray
        Velocity [m/s]; NaN where the message carries none.
    effort : ndarray
        Tension [N] (model-predicted, torque sensor or estimated, by topic); NaN where the message
        carries none.
    """

    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class ServiceResult:
    """A ``std_srvs`` service's answer: whether it succeeded and the node's message."""

    success: bool
    message: str


@dataclass(frozen=True)
class Averages:
    """Means of what the suite published during an averaging window
    (:meth:`CatheterClient.average`).

    Attributes
    ----------
    positions : ndarray
        Encoder displacements [m] (``tendon_states``).
    tensions : ndarray
        Torque-sensor tensions [N] (``tendon_states``).
    estimate : ndarray
        Slack estimator's configuration (``configuration_estimate``), ``[kappa_x, kappa_z,
        strain]`` per section.
    slack : ndarray
        Slack displacements [m] (``slack``).
    measured_configuration : ndarray or None
        Vision-measured configuration (``configuration_measured``; NaN where not observable); None
        without a fit.
    vision_tip : ndarray or None
        Last pose of ``shape/path``, the tip the vision system saw [m] in ``catheter_base``; None
        without a fit.
    samples : dict
        Messages averaged per topic name.
    """

    positions: np.ndarray
    tensions: np.ndarray
    estimate: np.ndarray
    slack: np.ndarray
    measured_configuration: np.ndarray | None
    vision_tip: np.ndarray | None
    samples: dict[str, int]


@dataclass(frozen=True)
class TipPose:
    """A tip pose of ``tip_measured`` (or a path's last pose): position, unit tangent, stamp.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Tip position [m] in ``catheter_base``.
    tangent : ndarray, shape (3,)
        Unit tip tangent (the pose's y axis).
    stamp : float
        Header stamp [s] (for ``tip_measured``: the camera's capture time).
    """

    position: np.ndarray
    tangent: np.ndarray
    stamp: float
