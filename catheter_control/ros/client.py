"""``CatheterClient``: the suite from a Python script, in the manner of nav2's ``BasicNavigator``.

::

    from catheter_control.ros.client import CatheterClient

    client = CatheterClient() # a node in /catheter, on a context of its own
    client.wait_for_suite() # commander and drive up, spool parameters read client.send_goal(q) #
    q: [kappa_x 1/m, kappa_z 1/m, axial_strain] per section client.wait_for_command() if
    client.wait_until_settled(timeout=15.0):
        print(client.latest_estimate(), client.measured_configuration())
    client.close()

Task space and closed loop::

    client.set_method("constrained") # every tendon taut client.send_tip_goal([0.0, 0.80, 0.05]) #
    tip position [m] in catheter_base (tangent optional) client.set_feedback("tip", gain=4.0) #
    configuration_command's feedback_* parameters, live client.start_recording() # time series of
    tip errors (vision and true), tensions, slack client.spin_for(3.0) record =
    client.stop_recording() t, error = record.vision_error() # |tip_measured - goal tip| [m]
    against time [s] with client.using(method="geometric"): # the previous method (and feedback)
    again after the block
        ...

The client holds one node and spins it (with ``spin_once``) only while one of
its ``wait_*``/``spin_*`` methods runs; between calls the latest message of
every stream is kept. Every topic, type, QoS and service name comes from
:mod:`catheter_control.ros.interface`. All values are SI (docs/architecture.md §2):
displacements [m], velocities [m/s], tensions [N], curvatures [1/m].

Errors (a suite that does not come up, a refused parameter, a service that
does not answer) raise :class:`ClientError`, a ``RuntimeError``.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from catheter_control.control.commander import CommandMethod
from catheter_control.control.feedback import FEEDBACK_MODES, FeedbackMode
from catheter_control.ros.client_readings import ClientError, SuiteReadings
from catheter_control.ros.conversions import (
    configuration_message,
    pose_message,
    tangent_frame,
)

# the client's results, importable from here as before
from catheter_control.ros.readings import (  # noqa: F401
    Averages,
    ServiceResult,
    TendonReading,
    TipPose,
)
from catheter_control.ros.tip_record import TipRecord, TipRecorder
from catheter_control.ros.interface import (
    BASE_FRAME,
    CONFIGURATION_COMMAND,
    CONFIGURATION_ESTIMATE,
    CONFIGURATION_GOAL,
    CONFIGURATION_MEASURED,
    CONFIGURATION_REFERENCE,
    DEFAULT_NAMESPACE,
    ENABLE,
    ESTOP,
    PREDICTED_CONFIGURATION,
    RESET_FAULT,
    SHAPE_PATH,
    SIM_TRUE_SHAPE,
    SLACK,
    TENDON_COMMAND,
    TENDON_DRIVE,
    TENDON_STATES,
    TIP_GOAL,
    TIP_MEASURED,
    TRACKING_ERROR,
    Service,
    Topic,
)
from catheter_control.drive.spool import SPOOL_SCHEMA, SpoolParameters, settle_tolerance

#: Streams the client keeps the latest message of.
SUBSCRIBED: tuple[Topic, ...] = (
    TENDON_COMMAND,
    PREDICTED_CONFIGURATION,
    TENDON_STATES,
    SLACK,
    CONFIGURATION_ESTIMATE,
    CONFIGURATION_MEASURED,
    SHAPE_PATH,
    CONFIGURATION_REFERENCE,
    TIP_MEASURED,
    TRACKING_ERROR,
    SIM_TRUE_SHAPE,
)
#: Settle test on the spool velocities [m/s]: at rest the encoder dithers by one count per servo
#: period, which reads as ~2 mm/s of velocity.
SETTLED_VELOCITY = 5e-3


def _vector3(name: str, value: Sequence[float] | np.ndarray) -> np.ndarray:
    """``value`` as 3 finite floats; ValueError naming ``name`` otherwise."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 3 finite values [x, y, z], got {value!r}") from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(
            f"{name}: expected 3 finite values [x, y, z], got {np.asarray(value).tolist()!r}"
        )
    return v


