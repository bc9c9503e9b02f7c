"""``tendon_drive``: the tendon spools — PD position servos with torque-sensing shafts (paper
§IV-A).

Subscribes ``tendon_command`` (sensor_msgs/JointState, by tendon name),
publishes ``tendon_states`` (position [m] from the encoders, velocity [m/s],
effort = tension [N] from the torque sensors) at ``publish_rate`` and, where
the backend knows it (simulation), the true backbone on ``sim/true_shape``
(nav_msgs/Path) at ``true_shape_rate`` for ``sim_camera``. Services
``~/enable`` (std_srvs/SetBool), ``~/estop`` and ``~/reset_fault``
(std_srvs/Trigger).

A managed (lifecycle) node, the ROS 2 convention for drivers
(``rclpy.lifecycle``; services ``~/change_state``, ``~/get_state``...): it
starts *unconfigured*, every parameter declared and checked, nothing opened.
Each transition calls the backend's own (``TendonDriveBackend.configure``,
``activate``, ``deactivate``, ``cleanup``). ``configure`` reads the parameters
and opens the backend with the motors off (*inactive*); ``activate`` starts
the servo loop, publishes and enables the motors if ``enable_on_start``
(*active*; ``~/enable`` works here and only here); ``deactivate`` disables
the motors and stops the loop (holding nothing); ``cleanup`` closes the
backend; ``shutdown`` does both from any
state. A transition that fails (a backend that cannot open, tendons that are
not the catheter's) returns FAILURE with the reason logged and on
``/diagnostics``, and the node stays where it was. A tick that fails while
active (the backend raised) e-stops, then goes through *ErrorProcessing*:
motors disabled, backend closed, back to *unconfigured*. ``catheter_sim`` and
``sim.launch.py`` configure and activate the drive (``--manual-activation``
leaves it unconfigured).

A latched e-stop or fault is the node's (``_latched``), not only the
supervisor's: configure builds a fresh supervisor with the same fault
latched, so no transition clears it. ``~/estop`` latches in every state
(unconfigured and inactive too, reported on ``/diagnostics``); after activate
with a fault latched the motors stay off, commands are refused and the status
says how to clear it. Only ``~/reset_fault`` clears it: active or inactive
through the supervisor (refused while a tension is over the limit),
unconfigured by clearing the node's latch (the next activate then enables the
motors if ``enable_on_start``, as a fresh start does).

One commander per drive: a :class:`~catheter_control.drive.supervisor.CommanderGate`
accepts the first publisher's ``tendon_command`` stream and refuses the others
(told apart by their writers' publication sequence numbers, rclpy's
``MessageInfo`` having no publisher GID), naming the publishers found on the
graph (``commander``, ``extra_commanders``); once the commander has left the
graph the next publisher takes over.

A backend's ``notice`` (``backend: auto`` running the simulation because no
drive answered: "simulated: no hardware attached") is appended to every status
message and keeps the level at least WARN, for as long as it runs.

The drive is the backend named by ``backend``, found through the entry-point
group ``catheter_control.drive_backends`` (:mod:`catheter_control.drive.registry`);
its own parameters are declared from the schemas it gives. The built-in
``sim`` backend integrates the spools in simulated time with a fixed step of
``1/servo_rate``; each publish tick lets the time that passed on the steady
clock pass on the backend (at most ``MAX_TICK``), so simulated time keeps up
with it; nothing sleeps in the physics. The safety logic (limits, hard
tension limit, command watchdog, e-stop) is the backend-independent
:class:`~catheter_control.drive.supervisor.DriveSupervisor`.

Clocks: the servo/safety loop (the tick and ``sim/true_shape`` timers, the
supervisor's times, the command watchdog) runs on the **steady** clock,
whatever ``use_sim_time`` says, so that setting ``use_sim_time`` with no
``/clock`` (or a paused simulation clock) cannot stop it; only message stamps
are ROS time. ``/diagnostics`` is also published every second on the steady
clock while ROS time is simulated. A :class:`~catheter_control.drive.watchdog.LoopWatchdog`
thread disables the motors if the tick has not run for ``loop_timeout`` [s]
(an executor blocked or no longer spun); the next tick latches the
``loop_timeout`` fault (reset it, then enable). A tick that comes more than
``loop_timeout`` after the loop last ran is a stall: logged with its duration
and kept in the status for ``STALL_REPORT_PERIOD``; with the motors on it
latches ``loop_timeout`` itself, for the case the watchdog thread misses (the
whole process stopped, SIGSTOP, stops that thread too, and its late first
check after SIGCONT gives the loop one more timeout), when it lasted more than
``STALL_LATCH_TIMEOUTS`` x ``loop_timeout`` (the allowance the thread gives a
starved process); a shorter one is reported only.

Command rate: a commander re-publishing every ``T`` [s] feeds the command
watchdog only if ``T < command_timeout``, with margin ``T <= command_timeout/3``
(``configuration_command``'s 50 Hz against 0.5 s). A slower one makes the drive
report a stale ``tendon_command`` between messages; the hold is bumpless, so
this does not move the tendons.

Tension feed-forward: ``tendon_command.effort`` (the tensions [N] the model
predicts for the command, by tendon name) goes to the backend's
``write_feedforward`` with the command's set-points (the backend's
``tension_feedforward`` parameter switches the sim's servos' use of it, live);
an empty ``effort`` means none (zero). How it is bounded, dropped on a
clipped command, slewed and zeroed on every fault or disable is the
supervisor's (:mod:`catheter_control.drive.supervisor`, "Tension
feed-forward"). ``/diagnostics`` carries ``feedforward_supported`` (false for a
backend without it, which ignores the effort), ``feedforward_max_N`` and
``feedforward_note``.

Refused ``tendon_command`` messages (wrong sizes, names missing, unknown or
duplicated, NaN/inf; an effort that is not empty and not one finite tension
>= 0 per name) change nothing: set-points and feed-forward stay; the last
refusal's reason and age stay in the status (``last_refused_command``,
``last_refused_command_age_s``). Commands beyond the displacement limits are
clipped to them (and carry no feed-forward).

The parameters and loop constants are :mod:`.tendon_drive_parameters`', the tick's report and the
stalls a mixin of :mod:`.tendon_drive_report`.
"""

