"""Draw one scene's two-finger grasp proposals and, if given, its chosen dexterous grasp.

Example:

    dex show-grasps scene.zarr grasps.zarr --out grasps.png
    dex show-grasps scene.zarr grasps.zarr dexgrasps.zarr --scene-index 2 --out chosen.png

Reads a `dex.scenes` artifact, the `dex.grasps` proposed on it and, optionally, the
`dex.dexgrasps` mapped from those. Writes a PNG with two views of the scene's cloud near the
functional part (orange; the rest grey): from the initial camera, and from above. Each
two-finger grasp is a gripper glyph (fingers, palm and approach stick) coloured by score. With
dexgrasps, the chosen Allegro hand is drawn from its URDF collision boxes, its palm frame at
`palm_pose` and its joints at `hand_qpos`, and the two-finger grasp it came from is drawn red.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from numpy.typing import NDArray

from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError, OutputExistsError, check_finite_fields
from stages.core.files import write_file_atomically
from stages.grasping.grasp_array import GraspSet, ParallelJawGripper, read_grasps
from stages.sim.layout import PointLabel

# How far around the functional part the cloud is drawn.
VIEW_MARGIN_M = 0.05
MAX_CLOUD_POINTS = 6000


@dataclass
class ShowGraspsConfig:
    scene: Path  # the dex.scenes artifact the grasps were proposed on
    grasps: Path  # its dex.grasps artifact
    out: Path  # the PNG to write
    dexgrasps: Path | None = None  # a dex.dexgrasps artifact mapped from the grasps
    scene_index: int = 0  # which scene of the artifacts to draw
    max_drawn: int = 30  # most two-finger grasps drawn, best first
    dpi: int = 100  # image resolution: the figure is 12 x 6 inches
    overwrite: bool = False  # replace an existing PNG

    def __post_init__(self) -> None:
        check_finite_fields(self)
        if self.out.suffix.lower() != ".png":
            raise ConfigError(f"--out {self.out} must end in .png")
        if self.max_drawn < 0:
            raise ConfigError(f"--max-drawn must be 0 or more, got {self.max_drawn}")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


@dataclass
class _HandPose:
    boxes: list[NDArray[np.float64]]  # (8, 3) corners of each collision box, robot base frame
    source_grasp: int  # the dex.grasps row it was mapped from


def gripper_segments(grasps: GraspSet, tail_m: float = 0.04) -> NDArray[np.float64]:
    """Line segments of each grasp's gripper glyph, (N, 4, 2, 3) in the grasps' frame.

    The glyph is graspnetAPI's: two fingers from the palm to ``depth`` past the centre at
    ``+-width / 2``, the palm across them, and a stick back along the approach.
    """
    po = ParallelJawGripper().palm_offset_m
    w2, d = grasps.width_m.astype(float) / 2, grasps.depth_m.astype(float)
    zero = np.zeros(len(grasps))
    local = np.stack([
        np.stack([np.stack([-po + zero, -w2, zero], 1), np.stack([d, -w2, zero], 1)], 1),
        np.stack([np.stack([-po + zero, w2, zero], 1), np.stack([d, w2, zero], 1)], 1),
        np.stack([np.stack([-po + zero, -w2, zero], 1), np.stack([-po + zero, w2, zero], 1)], 1),
        np.stack([np.stack([-po + zero, zero, zero], 1), np.stack([-po - tail_m + zero, zero, zero], 1)], 1),
    ], 1)  # (N, 4, 2, 3)
    R, t = grasps.rotation.astype(float), grasps.translation.astype(float)
    return np.einsum("nij,nsej->nsei", R, local) + t[:, None, None]


@functools.cache
def _hand_collision_boxes() -> tuple[tuple[str, NDArray[np.float64], NDArray[np.float64]], ...]:
    """(link, T_link_shape, half_extents) of each hand collision shape; capsules as their boxes."""
    from scipy.spatial.transform import Rotation

    from stages.sim.robots.kinematics import read_urdf

    shapes = []
    for link in read_urdf().iter("link"):
        for collision in link.iter("collision"):
            geometry = collision.find("geometry")[0]
            if geometry.tag == "box":
                half = np.array([float(v) for v in geometry.get("size").split()]) / 2
            elif geometry.tag == "capsule":
                r, length = float(geometry.get("radius")), float(geometry.get("length"))
                half = np.array([r, r, length / 2 + r])
            else:  # the arm's meshes
                continue
            origin = collision.find("origin")
            T = np.eye(4)
            if origin is not None:
                T[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
                rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
                T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
            shapes.append((link.get("name"), T, half))
    return tuple(shapes)


def hand_boxes(palm_pose: NDArray[np.float64], hand_qpos: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Corners (8, 3) of every hand collision box with the palm centre at ``palm_pose``.

    Args:
        palm_pose: (4, 4) pose of the ``palm_center`` frame (as dex.dexgrasps stores it), robot
            base frame.
        hand_qpos: (16,) Allegro joints in ``HAND_JOINT_NAMES`` order.
    """
    import torch

    from stages.sim.robots.kinematics import ARM_JOINT_NAMES, PALM_CENTER_LINK

    shapes = _hand_collision_boxes()
    links = sorted({name for name, _, _ in shapes} | {PALM_CENTER_LINK})
    q = torch.zeros(1, len(ARM_JOINT_NAMES) + len(hand_qpos), dtype=torch.float64)
    q[0, len(ARM_JOINT_NAMES):] = torch.as_tensor(np.asarray(hand_qpos, float))
    frames = {k: v[0].numpy() for k, v in _kinematics().frames(q, links).items()}
    # Link poses relative to the palm do not depend on the arm, so any arm pose will do.
    base_to_palm = np.linalg.inv(frames[PALM_CENTER_LINK])
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    boxes = []
    for link, T_link_shape, half in shapes:
        T = palm_pose @ base_to_palm @ frames[link] @ T_link_shape
        boxes.append((signs * half) @ T[:3, :3].T + T[:3, 3])
    return boxes


