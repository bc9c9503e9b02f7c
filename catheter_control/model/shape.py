"""Constant-curvature backbone of a configuration (Camarillo et al. 2009, §II-A, Fig. 2).

Frame ``catheter_base`` (docs/architecture.md §2): ``y`` along the undeformed
axis (distal direction), ``x``, ``z`` span the cross section. Each section is a
torsion-free circular arc of length ``l0 (1 - axial_strain)`` whose curvature
vector, in the section's material frame at its proximal end, is
``(kappa_x, 0, kappa_z)``: positive ``kappa_x`` turns the tangent towards +z,
positive ``kappa_z`` towards -x. A section starts in the frame in which its
proximal neighbour ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .checks import instance, numeric_array, positive_integer
from .beam import BeamConfigurationModel

_AXIS = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Backbone:
    """The catheter's backbone for one configuration, in ``catheter_base``.

    Attributes
    ----------
    points : ndarray, shape (N, 3)
        Backbone points, proximal to distal [m].
    arc_length : ndarray, shape (N,)
        Arc length of each point from the base [m].
    section_index : ndarray, shape (N,)
        Section each point lies on (a transition point belongs to the distal end of its section).
    transition_points : ndarray, shape (m + 1, 3)
        Base, the end of every section (section transitions), the tip [m].
    transition_rotations : ndarray, shape (m + 1, 3, 3)
        Material frame at each transition point (columns: x, y = tangent, z axes).
    """

    points: np.ndarray
    arc_length: np.ndarray
    section_index: np.ndarray
    transition_points: np.ndarray
    transition_rotations: np.ndarray

    @property
    def tip_position(self) -> np.ndarray:
        """Tip position [m]."""
        return self.transition_points[-1]

    @property
    def tip_rotation(self) -> np.ndarray:
        """Tip frame as a rotation matrix (its y column is the tip direction)."""
        return self.transition_rotations[-1]

    @property
    def tip_direction(self) -> np.ndarray:
        """Unit tangent at the tip."""
        return self.transition_rotations[-1][:, 1]

    @property
    def tip_quaternion(self) -> np.ndarray:
        """Tip orientation as a quaternion ``[x, y, z, w]`` (ROS order)."""
        return Rotation.from_matrix(self.tip_rotation).as_quat()


def arc_points(kappa_x: float, kappa_z: float, s: np.ndarray) -> np.ndarray:
    """Points ``s`` [m] along a constant-curvature arc from the origin, in the arc's base frame.

    ``p(s) = sin(k s)/k e_y + (1 - cos(k s))/k^2 (-kappa_z, 0, kappa_x)`` with
    ``k = |kappa|``, written with ``sinc`` so that it is exact and smooth at
    ``k -> 0`` (a straight section).
    """
    for name, value in (("kappa_x", kappa_x), ("kappa_z", kappa_z)):
        if (
            isinstance(value, (bool, np.bool_))
            or not isinstance(value, (int, float, np.integer, np.floating))
            or not np.isfinite(value)
        ):
            raise ValueError(f"{name}: expected a finite curvature [1/m], got {value!r}")
    s = numeric_array("s", s, "arc lengths [m]")
    if s.ndim != 1 or not np.isfinite(s).all():
        raise ValueError(f"s: expected a 1-D array of finite arc lengths [m], got shape {s.shape}")
    k = float(np.hypot(kappa_x, kappa_z))
    along = s * np.sinc(k * s / np.pi)  # sin(ks)/k
    half = np.sinc(k * s / (2 * np.pi))
    across = 0.5 * s * s * half * half  # (1 - cos(ks))/k^2
    return np.column_stack([-kappa_z * across, along, kappa_x * across])


def backbone(
    model: BeamConfigurationModel, configuration: object, points_per_section: int = 50
) -> Backbone:
    """Constant-curvature backbone of ``configuration`` (3 values per section, SI).

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter (its section lengths).
    configuration : array_like, shape (3m,)
        ``[kappa_x, kappa_z, axial_strain]`` per section.
    points_per_section : int
        Points per section, including its distal end (>= 1).

    Raises
    ------
    ValueError
        On a configuration of the wrong size, NaN/inf, an axial strain >= 1
        (a section of zero or negative length) or ``points_per_section < 1``.
    """
    instance("model", model, BeamConfigurationModel)
    q = model.check_configuration(configuration).reshape(-1, 3)
    points_per_section = positive_integer("points_per_section", points_per_section)
    if (q[:, 2] >= 1.0).any():
        i = int(np.flatnonzero(q[:, 2] >= 1.0)[0])
        raise ValueError(
            f"configuration: axial strain of section {i} must be < 1 (compression of its whole "
            f"length), got {q[i, 2]}"
        )
    lengths = np.array([s.length for s in model.parameters.sections]) * (1.0 - q[:, 2])

    m = len(q)
    position = np.zeros(3)
    rotation = np.eye(3)
    points = [position[None, :]]
    arc = [np.zeros(1)]
    index = [np.zeros(1, dtype=int)]
    transitions = [position]
    rotations = [rotation]
    travelled = 0.0
    fraction = np.arange(1, points_per_section + 1) / points_per_section
    for i in range(m):
        kappa_x, kappa_z, _ = q[i]
        s = lengths[i] * fraction
        local = arc_points(kappa_x, kappa_z, s)
        points.append(position + local @ rotation.T)
        arc.append(travelled + s)
        index.append(np.full(points_per_section, i))
        position = points[-1][-1]
        rotation = (
            rotation
            @ Rotation.from_rotvec(np.array([kappa_x, 0.0, kappa_z]) * lengths[i]).as_matrix()
        )
        travelled += lengths[i]
        transitions.append(position)
        rotations.append(rotation)
    return Backbone(
        points=np.vstack(points),
        arc_length=np.concatenate(arc),
        section_index=np.concatenate(index),
        transition_points=np.array(transitions),
        transition_rotations=np.array(rotations),
    )
