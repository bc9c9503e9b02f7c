"""A node never dies on input: :func:`guarded` wraps a callback so that any failure is caught and
reported.

A subscription, timer or parameter callback that raises would end the
executor's spin and with it the node (and, under ``catheter_sim``, the whole
suite). Wrapped with :func:`guarded`, a callback's exception is logged
(throttled, naming the input and the exception), set on the node's
``/diagnostics`` status (ERROR by default: an uncaught exception is a defect,
not an expected refusal, which the callback reports itself as WARN) and
swallowed, so the node keeps whatever state the callback had not yet changed:
its last good output. Typical use::

    self.create_subscription(VISION_POINTS.type, VISION_POINTS.name,
                             guarded(self, self.diagnostics, VISION_POINTS.name)(self.on_points),
                             qos)

The shutdown path is not a fault: an :class:`ExternalShutdownException`, or
any exception raised while the node's context is shutting down (a publish on
a dead context raises ``RCLError``), propagates unchanged, for
:func:`catheter_control.ros.runner.run` to end the spin quietly.
``KeyboardInterrupt``/``SystemExit`` are not ``Exception`` and are never caught.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Callable, TypeVar

from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

F = TypeVar("F", bound=Callable[..., Any])

#: Default shortest interval between two logged failures of one guarded callback [s].
LOG_PERIOD = 1.0
#: Shortest interval between two WARN lines about one stale input (the first comes when it goes
#: stale) [s].
STALE_LOG_PERIOD = 10.0


def shutting_down(node: Node, exc: BaseException) -> bool:
    """Whether ``exc`` belongs to the shutdown path of ``node`` (and must propagate, not be
    reported)."""
    if isinstance(exc, ExternalShutdownException):
        return True
    try:
        return not node.context.ok()
    except Exception:  # a context already torn down: shutting down all the same
        return True


def _report_callback_failure(
    node: Node, status: Any, level: str, what: str, reason: str, failures: int
) -> None:
    """Set a guarded callback's failure on ``status`` (its ``/diagnostics``), the count and the
    input named; a failing report is swallowed too, unless the node is shutting down."""
    try:
        status.set(
            level,
            f"{what}: callback failed, last good output kept: {reason}",
            {
                **status.values,
                "callback_failures": failures,
                "last_failed_input": what,
            },
        )
    except Exception as report_exc:  # the report must not kill the node either
        if shutting_down(node, report_exc):
            raise


def guarded(
    node: Node,
    diagnostics: Any,
    what: str,
    level: str = "ERROR",
    fallback: Callable[[Exception], Any] | None = None,
    log_period: float = LOG_PERIOD,
) -> Callable[[F], F]:
    """A decorator that makes a callback of ``node`` unable to kill it.

    Parameters
    ----------
    node : Node
        The callback's node (its logger and context).
    diagnostics : Diagnostics or None
        Where the failure is reported; None uses ``node.diagnostics`` at the time
        of the failure (for callbacks created before the node's Diagnostics).
    what : str
        The input the callback handles (a topic name, "timer", "parameters"): named in
        the log and on ``/diagnostics``.
    level : str
        Diagnostic level of a failure ("WARN" or "ERROR").
    fallback : callable, optional
        ``fallback(exc)`` is returned instead of None when the callback fails (a parameter
        callback returns a refusal, so a failed check applies nothing).
    log_period : float
        Shortest interval between two logged failures of this callback [s] (a 1 kHz
        stream of bad input logs once per period, with the count in between).

    Returns
    -------
    callable
        ``decorator(callback) -> wrapped callback`` with the same signature. The wrapped
        callback's ``failures`` attribute counts the failures it caught.
    """

    def decorate(callback: F) -> F:
        last_logged = [-float("inf")]
        unlogged = [0]

        @functools.wraps(callback)
        def wrapper(*args, **kwargs):
            try:
                return callback(*args, **kwargs)
            except Exception as exc:
                if shutting_down(node, exc):
                    raise
                wrapper.failures += 1
                reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                now = (
                    time.monotonic()
                )  # steady: throttling must not depend on a clock that can stop
                if now - last_logged[0] >= log_period:
                    more = f" ({unlogged[0]} more since the last report)" if unlogged[0] else ""
                    node.get_logger().error(
                        f"{what}: callback failed, last good output kept: {reason}{more}"
                    )
                    last_logged[0], unlogged[0] = now, 0
                else:
                    unlogged[0] += 1
                status = (
                    diagnostics if diagnostics is not None else getattr(node, "diagnostics", None)
                )
                if status is not None:
                    _report_callback_failure(node, status, level, what, reason, wrapper.failures)
                return fallback(exc) if fallback is not None else None

        wrapper.failures = 0
        return wrapper  # type: ignore[return-value]

    return decorate


class InputWatch:
    """Stale-input reporting: the node's status, with the streams it depends on that have gone
    quiet.

    A node reports its own status through :meth:`report` (as it would through
    ``Diagnostics.set``); the watch publishes it with every watched stream
    older than its timeout named and the level raised to at least WARN, and
    re-publishes it when a stream goes stale (checked on a steady timer, a
    quarter of the shortest timeout: the check does not stop with a
    ``/clock`` that stops) or resumes. A stream that has not yet sent anything
    is "waiting", not stale: a node that never had input has no old output;
    unless the node :meth:`require` s it (a closed loop that runs open
    without its measurements): then it is stale, "never received", once its
    timeout has passed since it was required. A stream going stale is logged
    (WARN, once, then every :data:`STALE_LOG_PERIOD` while it stays stale).

    Parameters
    ----------
    node : Node
        The node (its timers; the check is guarded).
    diagnostics : Diagnostics
        Its status.
    timeouts : dict
        ``{stream name: timeout [s]}``.
    """

    def __init__(self, node: Node, diagnostics: Any, timeouts: dict[str, float]) -> None:
        from rclpy.clock import Clock, ClockType  # local: only this class needs them

        self._node = node
        self._diagnostics = diagnostics
        self._clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.timeouts = {name: float(t) for name, t in timeouts.items()}
        self.last: dict[str, float] = {}  # stream -> time.monotonic() of its newest message
        self.required: dict[str, float] = {}  # stream -> time.monotonic() since it is needed
        self._logged: dict[
            str, float
        ] = {}  # stale stream -> time.monotonic() of its last WARN line
        self._base: tuple[str, str, dict | None] = (diagnostics.level, diagnostics.message, None)
        self._stale: tuple[str, ...] = ()
        self._timer = None
        self._start_timer()

    def _start_timer(self) -> None:
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
        period = max(min(self.timeouts.values()) / 4.0, 1e-3)
        self._timer = self._node.create_timer(
            period,
            guarded(self._node, self._diagnostics, "input watch")(self.check),
            clock=self._clock,
        )

    def set_timeout(self, timeout: float, name: str | None = None) -> None:
        """Set the timeout [s] of stream ``name`` (of every stream if None) and re-check."""
        for stream in [name] if name is not None else list(self.timeouts):
            self.timeouts[stream] = float(timeout)
        self._start_timer()
        self.check()

    def seen(self, name: str) -> None:
        """Stream ``name`` delivered a message now (call first thing in its callback)."""
        self.last[name] = time.monotonic()
        if name in self._stale:
            self.check()

    def require(self, name: str) -> None:
        """Stream ``name`` is needed from now: if nothing comes within its timeout it is stale,
        "never received"
        (what it had sent before is forgotten)."""
        self.last.pop(name, None)
        self.required[name] = time.monotonic()
        self.check()

    def release(self, name: str) -> None:
        """Stream ``name`` is no longer needed: neither stale nor waited for (until it is required
        again)."""
        self.last.pop(name, None)
        self.required.pop(name, None)
        self.check()

    def age(self, name: str) -> float | None:
        """Seconds since stream ``name``'s newest message; None before the first."""
        return None if name not in self.last else time.monotonic() - self.last[name]

    def is_stale(self, name: str) -> bool:
        """Whether stream ``name`` has delivered before but not within its timeout, or is required
        and has
        sent nothing within its timeout since."""
        age = self.age(name)
        if age is None and name in self.required:
            age = time.monotonic() - self.required[name]
        return age is not None and age > self.timeouts[name]

    def _describe(self, name: str) -> str:
        """Why stream ``name`` is stale, for the status and the log."""
        age = self.age(name)
        if age is None:
            since = time.monotonic() - self.required.get(name, time.monotonic())
            return (
                f"{name} (never received in {since:.2f} s, input_timeout {self.timeouts[name]:g} "
                "s)"
            )
        return f"{name} (no message for {age:.2f} s, input_timeout {self.timeouts[name]:g} s)"

    @property
    def stale(self) -> tuple[str, ...]:
        """The watched streams that are stale now."""
        return tuple(name for name in self.timeouts if self.is_stale(name))

    def report(self, level: str, message: str, values: dict | None = None) -> None:
        """Set the node's own status; published with the stale streams named."""
        self._base = (level, message, values)
        self._publish()

    def check(self) -> None:
        """Re-publish the status if the set of stale streams changed; log the stale ones
        (rate-limited)."""
        if self.stale != self._stale:
            self._publish()
        now = time.monotonic()
        for name in list(self._logged):
            if name not in self._stale:
                del self._logged[name]  # resumed: its next stall is logged at once
        for name in self._stale:
            if now - self._logged.get(name, -float("inf")) >= STALE_LOG_PERIOD:
                self._logged[name] = now
                self._node.get_logger().warning(
                    f"stale input: {self._describe(name)}; outputs from it stopped"
                )

    def _publish(self) -> None:
        level, message, values = self._base
        self._stale = stale = self.stale
        extra = {"stale_inputs": list(stale)}
        if stale:
            ages = ", ".join(self._describe(name) for name in stale)
            message = f"stale input: {ages}; outputs from it stopped; {message}"
            if level == "OK":
                level = "WARN"
        merged = {**(self._diagnostics.values if values is None else values), **extra}
        self._diagnostics.set(level, message, merged)