@functools.cache
def _kinematics():
    from stages.sim.robots.kinematics import HandArmKinematics

    return HandArmKinematics()


_BOX_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))


def _chosen_hand(path: Path, scene_index: int, n_scenes: int) -> _HandPose | None:
    art = read_artifact(path, "dex.dexgrasps")
    chosen = art.load("chosen")
    if len(chosen) != n_scenes:
        raise ConfigError(f"{path} has {len(chosen)} scenes but the scene artifact has {n_scenes}; "
                          "pass the dexgrasps mapped from these grasps")
    k = int(chosen[scene_index])
    if k < 0:
        return None
    palm_pose = np.asarray(art["palm_pose"][scene_index, k], float)
    hand_qpos = np.asarray(art["hand_qpos"][scene_index, k], float)
    return _HandPose(hand_boxes(palm_pose, hand_qpos), int(art["source_grasp"][scene_index, k]))


def _view_angles(camera_xyz: NDArray[np.float64], target: NDArray[np.float64]) -> tuple[float, float]:
    """matplotlib (elev, azim) in degrees of a view from ``camera_xyz`` toward ``target``."""
    v = camera_xyz - target
    return (float(np.degrees(np.arctan2(v[2], np.hypot(v[0], v[1])))),
            float(np.degrees(np.arctan2(v[1], v[0]))))