from __future__ import annotations

import threading

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from catheter_control.drive import SafetyLimits, backend_class
from catheter_control.drive.supervisor import FAULT_ESTOP, CommanderGate, DriveMode
from catheter_control.drive.watchdog import LoopWatchdog
from catheter_control.ros.change_state import guard_change_state
from catheter_control.ros.conversions import (
    displacements_from_joint_state,
    joint_state_message,
    path_message,
)
from catheter_control.ros.diagnostics import Diagnostics
from catheter_control.ros.interface import (
    BASE_FRAME,
    ENABLE,
    ESTOP,
    RESET_FAULT,
    SIM_TRUE_SHAPE,
    TENDON_COMMAND,
    TENDON_DRIVE,
    TENDON_STATES,
)
from catheter_control.ros.parameters import (
    ACCEPT,
    ParameterError,
    changed_values,
    declare_catheter,
    declare_parameters,
    reject,
)
from catheter_control.ros.runner import run
from catheter_control.ros.tendon_command import (
    check_command_names,
    command_efforts,
    publication_sequence_number,
)

# The node's parameters and loop constants (tendon_drive_parameters) are also this module's names.
from .tendon_drive_parameters import (  # noqa: F401
    CLEAR_HINT,
    DEFAULTS,
    GRAPH_PERIOD,
    GRAPH_RETRY,
    LEVEL_NAMES,
    LOOP_TIMEOUT_PERIODS,
    MAX_TICK,
    SCHEMA,
    SLOW_SIM_WARN,
    STALL_LATCH_TIMEOUTS,
    STALL_REPORT_PERIOD,
    check_loop_timeout,
)
from .tendon_drive_report import DriveLoopReport


