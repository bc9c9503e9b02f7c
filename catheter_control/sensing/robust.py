"""Robust statistics of the shape fit: medians, quantiles, robust centres and band edges.

Cheap on the few thousand points of a section (one partition or one sort each) and robust to the
stray labels and density gradients of a vision system's cloud: a band's robust centre and its
distal edge (``q90 + (q90 - q10) / 8``, step 2 of :mod:`catheter_control.sensing.fit`).
"""

from __future__ import annotations

import math

import numpy as np

from .results import ShapeFitError

__all__ = ["band_edge", "median", "quantiles", "robust_centre"]


def median(v: np.ndarray) -> float:
    """Median of a 1-D array by one partition (``np.median`` costs ~3x more on a few thousand
    values)."""
    n = len(v)
    k = n // 2
    if n % 2:
        return float(np.partition(v, k)[k])
    part = np.partition(v, (k - 1, k))
    return 0.5 * float(part[k - 1] + part[k])


def robust_centre(p: np.ndarray) -> np.ndarray:
    """Coordinate-wise (upper) median, then the mean of the points near it (stray labels do not
    pull it)."""
    k = len(p) // 2
    c = np.partition(p, k, axis=0)[k]
    rel = p - c
    d = np.einsum("ij,ij->i", rel, rel)
    near = d <= (2.0 * math.sqrt(median(d)) + 1e-4) ** 2
    return p[near].mean(axis=0)


def quantiles(v: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    """Linear-interpolated quantiles of ``v`` (one sort; ``np.percentile`` costs more for a few
    values)."""
    if (
        len(v) == 0
        # every caller checks its points first; this keeps a missed case a refusal, not an
        # IndexError
    ):
        raise ShapeFitError("no points left to take quantiles of (a degenerate cloud)")
    v = np.sort(v)
    last = len(v) - 1
    out = []
    for q in qs:
        x = q * last
        i = min(int(x), last - 1) if last > 0 else 0
        out.append(float(v[i] + (v[min(i + 1, last)] - v[i]) * (x - i)))
    return out


def band_edge(s: np.ndarray) -> float:
    """Distal edge of a band from its points' arc positions: ``q90 + (q90 - q10) / 8``.

    Exact for a uniformly covered band; using the upper deciles (rather than
    the median and quartiles) keeps a density gradient across the band, and
    the noise on its proximal end, from pulling the edge.
    """
    q10, q90 = quantiles(s, (0.1, 0.9))
    return q90 + 0.125 * (q90 - q10)
