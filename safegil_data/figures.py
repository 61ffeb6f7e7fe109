"""Matplotlib figures (PNG) of scenes and rollouts; pyplot comes from ``safegil_data.pyplot`` (Agg, lazily)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safegil_data.pyplot import pyplot
from safegil_data.recording import NEGATIVE_RGB, OBSTACLE_RGB, POSITIVE_RGB
from safegil_data.scenes import Scene


def _rgb(color: tuple[int, int, int]) -> tuple[float, ...]:
    return tuple(c / 255 for c in color)


def plot_disturbance_fields(path: Path, scene: Scene, bounds, positions: np.ndarray, d_hj: np.ndarray,
                            d_mppi: np.ndarray, zero_gradient: np.ndarray, *, theta: float, title: str) -> Path:
    """The paper's Fig. 2: HJ and MPPI disturbance directions on one heading slice, side by side."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.3), constrained_layout=True)
    (x0, x1), (y0, y1) = bounds
    size = (300 / np.sqrt(max(len(positions), 1))) ** 2  # marker area (pt^2) that tiles the lattice
    panels = (("(a) HJ reachability", d_hj, zero_gradient), ("(b) MPPI (MPC-SafeGIL)", d_mppi, None))
    for ax, (name, d, zero) in zip(axes, panels, strict=True):
        directions = ((1, POSITIVE_RGB, "d* = +d̄ (turn left)"), (-1, NEGATIVE_RGB, "d* = -d̄ (turn right)"))
        for sign, color, label in directions:
            keep = (np.sign(d) == sign) & (np.ones_like(zero_gradient) if zero is None else ~zero)
            ax.scatter(positions[keep, 0], positions[keep, 1], s=size, marker="s", color=_rgb(color),
                       linewidths=0, label=label)
        if zero is not None:
            ax.scatter(positions[zero, 0], positions[zero, 1], s=size / 6, color="black", linewidths=0,
                       label="zero gradient")
        for o in scene.obstacles:
            ax.add_patch(plt.Circle((o.x, o.y), o.radius, color=_rgb(OBSTACLE_RGB), zorder=3))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("px (m)")
        ax.set_ylabel("py (m)")
        ax.set_title(f"{name}, θ = {theta:g} rad")
    axes[1].legend(*axes[0].get_legend_handles_labels(), loc="upper right", fontsize=8, framealpha=0.9)
    fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


OUTCOME_COLORS = {"success": "tab:green", "collision": "tab:red", "timeout": "tab:orange"}


def plot_rollouts(path: Path, panels: list[tuple], *, title: str) -> Path:
    """Evaluation rollouts over each scene (cylinders, or a track's edges), colored by outcome; crosses mark
    where collisions happened. panels: (scene, outlines, paths, outcomes, name) per scene, paths per rollout
    (T, 2) positions in meters."""
    plt = pyplot()
    columns = min(len(panels), 3)
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(8 if columns == 1 else 5.5 * columns, 6 if rows == 1 else
                                                     4.5 * rows), constrained_layout=True, squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    for ax, (scene, outlines, paths, outcomes, name) in zip(axes.flat, panels, strict=False):
        for o in scene.obstacles:
            ax.add_patch(plt.Circle((o.x, o.y), o.radius, color=_rgb(OBSTACLE_RGB), alpha=0.8))
        for outline in outlines:
            ax.plot(outline[:, 0], outline[:, 1], color="0.3", lw=1.0)
        for xy, outcome in zip(paths, outcomes, strict=True):
            ax.plot(xy[:, 0], xy[:, 1], color=OUTCOME_COLORS.get(outcome, "k"), lw=0.8, alpha=0.6)
            if outcome == "collision":
                ax.plot(*xy[-1], "x", color="tab:red", ms=6)
        counts = ", ".join(f"{k} {outcomes.count(k)}" for k in OUTCOME_COLORS if outcomes.count(k))
        ax.set(title=f"{name}: {counts}", xlabel="x (m)", ylabel="y (m)")
        ax.set_aspect("equal")
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
