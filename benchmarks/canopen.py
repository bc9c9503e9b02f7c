"""CANopen cycle timing: achieved SYNC rate and period jitter at 250 Hz and 1 kHz, beside the
``sim`` backend's loop.

Simulated CiA 402 slaves on python-can's virtual bus (this process). The SYNC periods are measured
where a drive sees them: at the slaves' reception (monotonic clock). Two SYNC producers:
``periodic`` (python-can's periodic sender thread) and ``advance`` (one SYNC per backend tick, the
tick paced by a sleep loop like the node's timer). Baseline in the same run: the ``sim`` backend's
``advance`` loop paced the same way (period between calls).

Run: ``PYTHONPATH=. python benchmarks/canopen.py [--seconds 3]``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

# Run by path, this folder is first on sys.path and this file would shadow the `canopen` library
# itself.
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np

from catheter_control.drive import SimDriveBackend
from catheter_control.drive.canopen import DEFAULTS, PREFIX, CanopenDriveBackend
from catheter_control.model import BeamConfigurationModel, default_parameters
from catheter_control.sim import LinearCatheter

_channel = itertools.count()


def paced(rate: float, seconds: float, tick) -> np.ndarray:
    """Call ``tick`` at ``rate`` [Hz] on absolute monotonic deadlines for ``seconds``; the call
    times [s]."""
    period, times = 1.0 / rate, []
    start = next_due = time.monotonic()
    while next_due - start < seconds:
        delay = next_due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        times.append(time.monotonic())
        tick()
        next_due += period
    return np.asarray(times)


def stats(times: np.ndarray, rate: float, seconds: float) -> tuple[float, float, float, float]:
    periods = np.diff(times)
    jitter = np.abs(periods - 1.0 / rate) * 1e6
    return len(times) / seconds, *np.percentile(jitter, [50, 99]), jitter.max()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    model = BeamConfigurationModel(default_parameters())
    rows = []
    for rate in (250.0, 1000.0):
        sim = SimDriveBackend(LinearCatheter(model))
        sim.enable()
        times = paced(rate, args.seconds, lambda: sim.advance(1.0 / rate))
        rows.append(("sim advance loop", rate, *stats(times, rate, args.seconds)))
        for source in ("periodic", "advance"):
            v = {
                **DEFAULTS,
                "interface": "virtual",
                "channel": f"bench_{next(_channel)}",
                "simulate_slaves": True,
                "sync_rate": rate,
                "sync_source": source,
            }
            b = CanopenDriveBackend.from_parameters(model, {PREFIX: v})
            try:
                b.enable()
                b.simulated.sync_times.clear()
                b.simulated.record_sync_times = True
                paced(
                    rate if source == "advance" else 250.0,
                    args.seconds,
                    lambda: b.advance(1.0 / rate),
                )
                b.simulated.record_sync_times = False
                times = np.asarray(b.simulated.sync_times)
                rows.append(
                    (f"canopen SYNC {source}", rate, *stats(times, rate, times[-1] - times[0]))
                )
                if not b.enabled:
                    print(f"  (note: {source} at {rate:g} Hz dropped out: {b.fault})")
            finally:
                b.close()
    print(
        f"{'loop':24s} {'rate Hz':>8s} {'achieved Hz':>12s} {'jitter p50 us':>14s} {'p99 us':>9s} "
        f"{'max us':>9s}"
    )
    for name, rate, achieved, p50, p99, worst in rows:
        print(f"{name:24s} {rate:8.0f} {achieved:12.1f} {p50:14.1f} {p99:9.1f} {worst:9.1f}")


if __name__ == "__main__":
    main()
