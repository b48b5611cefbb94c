"""The robot's collision models, posed by forward kinematics, checked against a scene cloud.

The hand (:class:`HandModel`, :class:`CloudCollisionChecker`, used by map-grasps) and the arm
(:class:`ArmCloudChecker`, used by solve-ik) are checked separately: a dexterous grasp is mapped
and collision-checked before any arm configuration exists.

The model is the hand's collision geometry in ``data/robots/xarm6_allegro.urdf``: the palm box,
a box per finger link and a capsule fingertip on each distal link (allegro-hand facts). Shapes are
posed in the *palm-centre frame* (``PALM_CENTER_LINK``, the frame ``palm_pose`` names) by
:class:`HandModel`, then placed in the robot base frame by a candidate's palm pose.

The cloud side is one python-fcl ``BVHModel`` per scene: the cloud is voxel-downsampled and every
kept point becomes a triangle 1 mm across, so one BVH traversal per hand shape answers "does any
point lie in this shape". The safety margin inflates the hand shapes (box half-extents and capsule
radii grow by ``margin_m``; an inflated box keeps sharp corners, which is conservative by at most
``margin_m * (sqrt(3) - 1)``). Points are surface samples about 3 mm apart, and every hand part is
at least 19 mm thick, so a part cannot slip between points.

Example:
    >>> model = HandModel()
    >>> local = model.shape_poses(torch.zeros(1, 16, dtype=torch.float64)).numpy()  # (1, S, 4, 4)
    >>> cloud = np.random.default_rng(0).uniform(-0.05, 0.05, size=(500, 3))  # robot base frame
    >>> checker = CloudCollisionChecker(cloud, model.shapes, margin_m=0.003)
    >>> palm_poses = np.stack([np.eye(4), np.eye(4)])
    >>> palm_poses[1, :3, 3] = (0.0, 0.0, 1.0)
    >>> checker.collides(palm_poses[:, None] @ local[0])  # (K,) bool
    array([ True, False])
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import fcl
import numpy as np
import pytorch_kinematics as pk
import torch
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stages.core.errors import SimulationError
from stages.sim.robots.kinematics import (
    ARM_LINK_NAMES,
    FINGERS,
    HAND_JOINT_NAMES,
    PALM_CENTER_LINK,
    ROBOT_URDF,
    TIP_LINK_NAMES,
    read_urdf,
    urdf_bytes_for_pk,
)

log = logging.getLogger(__name__)

# The links that carry collision geometry, palm first, then each finger from its base outwards.
HAND_COLLISION_LINKS: tuple[str, ...] = ("palm",) + tuple(
    f"{finger}_{part}" for finger in FINGERS for part in ("base", "proximal", "medial", "distal")
)
# The hand alone, as the composed robot URDF carries it (tests/sim/test_robot.py checks that).
HAND_URDF = ROBOT_URDF.parent / "allegro_right.urdf"
FINGERTIP_RADIUS_M = 0.012  # the capsule radius of every fingertip (allegro-hand facts)
# Half the side of the triangle that stands for one cloud point in the BVH.
_POINT_TRIANGLE_HALF_M = 0.0005


@dataclass(frozen=True)
class CollisionShape:
    """One collision primitive of a hand link.

    Attributes:
        link: the URDF link carrying it.
        kind: ``"box"`` or ``"capsule"`` (capsule axis along the shape's z).
        half_extents: box half-extents (x, y, z); for a capsule (radius, radius, half cylinder length).
        origin: (4, 4) pose of the shape in its link frame.
    """

    link: str
    kind: Literal["box", "capsule"]
    half_extents: tuple[float, float, float]
    origin: NDArray[np.float64]



def _origin(element) -> NDArray[np.float64]:
    pose = np.eye(4)
    if element is None:
        return pose
    xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
    # URDF rpy is fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll), scipy's extrinsic "xyz".
    pose[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    pose[:3, 3] = xyz
    return pose


def hand_collision_shapes(urdf_path: Path = HAND_URDF) -> tuple[CollisionShape, ...]:
    """The hand's collision primitives from the robot URDF, in ``HAND_COLLISION_LINKS`` order.

    Args:
        urdf_path: the hand URDF (the composed robot URDF works too).

    Returns:
        One shape per ``<collision>`` element of the hand links (21 for dex's Allegro).
    """
    links = {link.get("name"): link for link in read_urdf(urdf_path).iter("link")}
    shapes = []
    for name in HAND_COLLISION_LINKS:
        for collision in links[name].findall("collision"):
            geometry = collision.find("geometry")[0]
            if geometry.tag == "box":
                size = [float(v) / 2 for v in geometry.get("size").split()]
                shapes.append(CollisionShape(name, "box", tuple(size), _origin(collision.find("origin"))))
            elif geometry.tag == "capsule":
                radius, length = float(geometry.get("radius")), float(geometry.get("length"))
                shapes.append(
                    CollisionShape(
                        name, "capsule", (radius, radius, length / 2), _origin(collision.find("origin"))
                    )
                )
            else:
                raise ValueError(f"{urdf_path}: link {name} has unsupported geometry {geometry.tag!r}")
    return tuple(shapes)


class HandModel:
    """Hand link and collision-shape poses in the palm-centre frame, batched over hand joints B.

    Runs forward kinematics on the hand alone (``allegro_right.urdf``, which the composed robot
    carries verbatim), so a pose does not depend on the arm. Gradients flow to ``hand_qpos``.

    Args:
        shapes: the collision primitives (``hand_collision_shapes()``).
        urdf_path: the hand URDF.
        dtype: floating type of the chain and of every result.
    """

    def __init__(
        self,
        shapes: Sequence[CollisionShape] | None = None,
        urdf_path: Path = HAND_URDF,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        self.shapes = tuple(shapes if shapes is not None else hand_collision_shapes())
        self.dtype = dtype
        self.chain = pk.build_chain_from_urdf(urdf_bytes_for_pk(urdf_path)).to(dtype=dtype)
        names = self.chain.get_joint_parameter_names()
        if sorted(names) != sorted(HAND_JOINT_NAMES):
            raise SimulationError(f"{urdf_path} has joints {names}; expected {list(HAND_JOINT_NAMES)}")
        self._to_pk = torch.tensor([HAND_JOINT_NAMES.index(n) for n in names])
        self._frame = {n: int(self.chain.frame_to_idx[n]) for n in self.chain.get_frame_names(False)}
        palm_center = self.chain.forward_kinematics_tensor(torch.zeros(1, len(names), dtype=dtype))
        self._palm_to_center = torch.linalg.inv(palm_center[self._frame[PALM_CENTER_LINK], 0])
        self._shape_frames = torch.tensor([self._frame[s.link] for s in self.shapes])
        self._tip_frames = torch.tensor([self._frame[n] for n in TIP_LINK_NAMES])
        self._shape_origins = torch.tensor(np.stack([s.origin for s in self.shapes]), dtype=dtype)

    def _frames(self, hand_qpos: torch.Tensor) -> torch.Tensor:
        if hand_qpos.ndim != 2 or hand_qpos.shape[1] != len(HAND_JOINT_NAMES):
            raise ValueError(f"hand_qpos must be (B, {len(HAND_JOINT_NAMES)}), got {tuple(hand_qpos.shape)}")
        frames = self.chain.forward_kinematics_tensor(hand_qpos.to(self.dtype)[:, self._to_pk])
        return self._palm_to_center @ frames.transpose(0, 1)  # (B, F, 4, 4)

    def link_poses(self, hand_qpos: torch.Tensor, names: Sequence[str]) -> torch.Tensor:
        """(B, len(names), 4, 4) poses of the named hand links in the palm-centre frame.

        Args:
            hand_qpos: (B, 16) hand joints in ``HAND_JOINT_NAMES`` order, radians.
            names: link names, e.g. ``TIP_LINK_NAMES``.
        """
        return self._frames(hand_qpos)[:, [self._frame[n] for n in names]]

    def tip_positions(self, hand_qpos: torch.Tensor) -> torch.Tensor:
        """(B, 4, 3) fingertip points (ff, mf, rf, th tip links) in the palm-centre frame."""
        return self._frames(hand_qpos)[:, self._tip_frames, :3, 3]

    def shape_poses(self, hand_qpos: torch.Tensor) -> torch.Tensor:
        """(B, S, 4, 4) poses of ``self.shapes`` in the palm-centre frame."""
        return self._frames(hand_qpos)[:, self._shape_frames] @ self._shape_origins

    def tips_and_shapes(self, hand_qpos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both :meth:`tip_positions` and :meth:`shape_poses` from one FK pass."""
        frames = self._frames(hand_qpos)
        return frames[:, self._tip_frames, :3, 3], frames[:, self._shape_frames] @ self._shape_origins


def shape_lowest_z(shapes: Sequence[CollisionShape], poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """The lowest z reached by any shape, per pose set.

    Args:
        shapes: S primitives.
        poses: (K, S, 4, 4) shape poses in a frame whose z is up.

    Returns:
        (K,) the minimum over shapes of each shape's lowest point.
    """
    half = np.array([s.half_extents for s in shapes])  # (S, 3)
    capsule = np.array([s.kind == "capsule" for s in shapes])
    rz = np.abs(poses[..., 2, :3])  # (K, S, 3): |z component| of each shape axis
    box_reach = (rz * half).sum(-1)
    # A capsule reaches its half length along its axis, then its radius in every direction.
    capsule_reach = rz[..., 2] * half[:, 2] + half[:, 0]
    reach = np.where(capsule, capsule_reach, box_reach)
    return (poses[..., 2, 3] - reach).min(axis=-1)


def shape_bounding_radius(shapes: Sequence[CollisionShape]) -> NDArray[np.float64]:
    """(S,) radius of the smallest sphere about each shape's centre that holds the shape."""
    half = np.array([s.half_extents for s in shapes])
    capsule = np.array([s.kind == "capsule" for s in shapes])
    return np.where(capsule, half[:, 2] + half[:, 0], np.linalg.norm(half, axis=1))


def voxel_downsample(points: NDArray[np.floating], voxel_m: float) -> NDArray[np.float64]:
    """One point per occupied voxel of side ``voxel_m`` (the first in input order)."""
    points = np.asarray(points, dtype=np.float64)
    if voxel_m <= 0 or len(points) == 0:
        return points
    cells = np.floor(points / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    # One integer per voxel: np.unique on it is several times faster than on rows.
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, first = np.unique(keys, return_index=True)
    return points[np.sort(first)]


def points_in_box(points: NDArray[np.floating], lower: NDArray[np.floating],
                  upper: NDArray[np.floating]) -> NDArray[np.float64]:
    """The points inside the axis-aligned box [lower, upper] (a pre-filter before fcl)."""
    points = np.asarray(points, dtype=np.float64)
    return points[np.all((points >= lower) & (points <= upper), axis=1)]


def _inflated_geometry(shape: CollisionShape, margin_m: float) -> fcl.CollisionGeometry:
    hx, hy, hz = shape.half_extents
    if shape.kind == "box":
        return fcl.Box(2 * (hx + margin_m), 2 * (hy + margin_m), 2 * (hz + margin_m))
    return fcl.Capsule(hx + margin_m, 2 * hz)


class CloudCollisionChecker:
    """A scene cloud as one python-fcl BVH, checked against posed hand collision shapes.

    Args:
        points: (N, 3) cloud in the frame the shape poses will be given in (robot base frame).
        shapes: the hand's collision primitives, in the order of the poses' shape axis.
        margin_m: safety margin added to every shape.
        voxel_m: voxel side of the downsampling before the BVH is built (0 keeps every point);
            keep it below the thinnest hand part (19.6 mm) plus twice the margin.
    """

    def __init__(
        self,
        points: NDArray[np.floating],
        shapes: Sequence[CollisionShape],
        margin_m: float = 0.003,
        voxel_m: float = 0.004,
    ) -> None:
        self.shapes = tuple(shapes)
        self.margin_m = margin_m
        kept = voxel_downsample(points, voxel_m)
        self.num_points = len(kept)
        corners = _POINT_TRIANGLE_HALF_M * np.array(
            [[1.0, 0.0, 0.0], [-0.5, 0.866, 0.0], [-0.5, -0.866, 0.0]]
        )
        self._cloud: fcl.CollisionObject | None = None
        if len(kept):
            vertices = (kept[:, None, :] + corners).reshape(-1, 3)
            triangles = np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)
            model = fcl.BVHModel()
            model.beginModel(len(vertices), len(triangles))
            model.addSubModel(vertices, triangles)
            model.endModel()
            self._cloud = fcl.CollisionObject(model, fcl.Transform())
        log.debug("cloud BVH: %d of %d points kept by %.1f mm voxels", self.num_points, len(points),
                  1000 * voxel_m)
        self._objects = [
            fcl.CollisionObject(_inflated_geometry(s, margin_m), fcl.Transform()) for s in self.shapes
        ]
        self._request = fcl.CollisionRequest()

    def _touching(self, pose_set: NDArray[np.float64]):
        """The indices of the shapes of one pose set (S, 4, 4) that touch the cloud, lazily."""
        if self._cloud is None:
            return
        for s, obj in enumerate(self._objects):
            obj.setTransform(fcl.Transform(pose_set[s, :3, :3], pose_set[s, :3, 3]))
            if fcl.collide(obj, self._cloud, self._request, fcl.CollisionResult()) > 0:
                yield s

    def collides(self, poses: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(K,) True where any shape of a pose set touches the cloud; stops at the first hit."""
        poses = np.asarray(poses, dtype=np.float64)
        return np.array([next(self._touching(pose_set), None) is not None for pose_set in poses], dtype=bool)

    def touching_shapes(self, pose_set: NDArray[np.floating]) -> list[int]:
        """Every shape of one pose set (S, 4, 4) that touches the cloud (``shapes`` indices)."""
        return list(self._touching(np.asarray(pose_set, dtype=np.float64)))


@dataclass(frozen=True)
class ConvexPiece:
    """One convex collision piece of an arm link, as half-spaces in its link frame.

    Attributes:
        link: the URDF link carrying it.
        equations: (F, 4) outward face planes ``n . x + d`` (negative inside), link frame.
        centre: (3,) the centre of its vertices' bounding sphere, link frame.
        radius: that sphere's radius.
    """

    link: str
    equations: NDArray[np.float64]
    centre: NDArray[np.float64]
    radius: float


def _obj_pieces(path: Path) -> list[NDArray[np.float64]]:
    """The vertex sets of the objects (``o`` groups) of a Wavefront file, one per convex piece."""
    pieces: list[list[list[float]]] = []
    for line in path.read_text().splitlines():
        if line.startswith("o ") or (line.startswith("v ") and not pieces):
            pieces.append([])
        if line.startswith("v "):
            pieces[-1].append([float(v) for v in line.split()[1:4]])
    return [np.asarray(p) for p in pieces if len(p) >= 4]


# The arm links checked against a scene: link_base and link1 sit on the table or pedestal and only
# turn about the base's vertical axis, so what a cloud holds inside them is the robot's own base or
# the surface it stands on (the world disables their collisions with it for the same reason).
ARM_CHECKED_LINKS: tuple[str, ...] = ARM_LINK_NAMES[2:]


@functools.cache
def arm_collision_pieces(urdf_path: Path = ROBOT_URDF,
                         links: tuple[str, ...] = ARM_CHECKED_LINKS) -> tuple[ConvexPiece, ...]:
    """The collision geometry of the arm ``links``: the convex (V-HACD) pieces of their meshes.

    The URDF names the meshes as ``package://xarm_description/...``, found in the installed
    pybullet_data; each ``o`` object of a mesh file is one convex piece (as pybullet reads it).
    """
    from scipy.spatial import ConvexHull

    from stages.sim.robots.xarm_allegro import xarm_mesh_path

    by_name = {link.get("name"): link for link in read_urdf(urdf_path).iter("link")}
    pieces = []
    for name in links:
        if name not in by_name:
            raise ValueError(f"{urdf_path}: no link {name!r}; expected the xArm links {ARM_LINK_NAMES}")
        count = len(pieces)
        for collision in by_name[name].findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                raise ValueError(f"{urdf_path}: arm link {name} has no collision mesh")
            origin = _origin(collision.find("origin"))
            scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
            for vertices in _obj_pieces(xarm_mesh_path(mesh.get("filename"), urdf_path.parent)):
                v = (vertices * scale) @ origin[:3, :3].T + origin[:3, 3]
                equations = ConvexHull(v).equations.copy()
                lo, hi = v.min(axis=0), v.max(axis=0)
                centre = (lo + hi) / 2
                radius = float(np.max(np.linalg.norm(v - centre, axis=1)))
                for array in (equations, centre):
                    array.setflags(write=False)  # cached and shared
                pieces.append(ConvexPiece(name, equations, centre, radius))
        if len(pieces) == count:
            raise ValueError(f"{urdf_path}: arm link {name} has no convex collision piece")
    return tuple(pieces)


class ArmCloudChecker:
    """Does the arm, posed by its link frames, hold any point of a scene cloud?

    The convex pieces of link2 to link6 (:func:`arm_collision_pieces`) are grown by ``margin_m``
    (each face moved out; corners grow a little more); a cloud point inside a grown piece is a
    collision. The cloud is voxel-downsampled first (one point per ``voxel_m`` voxel), so the
    margin holds to within a voxel. Points are looked up per piece in a
    k-d tree ball around the piece, so a pose costs a few small half-space tests.

    Args:
        points: (N, 3) the scene cloud, robot base frame.
        margin_m: how far outside the arm's collision meshes a point still counts as touching.
        voxel_m: voxel side of the downsampling (0 keeps every point).
    """

    def __init__(self, points: NDArray[np.floating], margin_m: float = 0.005,
                 voxel_m: float = 0.004) -> None:
        from scipy.spatial import cKDTree

        self.pieces = arm_collision_pieces()
        self.margin_m = margin_m
        self.points = voxel_downsample(points, voxel_m)
        self._tree = cKDTree(self.points) if len(self.points) else None

    def collides(self, link_poses: dict[str, NDArray[np.float64]]) -> NDArray[np.bool_]:
        """(K,) True where the arm at ``link_poses`` (link name -> (K, 4, 4), robot base frame)
        holds a cloud point."""
        if not link_poses:
            raise ValueError("collides() needs the poses of the arm links, e.g. ArmIK.link_poses(qpos)")
        n = len(next(iter(link_poses.values())))
        hits = np.zeros(n, dtype=bool)
        if self._tree is None:
            return hits
        for piece in self.pieces:
            poses = link_poses[piece.link]
            centres = poses[:, :3, :3] @ piece.centre + poses[:, :3, 3]
            for k, near in enumerate(self._tree.query_ball_point(centres, piece.radius + self.margin_m)):
                if hits[k] or not near:
                    continue
                local = (self.points[near] - poses[k, :3, 3]) @ poses[k, :3, :3]
                signed = local @ piece.equations[:, :3].T + piece.equations[:, 3]
                hits[k] = bool(np.any(np.all(signed < self.margin_m, axis=1)))
        return hits
