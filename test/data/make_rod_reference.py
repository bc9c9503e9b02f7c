"""Regenerate ``rod_reference.json``: the Cosserat rod solved independently (scipy, adaptive), two
cases.

``reference_rod.ReferenceRod`` (beside this script) solves the same rod
equations as ``catheter_control.sim.rod`` without any of its code: scipy's
DOP853 (rtol 1e-10), fsolve for the strains, root for the shooting, and an
exhaustive search over the taut sets under displacement control. The
catheters are built here as plain records, not with the library. Each case
stores its inputs (catheter, rod, loads, commands; SI) and the reference's
outputs with every digit (JSON floats round-trip exactly); ``steps_per_section``
is the RK4 discretisation the test gives *our* rod, unused by the adaptive
reference. Takes ~30 s. Run: python test/data/make_rod_reference.py
"""

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from reference_rod import ReferenceRod


def catheter(sections, tendons):
    """A record with what ReferenceRod reads (the library's field names, so the test can build it
    back)."""
    return SimpleNamespace(
        sections=[SimpleNamespace(**s) for s in sections],
        tendons=[SimpleNamespace(**t) for t in tendons],
        n_sections=len(sections),
        n_tendons=len(tendons),
    )


def tension_case():
    """Two sections, three tendons ending on each, those of the distal section rotated 20 deg in
    it;
    tip force, tip moment and gravity."""
    sections = [
        dict(length=0.10, axial_stiffness=800.0, bending_stiffness=2e-3),
        dict(length=0.08, axial_stiffness=600.0, bending_stiffness=1e-3),
    ]
    tendons = []
    for k in range(3):
        a = math.radians(120 * k)
        tendons.append(
            dict(
                name=f"p{k}",
                section=0,
                location=[[3e-3 * math.cos(a), 3e-3 * math.sin(a)]],
                stiffness=4000.0,
            )
        )
    for k in range(3):
        a, b = math.radians(120 * k + 60), math.radians(120 * k + 80)
        tendons.append(
            dict(
                name=f"d{k}",
                section=1,
                location=[
                    [2.5e-3 * math.cos(a), 2.5e-3 * math.sin(a)],
                    [2.5e-3 * math.cos(b), 2.5e-3 * math.sin(b)],
                ],
                stiffness=4000.0,
            )
        )
    rod = dict(
        section_torsional_stiffness=[2e-3 / 1.3, 1e-3 / 1.3],
        section_linear_density=[0.02, 0.015],
        steps_per_section=[48, 48],
    )
    tau = [1.0, 0.0, 0.5, 0.8, 0.3, 0.0]
    loads = dict(
        tip_force=[0.01, -0.02, 0.03], tip_moment=[0.0, 1e-4, 0.0], gravity=[0.0, 0.0, -9.81]
    )
    reference = ReferenceRod(
        catheter(sections, tendons),
        rod["section_torsional_stiffness"],
        rod["section_linear_density"],
    )
    tip, base_moment = reference.solve_tensions(tau, **loads)
    return {
        "sections": sections,
        "tendons": tendons,
        "rod": rod,
        "tensions": tau,
        "loads": loads,
        "tip_position": tip[0:3].tolist(),
        "tip_rotation": tip[3:12].reshape(3, 3).tolist(),
        "base_moment": np.asarray(base_moment).tolist(),
        "path_lengths": tip[18:].tolist(),
    }


def displacement_case():
    """One section, four tendons 90 deg apart, gravity, one tendon paid out (slack)."""
    sections = [dict(length=0.12, axial_stiffness=700.0, bending_stiffness=1.5e-3)]
    tendons = [
        dict(
            name=f"t{k}",
            section=0,
            location=[[2.5e-3 * math.cos(k * math.pi / 2), 2.5e-3 * math.sin(k * math.pi / 2)]],
            stiffness=3000.0,
        )
        for k in range(4)
    ]
    rod = dict(
        section_torsional_stiffness=[1e-3], section_linear_density=[0.03], steps_per_section=[48]
    )
    y = [2e-3, -1e-3, 0.2e-3, 0.5e-3]
    loads = dict(gravity=[0.0, 0.0, -9.81])
    reference = ReferenceRod(
        catheter(sections, tendons),
        rod["section_torsional_stiffness"],
        rod["section_linear_density"],
    )
    tip, tensions, slack = reference.solve_displacements(
        y, loads["gravity"]
    )  # asserts a unique taut set
    return {
        "sections": sections,
        "tendons": tendons,
        "rod": rod,
        "displacements": y,
        "loads": loads,
        "tip_position": tip[0:3].tolist(),
        "tip_rotation": tip[3:12].reshape(3, 3).tolist(),
        "tensions": tensions.tolist(),
        "slack": slack.tolist(),
        "path_lengths": tip[18:].tolist(),
    }


def main():
    cases = {"tension_control": tension_case(), "displacement_control": displacement_case()}
    out = Path(__file__).with_name("rod_reference.json")
    out.write_text(
        json.dumps({"source": __doc__.splitlines()[0], "cases": cases}, indent=1) + "\n"
    )
    print(f"wrote {len(cases)} cases to {out}")


if __name__ == "__main__":
    main()
