"""The latest of every stream the suite publishes, as :class:`CatheterClient` returns it.

:class:`SuiteReadings` holds the reading accessors of
:class:`~catheter_control.ros.client.CatheterClient` (which inherits them): the tendon arrays
of ``tendon_command``, ``tendon_states`` and ``slack`` in the client's tendon order, the
configurations, the fitted and true backbones and tips, the tracking error, and
:meth:`SuiteReadings.average` over a window. Each reads the latest message the client kept
(``None`` before one); only :meth:`~SuiteReadings.average` spins. :class:`ClientError`, the
client's one error, is defined here for them and importable from
:mod:`catheter_control.ros.client` as before.
"""

from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from catheter_control.ros.conversions import configuration_from_message, path_from_message
from catheter_control.ros.interface import (
    CONFIGURATION_ESTIMATE,
    CONFIGURATION_MEASURED,
    CONFIGURATION_REFERENCE,
    PREDICTED_CONFIGURATION,
    SHAPE_PATH,
    SIM_TRUE_SHAPE,
    SLACK,
    TENDON_COMMAND,
    TENDON_STATES,
    TIP_MEASURED,
    TRACKING_ERROR,
    Topic,
)
from catheter_control.ros.readings import Averages, TendonReading, TipPose
from catheter_control.ros.tip_record import stamp_seconds


class ClientError(RuntimeError):
    """The suite did not do what the client asked: not up, refused, no answer in time."""