class TendonDrive(DriveLoopReport, LifecycleNode):
    """Tendon drive node (docs/architecture.md §4), a managed (lifecycle) node; see the module
    docstring."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__(TENDON_DRIVE, **kwargs)
        self._declare_parameters()
        self.names = list(self.model.tendon_names)
        self.backend = None  # configure opens it, cleanup closes it
        self.supervisor = None
        # a latched e-stop or fault (reason, detail): the node's, not only the supervisor's
        # (rebuilt by configure), so that no lifecycle transition clears it; only ~/reset_fault
        # does
        self._latched: tuple[str, str] | None = None
        self._idle = (
            "unconfigured",
            "configure, then activate (lifecycle ~/change_state)",
            "WARN",
        )
        self._init_loop_report()
        self.commander = CommanderGate(TENDON_COMMAND.name)  # one commander per drive
        self._graph_time: float | None = None
        self.loop_watchdog: LoopWatchdog | None = None
        self.status = None
        self.rejected = 0
        self._failure: str | None = (
            None  # why the active drive failed: deactivate then errs (ErrorProcessing)
        )
        self._last_tick: float | None = None
        self._rate_window: tuple[float, int] | None = (
            None  # (start [s], ticks since) of the achieved-rate count
        )
        self.achieved_rate = 0.0
        # the servo/safety loop's clock: steady, whatever use_sim_time says (ROS time can stop)
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._stopping = (
            threading.Event()
        )  # the context is shutting down: no tick reports an e-stop
        self.context.on_shutdown(self._on_context_shutdown)
        self._create_interfaces()
        self.diagnostics = Diagnostics(
            self, clock=self.steady_clock
        )  # keeps publishing when ROS time stops
        self._set_idle(*self._idle)
        self._steady_timer(GRAPH_PERIOD, self._on_graph_timer)
        self.add_on_set_parameters_callback(self.on_parameters)
        self.tick_timer = None
        self.true_shape_timer = None
        guard_change_state(self, self._state)

    def _declare_parameters(self) -> None:
        """Declare and check every parameter: the catheter's, the node's, the safety limits', the
        backend's (ParameterError naming the one that is wrong)."""
        self.model = declare_catheter(self)
        self.settings, _ = declare_parameters(self, SCHEMA, DEFAULTS)
        limits, _ = declare_parameters(self, SafetyLimits.SCHEMA, vars(SafetyLimits()))
        try:
            # every parameter is declared and checked here; only configure opens the backend
            self.backend_class = backend_class(self.settings["backend"])
            self.parameter_sets = self.backend_class.parameter_sets(self.model)
            for ps in self.parameter_sets:
                declare_parameters(self, ps.schema, ps.defaults, ps.prefix)
            self.limits = SafetyLimits(**limits)
            check_loop_timeout(self.settings["loop_timeout"], self.settings["publish_rate"])
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        # the backend's live parameters (full names): those it declares as not read-only
        self.backend_live = {
            _full(ps.prefix, spec.name)
            for ps in self.parameter_sets
            for spec in ps.schema
            if not spec.read_only
        }

    def _create_interfaces(self) -> None:
        """The publishers, the ``tendon_command`` subscription and the services."""
        self.states_pub = self.create_lifecycle_publisher(
            TENDON_STATES.type, TENDON_STATES.name, TENDON_STATES.qos
        )
        self.true_shape_pub = self.create_lifecycle_publisher(
            SIM_TRUE_SHAPE.type, SIM_TRUE_SHAPE.name, SIM_TRUE_SHAPE.qos
        )
        # on_command(msg, info): rclpy passes the MessageInfo (the writer's publication sequence
        # number)
        self.create_subscription(
            TENDON_COMMAND.type, TENDON_COMMAND.name, self.on_command, TENDON_COMMAND.qos
        )
        self.create_service(ENABLE.type, ENABLE.private_name, self.on_enable)
        self.create_service(ESTOP.type, ESTOP.private_name, self.on_estop)
        self.create_service(RESET_FAULT.type, RESET_FAULT.private_name, self.on_reset_fault)

    # ------------------------------------------------------------- lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read the parameters and open the backend, motors off."""
        backend = None
        try:
            current = changed_values(
                self.get_parameters(
                    [
                        _full(ps.prefix, spec.name)
                        for ps in self.parameter_sets
                        for spec in ps.schema
                    ]
                )
            )
            values = {
                ps.prefix: {spec.name: current[_full(ps.prefix, spec.name)] for spec in ps.schema}
                for ps in self.parameter_sets
            }
            backend = self.backend_class.from_parameters(self.model, values)
            if tuple(backend.tendon_names) != tuple(self.model.tendon_names):
                raise ValueError(
                    f"backend: its tendons {list(backend.tendon_names)} are not the catheter's "
                    f"{list(self.model.tendon_names)}"
                )
            backend.configure()  # the backend's own configure (from_parameters may have done it)
            # configured means opened with the motors off, whatever the backend did
            backend.disable()
            supervisor = self.limits.supervisor(backend, TENDON_COMMAND.name)
            if (
                self._latched is not None
            ):  # a fresh supervisor, the same latched fault: only ~/reset_fault clears it
                supervisor.restore_fault(*self._latched)
        except Exception as exc:  # noqa: BLE001
            # a driver's own errors too: the transition fails, the node stays
            if backend is not None:
                _close_quietly(backend)
            return self._transition_failed("configure", exc)
        self.backend, self.supervisor, self._failure = backend, supervisor, None
        self.status = None
        notice = self._notice()
        if notice:
            self.get_logger().warning(f"backend {self.settings['backend']}: {notice}")
        self._set_idle("inactive", "configured, motors off: activate to run")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Activate the backend, start the servo loop and the publishers; enable if
        ``enable_on_start``."""
        try:
            self.backend.activate()
        except Exception as exc:  # noqa: BLE001
            # a driver's own errors too: ErrorProcessing closes it
            self._failure = f"activate failed: {exc}"
            self._transition_failed("activate", exc)
            return TransitionCallbackReturn.ERROR
        self._last_tick, self._rate_window = None, None
        self.loop_watchdog = LoopWatchdog(self.backend, self.settings["loop_timeout"])
        self.tick_timer = self._steady_timer(1.0 / self.settings["publish_rate"], self.on_tick)
        self._set_true_shape_rate(self.settings["true_shape_rate"])
        self.loop_watchdog.start()  # armed by the first tick
        if self._latched is not None:
            self.get_logger().error(
                f"activated with fault {self._latched[0]} latched ({self._latched[1]}): motors "
                f"off, commands refused; {CLEAR_HINT}"
            )
        elif self.settings["enable_on_start"] and not self._enable():
            self.get_logger().warning(
                f"activated, but the motors were not enabled: {self.supervisor.message}"
            )
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Motors off, loop stopped; ERROR (to ErrorProcessing) when the active drive failed."""
        self._stop_loop()
        if self._failure is None and self.backend is not None:
            try:
                self.backend.deactivate()
            except Exception as exc:  # noqa: BLE001
                # a driver's own errors: ErrorProcessing closes it
                self._failure = f"deactivate failed: {exc}"
        if self._failure is not None:
            return TransitionCallbackReturn.ERROR
        super().on_deactivate(state)
        self._set_idle("inactive", "deactivated, motors off: activate to run")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Clean the backend up (its ``cleanup()``: release the hardware)."""
        self._close_backend(cleanup=True)
        self._set_idle("unconfigured", "cleaned up, backend closed: configure, then activate")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Motors off and the backend closed, from any state."""
        self._stop_loop()
        self._close_backend()
        self._set_idle("finalized", "shut down, backend closed")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ErrorProcessing: motors disabled, backend closed; back to unconfigured."""
        self._stop_loop()
        self._close_backend()
        why = self._failure or "a transition raised"
        self._failure = None
        self.get_logger().error(
            f"error processed ({why}): motors disabled, backend closed; unconfigured"
        )
        self._set_idle(
            "unconfigured",
            f"{why}; error processed: motors disabled, backend closed (configure, then "
            "activate)",
            "ERROR",
        )
        return TransitionCallbackReturn.SUCCESS

    # ------------------------------------------------------------- callbacks
    def on_command(self, msg, info) -> None:
        if not self._active():
            self.get_logger().warning(
                f"{TENDON_COMMAND.name} ignored: the drive is not active (lifecycle)",
                throttle_duration_sec=5.0,
            )
            return
        now = self._now()
        seq = publication_sequence_number(info)
        if self.commander.doubtful(seq) and (
            self._graph_time is None or now - self._graph_time > GRAPH_RETRY
        ):
            self._look_up_commanders()
        foreign = self.commander.admit(seq)
        if self.commander.took_over:
            self.get_logger().warning(
                f"{TENDON_COMMAND.name}: the commander {self.commander.took_over} left the "
                f"graph; the next publisher takes over: {self.commander.commander}"
            )
        if foreign is not None:
            self._refuse(foreign, now)
            return
        try:
            check_command_names(msg, self.names)
            positions = displacements_from_joint_state(msg, self.names, TENDON_COMMAND.name)
            report = self.supervisor.command(positions, now, command_efforts(msg, self.names))
        except ValueError as exc:
            self._refuse(str(exc), now)
            return
        if report.clipped:
            self.get_logger().warning(
                f"{TENDON_COMMAND.name} clipped to the displacement limits: "
                f"{', '.join(report.clipped)}",
                throttle_duration_sec=1.0,
            )
        if report.feedforward_note:
            self.get_logger().warning(
                f"{TENDON_COMMAND.name}: {report.feedforward_note}", throttle_duration_sec=1.0
            )

    def _refuse(self, reason: str, now: float) -> None:
        """A command refused before the supervisor took it: counted, logged, on /diagnostics;
        nothing changes."""
        self.rejected += 1
        self.supervisor.refused(reason, now)
        self.get_logger().warning(
            f"{TENDON_COMMAND.name} refused, set-point kept: {reason}", throttle_duration_sec=1.0
        )
        self.diagnostics.set(
            "WARN",
            f"{TENDON_COMMAND.name} refused: {reason}",
            {
                **self.diagnostics.values,
                "rejected_commands": self.rejected,
                "last_refused_command": reason,
                "last_refused_command_age_s": 0.0,
            },
        )

    def _look_up_commanders(self) -> None:
        """The publishers of ``tendon_command`` on the graph, for the one-commander gate."""
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(TENDON_COMMAND.name))
        self.commander.graph(
            {bytes(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos}
        )
        self._graph_time = self._now()

    def _on_graph_timer(self) -> None:
        try:
            self._look_up_commanders()
        except Exception as exc:  # noqa: BLE001
            # a graph query that failed leaves the last one: never fatal
            if not self._shutting_down():
                self.get_logger().warning(
                    f"{TENDON_COMMAND.name}: publishers not looked up: {exc!r}",
                    throttle_duration_sec=10.0,
                )

    def on_tick(self) -> None:
        if self._stopping.is_set() or self.backend is None:
            return
        try:
            self._tick()
        except Exception as exc:  # noqa: BLE001
            # whatever broke, the motors must not run unsupervised
            if self._shutting_down():
                # A tick that was running when SIGINT/SIGTERM shut the context down (its publish on
                # the dead context raises RCLError): the stop was asked for; motors off, and no
                # e-stop is reported.
                self.backend.disable()
                return
            self.supervisor.estop()
            self.get_logger().error(f"drive tick failed, e-stopped: {exc!r}")
            self.diagnostics.set("ERROR", f"drive tick failed, e-stopped: {exc!r}")
            # an error while active: deactivate errs, ErrorProcessing disables the motors and
            # closes the backend
            self._failure = f"drive tick failed, e-stopped: {exc!r}"
            self.trigger_deactivate()

    def _tick(self) -> None:
        # Backend time follows the steady clock (the sim backend in fixed servo steps, carrying the
        # remainder), so a late tick integrates the time that passed; a stall is not caught up on.
        now = self._now()
        first = self._last_tick is None  # the first tick after activate (the loop had not started)
        self._take_loop_trip(now)
        elapsed = (
            1.0 / self.settings["publish_rate"]
            if self._last_tick is None
            else now - self._last_tick
        )
        self._last_tick = now
        self._count_tick(now)
        self.backend.advance(min(max(elapsed, 0.0), MAX_TICK))
        status = self.supervisor.update(now)
        self._remember_fault()
        self.status = status
        drive = status.drive
        self.states_pub.publish(
            joint_state_message(
                self.names,
                self.get_clock().now().to_msg(),
                drive.positions,
                drive.velocities,
                drive.tensions,
            )
        )
        values = self._tick_values(status, now)
        level, message = self._tick_message(status, values, now)
        self.diagnostics.set(level, message, values)
        # a long advance() or publish is not counted against the next tick, but a tick that itself
        # outlasted loop_timeout (a process stopped inside it) is a stall (the first tick may
        # compile the plant: not it)
        self._loop_ran(self.loop_watchdog.feed(), self._now(), check=not first)

    def _count_tick(self, now: float) -> None:
        """The publish rate achieved: ticks counted over windows of >= 1 s (count / elapsed, not
        mean 1/dt)."""
        if self._rate_window is None:
            self._rate_window = (now, 0)
            return
        start, count = self._rate_window
        count += 1
        if now - start >= 1.0:
            self.achieved_rate = count / (now - start)
            self._rate_window = (now, 0)
        else:
            self._rate_window = (start, count)

    def on_true_shape(self) -> None:
        truth = self.backend.true_backbone()
        if truth is not None:
            self.true_shape_pub.publish(
                path_message(truth[0], truth[1], BASE_FRAME, self.get_clock().now().to_msg())
            )

    def on_enable(self, request, response):
        if not self._active():
            response.success = (
                not request.data
            )  # disabling a drive that is not running is done already
            response.message = (
                f"the drive is {self._state()}: motors off; activate it first (lifecycle)"
            )
            return response
        self._take_loop_trip()  # a trip not yet latched by a tick must not be enabled over
        if request.data:
            response.success = self._enable()
            self._remember_fault()  # a drive that would not enable latches drive_disabled
        else:
            self.supervisor.disable()
            response.success = True
        response.message = self.supervisor.message
        return response

    def on_estop(self, request, response):
        # latched in every state (unconfigured, inactive too): the next activate keeps the motors
        # off
        state = self._state()
        self._latched = (FAULT_ESTOP, "emergency stop")
        if self.supervisor is not None:
            self.supervisor.estop()
            message = self.supervisor.message
        else:
            message = "emergency stop: motors off (no backend open), fault latched"
        self.get_logger().error(f"e-stop ({state}): motors off, fault latched until ~/reset_fault")
        if not self._active():
            message = f"{message} (the drive is {state})"
            self._set_idle(*self._idle)
        response.success, response.message = True, f"{message}; {CLEAR_HINT}"
        return response

    def on_reset_fault(self, request, response):
        """Clear a latched fault, in every state. Active or inactive, the supervisor's reset
        (refused while a tension is over the limit); unconfigured (nothing open, motors off), the
        node's latch: the next activate then enables the motors if ``enable_on_start``, as a fresh
        start does."""
        if self.supervisor is None:
            if self._latched is None:
                response.message = f"no fault to reset (the drive is {self._state()})"
            else:
                response.message = (
                    f"fault {self._latched[0]} reset (the drive is {self._state()}: configure, "
                    "then activate)"
                )
                self.get_logger().info(response.message)
                self._latched = None
                self._set_idle(*self._idle)
            response.success = True
            return response
        self._take_loop_trip()
        response.success = self._enable(self.supervisor.reset_fault)
        if response.success:
            self._latched = None
        response.message = self.supervisor.message
        if not self._active():
            self._set_idle(*self._idle)
        return response

    def on_parameters(self, parameters):
        # types and ranges are the descriptors' (ROS refuses those before this runs)
        values = changed_values(parameters)
        backend_values = {k: v for k, v in values.items() if k in self.backend_live}
        try:
            # validate everything before anything changes: a refused set leaves the drive as it was
            limits = SafetyLimits(
                **{
                    **vars(self.limits),
                    **{k: v for k, v in values.items() if k in vars(self.limits)},
                }
            )
            check_loop_timeout(
                values.get("loop_timeout", self.settings["loop_timeout"]),
                values.get("publish_rate", self.settings["publish_rate"]),
            )
            if backend_values and self.backend is not None:
                self.backend.set_parameters(
                    backend_values
                )  # validates all before it changes any; the last check
        except (ValueError, TypeError) as exc:
            return reject(str(exc))
        # nothing below can fail: the node and its objects change together
        if limits != self.limits:
            if self.supervisor is not None:
                limits.apply(self.supervisor)
            self.limits = limits
        if "loop_timeout" in values:
            self.settings["loop_timeout"] = values["loop_timeout"]
            if self.loop_watchdog is not None:
                self.loop_watchdog.timeout = values["loop_timeout"]
        if "publish_rate" in values:
            self.settings["publish_rate"] = values["publish_rate"]
            if self.tick_timer is not None:
                self.destroy_timer(self.tick_timer)
                self.tick_timer = self._steady_timer(1.0 / values["publish_rate"], self.on_tick)
        if "true_shape_rate" in values:
            self.settings["true_shape_rate"] = values["true_shape_rate"]
            if self.tick_timer is not None:  # active
                self._set_true_shape_rate(values["true_shape_rate"])
        return ACCEPT

    def destroy_node(self) -> None:
        """Motors off and the backend closed before the node goes: nothing runs unsupervised."""
        self._stopping.set()
        if self.backend is not None:
            self.backend.disable()  # first, whatever fails after
        self._stop_loop()
        self._close_backend()
        super().destroy_node()

    # --------------------------------------------------------------- helpers
    def _enable(self, transition=None) -> bool:
        """The supervisor's ``enable`` (or ``reset_fault``, which re-enables), the loop watchdog
        disarmed meanwhile: a backend's enable may take longer than ``loop_timeout`` (CiA 402
        drives walked through their state machine by SDO), with the motors off."""
        call = transition or self.supervisor.enable
        if self.loop_watchdog is None:  # inactive: no loop to watch
            return bool(call())
        self.loop_watchdog.disarm()
        try:
            return bool(call())
        finally:
            self.loop_watchdog.feed()

    def _active(self) -> bool:
        return self.tick_timer is not None and self.backend is not None

    def _state(self) -> str:
        return (
            "active"
            if self._active()
            else ("inactive" if self.backend is not None else "unconfigured")
        )

    def _notice(self) -> str | None:
        return getattr(self.backend, "notice", None) if self.backend is not None else None

    def _set_idle(self, state: str, message: str, level: str = "WARN") -> None:
        """The status of a drive that is not running (no tick reports it); ERROR while a fault is
        latched."""
        self._idle = (state, message, level)
        notice = self._notice()
        message = f"{state}: {message}" + (f"; {notice}" if notice else "")
        values = {"lifecycle_state": state, "backend": self.settings["backend"], "fault": "none"}
        if self._latched is not None:
            reason, detail = self._latched
            latched = (
                "e-stop latched" if reason == FAULT_ESTOP else f"fault {reason} latched ({detail})"
            )
            message = f"{message}; {latched}: the motors stay off; {CLEAR_HINT}"
            level = "ERROR"
            values.update(fault=reason, fault_detail=detail)
        self.diagnostics.set(level, message, values)

    def _remember_fault(self) -> None:
        """The supervisor's latched fault, kept by the node (a lifecycle cycle rebuilds the
        supervisor)."""
        if self.supervisor is not None and self.supervisor.mode is DriveMode.FAULT:
            self._latched = (self.supervisor.fault_reason, self.supervisor.fault_detail)

    def _transition_failed(self, transition: str, exc: Exception) -> TransitionCallbackReturn:
        reason = f"{transition} failed: {exc}"
        self.get_logger().error(reason)
        self.diagnostics.set(
            "ERROR",
            reason,
            {"lifecycle_state": self._state(), "backend": self.settings["backend"]},
        )
        return TransitionCallbackReturn.FAILURE

    def _stop_loop(self) -> None:
        """Motors off first, then the servo loop's timers and watchdog (a trip not yet latched is
        latched)."""
        if self.backend is not None:
            self.backend.disable()
        if self.loop_watchdog is not None and self.supervisor is not None:
            stalled = self.loop_watchdog.take_trip()
            if stalled is not None:
                self._latch_stall(stalled)
        if self.supervisor is not None:
            self._remember_fault()
            self.supervisor.disable()
        for timer in (self.tick_timer, self.true_shape_timer):
            if timer is not None:
                self.destroy_timer(timer)
        self.tick_timer = self.true_shape_timer = None
        if self.loop_watchdog is not None:
            self.loop_watchdog.stop()
            self.loop_watchdog = None

    def _close_backend(self, cleanup: bool = False) -> None:
        self._remember_fault()
        if self.backend is not None:
            _close_quietly(self.backend, cleanup)
        self.backend = self.supervisor = None

    def _set_true_shape_rate(self, rate: float) -> None:
        if self.true_shape_timer is not None:
            self.destroy_timer(self.true_shape_timer)
        self.true_shape_timer = (
            self._steady_timer(1.0 / rate, self.on_true_shape) if rate > 0 else None
        )

    def _steady_timer(self, period: float, callback):
        return self.create_timer(period, callback, clock=self.steady_clock)

    def _now(self) -> float:
        """Steady time [s]: the supervisor's and the backend's time base (never ROS time, which can
        stop)."""
        return self.steady_clock.now().nanoseconds * 1e-9

    def _shutting_down(self) -> bool:
        try:
            return self._stopping.is_set() or not self.context.ok()
        except Exception:  # noqa: BLE001 - a context already torn down
            return True

    def _on_context_shutdown(self) -> None:
        # rclpy.shutdown()/try_shutdown() from Python: motors off first (the C signal handler does
        # not call this; a tick that meets the dead context disables them instead, see on_tick)
        self._stopping.set()
        if self.backend is not None:
            self.backend.disable()


def _full(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _close_quietly(backend, cleanup: bool = False) -> None:
    """Motors off and the backend closed (``cleanup``: by its ``cleanup()``); a driver that raises
    while closing
    does not stop the node's cleanup."""
    try:
        backend.disable()
    finally:
        try:
            backend.cleanup() if cleanup else backend.close()
        except Exception:  # noqa: BLE001 - already failing: the motors are off, nothing more to do
            pass


def main(args=None) -> int:
    return run(TendonDrive, TENDON_DRIVE, args)


if __name__ == "__main__":
    raise SystemExit(main())
