"""Synthetic recovery through the real suite (issue 11 §3): identify a catheter unlike the nominal
one from its bag.

Run as ``python benchmarks/identify_suite.py`` (``make bench-identify-suite``, ~90 s): the
simulated drive's plant is the default catheter with the articulating sections' bending stiffness
x1.3 / x0.7, four tendon locations moved by 0.3-0.5 mm and encoder zero errors of -1..1 mm; every
other node and the commands use the nominal catheter. ``catheter_demo --scenario excite`` records
60 random taut commands through the suite (camera noise 0.2 mm, 5 % outliers), and the
identification from the nominal start is compared with the truth.
"""

import glob
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml
from catheter_control.model import default_parameters
from catheter_control.identify.data import read_bag
from catheter_control.identify.fit import FitOptions, Registration, identify
from catheter_control.identify.report import error_table

v = default_parameters().to_ros_parameters()
kb = list(v["section_bending_stiffness"])
v["section_bending_stiffness"] = [kb[0], kb[1] * 1.3, kb[2] * 0.7]
lx, lz = list(v["tendon_locations_x"]), list(v["tendon_locations_z"])
lx[0] += 0.5e-3
lz[1] -= 0.5e-3
lx[2] -= 0.3e-3
lz[3] += 0.4e-3
v["tendon_locations_x"], v["tendon_locations_z"] = lx, lz
offsets = [1.0e-3, -0.8e-3, 0.6e-3, -1.0e-3]
work = Path(tempfile.mkdtemp(prefix="identify_suite_"))
plant = work / "true.yaml"
v["tendon_zero_offsets"] = offsets  # the plant's tendons sit at the encoder reading minus these
plant.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"catheter": v}}}, sort_keys=False))
env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
env.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
subprocess.run(
    [
        sys.executable,
        "-m",
        "catheter_control.tools.demo",
        "--scenario",
        "excite",
        "--samples",
        "60",
        "--seed",
        "5",
        "--plant-params",
        str(plant),
        "--record-topics",
        "tendon_states,tip_measured,configuration_measured,tendon_command",
        "--output",
        str(work / "out"),
    ],
    env=env,
    check=True,
    stdout=open(work / "demo.log", "w"),
    stderr=subprocess.STDOUT,
)
bag = sorted(glob.glob(str(work / "out" / "*" / "bag")))[-1]
print(f"bag {bag} (demo log {work / 'demo.log'})")
start = default_parameters()
s = read_bag(bag, start.tendon_names)
r = identify(
    start,
    s,
    FitOptions(
        groups=("Kb", "tendon_locations", "zero_offsets"), registration=Registration.identity()
    ),
)
p = r.parameters
print("samples", len(s), "commands", s.n_commands)
print(
    "Kb ratio fitted/true:",
    [p.sections[i].bending_stiffness / v["section_bending_stiffness"][i] for i in (1, 2)],
)
print(
    "offset error mm:", np.round((np.asarray(p.tendon_zero_offsets) - offsets) * 1e3, 4).tolist()
)
fx = [t.location[-1][0] for t in p.tendons]
fz = [t.location[-1][1] for t in p.tendons]
print(
    "location error mm x:",
    np.round((np.array(fx) - lx) * 1e3, 4).tolist(),
    "z:",
    np.round((np.array(fz) - lz) * 1e3, 4).tolist(),
)
print("fixed as inseparable:", [(f.name, f.reason[:80]) for f in r.fixed])
print(error_table(r))
