"""The registration of ``catheter_base`` in a tracker's frame: ``x_tracker = R x_base + p``.

A rigid transform with its YAML form, and its least-squares estimate (Kabsch) from point pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..model.parameter_files import load_yaml


@dataclass(frozen=True)
class Registration:
    """``catheter_base`` in the tracker's frame: ``x_tracker = R x_base + position``.

    Attributes
    ----------
    position : ndarray, shape (3,)
        Origin of ``catheter_base`` in the tracker frame [m].
    rotation_vector : ndarray, shape (3,)
        Axis-angle of ``R`` [rad].
    """

    position: np.ndarray
    rotation_vector: np.ndarray

    def __post_init__(self) -> None:
        for name in ("position", "rotation_vector"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.isfinite(v).all():
                raise ValueError(
                    f"registration.{name}: expected 3 finite values, got {getattr(self, name)!r}"
                )
            object.__setattr__(self, name, v)

    @classmethod
    def identity(cls) -> "Registration":
        """The tracker frame is ``catheter_base``."""
        return cls(np.zeros(3), np.zeros(3))

    @property
    def rotation(self) -> np.ndarray:
        """``R`` (3, 3)."""
        return Rotation.from_rotvec(self.rotation_vector).as_matrix()

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 3) in ``catheter_base`` -> tracker frame [m]."""
        return points @ self.rotation.T + self.position

    def to_dict(self) -> dict:
        """The YAML form (``registration:`` block) written beside the fitted parameters."""
        q = Rotation.from_rotvec(self.rotation_vector).as_quat()
        return {
            "registration": {
                "parent_frame": "tracker",
                "child_frame": "catheter_base",
                "position": [float(v) for v in self.position],
                "rotation_vector": [float(v) for v in self.rotation_vector],
                "quaternion_xyzw": [float(v) for v in q],
            }
        }

    @classmethod
    def from_file(cls, path: str | Path) -> "Registration":
        """Read a registration file (:meth:`to_dict`'s form; ``rotation_vector`` or
        ``quaternion_xyzw``).

        Raises
        ------
        ValueError
            Naming the file and the missing or malformed entry.
        """
        path = Path(path)
        document = load_yaml(
            path, "registration file"
        )  # the strict reader: no aliases, bounded size and depth
        block = document.get("registration") if isinstance(document, dict) else None
        if not isinstance(block, dict):
            raise ValueError(
                f"{path}: expected a 'registration:' mapping with position and rotation_vector"
            )
        try:
            position = block["position"]
            if "rotation_vector" in block:
                rotvec = block["rotation_vector"]
            elif "quaternion_xyzw" in block:
                q = np.asarray(block["quaternion_xyzw"], dtype=float)
                if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
                    raise ValueError(
                        f"registration.quaternion_xyzw: expected 4 finite values, not all zero, "
                        f"got {block['quaternion_xyzw']!r}"
                    )
                rotvec = Rotation.from_quat(q / np.linalg.norm(q)).as_rotvec()
            else:
                raise ValueError("registration: missing rotation_vector (or quaternion_xyzw)")
            return cls(position, rotvec)
        except KeyError:
            raise ValueError(f"{path}: registration: missing position [m]") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None


def fit_registration(base_points: np.ndarray, tracker_points: np.ndarray) -> Registration:
    """Least-squares rigid transform (Kabsch) taking ``base_points`` onto ``tracker_points`` (both
    (N, 3) [m])."""
    a_mean, b_mean = base_points.mean(axis=0), tracker_points.mean(axis=0)
    rotation, _ = Rotation.align_vectors(tracker_points - b_mean, base_points - a_mean)
    return Registration(b_mean - rotation.apply(a_mean), rotation.as_rotvec())
