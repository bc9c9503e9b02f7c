"""``catheter_demo``'s plots: Fig. 8(a)–(c) style cases, Fig. 10's roll, the circle's tip error
against time.

Matplotlib with the Agg backend (files only, no display), imported when a plot is drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from catheter_control.model import BeamConfigurationModel, backbone, bend_plane_angles
from catheter_control.model.scenarios import roll_matrix

if TYPE_CHECKING:
    from catheter_control.ros.tip_record import TipRecord


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: One colour per case (decoupled, coupled, taut) in every panel.
CASE_COLOURS = ("C0", "C3", "C2")
#: Outside the axes, below them: legends must not hide bars or shapes.
BELOW = dict(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)


def _distal(model: BeamConfigurationModel, points: np.ndarray) -> np.ndarray:
    """The points (N, 3) [m] beyond the last 30 mm of the shaft: the articulating sections, where
    the bend is."""
    return points[points[:, 1] > model.parameters.sections[0].length - 0.03]


def _plot_shapes(ax, model: BeamConfigurationModel, outcomes: list) -> None:
    """Commanded (the goal's model shape), estimated, vision-measured and (simulated plant) true
    backbones."""

    def draw(points: np.ndarray, style: str, colour: str, label: str) -> None:
        p = _distal(model, points) * 1e3
        ax.plot(p[:, 0], p[:, 2], p[:, 1], style, color=colour, lw=1.2, label=label)

    goal = backbone(model, outcomes[0].goal)
    draw(goal.points, "--", "k", "commanded (model shape of the goal)")
    for o, colour in zip(outcomes, CASE_COLOURS):
        b = backbone(model, o.estimate)
        draw(b.points, "-", colour, f"{o.label}: estimated")
        ax.scatter(*(b.transition_points[1:, [0, 2, 1]].T * 1e3), color=colour, s=14)
        if o.vision_shape is not None:
            draw(o.vision_shape, ":", colour, f"{o.label}: vision-measured")
        if o.true_shape is not None:
            draw(o.true_shape, "-.", colour, f"{o.label}: true (simulated plant)")
    ax.scatter(*(goal.transition_points[1:, [0, 2, 1]].T * 1e3), color="k", s=14)
    equal_axes(ax)
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]"), ax.set_zlabel("y [mm]")


def _plot_tip_zoom(ax, model: BeamConfigurationModel, outcomes: list) -> None:
    """The shapes of (a) near the goal's tip, side on (the goal's bend across, y up), to scale:
    where the
    millimetres between commanded, estimated, vision-measured and true show (a rod's sag under
    gravity)."""
    goal_tip = backbone(model, outcomes[0].goal).tip_position
    across = (
        0 if abs(goal_tip[0]) > abs(goal_tip[2]) else 2
    )  # x or z: the axis the goal bends along most
    shapes = [(backbone(model, outcomes[0].goal).points, "--", "k", "commanded")]
    for o, colour in zip(outcomes, CASE_COLOURS):
        shapes.append((backbone(model, o.estimate).points, "-", colour, f"{o.label}: estimated"))
        shapes += [
            (points, style, colour, f"{o.label}: {what}")
            for points, style, what in (
                (o.vision_shape, ":", "vision-measured"),
                (o.true_shape, "-.", "true"),
            )
            if points is not None
        ]
    reach = 0.01
    for points, style, colour, label in shapes:
        ax.plot(
            points[:, across] * 1e3, points[:, 1] * 1e3, style, color=colour, lw=1.2, label=label
        )
        ax.plot(points[-1, across] * 1e3, points[-1, 1] * 1e3, "o", color=colour, ms=3)
        reach = max(reach, float(np.abs(points[-1] - goal_tip).max()) * 1.3)
    ax.set_xlim((goal_tip[across] - reach) * 1e3, (goal_tip[across] + reach) * 1e3)
    ax.set_ylim((goal_tip[1] - reach) * 1e3, (goal_tip[1] + reach) * 1e3)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xz'[across // 2]} [mm]"), ax.set_ylabel("y [mm]")
    ax.set_title("(b) near the tip, to scale (o: tips)")


def plot_case(model: BeamConfigurationModel, outcomes: list, title: str, path: Path) -> None:
    """Fig. 8(a)–(c) style: 3-D shapes, tensions per tendon, displacements per tendon
    (``outcomes``: the demo's
    :class:`~catheter_control.tools.demo.Outcome` per case)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(21, 6.5))
    ax = fig.add_subplot(1, 4, 1, projection="3d")
    _plot_shapes(ax, model, outcomes)
    ax.set_title("(a) backbone, articulating sections")
    ax.legend(**{**BELOW, "bbox_to_anchor": (0.5, -0.02), "ncol": 1 + (len(outcomes) > 1)})
    _plot_tip_zoom(fig.add_subplot(1, 4, 2), model, outcomes)
    names = list(model.tendon_names)
    x = np.arange(len(names))
    width = 0.8 / (2 * len(outcomes))
    ax = fig.add_subplot(1, 4, 3)
    for i, (o, colour) in enumerate(zip(outcomes, CASE_COLOURS)):  # each case in its colour of (a)
        offset = (2 * i - len(outcomes) + 0.5) * width
        ax.bar(
            x + offset,
            o.unbounded_tensions,
            width,
            color=colour,
            alpha=0.45,
            hatch="//",
            label=f"{o.label}: inverse without limits",
        )
        ax.bar(
            x + offset + width,
            o.measured_tensions,
            width,
            color=colour,
            label=f"{o.label}: torque sensors",
        )
    ax.axhline(0, color="k", lw=0.5)
    (
        ax.set_xticks(x, names),
        ax.set_ylabel("tension [N]"),
        ax.set_title("(c) tensions (negative: would push)"),
    )
    ax.legend(**BELOW)
    ax = fig.add_subplot(1, 4, 4)
    for i, (o, colour) in enumerate(zip(outcomes, CASE_COLOURS)):
        ax.bar(
            x + (i - len(outcomes) / 2 + 0.5) * 0.8 / len(outcomes),
            o.command * 1e3,
            0.8 / len(outcomes),
            color=colour,
            label=f"{o.label} command",
        )
    (
        ax.set_xticks(x, names),
        ax.set_ylabel("displacement [mm]"),
        ax.set_title("(d) tendon displacements"),
    )
    ax.legend(**BELOW)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def equal_axes(ax) -> None:
    """Same scale on the three axes, and a cubic box: a bend must look like a bend."""
    limits = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
    centre, half = limits.mean(axis=1), (limits[:, 1] - limits[:, 0]).max() / 2
    ax.set_xlim3d(centre[0] - half, centre[0] + half)
    ax.set_ylim3d(centre[1] - half, centre[1] + half)
    ax.set_zlim3d(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_roll(
    model: BeamConfigurationModel, angles: np.ndarray, outcomes: list, path: Path
) -> None:
    """Fig. 10: the roll seen along the shaft axis, the bend planes, and the world-frame tip
    drift."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(20, 5.5))
    ax = axes[0]
    drift = []
    start = None
    for k, (angle, o) in enumerate(zip(angles, outcomes)):
        catheter = _distal(model, backbone(model, o.estimate).points)
        world = catheter @ roll_matrix(-angle).T  # shaft counter-rotated by -angle
        colour = f"C{k % 10}"
        ax.plot(catheter[:, 0] * 1e3, catheter[:, 2] * 1e3, ":", color=colour, lw=1)
        ax.plot(
            world[:, 0] * 1e3,
            world[:, 2] * 1e3,
            "-",
            color=colour,
            lw=1.5,
            label=f"{np.degrees(angle):+.0f} deg",
        )
        ax.plot(*(world[-1, [0, 2]] * 1e3), "o", color=colour, ms=4)
        start = world[-1] if start is None else start
        drift.append(np.linalg.norm(world[-1] - start) * 1e3)
    ax.plot([], [], "k:", lw=1, label="catheter frame (rolled)")
    ax.plot([], [], "k-", lw=1.5, label="world frame (o: tip)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]"), ax.set_ylabel("z [mm]")
    ax.set_title("(a) estimated shape seen along the shaft axis")
    ax.legend(**{**BELOW, "ncol": 3})
    _zoom_tips(
        axes[1],
        [
            backbone(model, o.estimate).tip_position @ roll_matrix(-a).T
            for a, o in zip(angles, outcomes)
        ],
        angles,
    )
    ax = axes[2]
    for i in (1, 2):
        goal = [np.degrees(bend_plane_angles(*o.goal[3 * i : 3 * i + 2])) for o in outcomes]
        est = [np.degrees(bend_plane_angles(*o.estimate[3 * i : 3 * i + 2])) for o in outcomes]
        ax.plot(np.degrees(angles), goal, "o--", label=f"section {i} commanded")
        ax.plot(np.degrees(angles), est, "x-", label=f"section {i} estimated")
    (
        ax.set_xlabel("roll angle [deg]"),
        ax.set_ylabel("bend plane [deg]"),
        ax.set_title("(c) bend planes"),
    )
    ax.legend(**BELOW)
    ax = axes[3]
    ax.plot(np.degrees(angles), drift, "o-")
    (
        ax.set_xlabel("roll angle [deg]"),
        ax.set_ylabel("world tip drift [mm]"),
        ax.set_title("(d) tip holds position"),
    )
    fig.suptitle("Fig. 10: pure roll")
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _zoom_tips(ax, tips: Sequence[np.ndarray], angles: np.ndarray) -> None:
    """The world-frame tips (x, z) [mm] about their mean, seen along the shaft axis: where 0.1 mm
    shows."""
    p = (np.array(tips) - np.mean(tips, axis=0))[:, [0, 2]] * 1e3
    for k, ((u, v), angle) in enumerate(zip(p, angles)):
        ax.plot(u, v, "o", color=f"C{k % 10}", label=f"{np.degrees(angle):+.0f} deg")
    half = max(float(np.abs(p).max()), 0.05) * 1.3
    ax.set_xlim(-half, half), ax.set_ylim(-half, half), ax.set_aspect("equal")
    ax.set_xlabel("x - mean [mm]"), ax.set_ylabel("z - mean [mm]")
    ax.set_title("(b) world-frame tip, zoomed")
    ax.legend(**{**BELOW, "ncol": 4})


def plot_circle(
    runs: "Sequence[tuple[str, TipRecord]]",
    centre: np.ndarray,
    axes: np.ndarray,
    radius: float,
    period: float,
    path: Path,
) -> None:
    """The circle scenario: tip error against time per feedback mode (vision solid, true dashed),
    and the true tip's path in the circle's plane beside the goal circle.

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
    ax_t.legend(**{**BELOW, "ncol": 4})
    angle = np.linspace(0, 2 * np.pi, 200)
    ax_p.plot(radius * 1e3 * np.cos(angle), radius * 1e3 * np.sin(angle), "k:", label="goal")
    ax_p.set_aspect("equal")
    (
        ax_p.set_xlabel("u [mm]"),
        ax_p.set_ylabel("v [mm]"),
        ax_p.set_title("(b) tip in the circle's plane"),
    )
    ax_p.legend(**BELOW)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_excitation(model: BeamConfigurationModel, runs: list, path: Path) -> None:
    """The excitation: each articulating section's commanded curvatures ``(kappa_x, kappa_z)`` (its
    reachable cone, covered), and the tips the nominal model predicts beside those the vision
    system saw.

    ``runs``: the demo's :class:`~catheter_control.tools.demo.ExcitationRun` per command.
    """
    plt = _pyplot()
    articulating = list(range(1, model.n_sections))
    fig, axes = plt.subplots(1, len(articulating) + 1, figsize=(5 * (len(articulating) + 1), 4.5))
    for ax, i in zip(axes, articulating):
        q = np.array([r.excitation.configuration[3 * i : 3 * i + 2] for r in runs])
        settled = np.array([r.settled for r in runs])
        ax.scatter(q[settled, 0], q[settled, 1], s=14, label="settled")
        if (~settled).any():
            ax.scatter(
                q[~settled, 0], q[~settled, 1], s=14, marker="x", color="C3", label="not settled"
            )
        ax.axhline(0, color="k", lw=0.5), ax.axvline(0, color="k", lw=0.5)
        ax.set_aspect("equal")
        (
            ax.set_xlabel("kappa_x [1/m]"),
            ax.set_ylabel("kappa_z [1/m]"),
            ax.set_title(f"section {i}: commanded"),
        )
        ax.legend(fontsize=7)
    ax = axes[-1]
    seen = [
        (
            backbone(
                model, model.forward_kinematics(model.model_displacements(r.measured))
            ).tip_position,
            r.vision_tip,
        )
        for r in runs
        if r.measured is not None and r.vision_tip is not None
    ]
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
