"""Pictures of scenes and clouds (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from stages.core.files import write_file_atomically
from stages.sim.layout import PointLabel

LABEL_COLOURS = {
    PointLabel.BACKGROUND: "#b0b0b0",
    PointLabel.OBJECT_BODY: "#4c72b0",
    PointLabel.FUNCTIONAL_PART: "#dd8452",
    PointLabel.ARM: "#55a868",
    PointLabel.HAND: "#8172b3",
}


def label_colours(labels: ArrayLike) -> list[str]:
    return [LABEL_COLOURS[PointLabel(int(v))] for v in np.asarray(labels).reshape(-1)]


def _axes_equal(ax, pts: np.ndarray) -> None:
    ax.set_box_aspect((1, 1, 1))
    lo, hi = pts.min(0), pts.max(0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.05)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)


def draw_scene(scene, out: Path) -> Path:
    """Three panels of a :class:`stages.sim.scene.SceneSnapshot`, written to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig = plt.figure(figsize=(15, 5), dpi=110)
    init = scene.initial_points[:: max(1, len(scene.initial_points) // 6000)]
    init_lab = scene.initial_labels[:: max(1, len(scene.initial_labels) // 6000)]
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    ax.scatter(*init.T, c=label_colours(init_lab), s=1, depthshade=False)
    ax.scatter(*scene.goal_point, c="red", s=60)
    ax.set_title(f"initial camera: {len(scene.initial_points)} points")
    _axes_equal(ax, init if len(init) else np.zeros((1, 3)))

    ax = fig.add_subplot(1, 3, 2, projection="3d")
    ax.scatter(*scene.rl_points.T, c=label_colours(scene.rl_labels), s=4, depthshade=False)
    ax.scatter(*scene.imagined_points.T, c="black", s=6, marker="x")
    ax.scatter(*scene.goal_point, c="red", s=60)
    ax.set_title(f"RL camera: {len(scene.rl_points)} observed + {len(scene.imagined_points)} imagined")
    _axes_equal(ax, np.concatenate([scene.rl_points, scene.imagined_points]))

    ax = fig.add_subplot(1, 3, 3)
    ax.scatter(init[:, 0], init[:, 1], c=label_colours(init_lab), s=1)
    ax.scatter(scene.rl_points[:, 0], scene.rl_points[:, 1], c=label_colours(scene.rl_labels), s=4,
               marker="s")
    ax.scatter(scene.imagined_points[:, 0], scene.imagined_points[:, 1], c="black", s=6, marker="x")
    ax.scatter([0], [0], c="black", s=80, marker="^")
    ax.annotate("robot base", (0, 0), textcoords="offset points", xytext=(5, 5))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, robot base frame)")
    ax.set_ylabel("y (m)")
    ax.set_title("top view")
    handles = [Line2D([], [], marker="o", ls="", color=c, label=lab.name.lower().replace("_", " "))
               for lab, c in LABEL_COLOURS.items()]
    handles.append(Line2D([], [], marker="o", ls="", color="red", label="goal point"))
    handles.append(Line2D([], [], marker="x", ls="", color="black", label="imagined hand"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False)
    fig.suptitle(f"{scene.task} {scene.split} #{scene.instance}, placement seed {scene.seed}")
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    try:
        return write_file_atomically(out, fig.savefig)
    finally:
        plt.close(fig)
