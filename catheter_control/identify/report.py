"""Reporting an identification: the fitted parameter file, the registration file, tables, JSON, the
plot."""

from __future__ import annotations

import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import yaml

from ..model.loading import load_parameters
from ..model.parameter_files import load_yaml
from ..model.parameters import PARAMETER_PREFIX
from .fit import IdentificationResult, articulated_length

#: Statistics of the error tables, in this order.
STATISTICS = ("mean", "median", "p95", "max")


def registration_path(out: str | Path) -> Path:
    """Where the registration is written beside the parameter file ``out``:
    ``<stem>_registration.yaml``."""
    out = Path(out)
    return out.with_name(out.stem + "_registration.yaml")


@contextmanager
def staged(path: str | Path) -> Iterator[Path]:
    """A temporary file beside ``path`` to write; it replaces ``path`` (``os.replace``, atomic on
    one file system) when the block ends without an exception, and is removed otherwise: ``path``
    is never half written, and an error leaves it as it was.

    Raises
    ------
    OSError
        If the folder cannot take the temporary file.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    temporary = Path(name)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)  # mkstemp's 0600 would make the result private
        yield temporary
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def warning_lines(result: IdentificationResult) -> list[str]:
    """The warnings of ``result`` as lines for the top of a written file and stderr (``WARNING:
    ...``)."""
    return [f"WARNING: {w}" for w in result.warnings]


def write_parameter_file(
    result: IdentificationResult, start_path: str | Path, out: str | Path
) -> Path:
    """Write the fitted catheter as a complete ROS 2 parameter file, and the registration beside
    it.

    Everything of the start file other than its ``catheter:`` block (other
    nodes' blocks, ``rod:``) is kept; the catheter block is the fitted one
    (:meth:`~catheter_control.model.CatheterParameters.to_ros_parameters`);
    the header comment names the warnings of the fit. Both files are written
    to temporaries beside them, the parameter file read back with
    :func:`~catheter_control.model.load_parameters`, and only then put in
    place (:func:`staged`): what is written is what a node accepts, and an
    error leaves both as they were. The caller makes sure neither is an input
    (``catheter_identify`` refuses such outputs before any work).

    Returns
    -------
    Path
        The registration file (:func:`registration_path`).

    Raises
    ------
    ValueError
        If the start file cannot be read, or the written file does not load back.
    """
    start_path, out = Path(start_path), Path(out)
    document = load_yaml(
        start_path, "start parameter file"
    )  # the strict reader, as load_parameters
    key = next(
        (
            k
            for k in ["/**"] + [k for k in document if k != "/**"]
            if isinstance(document.get(k), dict)
            and PARAMETER_PREFIX in (document[k].get("ros__parameters") or {})
        ),
        "/**",
    )
    document.setdefault(key, {}).setdefault("ros__parameters", {})[PARAMETER_PREFIX] = (
        result.parameters.to_ros_parameters()
    )
    header = (
        f"# Identified by catheter_identify from {start_path.name}: fitted "
        f"{', '.join(result.values) or 'nothing'}"
        "\n# held-out tip error mean "
        f"{result.errors['after'].get('test', {}).get('mean', float('nan')) * 1e3:.3f}"
        f" mm; registration in {registration_path(out).name}\n"
        + "".join(f"# {line}\n" for line in warning_lines(result))
    )
    reg_path = registration_path(out)
    try:
        with staged(out) as out_tmp, staged(reg_path) as reg_tmp:
            out_tmp.write_text(
                header + yaml.safe_dump(document, sort_keys=False, default_flow_style=None)
            )
            reg_tmp.write_text(
                "# catheter_base in the tracker's frame: x_tracker = R x_base + position [m]\n"
                + yaml.safe_dump(
                    result.registration.to_dict(), sort_keys=False, default_flow_style=None
                )
            )
            try:  # raises naming the field if what was written is not a valid catheter
                load_parameters(out_tmp)
            except ValueError as exc:
                raise ValueError(str(exc).replace(str(out_tmp), str(out))) from None
    except OSError as exc:
        raise ValueError(
            f"{out}: cannot write the fitted parameter file: {exc.strerror}"
        ) from None
    return reg_path


def error_table(result: IdentificationResult) -> str:
    """Before/after tip errors, train and test, in mm and % of the articulated length."""
    length = articulated_length(result.start_parameters)
    lines = [
        f"tip error [mm] (% of the articulated length {length * 1e3:.1f} mm)",
        f"{'':18s}" + "".join(f"{s:>17s}" for s in STATISTICS),
    ]
    for label in ("before", "after"):
        for part in ("train", "test"):
            stats = result.errors[label].get(part)
            if not stats or not stats["count"]:
                continue
            cells = "".join(
                f"{stats[s] * 1e3:9.3f} ({100 * stats[s] / length:4.1f} %)" for s in STATISTICS
            )
            lines.append(f"{label + ' ' + part:11s}({stats['count']:4d}){cells}")
    for label in ("before", "after"):
        conf = result.errors[label].get("configuration")
        if conf:
            for part in ("train", "test"):
                stats = conf[part]
                if stats["count"]:
                    lines.append(
                        f"configuration error |q - q_measured| {label} {part}: mean "
                        f"{stats['mean']:.4g}, "
                        f"median {stats['median']:.4g}, p95 {stats['p95']:.4g}, max "
                        f"{stats['max']:.4g}"
                    )
    return "\n".join(lines)


def parameter_table(result: IdentificationResult) -> str:
    """Fitted parameters with start value, standard error, and the fixed ones with the reason."""
    lines = [f"{'parameter':40s}{'start':>14s}{'fitted':>14s}{'std. error':>12s}"]
    for name, value in result.values.items():
        lines.append(
            f"{name:40s}{result.start_values[name]:14.6g}{value:14.6g}"
            f"{result.standard_errors[name]:12.3g}"
        )
    for f in result.fixed:
        lines.append(f"FIXED {f.name} = {f.value:.6g}: {f.reason}")
    return "\n".join(lines)


def summary(result: IdentificationResult) -> dict:
    """The ``--json`` object: fitted values, standard errors, fixed parameters, registration,
    errors [m]."""
    return {
        "fitted": result.values,
        "start": result.start_values,
        "standard_errors": result.standard_errors,
        "fixed": [{"name": f.name, "value": f.value, "reason": f.reason} for f in result.fixed],
        "registration": result.registration.to_dict()["registration"],
        "errors": result.errors,
        "noise": result.noise,
        "f_scale": result.f_scale,
        "samples": {
            "train": result.n_train,
            "test": result.n_test,
            "train_commands": result.train_commands,
            "test_commands": result.test_commands,
        },
        "correlations": {
            "names": list(result.values),
            "matrix": np.asarray(result.correlations).tolist(),
        },
        "warnings": list(result.warnings),
        "evaluations": result.evaluations,
        "seconds": result.seconds,
    }


def json_safe(value):
    """``value`` with NaN/inf floats as None (strict JSON)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def plot(result: IdentificationResult, bend: np.ndarray, path: str | Path) -> None:
    """PNG: tip error per sample before/after (test samples marked), and the residual against the
    bend angle.

    Parameters
    ----------
    bend : ndarray, shape (N,)
        Bend angle of each sample [rad] (the fitted model's tip tangent against the base axis).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before, after, test = (result.per_sample.get(k) for k in ("before", "after", "test"))
    if before is None:
        raise ValueError("--plot: the samples have no tip measurements to plot")
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    index = np.arange(before.size)
    a.plot(index, before * 1e3, ".", ms=2, color="0.6", label="before")
    a.plot(index[~test], after[~test] * 1e3, ".", ms=2, color="C0", label="after (train)")
    a.plot(index[test], after[test] * 1e3, ".", ms=3, color="C3", label="after (held out)")
    a.set_xlabel("sample")
    a.set_ylabel("tip error [mm]")
    a.set_yscale("log")
    a.legend()
    b.plot(np.degrees(bend), before * 1e3, ".", ms=2, color="0.6", label="before")
    b.plot(np.degrees(bend), after * 1e3, ".", ms=2, color="C0", label="after")
    b.set_xlabel("bend angle of the tip [deg]")
    b.set_ylabel("tip error [mm]")
    b.set_yscale("log")
    b.legend()
    fig.tight_layout()
    fig.savefig(
        path, dpi=100, format="png"
    )  # format: ``path`` may be a temporary without the .png suffix
    plt.close(fig)
