"""``make test-stress``: pytest on the given paths with CPU-bound processes beside it (a busy
machine).

Usage: ``python test/stress.py [--load N] [pytest arguments ...]`` (default: ``--load 2 test/ros
test/system``).

The load processes are started before pytest and stopped after it whatever happens: tests failing,
Ctrl-C, SIGTERM (``finally``); and each stops by itself when this runner is gone (it watches its
parent's pid), so even a killed runner leaves none behind. Prints the run's duration; exits with
pytest's code.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time

#: One busy loop: 100 % of a core until its parent (this runner) is gone.
BURNER = "import os\nparent = os.getppid()\nwhile os.getppid() == parent:\n    pass\n"
DEFAULT_PATHS = ("test/ros", "test/system")


def _terminate(
    signum, frame
) -> None:  # SIGTERM/SIGHUP: unwind through the finally that stops the load
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--load", type=int, default=2, help="CPU-bound processes beside the tests (default 2)"
    )
    args, pytest_args = parser.parse_known_args(argv)
    if args.load < 0:
        parser.error("--load: expected a number of processes >= 0")
    if not any(not a.startswith("-") for a in pytest_args):
        pytest_args = [*DEFAULT_PATHS, *pytest_args]
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGHUP, _terminate)
    burners: list[subprocess.Popen] = []
    start = time.monotonic()
    code = 1
    try:
        burners = [subprocess.Popen([sys.executable, "-c", BURNER]) for _ in range(args.load)]
        print(
            f"test-stress: {args.load} CPU-bound processes beside the tests (pids "
            f"{', '.join(str(b.pid) for b in burners) or 'none'})",
            flush=True,
        )
        code = subprocess.call(
            [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *pytest_args]
        )
    except KeyboardInterrupt:
        code = 130
    finally:
        for burner in burners:
            burner.kill()
        for burner in burners:
            burner.wait()
        print(
            f"test-stress: {time.monotonic() - start:.0f} s, pytest exit code {code}, "
            "load stopped",
            flush=True,
        )
    return code


if __name__ == "__main__":
    raise SystemExit(main())
