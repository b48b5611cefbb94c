"""Pinhole depth cameras and the per-task camera presets and crop boxes.

Every pose here is in the *robot base frame* (``stages.sim.layout``): a camera is placed with
``T_robot_cam``, and crop boxes bound robot-frame points. The camera's own frame is the OpenCV
optical frame: x to the right of the image, y down the image, z forward along the optical axis.
Pixel ``(u, v)`` is column ``u`` and row ``v`` from the top-left, and ``K`` maps a camera-frame
point to the pixel coordinates whose integer values are where pixels sample the scene. pybullet's
TinyRenderer samples each pixel half a pixel left of and below its centre, so the principal point
that describes its images is ``(W / 2, H / 2 - 1)``, not the image centre ``((W - 1) / 2,
(H - 1) / 2)``; `K` uses the former, so that clouds back-projected from pybullet depth images with
`K` lie on the surfaces, and a point projects to the pixel that shows it. A real camera keeps its
calibrated K instead (`Camera.from_intrinsics`; ``fovy_deg`` then follows from its fy).

Example::

    cam = rl_camera("laptop").jittered(np.random.default_rng(0))
    uv, depth = cam.project(points_robot)
    real = Camera.from_intrinsics(K, 640, 480, T_robot_cam)
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from stages.core.errors import ConfigError
from stages.sim.layout import ROBOT_BASE_POS, TABLE_HALF_SIZE_M, check_task

# DexArt perturbs the fixed camera at every reset by these standard deviations.
JITTER_POSITION_STD_M = 0.015
JITTER_ROTATION_STD_RAD = 0.05

RL_CAMERA_SIZE = (64, 64)
RL_CAMERA_FOVY_DEG = 69.4
INITIAL_CAMERA_SIZE = (320, 240)
# About a RealSense D435's depth field of view (58 deg vertical).
INITIAL_CAMERA_FOVY_DEG = 58.0

# What each task's cameras look at, in the robot base frame: the middle of the object at its
# nominal placement (about 0.5 m in front of the robot, on the table, whose top is at z = -base
# height), raised towards where the functional part goes (an opened lid, a lifted bucket). Taken
# from the objects' bounding boxes; pass the real placement to `initial_camera` when it is far
# off (the "big" workspace).
LOOK_AT_TARGET: dict[str, tuple[float, float, float]] = {
    "laptop": (0.47, 0.0, 0.08),
    "faucet": (0.45, 0.0, 0.12),
    "bucket": (0.52, 0.0, -0.15),
    "toilet": (0.55, -0.1, -0.05),
}

# Eye minus target. The RL camera looks from the robot's left (+y), slightly in front and above,
# like DexArt's side camera about 1 m away, so the object, the hand and part of the arm are in
# view; the toilet is larger, so its camera stands farther back. The initial camera looks from in
# front of the object (away from the robot) and above, at 45 deg, onto the parts a grasp would
# touch, close enough that the object fills much of the image. The toilet's looks down more
# steeply (about 68 deg): from 45 deg the tank hid the lid whenever the toilet was turned side-on
# (yaw near -pi/2), so no grasp, or one that pinched into the unseen lid, was planned.
RL_EYE_OFFSET: dict[str, tuple[float, float, float]] = {
    "laptop": (0.10, 0.90, 0.35),
    "faucet": (0.10, 0.90, 0.35),
    "bucket": (0.10, 0.90, 0.40),
    "toilet": (0.10, 1.10, 0.45),
}
INITIAL_EYE_OFFSET: dict[str, tuple[float, float, float]] = {
    "laptop": (0.45, 0.0, 0.45),
    "faucet": (0.45, 0.0, 0.45),
    "bucket": (0.45, 0.0, 0.45),
    "toilet": (0.35, 0.0, 0.85),
}

# Crop boxes: x from 0.15 m (drops the robot base and the pedestal that raises it for bucket and
# toilet; DexArt uses 0.1 m) to past the table's far edge, y over the whole table so the 16x "big"
# placement area still fits, z from 1 cm above the table top (drops the table and the floor
# below it) to above the highest the hand goes in the task.
CROP_X_M = (0.15, 1.2)
CROP_Y_M = (-(TABLE_HALF_SIZE_M[1] + 0.05), TABLE_HALF_SIZE_M[1] + 0.05)
CROP_ABOVE_TABLE_M: dict[str, tuple[float, float]] = {
    "laptop": (0.01, 0.6),
    "faucet": (0.01, 0.6),
    "bucket": (0.01, 0.7),
    "toilet": (0.01, 1.2),
}


def _frozen(array: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    out = np.array(array, dtype=np.float64)
    if out.shape != shape:
        raise ConfigError(f"{name} must have shape {shape}, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ConfigError(f"{name} must be finite, got {out.tolist()}")
    out.setflags(write=False)
    return out


def _focal_of_fovy(height: int, fovy_deg: float) -> float:
    """Focal length in pixels of a vertical field of view over ``height`` pixels."""
    return 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))


def _check_intrinsics(K: ArrayLike) -> NDArray[np.float64]:
    """A read-only copy of a pinhole ``K``, or ConfigError naming what is wrong with it."""
    K = _frozen(K, (3, 3), "K")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ConfigError(f"K needs focal lengths fx, fy > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
    if K[1, 0] != 0 or np.any(K[2] != (0.0, 0.0, 1.0)):
        raise ConfigError(f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    return K


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole depth camera: square pixels and pybullet's principal point, or an explicit K.

    Attributes:
        width: Image width in pixels.
        height: Image height in pixels.
        fovy_deg: Vertical field of view in degrees.
        T_robot_cam: (4, 4) pose of the OpenCV optical frame (x right, y down, z forward) in the
            robot base frame.
        near: Closest depth seen, in metres.
        far: Farthest depth seen, in metres.
        intrinsics: None (simulated cameras): ``K`` follows from ``fovy_deg`` as pybullet renders
            it. Or an explicit (3, 3) ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, a real camera's
            calibration: ``K`` is then that matrix and ``fovy_deg`` must be the one its ``fy``
            gives at ``height`` (build such a camera with :meth:`from_intrinsics`). Only
            ``fovy_deg`` reaches pybullet, so such a camera describes images; it is not what
            TinyRenderer would render unless K is the derived one.
    """

    width: int
    height: int
    fovy_deg: float
    T_robot_cam: NDArray[np.float64] = field(repr=False)
    near: float = 0.05
    far: float = 4.0
    intrinsics: NDArray[np.float64] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"camera size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fovy_deg < 180.0:
            raise ConfigError(f"fovy_deg must be in (0, 180), got {self.fovy_deg}")
        if not 0.0 < self.near < self.far:
            raise ConfigError(f"need 0 < near < far, got near={self.near}, far={self.far}")
        T = _frozen(self.T_robot_cam, (4, 4), "T_robot_cam")
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ConfigError("T_robot_cam must hold a rotation (orthonormal, det +1)")
        object.__setattr__(self, "T_robot_cam", T)
        if self.intrinsics is not None:
            K = _check_intrinsics(self.intrinsics)
            if not np.isclose(_focal_of_fovy(self.height, self.fovy_deg), K[1, 1], rtol=1e-9):
                raise ConfigError(
                    f"fovy_deg {self.fovy_deg} does not match the intrinsics' fy {K[1, 1]} at "
                    f"height {self.height}; build the camera with Camera.from_intrinsics"
                )
            object.__setattr__(self, "intrinsics", K)

    @classmethod
    def from_intrinsics(
        cls,
        K: ArrayLike,
        width: int,
        height: int,
        T_robot_cam: ArrayLike,
        *,
        near: float = 0.05,
        far: float = 4.0,
    ) -> Camera:
        """A camera with an explicit (3, 3) ``K`` (a real camera's); ``fovy_deg`` follows from fy.

        ``K`` must be ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with fx, fy > 0 (pixels need not
        be square, nor the principal point centred).
        """
        K = _check_intrinsics(K)
        fovy = float(np.rad2deg(2.0 * np.arctan(0.5 * height / K[1, 1])))
        return cls(width, height, fovy, np.asarray(T_robot_cam, dtype=np.float64), near, far, K)

    @classmethod
    def look_at(
        cls,
        eye: ArrayLike,
        target: ArrayLike,
        *,
        width: int,
        height: int,
        fovy_deg: float,
        up: ArrayLike = (0.0, 0.0, 1.0),
        near: float = 0.05,
        far: float = 4.0,
    ) -> Camera:
        """A camera at ``eye`` looking at ``target`` (robot base frame) with ``up`` up the image."""
        eye = np.asarray(eye, dtype=np.float64)
        forward = np.asarray(target, dtype=np.float64) - eye
        norm = np.linalg.norm(forward)
        if norm < 1e-9:
            raise ConfigError("look_at needs eye and target apart")
        z = forward / norm
        x = np.cross(z, np.asarray(up, dtype=np.float64))
        if np.linalg.norm(x) < 1e-6:
            raise ConfigError("look_at: the up vector is parallel to the viewing direction")
        x /= np.linalg.norm(x)
        T = np.eye(4)
        # Image y points down, so it is the negated up direction projected off the view axis.
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T[:3, 3] = eye
        return cls(width, height, fovy_deg, T, near, far)

    @property
    def fy(self) -> float:
        """Vertical focal length in pixels (the same along x unless ``intrinsics`` says otherwise)."""
        if self.intrinsics is not None:
            return float(self.intrinsics[1, 1])
        return _focal_of_fovy(self.height, self.fovy_deg)

    @property
    def K(self) -> NDArray[np.float64]:
        """(3, 3) intrinsic matrix: ``intrinsics`` where given, else that of pybullet's images
        (see the module docstring)."""
        if self.intrinsics is not None:
            return self.intrinsics.copy()
        f = self.fy
        return np.array(
            [[f, 0.0, 0.5 * self.width], [0.0, f, 0.5 * self.height - 1.0], [0.0, 0.0, 1.0]]
        )

    @property
    def T_cam_robot(self) -> NDArray[np.float64]:
        """(4, 4) inverse of ``T_robot_cam``: maps robot-frame points into the camera frame."""
        R, t = self.T_robot_cam[:3, :3], self.T_robot_cam[:3, 3]
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ t
        return T

    def project(self, points_robot: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Project robot-frame points to pixels.

        Args:
            points_robot: (N, 3) points in the robot base frame.

        Returns:
            ``uv`` (N, 2) continuous pixel coordinates (column, row) and ``depth`` (N,) along the
            optical axis; points behind the camera get depth <= 0 and meaningless ``uv``.
        """
        p = np.asarray(points_robot, dtype=np.float64).reshape(-1, 3)
        T = self.T_cam_robot
        pc = p @ T[:3, :3].T + T[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc[:, :2] / z[:, None]) @ self.K[:2, :2].T + self.K[:2, 2]
        return uv, z

    def jittered(self, rng: np.random.Generator) -> Camera:
        """This camera with DexArt's reset-time pose noise.

        The position moves by N(0, 1) * 0.015 m per robot-frame axis; the orientation turns by a
        rotation vector of N(0, 1) * 0.05 rad per axis of the camera's own frame.
        """
        T = self.T_robot_cam.copy()
        T[:3, 3] += rng.normal(0.0, JITTER_POSITION_STD_M, 3)
        turn = Rotation.from_rotvec(rng.normal(0.0, JITTER_ROTATION_STD_RAD, 3)).as_matrix()
        T[:3, :3] = T[:3, :3] @ turn
        return replace(self, T_robot_cam=T)


@dataclass(frozen=True)
class CropBox:
    """An axis-aligned box in the robot base frame; bounds in metres, inclusive."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not all(a < b for a, b in zip(self.lo, self.hi, strict=True)):
            raise ConfigError(f"crop box needs lo < hi on every axis, got {self.lo} and {self.hi}")

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Boolean mask of the (N, 3) ``points`` inside the box."""
        p = np.asarray(points).reshape(-1, 3)
        return np.all((p >= np.asarray(self.lo)) & (p <= np.asarray(self.hi)), axis=1)


def table_top_z(task: str) -> float:
    """Height of the table top in the robot base frame of ``task`` (the robot may be raised)."""
    return -ROBOT_BASE_POS[check_task(task)][2]


def crop_box(task: str) -> CropBox:
    """The robot-frame box an RL cloud of ``task`` is cropped to: object and hand, no table."""
    z0 = table_top_z(task)
    below, above = CROP_ABOVE_TABLE_M[task]
    return CropBox((CROP_X_M[0], CROP_Y_M[0], z0 + below), (CROP_X_M[1], CROP_Y_M[1], z0 + above))


# The initial camera's cloud is cut to this far around the object in x and y, keeping a rim of
# table (grasp collision checks need it) but not the whole table, which is most of the view.
OBJECT_CROP_HALF_XY_M = 0.3
OBJECT_CROP_ABOVE_TABLE_M = 0.9


def object_crop_box(task: str, object_xyz: ArrayLike) -> CropBox:
    """Robot-frame box around a placed object, from just below the table top to well above it."""
    c = np.asarray(object_xyz, dtype=float)
    z0 = table_top_z(task)
    h = OBJECT_CROP_HALF_XY_M
    return CropBox((c[0] - h, c[1] - h, z0 - 0.01), (c[0] + h, c[1] + h, z0 + OBJECT_CROP_ABOVE_TABLE_M))


def rl_camera(task: str) -> Camera:
    """The fixed DexArt-like RL observation camera of ``task`` (64x64, fovy 69.4 deg), unjittered."""
    target = np.asarray(LOOK_AT_TARGET[check_task(task)])
    return Camera.look_at(
        target + np.asarray(RL_EYE_OFFSET[task]),
        target,
        width=RL_CAMERA_SIZE[0],
        height=RL_CAMERA_SIZE[1],
        fovy_deg=RL_CAMERA_FOVY_DEG,
    )


def initial_camera(task: str, target: ArrayLike | None = None) -> Camera:
    """The grasp-proposal camera of ``task``: 320x240, in front of and above the object.

    Args:
        task: One of ``layout.TASKS``.
        target: Robot-frame point to look at; ``None`` looks at the task's nominal placement
            (``LOOK_AT_TARGET``). Pass the object's actual position when placements are spread
            wide (the "big" workspace), so the object stays centred.
    """
    aim = np.asarray(LOOK_AT_TARGET[check_task(task)] if target is None else target, dtype=float)
    return Camera.look_at(
        aim + np.asarray(INITIAL_EYE_OFFSET[task]),
        aim,
        width=INITIAL_CAMERA_SIZE[0],
        height=INITIAL_CAMERA_SIZE[1],
        fovy_deg=INITIAL_CAMERA_FOVY_DEG,
    )
