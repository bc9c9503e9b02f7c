"""``catheter_identify``: fit the model to a catheter from a recorded bag or a tracker log.

::

    catheter_identify run_bag/ --params config/catheter.yaml --out fitted.yaml catheter_identify
    --csv tracker.csv --units mm --params start.yaml --out fitted.yaml --fit stiffness --json
    catheter_identify --csv tracker.csv --params start.yaml --out fitted.yaml --fit
    Kb,zero_offsets,tip_offset \\
        --registration tracker_registration.yaml --plot fit.png

Writes ``--out`` (a complete parameter file the nodes and ``catheter_model``
accept) and ``<out stem>_registration.yaml`` (``catheter_base`` in the
tracker's frame), prints the parameters with their standard errors, the
ones fixed for lack of identifiability and why, and the tip error before and
after on the training and the held-out commands; ``--json`` prints one JSON
object instead. Warnings (a fitted parameter on its bound, or with a standard
error larger than itself) go to stderr, the JSON and the written file's header;
progress of the read and of each fit pass to stderr.

No input is ever written: an output (``--out``, its registration file,
``--plot``) that is an input (``--params``, ``--csv``, ``--registration``, a
file of the bag), resolving symbolic and hard links, or another output, or
whose folder is missing or not writable, is refused before any work, naming
the option. Outputs are written to temporaries beside them and renamed into
place once all are complete. Exit status 0 on success, 2 on bad input (with a
message naming what is wrong).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from catheter_control.identify import (
    GROUPS,
    PRESETS,
    FitOptions,
    Registration,
    SettleThresholds,
    identify,
    parse_groups,
    read_bag,
    read_csv,
)
from catheter_control.identify.data import MAX_ROWS, MIN_SAMPLES, Samples
from catheter_control.identify.fit import JACOBIANS, predict
from catheter_control.identify.report import (
    error_table,
    warning_lines,
    json_safe,
    parameter_table,
    plot,
    registration_path,
    staged,
    summary,
    write_parameter_file,
)
from catheter_control.model import load_parameters


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="catheter_identify",
        description="Identify the catheter model (Camarillo et al. 2009) from a bag recorded by "
        "the suite or a "
        "CSV tracker log.",
    )
    parser.add_argument(
        "bag", nargs="?", metavar="BAG_DIR", help="a rosbag2 bag directory recorded by the suite"
    )
    parser.add_argument(
        "--csv",
        metavar="FILE",
        help="a tracker log: header time,<tendon names>,tip_x,tip_y,tip_z[,tangent_x,tangent_y,"
        "tangent_z]",
    )
    parser.add_argument(
        "--params", required=True, metavar="START.yaml", help="start (nominal) parameter file"
    )
    parser.add_argument(
        "--out", required=True, metavar="FITTED.yaml", help="fitted parameter file to write"
    )
    parser.add_argument(
        "--fit",
        default="basic",
        metavar="GROUPS|PRESET",
        help=f"comma-separated groups ({', '.join(GROUPS)}) or a preset: "
        + "; ".join(f"{k} = {','.join(v)}" for k, v in PRESETS.items())
        + " (default basic)",
    )
    parser.add_argument(
        "--units", choices=("mm", "m"), default="m", help="length unit of the CSV (default m)"
    )
    parser.add_argument(
        "--registration",
        metavar="FILE",
        help="known registration (catheter_base in the tracker frame); not fitted then (a bag of "
        "this suite: identity unless given)",
    )
    parser.add_argument(
        "--test-fraction", type=float, default=0.2, help="fraction of commands held out (0.2)"
    )
    parser.add_argument(
        "--jacobian",
        choices=JACOBIANS,
        default=FitOptions.jacobian,
        help=f"residual Jacobian: analytic (chain rule, slack sets held fixed; faster) or finite "
        f"differences (default {FitOptions.jacobian})",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the held-out split (0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="PNG", help="write a plot of the errors before/after")
    parser.add_argument(
        "--max-rows",
        type=int,
        default=MAX_ROWS,
        metavar="N",
        help=f"most CSV rows read (default {MAX_ROWS}: a fit takes ~7 s per 1000 samples)",
    )
    return parser


def _input_files(args: argparse.Namespace) -> dict[str, Path]:
    """Every file the run reads, by the option that names it (a bag: each file in its
    directory)."""
    inputs = {"--params": Path(args.params)}
    if args.csv:
        inputs["--csv"] = Path(args.csv)
    if args.registration:
        inputs["--registration"] = Path(args.registration)
    if args.bag and Path(args.bag).is_dir():
        for f in sorted(Path(args.bag).iterdir()):
            inputs[f"the bag's {f.name}"] = f
    return inputs


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` are one file: the same path once symbolic links are resolved, or (both
    existing) the same
    inode (a hard link)."""
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_outputs(args: argparse.Namespace) -> None:
    """Refuse, before any work, outputs that are an input or another output, or that cannot be
    written.

    Raises
    ------
    ValueError
        Naming the option (``--out``, ``--out's registration file``, ``--plot``) and why.
    """
    # label -> (the option to change, path)
    outputs = {
        "--out": ("--out", Path(args.out)),
        f"--out's registration file ({registration_path(args.out).name})": (
            "--out",
            registration_path(args.out),
        ),
    }
    if args.plot:
        outputs["--plot"] = ("--plot", Path(args.plot))
    inputs = _input_files(args)
    for label, (option, path) in outputs.items():
        for source, given in inputs.items():
            if _same_file(path, given):
                raise ValueError(
                    f"{label}: {path} is the {source} file ({given}), an input: refusing to write "
                    f"over it; choose another {option}"
                )
        if path.is_dir():
            raise ValueError(f"{label}: {path} is a directory; expected a file name")
        folder = path.parent
        if not folder.is_dir():
            raise ValueError(
                f"{label}: folder {folder} does not exist (create it, or choose another {option})"
            )
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ValueError(f"{label}: folder {folder} is not writable (choose another {option})")
    labels = list(outputs)
    for i, a in enumerate(labels):
        for b in labels[i + 1 :]:
            if _same_file(outputs[a][1], outputs[b][1]):
                raise ValueError(f"{b}: {outputs[b][1]} is also the {a}; expected different files")