class SuiteReadings:
    """The reading accessors of :class:`~catheter_control.ros.client.CatheterClient` (a mixin).

    They need of the class they are mixed into: ``_latest`` (topic name to its latest
    message), ``tendon_names`` (the order of the tendon arrays, or None), ``executor`` (spun by
    :meth:`average`) and ``count(topic)`` (messages received on ``topic``).
    """

    _latest: dict[str, Any]
    tendon_names: tuple[str, ...] | None

    # ------------------------------------------------------------- readings
    def _tendons(self, topic: Topic, names: Sequence[str] | None) -> TendonReading | None:
        msg = self._latest.get(topic.name)
        if msg is None:
            return None
        names = tuple(names or self.tendon_names or msg.name)
        index = {n: i for i, n in enumerate(msg.name)}
        missing = [n for n in names if n not in index]
        if missing:
            raise ClientError(
                f"{topic.name}: no tendons {', '.join(missing)} (it has {', '.join(msg.name)})"
            )

        def field(values) -> np.ndarray:
            return np.array(
                [values[index[n]] if len(values) == len(msg.name) else np.nan for n in names],
                dtype=float,
            )

        return TendonReading(names, field(msg.position), field(msg.velocity), field(msg.effort))

    def latest_command(self, names: Sequence[str] | None = None) -> TendonReading | None:
        """The latest ``tendon_command``: displacements [m], model-predicted tensions [N]; None
        before one."""
        return self._tendons(TENDON_COMMAND, names)

    def tendon_states(self, names: Sequence[str] | None = None) -> TendonReading | None:
        """The latest ``tendon_states``: encoder displacements [m], velocities [m/s], tensions [N];
        None before one."""
        return self._tendons(TENDON_STATES, names)

    def slack(self, names: Sequence[str] | None = None) -> TendonReading | None:
        """The latest ``slack``: slack displacements [m] (eq. 7), estimated tensions [N]; None
        before one."""
        return self._tendons(SLACK, names)

    def _configuration(self, topic: Topic) -> np.ndarray | None:
        msg = self._latest.get(topic.name)
        return None if msg is None else configuration_from_message(msg, len(msg.data) // 3)

    def latest_estimate(self) -> np.ndarray | None:
        """The slack estimator's latest configuration (``configuration_estimate``); None before
        one."""
        return self._configuration(CONFIGURATION_ESTIMATE)

    def predicted_configuration(self) -> np.ndarray | None:
        """The configuration the current command produces under the slack-aware model; None before
        one.

        Transient local: the commander's current prediction arrives as soon as the client matches
        it.
        """
        return self._configuration(PREDICTED_CONFIGURATION)

    def measured_configuration(self) -> np.ndarray | None:
        """The vision-measured configuration (``configuration_measured``; NaN: not observable);
        None before one."""
        msg = self._latest.get(CONFIGURATION_MEASURED.name)
        return (
            None if msg is None else np.asarray(msg.data, dtype=float)
        )  # NaN is its content: no finite check

    def shape_path(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The latest fitted backbone (``shape/path``): points (N, 3) [m], frames (N, 3, 3); None
        before one."""
        msg = self._latest.get(SHAPE_PATH.name)
        return (
            None if msg is None or len(msg.poses) < 2 else path_from_message(msg, SHAPE_PATH.name)
        )

    def vision_tip(self) -> np.ndarray | None:
        """The tip the vision system saw [m] in ``catheter_base`` (last pose of ``shape/path``);
        None before one."""
        msg = self._latest.get(SHAPE_PATH.name)
        if msg is None or not msg.poses:
            return None
        p = msg.poses[-1].pose.position
        return np.array([p.x, p.y, p.z])

    def configuration_reference(self) -> np.ndarray | None:
        """The configuration the commander sent to its inverse (``configuration_reference``: goal
        after the
        task-space solve and the closed-loop correction); None before one. Transient local."""
        return self._configuration(CONFIGURATION_REFERENCE)

    def tip_measured(self) -> TipPose | None:
        """The latest ``tip_measured`` (the shape node's fitted tip, stamped with the capture
        time); None before one."""
        msg = self._latest.get(TIP_MEASURED.name)
        if msg is None:
            return None
        p, o = msg.pose.position, msg.pose.orientation
        tangent = (
            Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()[:, 1]
            if (o.x, o.y, o.z, o.w) != (0, 0, 0, 0)
            else np.full(3, np.nan)
        )
        return TipPose(np.array([p.x, p.y, p.z]), tangent, stamp_seconds(msg.header, float("nan")))

    def tracking_error(self) -> np.ndarray | None:
        """The latest ``tracking_error``: measured tip minus goal tip [m] in ``catheter_base``;
        None before one."""
        msg = self._latest.get(TRACKING_ERROR.name)
        return None if msg is None else np.array([msg.vector.x, msg.vector.y, msg.vector.z])

    def true_shape(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The simulated plant's true backbone (``sim/true_shape``): points (N, 3) [m], frames (N,
        3, 3).

        None before one.
        """
        msg = self._latest.get(SIM_TRUE_SHAPE.name)
        return (
            None
            if msg is None or len(msg.poses) < 2
            else path_from_message(msg, SIM_TRUE_SHAPE.name)
        )

    def true_tip(self) -> np.ndarray | None:
        """The simulated plant's true tip [m] (last pose of ``sim/true_shape``); None before
        one."""
        msg = self._latest.get(SIM_TRUE_SHAPE.name)
        if msg is None or not msg.poses:
            return None
        p = msg.poses[-1].pose.position
        return np.array([p.x, p.y, p.z])

    def average(
        self, window: float = 0.3, grace: float = 2.0, names: Sequence[str] | None = None
    ) -> Averages:
        """Average every stream over the next ``window`` [s].

        A loaded machine can starve a node for a while: the window is
        extended by up to ``grace`` [s] until ``tendon_states``,
        ``configuration_estimate`` and ``slack`` each gave a sample. The vision
        streams are averaged when they come (a cloud may not be fittable).

        Raises
        ------
        ClientError
            Naming the streams that gave no sample.
        """
        streams = (
            TENDON_STATES,
            CONFIGURATION_ESTIMATE,
            SLACK,
            CONFIGURATION_MEASURED,
            SHAPE_PATH,
        )
        needed = (TENDON_STATES, CONFIGURATION_ESTIMATE, SLACK)
        samples: dict[str, list] = {t.name: [] for t in streams}
        seen = {t.name: self.count(t) for t in streams}
        readers = {
            TENDON_STATES.name: lambda: self.tendon_states(names),
            CONFIGURATION_ESTIMATE.name: self.latest_estimate,
            SLACK.name: lambda: self.slack(names),
            CONFIGURATION_MEASURED.name: self.measured_configuration,
            SHAPE_PATH.name: self.vision_tip,
        }
        end = time.monotonic() + window
        while time.monotonic() < end or (
            not all(samples[t.name] for t in needed) and time.monotonic() < end + grace
        ):
            self.executor.spin_once(timeout_sec=0.01)
            for t in streams:
                if self.count(t) > seen[t.name]:
                    seen[t.name] = self.count(t)
                    value = readers[t.name]()
                    if value is not None:
                        samples[t.name].append(value)
        missing = [t.name for t in needed if not samples[t.name]]
        if missing:
            raise ClientError(
                f"no {', '.join(missing)} in the averaging window ({window} s + {grace} s)"
            )

        def mean(values: list) -> np.ndarray | None:
            return np.mean(values, axis=0) if values else None

        states = samples[TENDON_STATES.name]
        return Averages(
            positions=mean([s.position for s in states]),
            tensions=mean([s.effort for s in states]),
            estimate=mean(samples[CONFIGURATION_ESTIMATE.name]),
            slack=mean([s.position for s in samples[SLACK.name]]),
            measured_configuration=mean(samples[CONFIGURATION_MEASURED.name]),
            vision_tip=mean(samples[SHAPE_PATH.name]),
            samples={k: len(v) for k, v in samples.items()},
        )