class CatheterClient(SuiteReadings):
    """A node in the suite's namespace that sends goals and reads everything the suite publishes.

    Parameters
    ----------
    namespace : str
        Namespace of the suite (the launcher's ``/catheter``).
    context : rclpy.context.Context, optional
        Context to create the node in. Default: a private context the client
        initialises and shuts down itself (no ``rclpy.init`` needed).
    executor : rclpy.executors.Executor, optional
        Executor to add the node to and spin. Default: a single-threaded
        executor of the client's own. Pass one to spin nodes of the same
        process along with the client (an in-process test).
    node_name : str
        Name of the client's node.
    tendon_names : sequence of str, optional
        Order of the tendon arrays the client returns. Default: the order of
        each message (the suite's, i.e. the model's).
    """

    def __init__(
        self,
        namespace: str = DEFAULT_NAMESPACE,
        context: Context | None = None,
        executor: Executor | None = None,
        node_name: str = "catheter_client",
        tendon_names: Sequence[str] | None = None,
    ) -> None:
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self._own_context = context is None
        if context is None:
            context = Context()
            rclpy.init(context=context)
        self.context = context
        self.node = rclpy.create_node(node_name, namespace=self.namespace, context=context)
        self._own_executor = executor is None
        self.executor = SingleThreadedExecutor(context=context) if executor is None else executor
        self.executor.add_node(self.node)
        self.tendon_names = None if tendon_names is None else tuple(tendon_names)

        self._latest: dict[str, Any] = {}
        self._counts: dict[str, int] = {}
        for t in SUBSCRIBED:
            # each with the QoS its publisher offers (predicted_configuration: transient local, so
            # the current prediction arrives at once)
            self.node.create_subscription(
                t.type, t.name, lambda msg, name=t.name: self._store(name, msg), t.qos
            )
        self._goal_pub = self.node.create_publisher(
            CONFIGURATION_GOAL.type, CONFIGURATION_GOAL.name, CONFIGURATION_GOAL.qos
        )
        self._tip_goal_pub = self.node.create_publisher(TIP_GOAL.type, TIP_GOAL.name, TIP_GOAL.qos)
        self._recorder: TipRecorder | None = None
        self._services = {
            s: self.node.create_client(s.type, s.name_from_namespace)
            for s in (ENABLE, ESTOP, RESET_FAULT)
        }
        self._parameter_clients: dict[str, AsyncParameterClient] = {}
        self._spool: SpoolParameters | None = None
        # what was seen when the last goal went out: its answer is what comes after
        self._goal_mark: tuple[int, np.ndarray | None] | None = None

    # ------------------------------------------------------------- spinning
    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``condition()`` holds or ``timeout`` [s] passes; returns whether it held."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(condition())

    def spin_for(self, duration: float) -> None:
        """Spin for ``duration`` [s], receiving whatever arrives."""
        self.spin_until(lambda: False, duration)

    def _store(self, topic: str, msg) -> None:
        self._latest[topic] = msg
        self._counts[topic] = self._counts.get(topic, 0) + 1
        if self._recorder is not None:
            self._recorder.add_message(topic, msg, self.now())

    def now(self) -> float:
        """The client node's clock [s] (ROS time: the clock the suite stamps its messages with)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------ recording
    def start_recording(self, goal_tip: Sequence[float] | np.ndarray | None = None) -> None:
        """Start recording time series of the tip, its errors, tensions and slack
        (:class:`TipRecord`).

        Parameters
        ----------
        goal_tip : array_like, shape (3,), optional
            The goal tip [m] active from now (e.g. the tip of a configuration goal already sent);
            tip goals sent with :meth:`send_tip_goal` are recorded with their send times.

        Raises
        ------
        ClientError
            Without ``tendon_names`` and no ``tendon_states`` seen yet (the tension columns need an
            order).
        """
        names = self.tendon_names
        if names is None:
            state = self._latest.get(TENDON_STATES.name)
            if state is None:
                raise ClientError(
                    "start_recording: no tendon_names given and no tendon_states seen yet"
                )
            names = tuple(state.name)
            self.tendon_names = names
        self._recorder = TipRecorder(self.now(), names)
        if goal_tip is not None:
            self.record_goal_tip(goal_tip)

    def record_goal_tip(
        self, goal_tip: Sequence[float] | np.ndarray, stamp: float | None = None
    ) -> None:
        """Record that ``goal_tip`` [m] is the goal tip from ``stamp`` [s, ROS time; default now]
        on."""
        if self._recorder is None:
            raise ClientError("record_goal_tip: not recording (start_recording first)")
        tip = _vector3("goal_tip", goal_tip)
        self._recorder.add("goal", self.now() if stamp is None else float(stamp), tip)

    def stop_recording(self) -> TipRecord:
        """Stop recording; the time series since :meth:`start_recording`.

        Raises
        ------
        ClientError
            Not recording.
        """
        if self._recorder is None:
            raise ClientError("stop_recording: not recording")
        record = self._recorder.record()
        self._recorder = None
        return record

    @property
    def recording(self) -> bool:
        """Whether a recording runs."""
        return self._recorder is not None

    def count(self, topic: Topic) -> int:
        """Messages received on ``topic`` since the client started (0 for a topic it does not
        subscribe)."""
        return self._counts.get(topic.name, 0)

    def wait_for_messages(self, topic: Topic, n: int = 1, timeout: float = 2.0) -> bool:
        """Spin until ``n`` more messages of ``topic`` arrived (counted from now), at most
        ``timeout`` [s]."""
        start = self.count(topic)
        return self.spin_until(lambda: self.count(topic) >= start + n, timeout)

    def wait_for_capture(self, after: float, timeout: float = 3.0) -> bool:
        """Spin until a ``tip_measured`` captured at or after ``after`` [s, ROS time] arrived;
        whether one did.

        The vision pipeline delivers a frame a while after its capture (camera latency, the fit's
        time on a loaded machine): the next message after an event may show the catheter before it.
        """

        def captured() -> bool:
            seen = self.tip_measured()
            return seen is not None and seen.stamp >= after

        return self.spin_until(captured, timeout)

    # ------------------------------------------------------------ the suite
    def wait_for_suite(
        self,
        timeout: float = 60.0,
        subscribers: Iterable[tuple[Topic, int]] | None = None,
        match_time: float = 1.0,
    ) -> None:
        """Wait until the suite is up: commander and drive seen, services ready, spool parameters
        read.

        Parameters
        ----------
        timeout : float
            At most this long [s].
        subscribers : iterable of (Topic, int), optional
            Least subscription count per topic (this client's own included).
            Default: one on ``configuration_goal`` (the commander) and one on
            ``tendon_command`` (the drive). A caller that records a bag asks
            for the recorder's too, so nothing of the run misses the bag.
        match_time : float
            Spin this long [s] once everything is seen: seen in the graph is
            not yet matched in DDS, and the first goal must not be lost.

        Raises
        ------
        ClientError
            Naming what was not seen within ``timeout``.
        """
        wanted = (
            list(subscribers)
            if subscribers is not None
            else [(CONFIGURATION_GOAL, 1), (TENDON_COMMAND, 1)]
        )
        parameters = [
            self._parameter_client(TENDON_DRIVE),
            self._parameter_client(CONFIGURATION_COMMAND),
        ]

        def missing() -> list[str]:
            out = [
                f"{n} subscriber(s) of {t.name}"
                for t, n in wanted
                if self.node.count_subscribers(t.name) < n
            ]
            if TENDON_STATES.name not in self._latest:
                out.append(f"{TENDON_STATES.name} from {TENDON_DRIVE}")
            out += [
                f"service {s.name_from_namespace}"
                for s, c in self._services.items()
                if not c.service_is_ready()
            ]
            out += [
                f"parameter services of {p.remote_node_name}"
                for p in parameters
                if not p.services_are_ready()
            ]
            return out

        if not self.spin_until(lambda: not missing(), timeout):
            raise ClientError(
                f"the suite in {self.namespace} did not come up within {timeout} s: no "
                f"{', '.join(missing())}"
            )
        self.spin_for(match_time)
        self.spool_parameters(refresh=True)

    def _call(self, service: Service, request, timeout: float) -> ServiceResult:
        client = self._services[service]
        if not self.spin_until(client.service_is_ready, timeout):
            raise ClientError(
                f"service {self.namespace}/{service.name_from_namespace} is not available"
            )
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout) or future.result() is None:
            raise ClientError(
                f"service {self.namespace}/{service.name_from_namespace} did not answer "
                f"in {timeout} s"
            )
        return ServiceResult(bool(future.result().success), future.result().message)

    def enable(self, on: bool = True, timeout: float = 10.0) -> ServiceResult:
        """Enable (``on``) or disable the drive's motors (``tendon_drive/enable``); the drive's
        answer."""
        return self._call(ENABLE, ENABLE.type.Request(data=bool(on)), timeout)

    def estop(self, timeout: float = 10.0) -> ServiceResult:
        """E-stop the drive: motors off, a fault latched until :meth:`reset_fault`
        (``tendon_drive/estop``)."""
        return self._call(ESTOP, ESTOP.type.Request(), timeout)

    def reset_fault(self, timeout: float = 10.0) -> ServiceResult:
        """Clear the drive's latched fault (``tendon_drive/reset_fault``); refused while a tension
        is over the limit."""
        return self._call(RESET_FAULT, RESET_FAULT.type.Request(), timeout)

    # ----------------------------------------------------------- parameters
    def _parameter_client(self, node: str) -> AsyncParameterClient:
        if node not in self._parameter_clients:
            # the standard parameter services of <ns>/<node> (rcl_interfaces/srv/GetParameters,
            # ...)
            remote = f"{self.namespace.rstrip('/')}/{node}"
            self._parameter_clients[node] = AsyncParameterClient(self.node, remote)
        return self._parameter_clients[node]

    def get_parameters(
        self, node: str, names: Iterable[str], timeout: float = 10.0
    ) -> dict[str, Any]:
        """Values of the parameters ``names`` of the suite's node ``node`` (None for an undeclared
        one).

        Raises
        ------
        ClientError
            The node's parameter services did not answer within ``timeout`` [s].
        """
        names = list(names)
        client = self._parameter_client(node)
        if not self.spin_until(client.services_are_ready, timeout):
            raise ClientError(f"no parameter services of {client.remote_node_name}")
        future = client.get_parameters(names)
        if not self.spin_until(future.done, timeout) or future.result() is None:
            raise ClientError(
                f"{client.remote_node_name} did not answer get_parameters in {timeout} s"
            )
        return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}

    def set_parameters(self, node: str, values: Mapping[str, Any], timeout: float = 10.0) -> None:
        """Set parameters of the suite's node ``node`` (each one on its own, as ``ros2 param
        set``).

        Raises
        ------
        ClientError
            The node refused one (with its reason) or did not answer within ``timeout`` [s].
        """
        client = self._parameter_client(node)
        if not self.spin_until(client.services_are_ready, timeout):
            raise ClientError(f"no parameter services of {client.remote_node_name}")
        future = client.set_parameters([Parameter(n, value=v) for n, v in values.items()])
        if not self.spin_until(future.done, timeout) or future.result() is None:
            raise ClientError(
                f"{client.remote_node_name} did not answer set_parameters in {timeout} s"
            )
        refused = [
            f"{n}: {r.reason}" for n, r in zip(values, future.result().results) if not r.successful
        ]
        if refused:
            raise ClientError(f"{client.remote_node_name} refused {'; '.join(refused)}")
        if node == TENDON_DRIVE and self._spool is not None:
            self._spool = None  # kp, kd are live: read them again when next needed

    def set_method(self, method: str | CommandMethod, timeout: float = 10.0) -> None:
        """The commander's inverse kinematics ``method`` (:class:`CommandMethod`); ClientError if
        refused."""
        self.set_parameters(CONFIGURATION_COMMAND, {"method": str(method)}, timeout)

    @contextlib.contextmanager
    def using(
        self,
        method: str | CommandMethod | None = None,
        feedback: str | FeedbackMode | None = None,
        timeout: float = 10.0,
    ) -> Iterator["CatheterClient"]:
        """The commander on ``method`` and/or ``feedback`` for a ``with`` block, its previous
        values after it.

        ::

            with client.using(method=CommandMethod.CONSTRAINED, feedback=FeedbackMode.NONE):
                ...  # may switch the feedback itself; the block's end restores both

        The previous values are read from ``configuration_command``'s parameters first (None: that
        one is left alone) and set back on exit, also when the block raises: the feedback first, so
        the loop opens before the method changes under it.

        Raises
        ------
        ValueError
            A ``feedback`` not of :class:`FeedbackMode`.
        ClientError
            The commander did not answer or refused a value.
        """
        names = [
            name
            for name, value in (("method", method), ("feedback", feedback))
            if value is not None
        ]
        previous = self.get_parameters(CONFIGURATION_COMMAND, names, timeout) if names else {}
        try:
            if method is not None:
                self.set_method(method, timeout)
            if feedback is not None:
                self.set_feedback(feedback, call_timeout=timeout)
            yield self
        finally:
            if "feedback" in previous:
                self.set_feedback(previous["feedback"], call_timeout=timeout)
            if "method" in previous:
                self.set_method(previous["method"], timeout)

    def set_feedback(
        self, mode: str | FeedbackMode, *, call_timeout: float = 10.0, **gains: float
    ) -> None:
        """Switch the commander's closed loop live: ``feedback`` = ``mode`` and its ``feedback_*``
        parameters.

        Parameters
        ----------
        mode : {"none", "configuration", "tip"}
            Open loop, on ``configuration_measured``, or on ``tip_measured``.
        call_timeout : float
            Per parameter call [s].
        **gains
            ``configuration_command`` parameters, with or without their ``feedback_`` prefix:
            ``gain`` [1/s], ``max_correction`` [1/m], ``max_rate`` [1/m/s], ``timeout`` [s],
            ``outlier_distance`` [m], ``outlier_curvature`` [1/m], ...

        The gains are set before the mode, so the loop closes with them.

        Raises
        ------
        ValueError
            A ``mode`` not of :class:`FeedbackMode`.
        ClientError
            The commander refused a value (with its reason) or did not answer.
        """
        if mode not in FEEDBACK_MODES:
            raise ValueError(f"mode: expected one of {', '.join(FEEDBACK_MODES)}, got {mode!r}")
        mode = str(mode)  # a FeedbackMode as the parameter's plain string
        values = {
            (k if k.startswith("feedback_") else f"feedback_{k}"): v for k, v in gains.items()
        }
        if values:
            self.set_parameters(CONFIGURATION_COMMAND, values, call_timeout)
        self.set_parameters(CONFIGURATION_COMMAND, {"feedback": mode}, call_timeout)

    def spool_parameters(self, refresh: bool = False, timeout: float = 10.0) -> SpoolParameters:
        """The running drive's spool and servo parameters, read from ``tendon_drive``'s parameters.

        Read once and kept; ``refresh`` reads them again (``kp``, ``kd`` are
        live parameters; :meth:`set_parameters` on the drive forgets them).
        Parameters the node does not have (``velocity_cutoff``) are the
        :class:`~catheter_control.drive.spool.SpoolParameters` defaults.

        Raises
        ------
        ClientError
            The drive did not answer, or does not declare the spool parameters
            (a backend without PD spool servos): pass a tolerance yourself then.
        """
        if self._spool is None or refresh:
            names = [spec.name for spec in SPOOL_SCHEMA]
            values = self.get_parameters(TENDON_DRIVE, names, timeout)
            absent = [n for n, v in values.items() if v is None]
            if absent:
                raise ClientError(
                    f"{self.namespace.rstrip('/')}/{TENDON_DRIVE} does not declare the spool "
                    f"parameters {', '.join(absent)} (a backend without spool servos?)"
                )
            try:
                self._spool = SpoolParameters(**values)
            except (TypeError, ValueError) as exc:
                raise ClientError(f"{TENDON_DRIVE}'s spool parameters: {exc}") from None
        return self._spool

    def settle_tolerance(
        self,
        tensions: Sequence[float] | np.ndarray | None = None,
        margin: float = 1.2,
        extra_tension: float = 0.0,
        counts: float = 5.0,
    ) -> float:
        """How far [m] a settled spool may be from its command: the running drive's servo error.

        :func:`catheter_control.drive.spool.settle_tolerance` (the PD servo's
        droop ``r^2 T / kp`` at ``margin * max(tensions) + extra_tension``, plus
        ``counts`` encoder counts) with ``r``, ``kp`` and the encoder of the
        drive that runs (:meth:`spool_parameters`), not of a default spool.

        Parameters
        ----------
        tensions : array_like, optional
            Tendon tensions [N] to hold. Default: the model-predicted tensions
            of the latest ``tendon_command`` (its ``effort``).
        margin : float
            Factor on the largest tension (the plant's tensions differ from the model's).
        extra_tension : float
            Tension [N] added to it (a plant the model does not describe, e.g. a rod under
            gravity).
        counts : float
            Encoder counts added for quantization and dither.

        Raises
        ------
        ClientError
            No tensions given and no command with efforts seen yet.
        """
        if tensions is None:
            command = self.latest_command()
            if command is None or not np.isfinite(command.effort).any():
                raise ClientError(
                    "settle_tolerance: no tendon_command with model tensions seen; pass tensions"
                )
            tensions = command.effort
        return settle_tolerance(self.spool_parameters(), tensions, margin, extra_tension, counts)

    # -------------------------------------------------------------- goals
    def send_goal(
        self, configuration: Sequence[float] | np.ndarray, timeout: float = 10.0
    ) -> None:
        """Publish ``configuration`` on ``configuration_goal`` once the commander subscribes.

        Parameters
        ----------
        configuration : array_like, shape (3m,)
            ``[kappa_x 1/m, kappa_z 1/m, axial_strain]`` per section, proximal to distal.
        timeout : float
            Wait at most this long [s] for a subscriber.

        Raises
        ------
        ClientError
            Nobody subscribes ``configuration_goal`` within ``timeout``.
        """
        if not self.spin_until(lambda: self._goal_pub.get_subscription_count() > 0, timeout):
            raise ClientError(
                f"no subscriber of {self.namespace.rstrip('/')}/{CONFIGURATION_GOAL.name} "
                f"within {timeout} s (is configuration_command running?)"
            )
        previous = self.latest_command()
        self._goal_mark = (
            self.count(PREDICTED_CONFIGURATION),
            None if previous is None else previous.position,
        )
        self._goal_pub.publish(configuration_message(np.asarray(configuration, dtype=float)))

    def send_tip_goal(
        self,
        position: Sequence[float] | np.ndarray,
        tangent: Sequence[float] | np.ndarray | None = None,
        timeout: float = 10.0,
    ) -> None:
        """Publish a task-space goal on ``tip_goal`` (PoseStamped in ``catheter_base``) once the
        commander subscribes.

        Parameters
        ----------
        position : array_like, shape (3,)
            Goal tip position [m] in ``catheter_base``.
        tangent : array_like, shape (3,), optional
            Goal tip tangent (any length > 0); the pose's y axis. The commander weighs it with its
            ``tip_tangent_weight`` [m/rad]. None: the identity orientation (tangent ``+y``, the
            straight catheter's), which a commander with ``tip_tangent_weight`` 0 ignores.
        timeout : float
            Wait at most this long [s] for a subscriber.

        While recording, the goal tip is recorded with its stamp.

        Raises
        ------
        ValueError
            ``position`` or ``tangent`` not 3 finite values, or a zero tangent.
        ClientError
            Nobody subscribes ``tip_goal`` within ``timeout``.
        """
        p = _vector3("position", position)
        rotation = np.eye(3)
        if tangent is not None:
            t = _vector3("tangent", tangent)
            if np.linalg.norm(t) < 1e-12:
                raise ValueError("tangent: expected a non-zero direction, got a zero vector")
            rotation = tangent_frame(t)
        if not self.spin_until(lambda: self._tip_goal_pub.get_subscription_count() > 0, timeout):
            raise ClientError(
                f"no subscriber of {self.namespace.rstrip('/')}/{TIP_GOAL.name} "
                f"within {timeout} s (is configuration_command running?)"
            )
        previous = self.latest_command()
        self._goal_mark = (
            self.count(PREDICTED_CONFIGURATION),
            None if previous is None else previous.position,
        )
        stamp = self.node.get_clock().now()
        if self._recorder is not None:
            self._recorder.add("goal", stamp.nanoseconds * 1e-9, p)
        self._tip_goal_pub.publish(pose_message(p, rotation, BASE_FRAME, stamp.to_msg()))

    def wait_for_command(self, timeout: float = 10.0, fresh_timeout: float = 2.0) -> TendonReading:
        """Wait for the commander's answer to the last :meth:`send_goal`; returns its
        ``tendon_command``.

        The answer is a new ``predicted_configuration``, then a command that
        differs from the one before the goal (the commander re-publishes the
        current command at its ``command_rate``). A goal whose command equals
        the previous one waits ``fresh_timeout`` [s] for that, harmlessly.

        Raises
        ------
        ClientError
            No goal sent, or no prediction within ``timeout`` [s] (the goal was refused: see the
            commander's log).
        """
        if self._goal_mark is None:
            raise ClientError("wait_for_command: no goal sent")
        before, previous = self._goal_mark
        if not self.spin_until(lambda: self.count(PREDICTED_CONFIGURATION) > before, timeout):
            raise ClientError(
                f"no {PREDICTED_CONFIGURATION.name} for the goal within {timeout} s "
                f"(refused? see {CONFIGURATION_COMMAND}'s log)"
            )

        def fresh() -> bool:
            latest = self.latest_command()
            return latest is not None and (
                previous is None
                or latest.position.shape != previous.shape
                or np.abs(latest.position - previous).max() > 1e-12
            )

        self.spin_until(fresh, fresh_timeout)
        command = self.latest_command()
        if command is None:
            raise ClientError(f"no {TENDON_COMMAND.name} seen")
        return command

    def wait_until_settled(
        self,
        timeout: float = 15.0,
        tolerance: float | None = None,
        velocity_tolerance: float = SETTLED_VELOCITY,
    ) -> bool:
        """Spin until the spools have settled on the latest command; returns whether they did in
        time.

        Settled: every encoder displacement within ``tolerance`` of the latest
        ``tendon_command`` and every spool velocity below ``velocity_tolerance``.

        Parameters
        ----------
        timeout : float
            At most this long [s].
        tolerance : float, optional
            Position tolerance [m]. Default: :meth:`settle_tolerance` of the
            command's model tensions, from the running drive's spool parameters.
        velocity_tolerance : float
            Velocity tolerance [m/s].
        """
        if tolerance is None:
            self.spin_until(lambda: self.latest_command() is not None, timeout)
            tolerance = self.settle_tolerance()

        def settled() -> bool:
            command = self.latest_command()
            state = None if command is None else self.tendon_states(command.names)
            if state is None:
                return False
            return bool(
                np.abs(state.position - command.position).max() <= tolerance
                and np.abs(state.velocity).max() < velocity_tolerance
            )

        return self.spin_until(settled, timeout)

    # ---------------------------------------------------------------- close
    def close(self) -> None:
        """Destroy the node; shut down the executor and context if the client made them."""
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        if self._own_executor:
            self.executor.shutdown()
        if self._own_context:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "CatheterClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
