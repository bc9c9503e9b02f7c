"""Synthetic identification data from the linear model: to check what a given excitation can
identify.

The "recording" is the model itself: random taut tendon-space commands
(every tension in a range, so no tendon is slack and each displacement is
``y = C_m tau``, eq. 4), the tracked point registered into a tracker frame,
plus Gaussian noise and a few gross outliers. Used by the tests and the
benchmark; a user can run it with their own catheter to see which
parameters an excitation of that size determines.
"""

from __future__ import annotations

import numpy as np

from ..model.beam import BeamConfigurationModel
from ..model.parameters import CatheterParameters, Section, Tendon
from .data import Samples
from .fit import Registration, predict


def random_taut_commands(
    model: BeamConfigurationModel,
    count: int,
    rng: np.random.Generator,
    tension_range: tuple[float, float] = (0.2, 3.0),
    displacement_limit: float = 0.01,
) -> np.ndarray:
    """``count`` encoder readings (count, n) [m] whose tensions lie in ``tension_range`` [N] (all
    taut).

    Tensions are drawn uniformly in the box (every tendon independently, so co-contraction -- which
    only compresses the catheter, and shows the common mode of the zero offsets -- is as likely as
    bending; the suite's excitation,
    :func:`~catheter_control.identify.excitation.excitation_commands`, draws bend directions over
    each section's cone instead); ``y = C_m tau + offset`` (eq. 4 and the zero offsets); draws with
    any ``|y| > displacement_limit`` [m] are redrawn.

    Raises
    ------
    ValueError
        If the limit rejects nearly every draw (the range does not fit the limit).
    """
    lo, hi = tension_range
    out = np.empty((0, model.n_tendons))
    for _ in range(50):
        tau = rng.uniform(lo, hi, size=(4 * count, model.n_tendons))
        y = model.encoder_displacements(tau @ model.compliance_matrix.T)
        out = np.vstack([out, y[(np.abs(y) <= displacement_limit).all(axis=1)]])
        if out.shape[0] >= count:
            return out[:count]
    raise ValueError(
        f"tension_range {tension_range} N: fewer than {count} of the draws are within the "
        "displacement "
        f"limit {displacement_limit} m"
    )


def synthetic_samples(
    true_parameters: CatheterParameters,
    registration: Registration,
    n_commands: int,
    samples_per_command: int,
    noise: float,
    rng: np.random.Generator,
    outlier_fraction: float = 0.01,
    outlier_size: float = 0.01,
    tension_range: tuple[float, float] = (0.2, 3.0),
) -> Samples:
    """Tip measurements of ``true_parameters`` at random taut commands, in the tracker frame [m].

    Parameters
    ----------
    true_parameters : CatheterParameters
        The plant.
    registration : Registration
        ``catheter_base`` in the tracker frame.
    n_commands, samples_per_command : int
        Commands, and settled samples measured at each.
    noise : float
        Standard deviation [m] of the Gaussian noise on each tip coordinate.
    rng : numpy.random.Generator
    outlier_fraction : float
        Fraction of the samples with a gross error of ``outlier_size`` [m] in a random direction.
    tension_range : (float, float)
        Tensions of the commands [N].
    """
    model = BeamConfigurationModel(true_parameters)
    y = np.repeat(
        random_taut_commands(model, n_commands, rng, tension_range), samples_per_command, axis=0
    )
    tips = registration.apply(predict(true_parameters, y, model)[1])
    tips = tips + rng.normal(0.0, noise, tips.shape)
    outliers = rng.random(len(y)) < outlier_fraction
    direction = rng.normal(size=(int(outliers.sum()), 3))
    tips[outliers] += outlier_size * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    command = np.repeat(np.arange(n_commands), samples_per_command)
    return Samples(y, tips, None, None, command, np.arange(len(y)) * 0.1)


def four_cable_robot(radius: float = 0.002) -> CatheterParameters:
    """A single 64 mm section of Table I's articulating sections with four cables 90 degrees apart
    at ``radius``
    [m]: the shape of a real tracker log's data, for tests and trials of a tracker log."""
    return CatheterParameters(
        sections=[Section(0.064, 530.0, 5.3e-4)],
        tendons=[
            Tendon(
                f"cable_{k}",
                0,
                [radius * np.cos(k * np.pi / 2), radius * np.sin(k * np.pi / 2)],
                4450.0,
            )
            for k in range(4)
        ],
    )


def tracker_csv(
    samples: Samples, tendon_names: list[str] | tuple[str, ...], scale: float = 1e3
) -> str:
    """``samples`` as the text of a tracker log (:func:`~catheter_control.identify.data.read_csv`'s
    format), lengths
    times ``scale`` (1e3: mm, 6 and 5 decimals as a tracker writes them)."""
    lines = ["time," + ",".join(tendon_names) + ",tip_x,tip_y,tip_z"]
    for t, y, p in zip(samples.time, samples.displacements * scale, samples.tip * scale):
        lines.append(
            f"{t:.3f}," + ",".join(f"{v:.6f}" for v in y) + "," + ",".join(f"{v:.5f}" for v in p)
        )
    return "\n".join(lines) + "\n"
