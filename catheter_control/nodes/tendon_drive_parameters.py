"""The ``tendon_drive`` node's own parameters and the constants of its servo loop.

Its parameter schema and defaults (the backend declares its own, the safety limits are
:attr:`~catheter_control.drive.supervisor.SafetyLimits.SCHEMA`), the check that ``loop_timeout``
spans enough ticks, and the loop's timing constants: the longest tick, how long a stall or a
slow simulation is reported, when a stall latches, how often the commanders are looked up.
"""

from __future__ import annotations

from catheter_control.model.schema import ParameterSpec

#: Longest stretch of backend time one tick lets pass [s] (after a stall the sim does not race to
#: catch up).
MAX_TICK = 0.05
#: A simulation that dropped time is reported (WARN) for this long after it last did [s].
SLOW_SIM_WARN = 5.0
#: ``loop_timeout`` must span at least this many tick periods (a loop that runs is never taken for
#: a stalled one).
LOOP_TIMEOUT_PERIODS = 3
#: A stall of the loop (a tick later than ``loop_timeout``) is reported (WARN) for this long after
#: it [s].
STALL_REPORT_PERIOD = 10.0
#: A stall longer than this many ``loop_timeout`` with the motors on latches ``loop_timeout`` (the
#: watchdog thread gives a process that was held up one more timeout, a starved one on a busy
#: machine: the same allowance).
STALL_LATCH_TIMEOUTS = 2.0
#: The publishers of ``tendon_command`` are looked up on the graph this often [s] (steady clock)...
GRAPH_PERIOD = 0.5
#: ...and at most this often when a command's origin is in doubt [s] (a lookup costs ~0.6 ms).
GRAPH_RETRY = 0.1
#: How a latched fault is cleared (status, service replies).
CLEAR_HINT = "~/reset_fault clears it, then ~/enable"
#: The diagnostic level names of :class:`~catheter_control.drive.supervision.Level`'s values.
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR"}

#: The node's own parameters (the backend declares its own, the safety limits are
#: SafetyLimits.SCHEMA).
SCHEMA = (
    ParameterSpec(
        "backend",
        "string",
        "drive backend: a name registered under catheter_control.drive_backends",
    ),
    ParameterSpec("publish_rate", "double", "tendon_states rate", "Hz", 1.0, 1e4, read_only=False),
    ParameterSpec(
        "true_shape_rate",
        "double",
        "sim/true_shape rate where the backend knows the true backbone; " "0 = off",
        "Hz",
        0.0,
        1e3,
        read_only=False,
    ),
    ParameterSpec("enable_on_start", "bool", "enable the drive at start"),
    ParameterSpec(
        "loop_timeout",
        "double",
        "the tick not run for this long (steady clock) -> motors disabled and "
        f"the loop_timeout fault latched; at least {LOOP_TIMEOUT_PERIODS} tick periods",
        "s",
        1e-3,
        60.0,
        read_only=False,
    ),
)
DEFAULTS = {
    "backend": "sim",
    "publish_rate": 250.0,
    "true_shape_rate": 30.0,
    "enable_on_start": True,
    "loop_timeout": 1.0,
}


def check_loop_timeout(loop_timeout: float, publish_rate: float) -> None:
    """ValueError unless ``loop_timeout`` [s] spans :data:`LOOP_TIMEOUT_PERIODS` ticks at
    ``publish_rate`` [Hz]."""
    shortest = LOOP_TIMEOUT_PERIODS / publish_rate
    if loop_timeout < shortest:
        raise ValueError(
            f"loop_timeout, publish_rate: expected loop_timeout >= {LOOP_TIMEOUT_PERIODS} "
            "tick periods "
            f"({shortest:g} s at {publish_rate:g} Hz) [s], got {loop_timeout:g} s"
        )
