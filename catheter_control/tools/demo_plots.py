"""``catheter_demo``'s plots: Fig. 8(a)–(c) style cases, Fig. 10's roll, the circle's tip error against time.

Matplotlib with the Agg backend (files only, no display), imported when a plot is drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from catheter_control.model import BeamConfigurationModel, backbone, bend_plane_angles
from catheter_control.model.scenarios import roll_matrix

if TYPE_CHECKING:
    from catheter_control.ros.client import TipRecord


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_case(model: BeamConfigurationModel, outcomes: list, title: str, path: Path) -> None:
    """Fig. 8(a)–(c) style: 3-D shapes, tensions per tendon, displacements per tendon (``outcomes``: the demo's
    :class:`~catheter_control.tools.demo.Outcome` per case)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(15, 5))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    shapes = [("command", outcomes[0].goal, "k--")] + [(f"{o.label} (estimated)", o.estimate, c)
                                                       for o, c in zip(outcomes, ("C0-", "C3-", "C2-"))]
    for label, q, style in shapes:
        b = backbone(model, q)
        keep = b.points[:, 1] > model.parameters.sections[0].length - 0.03
        ax.plot(b.points[keep, 0] * 1e3, b.points[keep, 2] * 1e3, b.points[keep, 1] * 1e3, style, label=label)
        ax.scatter(*(b.transition_points[1:, [0, 2, 1]].T * 1e3), color=style[:2] if style[0] == "C" else "k", s=18)
    equal_axes(ax)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]"), ax.set_zlabel("y [mm]")
    ax.set_title("(a) configuration")
    ax.legend(fontsize=7)
    names = list(model.tendon_names)
    x = np.arange(len(names))
    width = 0.8 / (2 * len(outcomes))
    ax = fig.add_subplot(1, 3, 2)
    k = 0
    for o in outcomes:
        ax.bar(x + (k - len(outcomes)) * width, o.unbounded_tensions, width, label=f"{o.label}: unbounded C^-1 y")
        k += 1
        ax.bar(x + (k - len(outcomes)) * width, o.measured_tensions, width, label=f"{o.label}: torque sensors")
        k += 1
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xticks(x, names), ax.set_ylabel("tension [N]"), ax.set_title("(b) tensions")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 3)
    for i, o in enumerate(outcomes):
        ax.bar(x + (i - len(outcomes) / 2 + 0.5) * 0.8 / len(outcomes), o.command * 1e3, 0.8 / len(outcomes),
               label=f"{o.label} command")
    ax.set_xticks(x, names), ax.set_ylabel("displacement [mm]"), ax.set_title("(c) tendon displacements")
    ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def equal_axes(ax) -> None:
    """Same scale on the three axes: a bend must look like a bend."""
    limits = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
    centre, half = limits.mean(axis=1), (limits[:, 1] - limits[:, 0]).max() / 2
    ax.set_xlim3d(centre[0] - half, centre[0] + half)
    ax.set_ylim3d(centre[1] - half, centre[1] + half)
    ax.set_zlim3d(centre[2] - half, centre[2] + half)


