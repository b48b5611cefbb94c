"""Two-finger grasps in graspnetAPI's 17-float layout, and the parallel-jaw gripper it describes.

One grasp is ``[score, width, height, depth, R (3x3 row-major, 9), t (3), object_id]``
(graspnetAPI's ``GraspGroup``, MIT; the paper's two-finger grasp ``[R, t, w]`` plus a score).
``R``'s columns are the gripper axes in the frame the grasps are stored in (the robot base frame
in ``dex.grasps``): x is the approach direction, y the closing axis, with the fingers at
``t +- y * width / 2``, and z = x cross y the finger height axis. ``t`` is the grasp centre; the
fingers reach ``depth`` beyond it along x.

Example:
    >>> grasps = GraspSet.from_poses(np.eye(4)[None], width_m=[0.03], score=[0.9])
    >>> grasps.to_array().shape
    (1, 17)
    >>> GraspSet.from_array(grasps.to_array()).width_m
    array([0.03], dtype=float32)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.core.artifacts import read_artifact

GRASP_FIELDS = 17
SCORE, WIDTH, HEIGHT, DEPTH = 0, 1, 2, 3
ROTATION = slice(4, 13)
TRANSLATION = slice(13, 16)
OBJECT_ID = 16
FIELD_NAMES: tuple[str, ...] = (
    "score", "width", "height", "depth",
    *(f"R{i}{j}" for i in range(3) for j in range(3)),
    "tx", "ty", "tz", "object_id",
)

# graspnetAPI's defaults.
DEFAULT_WIDTH_M = 0.02
DEFAULT_HEIGHT_M = 0.02
DEFAULT_DEPTH_M = 0.02
DEFAULT_OBJECT_ID = -1

# graspnetAPI's GraspGroup.nms defaults, which AnyGrasp uses too.
NMS_TRANSLATION_M = 0.03
NMS_ROTATION_RAD = np.deg2rad(30.0)

# Turning the gripper half a turn about its approach axis swaps the fingers: the same grasp.
_FINGER_SWAP = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class ParallelJawGripper:
    """The parallel-jaw gripper a grasp describes: two finger boxes and a palm box.

    Dimensions follow graspnetAPI's gripper drawing and AnyGrasp's config. In the gripper frame
    the fingers span x in ``[-palm_offset_m, depth]`` and lie outside ``|y| <= width / 2``; the
    palm spans x in ``[-palm_offset_m - palm_thickness_m, -palm_offset_m]`` across both fingers.
    """

    max_width_m: float = 0.1  # widest opening (AnyGrasp's max_gripper_width)
    height_m: float = 0.03  # finger extent along z (AnyGrasp's gripper_height)
    finger_thickness_m: float = 0.01  # finger extent along y
    palm_offset_m: float = 0.02  # how far behind the grasp centre the palm face is
    palm_thickness_m: float = 0.02  # palm extent along x

    def boxes(self, width_m: float | ArrayLike, depth_m: float | ArrayLike) -> NDArray[np.float64]:
        """Finger and palm boxes in the gripper frame.

        Args:
            width_m: (N,) or scalar opening widths.
            depth_m: (N,) or scalar finger depths beyond the grasp centre.

        Returns:
            (N, 3, 2, 3) boxes as ``[box, (centre, half_extent), xyz]``; box 0 is the finger at -y,
            1 the finger at +y, 2 the palm.
        """
        w, d = np.broadcast_arrays(np.atleast_1d(np.asarray(width_m, float)),
                                   np.atleast_1d(np.asarray(depth_m, float)))
        n = len(w)
        out = np.zeros((n, 3, 2, 3))
        ft, h = self.finger_thickness_m, self.height_m / 2
        finger_x0 = -self.palm_offset_m
        for side, box in ((-1.0, 0), (1.0, 1)):
            out[:, box, 0] = np.stack([(finger_x0 + d) / 2, side * (w / 2 + ft / 2), np.zeros(n)], 1)
            out[:, box, 1] = np.stack([(d - finger_x0) / 2, np.full(n, ft / 2), np.full(n, h)], 1)
        palm_x = finger_x0 - self.palm_thickness_m / 2
        out[:, 2, 0] = np.stack([np.full(n, palm_x), np.zeros(n), np.zeros(n)], 1)
        out[:, 2, 1] = np.stack([np.full(n, self.palm_thickness_m / 2), w / 2 + ft, np.full(n, h)], 1)
        return out

    def closing_region(self, width_m: float | ArrayLike, depth_m: float | ArrayLike
                       ) -> NDArray[np.float64]:
        """The box between the fingers, (N, 2, 3) as ``[(centre, half_extent), xyz]``."""
        w, d = np.broadcast_arrays(np.atleast_1d(np.asarray(width_m, float)),
                                   np.atleast_1d(np.asarray(depth_m, float)))
        x0, zeros = -self.palm_offset_m, np.zeros(len(w))
        return np.stack([np.stack([(x0 + d) / 2, zeros, zeros], 1),
                         np.stack([(d - x0) / 2, w / 2, np.full(len(w), self.height_m / 2)], 1)], 1)

    def distances(self, local: ArrayLike, width_m: float | ArrayLike, depth_m: float | ArrayLike
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distances from gripper-frame points to the gripper's bodies and its closing region.

        The same boxes as :meth:`boxes` and :meth:`closing_region`, without building them.

        Args:
            local: (N, 3) points in the gripper frame.
            width_m: (N,) or scalar opening width of the gripper each point is measured against.
            depth_m: (N,) or scalar finger depth.

        Returns:
            ``body`` (N,): distance to the nearest finger or palm box, 0 inside one;
            ``region`` (N,): distance to the closing region, 0 inside it.
        """
        p = np.asarray(local, float)
        x, ay, az = p[:, 0], np.abs(p[:, 1]), np.abs(p[:, 2])
        w2, d = np.asarray(width_m, float) / 2, np.asarray(depth_m, float)
        po, pt, ft = self.palm_offset_m, self.palm_thickness_m, self.finger_thickness_m
        dz = np.maximum(az - self.height_m / 2, 0.0)
        dx_finger = np.maximum(np.maximum(-po - x, x - d), 0.0)
        dy_finger = np.maximum(np.maximum(w2 - ay, ay - w2 - ft), 0.0)
        dx_palm = np.maximum(np.maximum(-po - pt - x, x + po), 0.0)
        dy_palm = np.maximum(ay - w2 - ft, 0.0)
        finger = np.sqrt(dx_finger**2 + dy_finger**2 + dz**2)
        palm = np.sqrt(dx_palm**2 + dy_palm**2 + dz**2)
        region = np.sqrt(dx_finger**2 + np.maximum(ay - w2, 0.0) ** 2 + dz**2)
        return np.minimum(finger, palm), region