def _check_input(args: argparse.Namespace) -> None:
    """ValueError unless exactly one input is given, ``--max-rows`` is large enough and the
    outputs can be written (:func:`check_outputs`)."""
    if (args.bag is None) == (args.csv is None):
        raise ValueError(
            "input: give either a bag directory (BAG_DIR) or --csv FILE, not "
            + ("both" if args.bag else "neither")
        )
    if args.max_rows < MIN_SAMPLES:
        raise ValueError(f"--max-rows: expected an integer >= {MIN_SAMPLES}, got {args.max_rows}")
    check_outputs(args)


def _read_samples(
    args: argparse.Namespace,
    tendon_names: Sequence[str],
    registration: Registration | None,
    log,
    progress: Callable[[str], None],
) -> tuple[Samples, Registration | None]:
    """The samples of the bag (its settled commands) or of the CSV file, and the registration to
    fit with (a bag's without ``--registration``: the identity)."""
    if args.bag is None:
        samples = read_csv(
            args.csv, tendon_names, args.units, max_rows=args.max_rows, progress=progress
        )
        return samples, registration
    thresholds = SettleThresholds()
    print(f"reading {args.bag}; {thresholds.describe()}", file=log)
    samples = read_bag(args.bag, tendon_names, thresholds, progress=progress)
    if registration is None:
        # this suite's tip_measured is in catheter_base already (the camera's frame is the base's):
        # nothing to register, and a free registration would only soak up model error
        registration = Registration.identity()
        print(
            "tip_measured is in catheter_base: registration = identity (give "
            "--registration to "
            "override)",
            file=log,
        )
    return samples, registration


def _write_outputs(args: argparse.Namespace, result, samples: Samples) -> Path:
    """Write the parameter file (and the plot, if asked for); the registration file's path."""
    # rendered beside its place first: a failed plot leaves no parameter file written either
    if not args.plot:
        return write_parameter_file(result, args.params, args.out)
    tangents = predict(result.parameters, samples.displacements)[2]
    try:
        with staged(args.plot) as plot_tmp:
            plot(result, np.arccos(np.clip(tangents[:, 1], -1.0, 1.0)), plot_tmp)
            return write_parameter_file(result, args.params, args.out)
    except OSError as exc:
        raise ValueError(
            f"--plot: {args.plot}: cannot write the plot: {exc.strerror or exc}"
        ) from None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    began = time.perf_counter()
    log = sys.stderr if args.json else sys.stdout

    def progress(line: str) -> None:
        print(f"catheter_identify: {line}", file=sys.stderr, flush=True)

    try:
        _check_input(args)
        start = load_parameters(args.params)
        groups = parse_groups(args.fit)
        registration = Registration.from_file(args.registration) if args.registration else None
        samples, registration = _read_samples(
            args, start.tendon_names, registration, log, progress
        )
        print(
            f"{len(samples)} samples, {samples.n_commands} commands; fitting {', '.join(groups)}",
            file=log,
        )
        result = identify(
            start,
            samples,
            FitOptions(
                groups=groups,
                registration=registration,
                test_fraction=args.test_fraction,
                seed=args.seed,
                jacobian=args.jacobian,
                progress=progress,
            ),
        )
        for line in warning_lines(result):
            print(f"catheter_identify: {line}", file=sys.stderr)
        reg_file = _write_outputs(args, result, samples)
    except (ValueError, OSError) as exc:
        print(f"catheter_identify: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        report = summary(result)
        report.update(
            output=str(args.out),
            registration_file=str(reg_file),
            wall_time=time.perf_counter() - began,
        )
        print(json.dumps(json_safe(report), allow_nan=False))
    else:
        print(parameter_table(result))
        print(error_table(result))
        print(
            f"noise (MAD) {result.noise * 1e3:.3f} mm, soft-L1 scale "
            f"{result.f_scale * 1e3:.3f} mm; "
            f"{result.evaluations} model evaluations, {result.seconds:.1f} s"
        )
        print(f"wrote {args.out} and {registration_path(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
