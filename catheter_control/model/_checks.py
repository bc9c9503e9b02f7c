"""Input checks shared by the model's public functions.

Every public entry point converts its array arguments through these helpers so
that a wrong shape, a NaN or an infinity ends in a :class:`ValueError` that
names the argument and says what was expected, never in a numpy broadcasting
error or a silently wrong answer.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def as_vector(name: str, value: object, length: int, *, unit: str = "") -> np.ndarray:
    """Return ``value`` as a finite float vector of ``length`` elements.

    Parameters
    ----------
    name : str
        Name of the argument, used in the error message.
    value : array_like
        The value to convert.
    length : int
        Expected number of elements.
    unit : str, optional
        Unit shown in the error message.

    Raises
    ------
    ValueError
        If ``value`` is not numeric, has the wrong shape, or holds NaN/inf.
    """
    try:
        vec = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {length} numbers{_unit(unit)}, got {value!r}") from exc
    if vec.shape != (length,):
        raise ValueError(
            f"{name}: expected a vector of {length} values{_unit(unit)}, got shape {vec.shape}"
        )
    if not np.isfinite(vec).all():
        bad = np.flatnonzero(~np.isfinite(vec)).tolist()
        raise ValueError(f"{name}: expected finite values, got {vec[bad].tolist()} at index {bad}")
    return vec


def as_matrix(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    """Return ``value`` as a finite float matrix of ``shape``; see :func:`as_vector`."""
    try:
        mat = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a {shape[0]}x{shape[1]} matrix, got {value!r}") from exc
    if mat.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {mat.shape}")
    if not np.isfinite(mat).all():
        raise ValueError(f"{name}: expected finite values, found NaN or inf")
    return mat


def choice(name: str, value: str, allowed: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise a ValueError naming them."""
    if value not in allowed:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""