def plot_roll(model: BeamConfigurationModel, angles: np.ndarray, outcomes: list, path: Path) -> None:
    plt = _pyplot()
    fig = plt.figure(figsize=(15, 5))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    drift = []
    start = None
    for angle, o in zip(angles, outcomes):
        world = backbone(model, o.estimate).points @ roll_matrix(-angle).T  # shaft counter-rotated by -angle
        keep = world[:, 1] > model.parameters.sections[0].length - 0.03
        ax.plot(world[keep, 0] * 1e3, world[keep, 2] * 1e3, world[keep, 1] * 1e3, label=f"{np.degrees(angle):+.0f} deg")
        start = world[-1] if start is None else start
        drift.append(np.linalg.norm(world[-1] - start) * 1e3)
    equal_axes(ax)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]"), ax.set_zlabel("y [mm]")
    ax.set_title("(a) estimated shape in the world frame")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 2)
    for i in (1, 2):
        goal = [np.degrees(bend_plane_angles(*o.goal[3 * i: 3 * i + 2])) for o in outcomes]
        est = [np.degrees(bend_plane_angles(*o.estimate[3 * i: 3 * i + 2])) for o in outcomes]
        ax.plot(np.degrees(angles), goal, "o--", label=f"section {i} commanded")
        ax.plot(np.degrees(angles), est, "x-", label=f"section {i} estimated")
    ax.set_xlabel("roll angle [deg]"), ax.set_ylabel("bend plane [deg]"), ax.set_title("(b) bend planes")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 3)
    ax.plot(np.degrees(angles), drift, "o-")
    ax.set_xlabel("roll angle [deg]"), ax.set_ylabel("world tip drift [mm]"), ax.set_title("(c) tip holds position")
    fig.suptitle("Fig. 10: pure roll")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_circle(runs: "Sequence[tuple[str, TipRecord]]", centre: np.ndarray, axes: np.ndarray, radius: float,
                period: float, path: Path) -> None:
    """The circle scenario: tip error against time per feedback mode (vision solid, true dashed), and the true tip's
    path in the circle's plane beside the goal circle.

    Parameters
    ----------
    runs : sequence of (label, TipRecord)
        One recording per feedback mode, times from the start of the revolution [s].
    centre : ndarray, shape (3,)
        Circle centre [m] in ``catheter_base``.
    axes : ndarray, shape (2, 3)
        Unit vectors spanning the circle's plane.
    radius, period : float
        Circle radius [m] and the time of one revolution [s].
    path : Path
        PNG to write.
    """
    plt = _pyplot()
    fig, (ax_t, ax_p) = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={"width_ratios": [2, 1]})
    for (label, record), colour in zip(runs, ("C3", "C0", "C2", "C1")):
        t, e = record.vision_error()
        ax_t.plot(t, e * 1e3, "-", color=colour, lw=1, label=f"{label}: vision")
        t, e = record.true_error()
        ax_t.plot(t, e * 1e3, "--", color=colour, lw=1, label=f"{label}: true")
        if record.true_tip.size:
            plane = (record.true_tip - centre) @ axes.T * 1e3
            ax_p.plot(plane[:, 0], plane[:, 1], "-", color=colour, lw=1, label=f"{label} (true)")
    ax_t.axhline(1.0, color="k", lw=0.5, ls=":", label="1 mm (RMS target)")
    ax_t.set_xlim(0, period)
    ax_t.set_xlabel("time since the revolution started [s]"), ax_t.set_ylabel("tip error [mm]")
    ax_t.set_title(f"(a) tip error, {radius * 1e3:g} mm circle in {period:g} s")
    ax_t.legend(fontsize=7, ncol=2)
    angle = np.linspace(0, 2 * np.pi, 200)
    ax_p.plot(radius * 1e3 * np.cos(angle), radius * 1e3 * np.sin(angle), "k:", label="goal")
    ax_p.set_aspect("equal")
    ax_p.set_xlabel("u [mm]"), ax_p.set_ylabel("v [mm]"), ax_p.set_title("(b) tip in the circle's plane")
    ax_p.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_excitation(model: BeamConfigurationModel, runs: list, path: Path) -> None:
    """The excitation (issue 11): each articulating section's commanded curvatures ``(kappa_x, kappa_z)`` (its
    reachable cone, covered), and the tips the nominal model predicts beside those the vision system saw.

    ``runs``: the demo's :class:`~catheter_control.tools.demo.ExcitationRun` per command.
    """
    plt = _pyplot()
    articulating = list(range(1, model.n_sections))
    fig, axes = plt.subplots(1, len(articulating) + 1, figsize=(5 * (len(articulating) + 1), 4.5))
    for ax, i in zip(axes, articulating):
        q = np.array([r.excitation.configuration[3 * i: 3 * i + 2] for r in runs])
        settled = np.array([r.settled for r in runs])
        ax.scatter(q[settled, 0], q[settled, 1], s=14, label="settled")
        if (~settled).any():
            ax.scatter(q[~settled, 0], q[~settled, 1], s=14, marker="x", color="C3", label="not settled")
        ax.axhline(0, color="k", lw=0.5), ax.axvline(0, color="k", lw=0.5)
        ax.set_aspect("equal")
        ax.set_xlabel("kappa_x [1/m]"), ax.set_ylabel("kappa_z [1/m]"), ax.set_title(f"section {i}: commanded")
        ax.legend(fontsize=7)
    ax = axes[-1]
    seen = [(backbone(model, model.forward_kinematics(model.model_displacements(r.measured))).tip_position,
             r.vision_tip) for r in runs
            if r.measured is not None and r.vision_tip is not None]
    if seen:
        model_tips, vision_tips = (np.array(v) * 1e3 for v in zip(*seen))
        ax.scatter(model_tips[:, 0], model_tips[:, 2], s=14, label="nominal model of the encoders")
        ax.scatter(vision_tips[:, 0], vision_tips[:, 2], s=14, marker="+", label="vision")
        for a, b in zip(model_tips, vision_tips):
            ax.plot([a[0], b[0]], [a[2], b[2]], "k-", lw=0.4)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]"), ax.set_title("tip, seen along y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
