"""Public input checks (validation helpers) shared by every layer.

Every public entry point converts its array arguments through these helpers so
that a wrong shape, a NaN or an infinity ends in a :class:`ValueError` that
names the argument and says what was expected, never in a numpy broadcasting
error or a silently wrong answer.
"""

from __future__ import annotations

import re
from typing import Sequence

import numpy as np

#: Largest strain [-] the models can mean: both plants are linear-elastic (constant K_a, K_t, K_b),
#: and a section compressed to half its length, or a tendon stretched by half, is far outside any
#: elastic material. Inputs that would need more (a displacement beyond this fraction of the
#: tendon's length, a tension that strains the tendon or a section it crosses this much) are
#: refused; answers that show more are not converged.
MAX_STRAIN = 0.5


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
    vec = numeric_array(name, value, f"{length} numbers{unit_suffix(unit)}")
    if vec.shape != (length,):
        raise ValueError(
            f"{name}: expected a vector of {length} values{unit_suffix(unit)}, got "
            f"shape {vec.shape}"
        )
    if not np.isfinite(vec).all():
        bad = np.flatnonzero(~np.isfinite(vec)).tolist()
        raise ValueError(f"{name}: expected finite values, got {vec[bad].tolist()} at index {bad}")
    return vec


def numeric_array(name: str, value: object, expected: str) -> np.ndarray:
    """``value`` as a float array; ValueError unless it holds real numbers (not bool, complex or
    text)."""
    if type(value) is np.ndarray and value.dtype == np.float64:
        return value.copy()  # results keep their inputs; a caller's buffer must not change them
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected {expected}, got {value!r}") from exc
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected {expected} (real numbers), got {value!r}")
    return raw.astype(float)


def positive_number(name: str, value: object, unit: str = "") -> float:
    """``value`` as a finite float > 0; ValueError naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name}: expected a number{unit_suffix(unit)}, got {value!r}")
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name}: expected a finite value > 0{unit_suffix(unit)}, got {value}")
    return float(value)


def positive_integer(name: str, value: object) -> int:
    """``value`` as an int >= 1; ValueError naming ``name`` otherwise."""
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or value < 1
    ):
        raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


def instance(name: str, value: object, kind: type) -> object:
    """``value`` if it is a ``kind``, else a ValueError naming what was expected."""
    if not isinstance(value, kind):
        raise ValueError(f"{name}: expected a {kind.__name__}, got {type(value).__name__}")
    return value


def choice(name: str, value: str, allowed: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise a ValueError naming them."""
    if value not in allowed:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def tendon_limits(
    parameters: object, max_strain: float = MAX_STRAIN
) -> tuple[np.ndarray, np.ndarray]:
    """The largest displacement magnitude [m] and tension [N] per tendon that the models can mean.

    ``|y_j| <= max_strain * L_t,j`` (``L_t,j``: the tendon's length, the sections
    up to its termination) and ``T_j <= max_strain * min(K_t,j, K_a,i for every
    section i it crosses)``: the tension that strains the tendon or one of the
    sections it compresses by ``max_strain``. Inextensible tendons (``K_t = inf``)
    are bounded by the sections alone.

    Parameters
    ----------
    parameters : CatheterParameters
        The catheter (``sections`` with ``length``, ``axial_stiffness``; ``tendons``
        with ``section``, ``stiffness``).
    max_strain : float
        The strain bound (default :data:`MAX_STRAIN`).

    Returns
    -------
    max_displacement : ndarray, shape (n,)
        [m].
    max_tension : ndarray, shape (n,)
        [N].
    """
    ends = np.cumsum([s.length for s in parameters.sections])
    axial = np.array([s.axial_stiffness for s in parameters.sections], dtype=float)
    lengths = np.array([ends[t.section] for t in parameters.tendons])
    carry = np.array(
        [min(float(t.stiffness), float(axial[: t.section + 1].min())) for t in parameters.tendons]
    )
    return max_strain * lengths, max_strain * carry


def within_limits(
    name: str, values: np.ndarray, limits: np.ndarray, labels: Sequence[str], unit: str, why: str
) -> np.ndarray:
    """``values`` if every ``|values[j]| <= limits[j]``, else a ValueError naming the first element
    beyond.

    Parameters
    ----------
    name : str
        The argument (``--displacements``, ``tensions``).
    values, limits : ndarray, shape (n,)
        Finite values and their bounds (same unit).
    labels : sequence of str
        Name of every element (the tendons').
    unit : str
        Unit of both.
    why : str
        What the bound is, for the message (e.g. "half its length").
    """
    beyond = np.flatnonzero(np.abs(values) > limits)
    if beyond.size:
        j = int(beyond[0])
        raise ValueError(
            f"{name}: {labels[j]}: {values[j]:.4g} {unit} is beyond what the model can mean, "
            f"|value| <= {limits[j]:.4g} {unit} ({why})"
        )
    return values


def unit_suffix(unit: str) -> str:
    return f" [{unit}]" if unit else ""


#: A real number as people write one: decimal or scientific notation, an optional sign; nothing
#: else (Python's ``float()`` also takes ``1_5`` as 15, and hex floats through ``float.fromhex``).
_REAL = re.compile(
    r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
)  # [0-9]: \d takes any script's digits
#: The non-finite spellings ``parse_real(..., finite=False)`` accepts (case-insensitive, optionally
#: signed).
_NON_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)


def parse_real(text: str, *, finite: bool = True) -> float:
    """The real number written in ``text``: decimal or scientific notation only (surrounding blanks
    allowed).

    The one number parser of the command lines and the tracker log: ``float()``
    reads ``1_5`` as 15, which in a cell or a goal is a typo, not fifteen.

    Parameters
    ----------
    text : str
        E.g. ``"-1.5"``, ``"2e-3"``, ``".5"``.
    finite : bool
        True: ``inf`` and ``nan`` are refused too; False: they are read (the caller says what they
        mean).

    Raises
    ------
    ValueError
        ``"expected a number, got '1_5' (decimal or scientific notation)"`` or
        ``"expected a finite number, got 'nan'"`` (the caller prefixes what the text was).
    """
    stripped = text.strip()
    if _REAL.fullmatch(stripped):
        value = float(stripped)
        if finite and not np.isfinite(value):  # 1e400 overflows to inf
            raise ValueError(f"expected a finite number, got {stripped!r}")
        return value
    if _NON_FINITE.fullmatch(stripped):
        if finite:
            raise ValueError(f"expected a finite number, got {stripped!r}")
        return float(stripped)
    raise ValueError(f"expected a number, got {stripped!r} (decimal or scientific notation)")
