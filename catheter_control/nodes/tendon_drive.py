"""``tendon_drive``: the tendon spools — PD position servos with torque-sensing shafts (paper §IV-A).

Subscribes ``tendon_command`` (sensor_msgs/JointState, by tendon name),
publishes ``tendon_states`` (position [m] from the encoders, velocity [m/s],
effort = tension [N] from the torque sensors) at ``publish_rate`` and, as the
simulated vision system, ``vision/points`` (PointCloud2 ``x, y, z, marker``
in ``catheter_base``) at ``camera_rate``. Services ``~/enable``
(std_srvs/SetBool), ``~/estop`` and ``~/reset_fault`` (std_srvs/Trigger).

The ``sim`` backend (default, and the only one shipped) integrates the spools
in simulated time with a fixed step of ``1/servo_rate``; each publish tick
integrates the time that passed on the node's clock since the last (at most
``MAX_TICK``), so simulated time keeps up with the clock; nothing sleeps in the physics. The safety
logic (limits, hard tension limit, watchdog, e-stop) is the backend-independent
:class:`~catheter_control.drive.supervisor.DriveSupervisor`. The simulated
catheter is ``plant``: ``linear`` (the paper's slack-aware beam model) or
``cosserat`` (a Cosserat rod, :mod:`catheter_control.sim.cosserat`, solved at
``plant_rate`` under ``plant_gravity`` with the ``rod.*`` parameters; the
camera then sees the rod's own backbone).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import SetBool, Trigger

from catheter_control.drive.sim import SimDriveBackend
from catheter_control.drive.supervisor import DriveSupervisor
from catheter_control.nodes.common import (
    ACCEPT,
    COMMAND_QOS,
    SENSOR_QOS,
    Diagnostics,
    ParameterError,
    declare,
    declare_catheter,
    declare_rod,
    descriptor,
    displacements_from_joint_state,
    point_cloud_message,
    reject,
    run,
)
from catheter_control.sim.camera import SimulatedCamera
from catheter_control.sim.catheter import LinearCatheter
from catheter_control.sim.cosserat import CosseratCatheter
from catheter_control.sim.spool import SpoolParameters

BACKENDS = ("sim",)
PLANTS = ("linear", "cosserat")
#: Longest stretch of simulated time one tick integrates [s] (after a stall the sim does not race to catch up).
MAX_TICK = 0.05
_LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR"}


class TendonDrive(Node):
    """Tendon drive node (architecture.md §4)."""

    def __init__(self, **kwargs) -> None:
        # kwargs go to Node (context, namespace, parameter_overrides): tests run nodes in-process
        super().__init__("tendon_drive", **kwargs)
        self.model = declare_catheter(self)
        n = self.model.n_tendons
        ro = {"read_only": True}
        backend = declare(self, "backend", "sim", descriptor(f"drive backend: {' | '.join(BACKENDS)}", **ro))
        if backend not in BACKENDS:
            raise ParameterError(f"backend: expected one of {', '.join(BACKENDS)} (no hardware driver is installed), "
                                 f"got {backend!r}")
        d = SpoolParameters()
        spool = {
            "servo_rate": declare(self, "servo_rate", d.servo_rate, descriptor("PD servo rate [Hz]", **ro,
                                                                                 floating=(10.0, 1e5))),
            "spool_radius": declare(self, "spool_radius", d.spool_radius, descriptor("spool radius [m]", **ro)),
            "rotor_inertia": declare(self, "rotor_inertia", d.rotor_inertia, descriptor(
                "rotor inertia reflected at the spool [kg m^2]", **ro)),
            "viscous_friction": declare(self, "viscous_friction", d.viscous_friction, descriptor(
                "viscous friction [N m s/rad]", **ro)),
            "torque_limit": declare(self, "torque_limit", d.torque_limit, descriptor("motor torque limit [N m]", **ro)),
            "encoder_counts_per_rev": declare(self, "encoder_counts_per_rev", d.encoder_counts_per_rev, descriptor(
                "encoder resolution [counts/rev]", **ro, integer=(1, 1 << 30))),
            "kp": declare(self, "kp", d.kp, descriptor("PD proportional gain [N m/rad]", floating=(0.0, 1e4))),
            "kd": declare(self, "kd", d.kd, descriptor("PD derivative gain [N m s/rad]", floating=(0.0, 1e3))),
        }
        self.publish_rate = declare(self, "publish_rate", 250.0, descriptor("tendon_states rate [Hz]",
                                                                             floating=(1.0, 1e4)))
        camera_rate = declare(self, "camera_rate", 30.0, descriptor(
            "vision/points rate of the simulated camera [Hz]; 0 = off", floating=(0.0, 1e3)))
        noise = declare(self, "torque_sensor_noise", 0.01, descriptor("torque sensor noise, std [N]", **ro))
        bias = declare(self, "torque_sensor_bias", 0.0, descriptor("torque sensor bias [N]", **ro))
        seed = declare(self, "seed", 0, descriptor("seed of the simulated sensor noise", **ro))
        camera_noise = declare(self, "camera_noise", 0.2e-3, descriptor("simulated camera point noise, std [m]", **ro))
        limits = {
            "displacement_lower_limit": declare(self, "displacement_lower_limit", -0.005, descriptor(
                "lowest commanded tendon displacement [m] (negative = paid out)")),
            "displacement_upper_limit": declare(self, "displacement_upper_limit", 0.02, descriptor(
                "highest commanded tendon displacement [m]")),
            "tension_limit": declare(self, "tension_limit", 20.0, descriptor(
                "hard tension limit [N]: a measured tension beyond it faults the drive")),
            "command_timeout": declare(self, "command_timeout", 0.5, descriptor(
                "no tendon_command for this long [s] -> hold position and report; 0 = no watchdog")),
            "max_setpoint_speed": declare(self, "max_setpoint_speed", 0.05, descriptor(
                "largest set-point speed [m/s], also after enable/reset; 0 = commands apply at once")),
        }
        enable = declare(self, "enable_on_start", True, descriptor("enable the drive at start", **ro))
        plant = declare(self, "plant", "linear", descriptor(f"simulated catheter: {' | '.join(PLANTS)}", **ro))
        plant_rate = declare(self, "plant_rate", 100.0, descriptor(
            "Cosserat plant: rod solves per second [Hz] (tangent compliance in between)", **ro,
            floating=(1.0, 1e5)))
        gravity = declare(self, "plant_gravity", [0.0, 0.0, -9.81], descriptor(
            "Cosserat plant: gravitational acceleration in catheter_base [m/s^2]", **ro))
        if plant not in PLANTS:
            raise ParameterError(f"plant: expected one of {', '.join(PLANTS)}, got {plant!r}")
        if len(gravity) != 3 or not all(math.isfinite(g) for g in gravity):
            raise ParameterError(f"plant_gravity: expected 3 finite values [m/s^2], got {list(gravity)}")
        try:
            if plant == "cosserat":
                catheter = CosseratCatheter(self.model, declare_rod(self, self.model), gravity=list(gravity),
                                            solve_every=max(1, round(spool["servo_rate"] / plant_rate)))
            else:
                catheter = LinearCatheter(self.model)
            self.backend = SimDriveBackend(catheter, SpoolParameters(**spool), noise, bias, seed)
            self.supervisor = DriveSupervisor(self.backend, *self._limit_vectors(limits),
                                              max_speed=self._speed(limits["max_setpoint_speed"]))
            self.camera = SimulatedCamera(self.model, noise_std=camera_noise, seed=seed + 1)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.limits = limits
        self.names = list(self.model.tendon_names)
        self.status = None
        self.rejected = 0
        self._last_tick: float | None = None

        self.states_pub = self.create_publisher(JointState, "tendon_states", SENSOR_QOS)
        self.points_pub = self.create_publisher(PointCloud2, "vision/points", SENSOR_QOS)
        self.create_subscription(JointState, "tendon_command", self.on_command, COMMAND_QOS)
        self.create_service(SetBool, "~/enable", self.on_enable)
        self.create_service(Trigger, "~/estop", self.on_estop)
        self.create_service(Trigger, "~/reset_fault", self.on_reset_fault)
        self.diagnostics = Diagnostics(self)
        self.add_on_set_parameters_callback(self.on_parameters)
        if enable:
            self.supervisor.enable()
        self.tick_timer = self.create_timer(1.0 / self.publish_rate, self.on_tick)
        self.camera_timer = self.create_timer(1.0 / camera_rate, self.on_camera) if camera_rate > 0 else None
        self.achieved_rate = 0.0

    # ------------------------------------------------------------- callbacks
    def on_command(self, msg: JointState) -> None:
        try:
            positions = displacements_from_joint_state(msg, self.names)
            report = self.supervisor.command(positions, self._now())
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"tendon_command refused, set-point kept: {exc}", throttle_duration_sec=1.0)
            self.diagnostics.set("WARN", f"tendon_command refused: {exc}", {"rejected_commands": self.rejected})
            return
        if report.clipped:
            self.get_logger().warning(f"tendon_command clipped to the displacement limits: {', '.join(report.clipped)}",
                                      throttle_duration_sec=1.0)

    def on_tick(self) -> None:
        try:
            self._tick()
        except Exception as exc:  # noqa: BLE001 - whatever broke, the motors must not run unsupervised
            self.supervisor.estop()
            self.get_logger().error(f"drive tick failed, e-stopped: {exc!r}", throttle_duration_sec=1.0)
            self.diagnostics.set("ERROR", f"drive tick failed, e-stopped: {exc!r}")

    def _tick(self) -> None:
        # Simulated time follows the node's clock in fixed servo steps (the backend carries the
        # remainder), so a late tick integrates the time that passed; a stall is not caught up on.
        now = self._now()
        elapsed = 1.0 / self.publish_rate if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        if elapsed > 0:  # the rate actually achieved, smoothed over ~50 ticks (a loaded machine falls behind)
            self.achieved_rate += 0.02 * (1.0 / elapsed - self.achieved_rate)
        self.backend.advance(min(max(elapsed, 0.0), MAX_TICK))
        status = self.supervisor.update(now)
        self.status = status
        drive = status.drive
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = self.names
        msg.position = drive.positions.tolist()
        msg.velocity = drive.velocities.tolist()
        msg.effort = drive.tensions.tolist()
        self.states_pub.publish(msg)
        values = dict(status.values)
        values["rejected_commands"] = self.rejected
        values["simulated_time"] = drive.stamp
        values["publish_rate_achieved_hz"] = self.achieved_rate
        self.diagnostics.set(_LEVEL_NAMES[int(status.level)], status.message, values)

    def on_camera(self) -> None:
        state = self.backend.catheter_state()
        xyz, marker = self.camera.points(state.configuration, curve=state.curve)
        self.points_pub.publish(point_cloud_message(xyz, marker, "catheter_base", self.get_clock().now().to_msg()))

    def on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            response.success = bool(self.supervisor.enable())
        else:
            self.supervisor.disable()
            response.success = True
        response.message = self.supervisor.message
        return response

    def on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.supervisor.estop()
        self.get_logger().error("e-stop: drive disabled, fault latched until ~/reset_fault")
        response.success, response.message = True, self.supervisor.message
        return response

    def on_reset_fault(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = bool(self.supervisor.reset_fault())
        response.message = self.supervisor.message
        return response

    def on_parameters(self, parameters):
        values = {p.name: p.value for p in parameters}
        limits = {**self.limits, **{k: values[k] for k in self.limits if k in values}}
        p = self.backend.spool_parameters
        try:
            # validate everything before anything changes: a refused set leaves the drive as it was
            gains = dataclasses.replace(p, kp=values.get("kp", p.kp), kd=values.get("kd", p.kd))
            rates = {k: values[k] for k in ("publish_rate", "camera_rate") if k in values}
            if rates.get("publish_rate", 1.0) <= 0 or rates.get("camera_rate", 0.0) < 0:
                raise ValueError(f"rates: expected publish_rate > 0 and camera_rate >= 0 [Hz], got {rates}")
            if limits != self.limits:
                self.supervisor.set_limits(*self._limit_vectors(limits))
                self.supervisor.set_max_speed(self._speed(limits["max_setpoint_speed"]))
                self.limits = limits
        except (ValueError, TypeError) as exc:
            return reject(str(exc))
        if gains != p:
            self.backend.set_servo_gains(gains.kp, gains.kd)
        if "publish_rate" in rates:
            self.publish_rate = rates["publish_rate"]
            self.destroy_timer(self.tick_timer)
            self.tick_timer = self.create_timer(1.0 / self.publish_rate, self.on_tick)
        if "camera_rate" in rates:
            if self.camera_timer is not None:
                self.destroy_timer(self.camera_timer)
            rate = rates["camera_rate"]
            self.camera_timer = self.create_timer(1.0 / rate, self.on_camera) if rate > 0 else None
        return ACCEPT

    def destroy_node(self) -> None:
        """Motors off and the backend closed before the node goes: nothing runs unsupervised."""
        self.supervisor.disable()
        self.backend.close()
        super().destroy_node()

    # --------------------------------------------------------------- helpers
    def _limit_vectors(self, limits: dict) -> tuple:
        n = self.model.n_tendons
        timeout = limits["command_timeout"]
        return (np.full(n, limits["displacement_lower_limit"]), np.full(n, limits["displacement_upper_limit"]),
                limits["tension_limit"], math.inf if timeout == 0 else timeout)

    @staticmethod
    def _speed(value: float) -> float:
        return math.inf if value == 0 else value

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9


def main(args=None) -> int:
    return run(TendonDrive, "tendon_drive", args)


if __name__ == "__main__":
    raise SystemExit(main())
