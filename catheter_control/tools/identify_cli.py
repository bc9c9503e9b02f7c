"""``catheter_identify``: fit the model to a catheter from a recorded bag or a tracker log (issue 11).

::

    catheter_identify run_bag/ --params config/catheter.yaml --out fitted.yaml
    catheter_identify --csv tracker.csv --units mm --params start.yaml --out fitted.yaml --fit stiffness --json
    catheter_identify --csv tracker.csv --params start.yaml --out fitted.yaml --fit Kb,zero_offsets,tip_offset \\
        --registration tracker_registration.yaml --plot fit.png

Writes ``--out`` (a complete parameter file the nodes and ``catheter_model``
accept) and ``<out stem>_registration.yaml`` (``catheter_base`` in the
tracker's frame), prints the parameters with their standard errors, the
ones fixed for lack of identifiability and why, and the tip error before and
after on the training and the held-out commands; ``--json`` prints one JSON
object instead. Exit status 0 on success, 2 on bad input (with a message
naming what is wrong).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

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
from catheter_control.identify.fit import JACOBIANS, predict
from catheter_control.identify.report import (
    error_table,
    json_safe,
    parameter_table,
    plot,
    registration_path,
    summary,
    write_parameter_file,
)
from catheter_control.model import load_parameters


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="catheter_identify",
        description="Identify the catheter model (Camarillo et al. 2009) from a bag recorded by the suite or a "
                    "CSV tracker log.")
    parser.add_argument("bag", nargs="?", metavar="BAG_DIR", help="a rosbag2 bag directory recorded by the suite")
    parser.add_argument("--csv", metavar="FILE",
                        help="a tracker log: header time,<tendon names>,tip_x,tip_y,tip_z[,tangent_x,tangent_y,"
                             "tangent_z]")
    parser.add_argument("--params", required=True, metavar="START.yaml", help="start (nominal) parameter file")
    parser.add_argument("--out", required=True, metavar="FITTED.yaml", help="fitted parameter file to write")
    parser.add_argument("--fit", default="basic", metavar="GROUPS|PRESET",
                        help=f"comma-separated groups ({', '.join(GROUPS)}) or a preset: "
                             + "; ".join(f"{k} = {','.join(v)}" for k, v in PRESETS.items()) + " (default basic)")
    parser.add_argument("--units", choices=("mm", "m"), default="m", help="length unit of the CSV (default m)")
    parser.add_argument("--registration", metavar="FILE",
                        help="known registration (catheter_base in the tracker frame); not fitted then (a bag of "
                             "this suite: identity unless given)")
    parser.add_argument("--test-fraction", type=float, default=0.2, help="fraction of commands held out (0.2)")
    parser.add_argument("--jacobian", choices=JACOBIANS, default=FitOptions.jacobian,
                        help=f"residual Jacobian: analytic (chain rule, slack sets held fixed; faster) or finite "
                             f"differences (default {FitOptions.jacobian})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the held-out split (0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="PNG", help="write a plot of the errors before/after")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    began = time.perf_counter()
    log = sys.stderr if args.json else sys.stdout
    try:
        if (args.bag is None) == (args.csv is None):
            raise ValueError("input: give either a bag directory (BAG_DIR) or --csv FILE, not "
                             + ("both" if args.bag else "neither"))
        start = load_parameters(args.params)
        groups = parse_groups(args.fit)
        registration = Registration.from_file(args.registration) if args.registration else None
        if args.bag is not None:
            thresholds = SettleThresholds()
            print(f"reading {args.bag}; {thresholds.describe()}", file=log)
            samples = read_bag(args.bag, start.tendon_names, thresholds)
            if registration is None:
                # this suite's tip_measured is in catheter_base already (the camera's frame is the base's):
                # nothing to register, and a free registration would only soak up model error
                registration = Registration.identity()
                print("tip_measured is in catheter_base: registration = identity (give --registration to "
                      "override)", file=log)
        else:
            samples = read_csv(args.csv, start.tendon_names, args.units)
        print(f"{len(samples)} samples, {samples.n_commands} commands; fitting {', '.join(groups)}", file=log)
        result = identify(start, samples, FitOptions(groups=groups, registration=registration,
                                                     test_fraction=args.test_fraction, seed=args.seed,
                                                     jacobian=args.jacobian))
        reg_file = write_parameter_file(result, args.params, args.out)
        if args.plot:
            tangents = predict(result.parameters, samples.displacements)[2]
            plot(result, np.arccos(np.clip(tangents[:, 1], -1.0, 1.0)), args.plot)
    except (ValueError, OSError) as exc:
        print(f"catheter_identify: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        report = summary(result)
        report.update(output=str(args.out), registration_file=str(reg_file), wall_time=time.perf_counter() - began)
        print(json.dumps(json_safe(report), allow_nan=False))
    else:
        print(parameter_table(result))
        print(error_table(result))
        print(f"noise (MAD) {result.noise * 1e3:.3f} mm, soft-L1 scale {result.f_scale * 1e3:.3f} mm; "
              f"{result.evaluations} model evaluations, {result.seconds:.1f} s")
        print(f"wrote {args.out} and {registration_path(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
