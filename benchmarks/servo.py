"""Benchmark of the spool servo's tension feed-forward: steady-state droop with it on and off, in
the same run.

``python benchmarks/servo.py [--quick]`` on the default catheter (Table I,
spool defaults of :class:`~catheter_control.drive.spool.SpoolParameters`):

The Fig. 8 command (eq. 9, and the tension-constrained inverse's) is sent to the simulated drive
through the safety supervisor, with its feed-forward the tensions the slack-aware model predicts
for it (what ``configuration_command`` publishes as ``tendon_command.effort``), on two drives that
differ only in ``tension_feedforward`` (off: the paper's PD servo, the baseline; on). After
settling, the steady-state droop ``y_command - y`` per tendon is the mean over a window of the true
spool displacement (``y_true``, no encoder quantization) and of the encoder reading
(``y_measured``, what the drive reports), beside the prediction ``r^2 (T - T_ff) / kp`` from the
plant's true tension ``T``.

Plants: ``linear`` (the slack-aware beam model itself: the model's tension is
the plant's, so feed-forward leaves only the encoder's count) and
``cosserat`` (a Cosserat rod under gravity: the model's tension differs from
the rod's, and the residual droop is what that difference leaves).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from catheter_control.drive import DriveSupervisor, SimDriveBackend
from catheter_control.model import (
    BeamConfigurationModel,
    InverseKinematics,
    SlackSolver,
    TensionConstrainedInverse,
    default_parameters,
    default_parameters_path,
)
from catheter_control.model.scenarios import fig8_goal
from catheter_control.drive.spool import SpoolParameters
from catheter_control.sim import LinearCatheter
from catheter_control.sim.rod import CosseratCatheter, load_rod_parameters

GRAVITY = [0.0, 0.0, -9.81]
TICK = 0.004  # [s] the tendon_drive node's default 250 Hz tick


def _plant(name: str, model: BeamConfigurationModel):
    if name == "linear":
        return LinearCatheter(model)
    rod = load_rod_parameters(default_parameters_path(), model.parameters)
    return CosseratCatheter(
        model, rod, gravity=GRAVITY, solve_every=10
    )  # 100 Hz rod solves at the 1 kHz servo


def droop(
    plant: str,
    model: BeamConfigurationModel,
    command: np.ndarray,
    feedforward: np.ndarray | None,
    on: bool,
    settle: float,
    window: float,
) -> dict[str, np.ndarray]:
    """Steady-state ``y_command - y`` [m] per tendon (true and encoder) and the plant's tensions
    [N].

    The drive runs as ``tendon_drive`` runs it: supervisor (``max_speed`` inf, so the command
    applies at once), ``advance(TICK)`` then ``update`` every tick.
    """
    backend = SimDriveBackend(
        _plant(plant, model), SpoolParameters(tension_feedforward=on), torque_sensor_noise=0.0
    )
    n = backend.n_tendons
    sup = DriveSupervisor(backend, np.full(n, -0.005), np.full(n, 0.02), 20.0, math.inf)
    sup.enable()
    t = 0.0
    report = sup.command(command, t, feedforward)
    assert report.applied and not report.clipped, report
    for _ in range(int(round(settle / TICK))):
        t += TICK
        backend.advance(TICK)
        sup.update(t)
    true, measured = [], []
    for _ in range(int(round(window / TICK))):
        t += TICK
        backend.advance(TICK)
        status = sup.update(t)
        true.append(backend.true_displacements())
        measured.append(status.drive.positions)
    assert status.mode.value == "enabled", status.message
    return {
        "true": command - np.mean(true, axis=0),
        "measured": command - np.mean(measured, axis=0),
        "tensions": backend.catheter_state().tensions.copy(),
        "spool": backend.spool_parameters,
    }


def _row(label: str, values_m: np.ndarray) -> str:
    cells = "".join(f"{1e6 * v:>10.1f}" for v in values_m)
    return f"    {label:<34}{cells}{1e6 * np.abs(values_m).max():>10.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="shorter settling and averaging windows"
    )
    args = parser.parse_args()
    settle, window = (0.3, 0.1) if args.quick else (0.6, 0.3)

    model = BeamConfigurationModel(default_parameters())
    goal = fig8_goal(model)
    commands = {"eq. 9": InverseKinematics(model).solve(goal).displacements}
    commands["constrained"] = (
        TensionConstrainedInverse(model).solve(goal).displacements
    )  # 0.2 N pre-tension
    solver = SlackSolver(model)
    names = model.tendon_names
    count = SpoolParameters().count_displacement
    print(
        f"Spool servo droop y_command - y [um], steady state (settle {settle} s, mean over "
        f"{window} s); "
        f"one encoder count = {1e6 * count:.2f} um"
    )
    for label, command in commands.items():
        model_tensions = solver.solve(command).tensions  # tendon_command.effort
        print(
            f"\nFig. 8 command ({label}): y = {np.round(1e3 * command, 3).tolist()} mm, "
            f"model tensions T_ff = {np.round(model_tensions, 3).tolist()} N"
        )
        for plant in ("linear", "cosserat"):
            off = droop(plant, model, command, model_tensions, False, settle, window)
            on = droop(plant, model, command, model_tensions, True, settle, window)
            spool = on["spool"]
            print(
                f"  plant {plant}: true tensions T (ff on) = "
                f"{np.round(on['tensions'], 3).tolist()} N, "
                f"(ff off) = {np.round(off['tensions'], 3).tolist()} N"
            )
            print(f"    {'':<34}" + "".join(f"{n:>10}" for n in names) + f"{'max |.|':>10}")
            print(_row("feed-forward off, y_true (baseline)", off["true"]))
            print(_row("feed-forward off, y_measured", off["measured"]))
            print(_row("  predicted r^2 T / kp", spool.steady_state_error(off["tensions"], 0.0)))
            print(_row("feed-forward on,  y_true", on["true"]))
            print(_row("feed-forward on,  y_measured", on["measured"]))
            print(
                _row(
                    "  predicted r^2 (T - T_ff) / kp",
                    spool.steady_state_error(on["tensions"], model_tensions),
                )
            )


if __name__ == "__main__":
    main()
