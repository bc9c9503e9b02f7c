"""Named child processes, each in its own session, stopped in order: :class:`ProcessGroup`.

The process handling ``catheter_sim``'s :class:`~catheter_control.tools.launcher.Suite` is built
on and the benchmarks reuse for their children: a log file per child, death with the parent
(Linux ``PR_SET_PDEATHSIG``), children started with SIGINT ignored until their node runner takes
it, and the ordered SIGINT -> SIGTERM -> SIGKILL stop.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import IO, Callable, Iterable, Sequence

#: Signals a stop sends, in order, each followed by a wait of the stop's timeout.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
#: How often a stop sends SIGINT again to a child started with SIGINT ignored (``shielded``) [s]:
#: until its node runner takes the signal, one sent is lost.
SIGINT_REPEAT = 0.5


class ProcessGroup:
    """Named child processes, started one by one and stopped in order.

    Every child runs in its own session, so a terminal's Ctrl-C reaches only
    this process, which then stops the children in the order it chooses; and
    it gets SIGTERM when this process dies, even by SIGKILL (Linux), so no
    drive is left running. A stop sends SIGINT (the nodes' clean shutdown),
    then SIGTERM, then SIGKILL, waiting ``timeout`` after each.

    A child started ``shielded`` starts with SIGINT ignored (an exec keeps an
    ignored signal, and Python then installs no ``KeyboardInterrupt`` handler):
    a stop while it is still importing cannot end it with a traceback. Its node
    runner takes SIGINT once it is ready; until then a stop sends SIGINT again
    every :data:`SIGINT_REPEAT`.

    Parameters
    ----------
    env : dict, optional
        Environment of every child unless :meth:`start` is given one (default ``os.environ``).
    log_dir : path, optional
        Write each child's output (stdout and stderr) to ``<log_dir>/<name>.log``;
        None: the children write to this process's terminal.
    stdin : int or file, optional
        The children's standard input, as ``subprocess.Popen`` takes it
        (None: inherited; ``subprocess.DEVNULL`` for unattended runs).

    Examples
    --------
    >>> with ProcessGroup(suite_environment(), log_dir="logs") as group:  # doctest: +SKIP
    ...     group.start("shape", [sys.executable, "-m", "catheter_control.nodes.shape"])
    ...     group.check()
    """

    def __init__(
        self,
        env: dict[str, str] | None = None,
        log_dir: str | Path | None = None,
        stdin: int | IO | None = None,
    ) -> None:
        self.env = dict(os.environ if env is None else env)
        self.log_dir = Path(log_dir) if log_dir else None
        self.stdin = stdin
        #: The running children (started and not stopped yet), in start order.
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, IO] = {}
        self._log_paths: dict[str, Path] = {}
        self._shielded: set[str] = set()

    def start(
        self,
        name: str,
        command: Sequence[str],
        env: dict[str, str] | None = None,
        shielded: bool = False,
    ) -> subprocess.Popen:
        """Start ``command`` as the child ``name``.

        Parameters
        ----------
        name : str
            Unique among the running children; names its log file.
        command : sequence of str
            The program and its arguments.
        env : dict, optional
            Its environment (default: the group's).
        shielded : bool
            Start it with SIGINT ignored, for a program that takes SIGINT itself once it is ready
            (every node of the suite: :func:`catheter_control.ros.runner.run`); see the class.

        Returns
        -------
        subprocess.Popen

        Raises
        ------
        ValueError
            If a child called ``name`` is running already.
        """
        if name in self.processes:
            raise ValueError(f"name: a process called {name!r} is running already")
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            path = self.log_dir / f"{name}.log"
            out = open(path, "w")
            self._logs[name], self._log_paths[name] = out, path
        _prepare_parent_death_signal()  # resolved here: the forked child only makes one call
        try:
            process = subprocess.Popen(
                list(command),
                env=self.env if env is None else env,
                stdin=self.stdin,
                stdout=out,
                stderr=subprocess.STDOUT if out else None,
                start_new_session=True,
                preexec_fn=_die_with_parent_shielded if shielded else _die_with_parent,
            )
        except BaseException:
            if out is not None:
                self._logs.pop(name).close()
            raise
        self.processes[name] = process
        if shielded:
            self._shielded.add(name)
        return process

    def pid(self, name: str) -> int:
        """Process id of the running child ``name``."""
        return self.processes[name].pid

    def failed(self) -> dict[str, int]:
        """Children that have exited on their own, with their exit codes."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}

    def check(self) -> None:
        """Raise RuntimeError naming the first child that has exited, with the end of its log.

        Raises
        ------
        RuntimeError
            If a running child has exited.
        """
        for name, code in self.failed().items():
            tail = self.log_tail(name)
            raise RuntimeError(f"{name} exited with {code}" + (f":\n{tail}" if tail else ""))

    def log_tail(self, name: str, lines: int = 20) -> str:
        """The last ``lines`` lines of the log of ``name`` ('' without a log file)."""
        path = self._log_paths.get(name)
        if path is None:
            return ""
        if name in self._logs:
            self._logs[name].flush()
        text = path.read_text(errors="replace")
        return "\n".join(text.splitlines()[-lines:])

    def stop(self, name: str, timeout: float = 10.0) -> int:
        """Stop the child ``name`` (SIGINT, SIGTERM, SIGKILL, ``timeout`` [s] after each); returns
        its exit code."""
        process = self.processes.pop(name)
        shielded = name in self._shielded
        self._shielded.discard(name)
        try:
            for sig in STOP_SIGNALS:
                if process.poll() is not None:
                    break
                deadline = time.monotonic() + timeout
                repeat = (
                    shielded and sig == signal.SIGINT
                )  # lost while the child ignores it (still importing)
                while True:
                    process.send_signal(sig)
                    left = max(0.0, deadline - time.monotonic())
                    try:
                        process.wait(min(left, SIGINT_REPEAT) if repeat else left)
                        break
                    except subprocess.TimeoutExpired:
                        if not repeat or time.monotonic() >= deadline:
                            break
            return process.wait()
        finally:
            log = self._logs.pop(name, None)
            if log is not None:
                log.close()

    def stop_all(
        self, order: Iterable[str] | None = None, timeout: float = 10.0
    ) -> dict[str, int]:
        """Stop every running child, in ``order`` (default: reverse start order), then any not
        named there.

        Returns
        -------
        dict
            Exit code per child, in the order they were stopped.
        """
        names = [
            n
            for n in (reversed(list(self.processes)) if order is None else order)
            if n in self.processes
        ]
        names += [n for n in reversed(list(self.processes)) if n not in names]
        return {name: self.stop(name, timeout) for name in names}

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


_PRCTL: Callable[..., int] | None = None


def _prepare_parent_death_signal() -> None:
    """Resolve libc's ``prctl`` in this process, so that the forked child imports and loads
    nothing."""
    global _PRCTL
    if _PRCTL is None:
        try:
            import ctypes

            _PRCTL = ctypes.CDLL("libc.so.6", use_errno=True).prctl
        except (OSError, AttributeError):  # not Linux: the parent's own stop() is all there is
            _PRCTL = _no_prctl


def _no_prctl(*_args) -> int:
    return 0


def _die_with_parent() -> None:
    """In the child: SIGTERM when the parent dies, even by SIGKILL (Linux), so no drive is left
    running."""
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _die_with_parent_shielded() -> None:
    """:func:`_die_with_parent`, and SIGINT ignored until the child's own code takes it (kept
    across exec)."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