def run(cfg: ShowGraspsConfig) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    from stages.sim.plots import LABEL_COLOURS

    scene_art = read_artifact(cfg.scene, "dex.scenes")
    grasp_sets = read_grasps(cfg.grasps)
    n_scenes = scene_art["points"].shape[0]
    if len(grasp_sets) != n_scenes:
        raise ConfigError(f"{cfg.grasps} has {len(grasp_sets)} scenes but {cfg.scene} has {n_scenes}; "
                          "pass the grasps proposed on this scene artifact")
    if not 0 <= cfg.scene_index < n_scenes:
        raise ConfigError(f"--scene-index {cfg.scene_index} is out of range; expected 0 to {n_scenes - 1}")
    i = cfg.scene_index
    valid = np.asarray(scene_art["valid"][i])
    points = np.asarray(scene_art["points"][i])[valid].astype(float)
    if "functional_mask" in scene_art:
        functional, part_source = np.asarray(scene_art["functional_mask"][i])[valid], "segmented"
    else:
        functional = np.asarray(scene_art["labels_gt"][i])[valid] == PointLabel.FUNCTIONAL_PART
        part_source = "ground truth"
    camera_xyz = np.asarray(scene_art["camera_pose"][i], float)[:3, 3]
    grasps = grasp_sets[i]
    drawn = grasps[: cfg.max_drawn]
    hand = _chosen_hand(cfg.dexgrasps, i, n_scenes) if cfg.dexgrasps is not None else None

    focus = points[functional] if functional.any() else points
    lo, hi = focus.min(0) - VIEW_MARGIN_M, focus.max(0) + VIEW_MARGIN_M
    near = np.all((points >= lo) & (points <= hi), axis=1)
    if hand is not None:  # the view takes in the whole hand, the cloud stays near the part
        corners = np.concatenate(hand.boxes)
        lo, hi = np.minimum(lo, corners.min(0)), np.maximum(hi, corners.max(0))
    step = max(1, int(near.sum()) // MAX_CLOUD_POINTS)
    rest, part = points[near & ~functional][::step], points[near & functional][::step]
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2

    segments = gripper_segments(drawn)
    cmap = plt.get_cmap("viridis")
    fig = plt.figure(figsize=(12, 6), dpi=cfg.dpi)
    views = [("initial camera view", _view_angles(camera_xyz, centre)), ("top view", (89.0, -90.0))]
    for col, (title, (elev, azim)) in enumerate(views):
        # Layers in a fixed order: cloud, hand, glyphs, then the chosen grasp's source on top.
        ax = fig.add_subplot(1, 2, col + 1, projection="3d", computed_zorder=False)
        ax.scatter(*rest.T, s=0.5, c=LABEL_COLOURS[PointLabel.BACKGROUND], depthshade=False)
        ax.scatter(*part.T, s=2, c=LABEL_COLOURS[PointLabel.FUNCTIONAL_PART], depthshade=False)
        if hand is not None:
            faces = [box[list(f)] for box in hand.boxes for f in _BOX_FACES]
            ax.add_collection3d(Poly3DCollection(faces, alpha=0.3, facecolor="#8172b3",
                                                 edgecolor="#3b3363", linewidths=0.3, zorder=2))
        if len(drawn):
            colours = np.repeat(cmap(drawn.score), 4, axis=0)
            ax.add_collection3d(Line3DCollection(segments.reshape(-1, 2, 3), colors=colours,
                                                 linewidths=1.5, zorder=3))
        if hand is not None and 0 <= hand.source_grasp < len(grasps):
            source = gripper_segments(grasps[[hand.source_grasp]])[0]
            ax.add_collection3d(Line3DCollection(source, colors="red", linewidths=2.5, zorder=4))
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(title)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0.0, 1.0))
    fig.colorbar(mappable, ax=fig.axes, shrink=0.6, label="grasp score")
    widths = (f", widths {100 * grasps.width_m.min():.1f}-{100 * grasps.width_m.max():.1f} cm"
              if len(grasps) else "")
    hand_note = ("" if cfg.dexgrasps is None else
                 ", no collision-free dexterous grasp" if hand is None else ", chosen Allegro grasp")
    fig.suptitle(f"scene {i}: {len(grasps)} grasps ({len(drawn)} drawn){widths}; functional part "
                 f"{part_source}, {int(functional.sum())} points{hand_note}")
    try:
        write_file_atomically(cfg.out, fig.savefig)
    finally:
        plt.close(fig)
    typer.echo(f"wrote {cfg.out}: scene {i}, {len(drawn)} of {len(grasps)} grasps drawn"
               + ("" if hand is None else ", with the chosen hand"))
    return cfg.out


def cli(
    scene: Annotated[Path, typer.Argument(help="dex.scenes artifact.")],
    grasps: Annotated[Path, typer.Argument(help="dex.grasps artifact proposed on it.")],
    dexgrasps: Annotated[Path | None, typer.Argument(help="dex.dexgrasps artifact (optional).")] = None,
    out: Annotated[Path, typer.Option(help="PNG to write.")] = Path("grasps.png"),
    scene_index: Annotated[int, typer.Option(help="Which scene to draw.")] = 0,
    max_drawn: Annotated[int, typer.Option(help="Most grasps drawn, best first.")] = 30,
    dpi: Annotated[int, typer.Option(help="Resolution (the figure is 12 x 6 inches).")] = 100,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing PNG.")] = False,
) -> None:
    run(ShowGraspsConfig(scene=scene, grasps=grasps, out=out, dexgrasps=dexgrasps,
                         scene_index=scene_index, max_drawn=max_drawn, dpi=dpi, overwrite=overwrite))
