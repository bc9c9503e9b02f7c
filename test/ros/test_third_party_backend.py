"""A drive backend from another distribution: registered by entry point, run by tendon_drive, no
project file touched.

The test writes a throw-away distribution (a package and its ``.dist-info``
with an ``entry_points.txt``) into a temporary folder on ``sys.path``, as
``pip install`` of a lab's own driver would, and runs the node on it.
"""

from __future__ import annotations

import importlib
import sys
import textwrap

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from catheter_control.drive import ENTRY_POINT_GROUP, available_backends
from catheter_control.nodes.tendon_drive import TendonDrive
from catheter_control.ros.interface import (
    SENSOR_QOS,
    SIM_TRUE_SHAPE,
    TENDON_COMMAND,
    TENDON_STATES,
)


BACKEND = '''
"""A lab's drive: ideal position servos, tension from a spring per tendon.

(A stand-in for real hardware.)"""
import numpy as np
from catheter_control.drive import DriveState, TendonDriveBackend
from catheter_control.model.schema import ParameterSet, ParameterSpec


class LabDrive(TendonDriveBackend):
    def __init__(self, names, port, stiffness):
        self._names, self.port, self.stiffness = tuple(names), port, stiffness
        self._y = np.zeros(len(names))
        self._on = False
        self.time = 0.0

    @classmethod
    def parameter_sets(cls, model):
        specs = (
            ParameterSpec("port", "string", "serial port of the drive"),
            ParameterSpec("stiffness", "double", "tendon spring", "N/m", 0.0, 1e6,
                          read_only=False),
        )
        return (ParameterSet("lab", specs, {"port": "/dev/null", "stiffness": 500.0}),)

    @classmethod
    def from_parameters(cls, model, values):
        return cls(model.tendon_names, values["lab"]["port"], values["lab"]["stiffness"])

    tendon_names = property(lambda self: self._names)
    enabled = property(lambda self: self._on)

    def enable(self):
        self._on = True

    def disable(self):
        self._on = False

    def write_setpoints(self, positions_m):
        positions_m = np.asarray(positions_m, dtype=float)
        if positions_m.shape != self._y.shape or not np.isfinite(positions_m).all():
            raise ValueError("positions_m: expected finite set-points, one per tendon")
        if self._on:
            self._y = positions_m.copy()

    def read(self):
        n = len(self._names)
        tension = self.stiffness * np.maximum(self._y, 0)
        return DriveState(self.time, self._y.copy(), np.zeros(n), tension, np.zeros(n))

    def advance(self, duration_s):
        self.time += duration_s

    def close(self):
        self._on = False

    def status_values(self):
        return {"port": self.port}
'''


@pytest.fixture
def lab_distribution(tmp_path):
    (tmp_path / "lab_drive").mkdir()
    (tmp_path / "lab_drive" / "__init__.py").write_text(textwrap.dedent(BACKEND))
    info = tmp_path / "lab_drive-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-drive\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nlab = lab_drive:LabDrive\n")
    sys.path.insert(0, str(tmp_path))
    importlib.invalidate_caches()
    yield
    sys.path.remove(str(tmp_path))
    sys.modules.pop("lab_drive", None)
    importlib.invalidate_caches()


def test_the_registry_finds_both_the_built_in_and_the_third_party_backend(lab_distribution):
    assert {"sim", "lab"} <= set(available_backends())


def test_tendon_drive_runs_on_a_third_party_backend(lab_distribution, harness):
    node = harness.add(
        TendonDrive(
            context=harness.context,
            parameter_overrides=[
                Parameter("backend", value="lab"),
                Parameter("lab.port", value="/dev/ttyUSB0"),
                Parameter("max_setpoint_speed", value=0.0),
            ],
        )
    )
    assert type(node.backend).__name__ == "LabDrive" and node.backend.port == "/dev/ttyUSB0"
    # its parameters are declared on the node like the node's own, and the live one is live
    assert node.get_parameter("lab.port").value == "/dev/ttyUSB0"
    probe = harness.node("probe")
    command = probe.create_publisher(JointState, TENDON_COMMAND.name, TENDON_COMMAND.qos)
    states, shapes = [], []
    probe.create_subscription(JointState, TENDON_STATES.name, states.append, SENSOR_QOS)
    probe.create_subscription(SIM_TRUE_SHAPE.type, SIM_TRUE_SHAPE.name, shapes.append, SENSOR_QOS)
    assert harness.spin_until(lambda: command.get_subscription_count() > 0)
    target = [0.001, 0.002, 0.0, 0.003]
    command.publish(JointState(name=list(node.model.tendon_names), position=target))
    assert harness.spin_until(
        lambda: states and np.allclose(states[-1].position, target, atol=1e-12)
    )
    assert states[-1].effort == pytest.approx([0.5, 1.0, 0.0, 1.5])
    assert dict(node.status.values)["mode"] == "enabled"
    assert node.diagnostics.values["port"] == "/dev/ttyUSB0"
    assert not shapes  # no ground truth from hardware: sim/true_shape stays silent
    # a live parameter the backend declares but does not apply (no set_parameters) is refused, not
    # ignored
    result = node.set_parameters([Parameter("lab.stiffness", value=100.0)])[0]
    assert (
        not result.successful
        and "lab.stiffness" in result.reason
        and node.backend.stiffness == 500.0
    )


def test_an_unknown_backend_names_the_installed_ones(lab_distribution, harness):
    from catheter_control.ros.parameters import ParameterError

    with pytest.raises(ParameterError, match="backend: expected one of .*lab.*sim"):
        TendonDrive(
            context=harness.context, parameter_overrides=[Parameter("backend", value="ethercat")]
        )
