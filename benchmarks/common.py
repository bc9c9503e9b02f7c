"""Helpers shared by the benchmark scripts (``benchmarks/*.py``); imported as ``common`` by a
script run by path.

A script run as ``python benchmarks/<name>.py`` has this folder first on
``sys.path``, so ``from common import ...`` finds this module; everything here
uses only the public API of :mod:`catheter_control`.
"""

from __future__ import annotations

import os
import time
from typing import Callable

import numpy as np

from catheter_control.model import BeamConfigurationModel, SlackSolver


def readings(
    model: BeamConfigurationModel, count: int, seed: int, stream: bool
) -> list[np.ndarray]:
    """Encoder readings [m] that leave some tendon slack.

    Parameters
    ----------
    model : BeamConfigurationModel
        The catheter.
    count : int
        How many readings.
    seed : int
        Seed of the random generator.
    stream : bool
        True: a slow random walk (successive readings close together, as a
        drive publishes them); False: independent draws.

    Returns
    -------
    list of ndarray
        ``count`` readings, one value per tendon, each with at least one slack tendon.
    """
    rng = np.random.default_rng(seed)
    solver = SlackSolver(model, reuse_slack_set=False)
    out: list[np.ndarray] = []
    y = rng.uniform(-1e-3, 5e-3, model.n_tendons)
    while len(out) < count:
        y = (
            y + rng.normal(0, 2e-6, model.n_tendons)
            if stream
            else rng.uniform(-1e-3, 5e-3, model.n_tendons)
        )
        if solver.solve(y).status != "no slack":
            out.append(y.copy())
    return out


def per_call_us(
    call: Callable[[int], object] | None,
    calls: int,
    repeats: int,
    fresh: Callable[[], Callable[[int], object]] | None = None,
) -> float:
    """Median over ``repeats`` of the mean time of one call [µs]; ``call(i)`` gets the call index.

    With ``fresh``, each repeat times a new callable from ``fresh()`` (a solver with empty caches).
    """
    samples = []
    for _ in range(repeats):
        if fresh is not None:
            call = fresh()
        start = time.perf_counter_ns()
        for i in range(calls):
            call(i)
        samples.append((time.perf_counter_ns() - start) / calls / 1e3)
    return float(np.median(samples))


def machine_load() -> tuple[float, int]:
    """The 1-minute load average and the number of cores this process may run on.

    Printed beside a missed timing target: on a shared machine whose load
    exceeds its cores, every wall time stretches.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return os.getloadavg()[0], cores
