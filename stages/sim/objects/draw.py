"""Draw an object instance: two shaded views, the functional part coloured, the goal as a red ball."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import trimesh
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from stages.sim.objects.base import ObjectInstance
from stages.sim.objects.urdf import parse_urdf

BODY_RGB = np.array([0.72, 0.74, 0.78])
FUNCTIONAL_RGB = np.array([0.95, 0.55, 0.1])
GOAL_RGB = np.array([0.9, 0.05, 0.05])
GOAL_RADIUS_M = 0.012
MAX_FACES = 30000  # matplotlib sorts every face; PartNet meshes get thinned to this
LIGHT = np.array([-0.4, -0.5, 0.75]) / np.linalg.norm([-0.4, -0.5, 0.75])
# (title, elevation, azimuth): from the robot's side (it stands at -x), and from -y.
VIEWS = (("from the robot", 25.0, 215.0), ("side, done state ghosted", 8.0, -90.0))


def placed_meshes(instance: ObjectInstance, q: float) -> tuple[trimesh.Trimesh | None, trimesh.Trimesh, np.ndarray]:
    """(body, functional part, goal point) at joint position ``q``, turned by the base yaw.

    The frame is the object's, scaled, and turned by the task's base yaw, so -x faces the robot.
    """
    model = parse_urdf(instance.urdf_path)
    poses = model.link_poses({instance.functional_joint: q})
    turn = trimesh.transformations.rotation_matrix(instance.placement.base_yaw_rad, (0, 0, 1))
    turn = turn @ np.diag([instance.scale, instance.scale, instance.scale, 1.0])
    body, functional = [], None
    for link in model.links:
        mesh = model.link_mesh(link)
        if mesh is None:
            continue
        mesh.apply_transform(turn @ poses[link])
        if link == instance.functional_link:
            functional = mesh
        else:
            body.append(mesh)
    assert functional is not None, f"{instance.name}: the functional link has no visual mesh"
    goal_link = np.array([*(np.asarray(instance.goal_point_local) / instance.scale), 1.0])
    goal = (turn @ poses[instance.functional_link] @ goal_link)[:3]
    return (trimesh.util.concatenate(body) if body else None), functional, goal


def _shaded(mesh: trimesh.Trimesh, rgb: np.ndarray, alpha: float = 1.0) -> Poly3DCollection:
    faces = np.arange(len(mesh.faces))
    if len(faces) > MAX_FACES:
        faces = faces[:: int(np.ceil(len(faces) / MAX_FACES))]
    normals = mesh.face_normals[faces]
    light = 0.45 + 0.55 * np.abs(normals @ LIGHT)  # abs: PartNet meshes have mixed windings
    colors = np.c_[np.clip(light[:, None] * rgb, 0, 1), np.full(len(faces), alpha)]
    return Poly3DCollection(mesh.vertices[mesh.faces[faces]], facecolors=colors, linewidths=0)


def draw_instance(instance: ObjectInstance, out: Path, dpi: int = 100) -> Path:
    """Write a 10 x 5 inch PNG of ``instance`` at its start state (atomically: temp + rename)."""
    body, functional, goal = placed_meshes(instance, instance.start_q)
    _, functional_done, _ = placed_meshes(instance, instance.done_q)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=GOAL_RADIUS_M * instance.scale)
    ball.apply_translation(goal)
    every = [m for m in (body, functional, functional_done) if m is not None]
    lo = np.min([m.bounds[0] for m in every], axis=0)
    hi = np.max([m.bounds[1] for m in every], axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05

    fig = Figure(figsize=(10, 5), dpi=dpi)
    FigureCanvasAgg(fig)
    for k, (title, elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.computed_zorder = False  # draw in order: the goal ball stays visible on top
        if body is not None:
            ax.add_collection3d(_shaded(body, BODY_RGB))
        ax.add_collection3d(_shaded(functional, FUNCTIONAL_RGB))
        if k == 1:
            ax.add_collection3d(_shaded(functional_done, FUNCTIONAL_RGB, alpha=0.25))
        ax.add_collection3d(_shaded(ball, GOAL_RGB))
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - half, c + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.tick_params(labelsize=7)
        ax.set_title(title, fontsize=10)
    fig.suptitle(f"{instance.name}: {instance.functional_link} (orange), goal point (red)", fontsize=11)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{uuid.uuid4().hex[:8]}"
    try:
        fig.savefig(tmp, format="png", dpi=dpi)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