def grasp_rotation(approach: ArrayLike, closing: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices with columns (approach, closing, approach x closing).

    Args:
        approach: (..., 3) approach directions (x).
        closing: (..., 3) closing axes (y); the part along ``approach`` is removed.

    Returns:
        (..., 3, 3) right-handed rotations.
    """
    x = np.asarray(approach, float)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.asarray(closing, float)
    y = y - np.sum(y * x, axis=-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


@dataclass
class GraspSet:
    """N two-finger grasps, field by field (the rows of a graspnetAPI ``GraspGroup``).

    Attributes:
        score: (N,) quality in [0, 1], higher is better.
        width_m: (N,) opening width between the fingers.
        height_m: (N,) finger height along z.
        depth_m: (N,) how far the fingers reach beyond the centre along the approach.
        rotation: (N, 3, 3) gripper axes as columns (x approach, y closing, z height).
        translation: (N, 3) grasp centres.
        object_id: (N,) the object grasped, -1 when unknown.
    """

    score: NDArray[np.float32]
    width_m: NDArray[np.float32]
    height_m: NDArray[np.float32]
    depth_m: NDArray[np.float32]
    rotation: NDArray[np.float32]
    translation: NDArray[np.float32]
    object_id: NDArray[np.float32]

    def __post_init__(self) -> None:
        n = len(np.atleast_1d(self.score))
        for f in fields(self):
            shape = {"rotation": (n, 3, 3), "translation": (n, 3)}.get(f.name, (n,))
            value = np.asarray(getattr(self, f.name), dtype=np.float32)
            if value.shape != shape:
                value = np.broadcast_to(value, shape).copy()
            setattr(self, f.name, value)

    @classmethod
    def empty(cls) -> GraspSet:
        return cls.from_array(np.zeros((0, GRASP_FIELDS), np.float32))

    @classmethod
    def from_poses(
        cls,
        poses: ArrayLike,
        width_m: ArrayLike,
        score: ArrayLike,
        height_m: ArrayLike = DEFAULT_HEIGHT_M,
        depth_m: ArrayLike = DEFAULT_DEPTH_M,
        object_id: ArrayLike = DEFAULT_OBJECT_ID,
    ) -> GraspSet:
        """Grasps from (N, 4, 4) gripper poses and their widths and scores."""
        T = np.asarray(poses, float).reshape(-1, 4, 4)
        return cls(np.asarray(score), np.asarray(width_m), np.asarray(height_m), np.asarray(depth_m),
                   T[:, :3, :3], T[:, :3, 3], np.asarray(object_id))

    @classmethod
    def from_array(cls, array: ArrayLike) -> GraspSet:
        """Unpack (N, 17) rows of the graspnet layout."""
        a = np.asarray(array, dtype=np.float32)
        if a.ndim != 2 or a.shape[1] != GRASP_FIELDS:
            raise ValueError(f"a grasp array is (N, {GRASP_FIELDS}), got {a.shape}")
        return cls(a[:, SCORE], a[:, WIDTH], a[:, HEIGHT], a[:, DEPTH],
                   a[:, ROTATION].reshape(-1, 3, 3), a[:, TRANSLATION], a[:, OBJECT_ID])

    def to_array(self) -> NDArray[np.float32]:
        """Pack into (N, 17) float32 rows of the graspnet layout."""
        a = np.empty((len(self), GRASP_FIELDS), np.float32)
        a[:, SCORE], a[:, WIDTH], a[:, HEIGHT], a[:, DEPTH] = (
            self.score, self.width_m, self.height_m, self.depth_m)
        a[:, ROTATION] = self.rotation.reshape(-1, 9)
        a[:, TRANSLATION] = self.translation
        a[:, OBJECT_ID] = self.object_id
        return a

    def __len__(self) -> int:
        return len(self.score)

    def __getitem__(self, index: int | slice | Sequence[int] | NDArray) -> GraspSet:
        idx = np.atleast_1d(np.arange(len(self))[index])
        return GraspSet(*(getattr(self, f.name)[idx] for f in fields(self)))

    def poses(self) -> NDArray[np.float64]:
        """(N, 4, 4) gripper poses."""
        T = np.tile(np.eye(4), (len(self), 1, 1))
        T[:, :3, :3] = self.rotation
        T[:, :3, 3] = self.translation
        return T

    def transformed(self, T_new_old: ArrayLike) -> GraspSet:
        """These grasps expressed in another frame, given the (4, 4) pose of their frame in it."""
        T = np.asarray(T_new_old, float)
        return GraspSet(self.score, self.width_m, self.height_m, self.depth_m,
                        T[:3, :3] @ self.rotation.astype(float),
                        self.translation.astype(float) @ T[:3, :3].T + T[:3, 3], self.object_id)

    def sorted_by_score(self) -> GraspSet:
        """Best first; ties keep their order, so sorting is deterministic."""
        return self[np.argsort(-self.score, kind="stable")]

    def nms(self, translation_m: float = NMS_TRANSLATION_M,
            rotation_rad: float = NMS_ROTATION_RAD) -> GraspSet:
        """Greedy non-maximum suppression, best score first (graspnetAPI's ``GraspGroup.nms``).

        A grasp is dropped when a better kept one is within ``translation_m`` of it and turned by
        less than ``rotation_rad`` from it, counting the finger-swapped gripper as the same.
        """
        ranked = self.sorted_by_score()
        R = ranked.rotation.astype(float)
        t = ranked.translation.astype(float)
        cos_limit = np.cos(rotation_rad)
        keep: list[int] = []
        for i in range(len(ranked)):
            if keep:
                near = np.linalg.norm(t[keep] - t[i], axis=1) < translation_m
                if near.any():
                    Rk = R[keep][near]
                    # cos(angle) of R_k^T R_i is (trace - 1) / 2; check both finger assignments.
                    tr = np.einsum("kab,ab->k", Rk, R[i])
                    tr_swapped = np.einsum("kab,ab->k", Rk, R[i] @ _FINGER_SWAP)
                    if np.any((np.maximum(tr, tr_swapped) - 1) / 2 > cos_limit):
                        continue
            keep.append(i)
        return ranked[np.array(keep, dtype=int)]


def pack_grasps(grasps: GraspSet) -> NDArray[np.float32]:
    """(N, 17) float32 rows of ``grasps``; the inverse of :func:`unpack_grasps`."""
    return grasps.to_array()


def unpack_grasps(array: ArrayLike, count: int | None = None) -> GraspSet:
    """Grasps from (N, 17) rows; ``count`` keeps the first rows (a padded ``dex.grasps`` row)."""
    a = np.asarray(array)
    return GraspSet.from_array(a if count is None else a[:count])


def stack_grasps(grasp_sets: Sequence[GraspSet]) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
    """Pad per-scene grasps into ``dex.grasps``'s arrays.

    Returns:
        ``grasps`` (S, G, 17) with G the largest count (at least 1; padding rows are NaN) and
        ``count`` (S,) the real rows of each scene.
    """
    count = np.array([len(g) for g in grasp_sets], dtype=np.int32)
    stacked = np.full((len(grasp_sets), max(1, int(count.max(initial=0))), GRASP_FIELDS), np.nan,
                      np.float32)
    for i, g in enumerate(grasp_sets):
        stacked[i, : len(g)] = g.to_array()
    return stacked, count


def read_grasps(path: str | os.PathLike[str]) -> list[GraspSet]:
    """Each scene's grasps from a ``dex.grasps`` artifact (robot base frame, best first)."""
    art = read_artifact(path, "dex.grasps")
    grasps, count = art.load("grasps"), art.load("count")
    return [unpack_grasps(grasps[i], int(count[i])) for i in range(len(count))]
