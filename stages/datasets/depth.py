"""Real depth frames as initial-camera scenes: read, back-project, crop and decimate.

A depth frame is a 16-bit single-channel PNG of depth along the optical axis in units of
``depth_scale`` metres (millimetres by default; 0 is no reading) or a float ``.npy`` in metres
(0, negative, NaN and inf are no reading). It must be undistorted (rectified): K is applied as a
pinhole model and no distortion coefficients are read. Its intrinsics come as JSON, either
``{"fx": .., "fy": .., "cx": .., "cy": ..}`` or ``{"K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]]}``
(or a bare 3x3 list), optionally with ``"width"`` and ``"height"``, which must be the image's;
other keys are ignored. Its pose is ``{"T_robot_cam": 4x4}`` or a bare 4x4 list: the OpenCV
optical frame (x right, y down, z forward) in the robot base frame, metres; a rotation block off
by rounding (up to 1e-3) is snapped to the nearest rotation.

:func:`depth_capture` turns a frame into a :class:`~stages.datasets.scenes.SceneCapture` the way
the simulated initial camera's cloud is made (``stages.datasets.views.initial_cloud``):

1. Decimate: keep every ``stride``-th pixel of every ``stride``-th row (the pixels themselves,
   not averages, so no point floats between a foreground and a background surface). The
   automatic stride is the smallest that brings the image within the simulated initial
   camera's 320x240, so a 640x480 frame is sampled like the simulated one (stride 2). The stored
   camera is the decimated image's: K scaled by ``1 / stride`` and the decimated size, so that
   the cloud is one point per pixel of the stored camera, as simulated scenes are (the grasp
   proposer rebuilds a depth image from the cloud with that K for its visibility tests).
2. Back-project every pixel with a reading (closer than ``max_depth`` where given) through K
   and move it into the robot base frame with ``T_robot_cam``.
3. Crop to ``object_crop_box(task, centre)``, the simulated scenes' box: 0.3 m either side of the
   centre in x and y, from 1 cm below the task's table top (``table_top_z``; the real table must
   be at that height in the robot frame) to 0.9 m above it, which keeps a rim of table for the
   grasp collision checks. The centre is ``object_xyz`` where given (robot frame). Otherwise it
   is estimated: the median x, y of the points above the table (1 cm and more) inside the
   task's workspace box ``crop_box(task)`` (x 0.15 to 1.2 m, the table's width in y, up to the
   task's height limit), then once more the median of those within 0.3 m of that in x and y,
   so that clutter at the workspace's edge moves it little. The capture's ``object_xyz`` is the
   centre used (the estimate at table height) and its yaw is NaN: a real frame has no known
   placement. A crop with no point, or with only table, is refused.

Example::

    depth = read_depth(Path("frame.png"))
    K, size = read_intrinsics(Path("K.json"))
    T = read_camera_pose(Path("T.json"))
    capture, info = depth_capture("laptop", depth, K, T)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.core.errors import ConfigError, InputNotFoundError
from stages.datasets.scenes import SceneCapture
from stages.sim.cameras import (
    INITIAL_CAMERA_SIZE,
    OBJECT_CROP_HALF_XY_M,
    Camera,
    crop_box,
    object_crop_box,
    table_top_z,
)

# Metres per unit of a 16-bit depth PNG: millimetres, as RealSense, Azure Kinect and most
# RGB-D datasets write them.
DEPTH_PNG_SCALE_M = 0.001
# Pillow's modes of a 16-bit single-channel PNG ("I" in older versions).
_PNG_16BIT_MODES = ("I;16", "I;16B", "I;16L", "I;16N", "I")
# How far a pose's rotation block may be from a rotation before it is refused, not snapped.
POSE_ROTATION_TOL = 1e-3
# Farther than this from the robot base, a pose's translation is surely not in metres.
POSE_MAX_TRANSLATION_M = 10.0


@dataclass(frozen=True)
class DepthInfo:
    """What became of a depth frame: for the artifact's meta and the stage's report."""

    input_size: tuple[int, int]  # (width, height) of the frame as read
    input_K: NDArray[np.float64]  # (3, 3) its intrinsics as given
    stride: int  # pixel decimation
    readings: int  # decimated pixels with a reading (within max_depth)
    kept: int  # points inside the crop box
    centre_given: bool  # object_xyz was given, not estimated

    def meta(self) -> dict[str, Any]:
        return {
            "input_size": list(self.input_size),
            "input_K": self.input_K.tolist(),
            "stride": self.stride,
            "readings": self.readings,
            "points": self.kept,
            "object_xyz": "given" if self.centre_given else "estimated from the points above the table",
        }


def _require_file(path: Path, what: str, option: str) -> None:
    if not path.exists():
        raise InputNotFoundError(f"{what} {path} does not exist; pass an existing file to {option}")
    if not path.is_file():
        raise ConfigError(f"{what} {path} is not a file; pass a file to {option}")


def _read_json(path: Path, what: str, option: str) -> Any:
    _require_file(path, what, option)
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{path} is not valid JSON ({err}); pass the {what} as JSON to {option}") from None


def _matrix(value: Any, shape: tuple[int, int], where: str, form: str) -> NDArray[np.float64]:
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{where} must be a {shape[0]}x{shape[1]} list of numbers {form}, "
                          f"got {value!r:.80}") from None
    if m.shape != shape:
        raise ConfigError(f"{where} must be a {shape[0]}x{shape[1]} matrix {form}, got shape "
                          f"{m.shape}")
    if not np.all(np.isfinite(m)):
        raise ConfigError(f"{where} must be finite, got {m.tolist()}")
    return m


def read_depth(path: Path, depth_scale: float | None = None) -> NDArray[np.float64]:
    """A depth frame in metres, (H, W), NaN where there is no reading.

    Args:
        path: a 16-bit PNG (units of ``depth_scale`` m) or a ``.npy`` of float metres.
        depth_scale: metres per PNG unit; None is millimetres. Not for ``.npy`` (metres already).
    """
    path = Path(path)
    _require_file(path, "depth image", "--depth")
    suffix = path.suffix.lower()
    if suffix == ".png":
        scale = DEPTH_PNG_SCALE_M if depth_scale is None else float(depth_scale)
        if not (math.isfinite(scale) and scale > 0):
            raise ConfigError(f"--depth-scale must be positive metres per PNG unit, got {depth_scale}")
        raw = _read_png16(path)
        depth = raw.astype(np.float64) * scale
        depth[raw == 0] = np.nan
    elif suffix == ".npy":
        if depth_scale is not None:
            raise ConfigError("--depth-scale applies to 16-bit PNG depth only; a .npy depth holds "
                              "metres already: drop --depth-scale")
        depth = _read_npy(path)
    else:
        raise ConfigError(f"{path} is neither .png nor .npy; pass --depth a 16-bit PNG "
                          "(millimetres) or a .npy (float metres)")
    if not np.any(np.isfinite(depth)):
        raise ConfigError(f"{path} holds no depth reading (every pixel is 0 or invalid); pass a "
                          "depth frame that sees the scene")
    return depth


def _read_png16(path: Path) -> NDArray[np.int64]:
    from PIL import Image, UnidentifiedImageError  # Pillow comes with matplotlib

    try:
        with Image.open(path) as im:
            im.load()
            mode, fmt = im.mode, im.format
            raw = np.array(im)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as err:
        raise ConfigError(f"cannot read {path} as an image ({err}); pass --depth a 16-bit "
                          "single-channel PNG") from None
    if fmt != "PNG":
        raise ConfigError(f"{path} is a {fmt} image, not a PNG; pass --depth a 16-bit PNG or a .npy")
    if mode not in _PNG_16BIT_MODES or raw.ndim != 2:
        kind = "an 8-bit" if mode in ("1", "L", "P") else "a colour or multi-channel"
        raise ConfigError(f"{path} is {kind} PNG (mode {mode}); a depth PNG must be 16-bit "
                          "single-channel (millimetres, 0 = no reading), as depth cameras write it")
    raw = raw.astype(np.int64)
    if raw.min() < 0 or raw.max() > 65535:
        raise ConfigError(f"{path} holds values outside 0..65535; pass a 16-bit depth PNG")
    return raw


def _read_npy(path: Path) -> NDArray[np.float64]:
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise ConfigError(f"cannot read {path} as a .npy array ({err}); pass --depth a .npy of "
                          "float metres (H, W)") from None
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim != 2:
        raise ConfigError(f"{path} has shape {arr.shape}; a .npy depth must be (height, width)")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ConfigError(f"{path} holds {arr.dtype}, not float metres; save raw sensor units as a "
                          "16-bit PNG (with --depth-scale) or convert to metres")
    depth = arr.astype(np.float64)
    with np.errstate(invalid="ignore"):
        depth[~(np.isfinite(depth) & (depth > 0))] = np.nan
    return depth


def read_intrinsics(path: Path) -> tuple[NDArray[np.float64], tuple[int, int] | None]:
    """The (3, 3) K of a JSON file and its (width, height), None where the file gives none."""
    path = Path(path)
    doc = _read_json(path, "intrinsics", "--intrinsics")
    form = "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]"
    where = f"K in {path}"
    if isinstance(doc, list):
        K = _matrix(doc, (3, 3), where, form)
        size = None
    elif isinstance(doc, dict):
        keys = ("fx", "fy", "cx", "cy")
        has = [k for k in keys if k in doc]
        if "K" in doc and has:
            raise ConfigError(f"{path} gives both K and {', '.join(has)}; keep one of the two")
        if "K" in doc:
            K = _matrix(doc["K"], (3, 3), where, form)
        elif len(has) == 4:
            try:
                fx, fy, cx, cy = (float(doc[k]) for k in keys)
            except (TypeError, ValueError):
                raise ConfigError(f"{path}: fx, fy, cx, cy must be numbers, got "
                                  f"{[doc[k] for k in keys]}") from None
            K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
            if not np.all(np.isfinite(K)):
                raise ConfigError(f"{path}: fx, fy, cx, cy must be finite, got {[fx, fy, cx, cy]}")
        else:
            missing = [k for k in keys if k not in doc]
            raise ConfigError(f"{path} lacks {', '.join(missing)}; give fx, fy, cx, cy (pixels) or "
                              f"K = {form}")
        size = _image_size(doc, path)
    else:
        raise ConfigError(f"{path} must hold a JSON object with fx, fy, cx, cy or K, got "
                          f"{type(doc).__name__}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ConfigError(f"{where} needs focal lengths fx, fy > 0 (pixels), got fx={K[0, 0]}, "
                          f"fy={K[1, 1]}")
    if K[1, 0] != 0 or np.any(K[2] != (0.0, 0.0, 1.0)):
        raise ConfigError(f"{where} must be {form} (a skew s in row 0 is allowed), got {K.tolist()}")
    return K, size


def _image_size(doc: dict[str, Any], path: Path) -> tuple[int, int] | None:
    given = [k for k in ("width", "height") if k in doc]
    if not given:
        return None
    if len(given) == 1:
        raise ConfigError(f"{path} gives {given[0]} alone; give both width and height or neither")
    w, h = doc["width"], doc["height"]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (w, h)):
        raise ConfigError(f"{path}: width and height must be positive integers, got {w!r}, {h!r}")
    return int(w), int(h)


def read_camera_pose(path: Path) -> NDArray[np.float64]:
    """``T_robot_cam`` (4, 4) of a JSON file, its rotation snapped to the nearest rotation."""
    path = Path(path)
    doc = _read_json(path, "camera pose", "--camera-pose")
    if isinstance(doc, dict):
        if "T_robot_cam" not in doc:
            raise ConfigError(f"{path} lacks T_robot_cam; give {{\"T_robot_cam\": 4x4}}, the "
                              "camera's optical frame in the robot base frame")
        doc = doc["T_robot_cam"]
    form = "(rotation and translation in metres, last row 0 0 0 1)"
    T = _matrix(doc, (4, 4), f"T_robot_cam in {path}", form)
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=1e-9):
        raise ConfigError(f"T_robot_cam in {path} must end with the row 0 0 0 1, got {T[3].tolist()}")
    R = T[:3, :3]
    off = float(np.abs(R @ R.T - np.eye(3)).max())
    if off > POSE_ROTATION_TOL or np.linalg.det(R) <= 0:
        raise ConfigError(f"T_robot_cam in {path} is not a rigid transform: its 3x3 block is not a "
                          f"rotation (max |R R^T - I| = {off:.3g}, det {np.linalg.det(R):.3g}); pass "
                          "an orthonormal rotation with det +1")
    t = T[:3, 3]
    if np.linalg.norm(t) > POSE_MAX_TRANSLATION_M:
        raise ConfigError(f"T_robot_cam in {path} puts the camera {np.linalg.norm(t):.1f} m from the "
                          "robot base; give the translation in metres")
    u, _, vt = np.linalg.svd(R)
    T = T.copy()
    T[:3, :3] = u @ vt
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def auto_stride(width: int, height: int) -> int:
    """The smallest pixel stride that brings a frame within the simulated initial camera's size."""
    max_w, max_h = INITIAL_CAMERA_SIZE
    return max(1, math.ceil(width / max_w), math.ceil(height / max_h))


def decimate(
    depth: NDArray[np.float64], K: ArrayLike, stride: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Every ``stride``-th pixel of every ``stride``-th row from the top-left, and the K of the
    smaller image (pixel ``(u, v)`` of it is pixel ``(stride u, stride v)`` of the frame)."""
    if stride < 1:
        raise ConfigError(f"the pixel stride must be at least 1, got {stride}")
    K2 = np.array(K, dtype=np.float64)
    K2[:2] /= stride
    return depth[::stride, ::stride], K2


def backproject(depth: NDArray[np.float64], K: ArrayLike) -> NDArray[np.float64]:
    """Camera-frame (OpenCV) points of every pixel with a finite depth, in row-major order."""
    K = np.asarray(K, dtype=np.float64)
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u]
    y = (v - K[1, 2]) / K[1, 1]
    x = (u - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.column_stack([x * z, y * z, z])


def estimate_object_xyz(task: str, points: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The crop centre of a real cloud (robot frame, table height), or None if nothing is above
    the table in the task's workspace (see the module docstring)."""
    above = points[crop_box(task).contains(points)]
    if len(above) == 0:
        return None
    xy = np.median(above[:, :2], axis=0)
    near = above[np.all(np.abs(above[:, :2] - xy) <= OBJECT_CROP_HALF_XY_M, axis=1), :2]
    if len(near):
        xy = np.median(near, axis=0)
    return np.array([xy[0], xy[1], table_top_z(task) + 0.0])  # + 0.0: no -0.0


def depth_capture(
    task: str,
    depth: NDArray[np.float64],
    K: ArrayLike,
    T_robot_cam: ArrayLike,
    *,
    object_xyz: ArrayLike | None = None,
    max_depth: float | None = None,
    stride: int = 0,
    name: str = "the depth frame",
) -> tuple[SceneCapture, DepthInfo]:
    """One real frame as a scene capture (see the module docstring for the steps).

    Args:
        task: one of ``layout.TASKS``: its table height and crop boxes.
        depth: (H, W) metres along the optical axis, NaN where there is no reading.
        K: (3, 3) intrinsics of ``depth``.
        T_robot_cam: (4, 4) pose of the optical frame in the robot base frame.
        object_xyz: crop centre, robot frame; None estimates it.
        max_depth: drop readings farther than this (m); None keeps all.
        stride: pixel decimation; 0 is :func:`auto_stride`.
        name: how errors name the frame.
    """
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_robot_cam, dtype=np.float64)
    height, width = depth.shape
    step = auto_stride(width, height) if stride == 0 else stride
    small, K_small = decimate(depth, K, step)
    if max_depth is not None:
        small = np.where(small <= max_depth, small, np.nan)
    camera = Camera.from_intrinsics(K_small, small.shape[1], small.shape[0], T)
    points_cam = backproject(small, K_small)
    if len(points_cam) == 0:
        raise ConfigError(f"{name} has no reading within --max-depth {max_depth} m; raise --max-depth")
    points = points_cam @ T[:3, :3].T + T[:3, 3]
    if object_xyz is None:
        centre = estimate_object_xyz(task, points)
        if centre is None:
            box = crop_box(task)
            raise ConfigError(
                f"no point of {name} lies above the table in the {task} workspace (robot frame "
                f"{_box_text(box.lo, box.hi)}); check --camera-pose (T_robot_cam: the optical "
                "frame in the robot base frame) and the depth units, or pass --object-xyz"
            )
    else:
        centre = np.asarray(object_xyz, dtype=np.float64).reshape(3)
    box = object_crop_box(task, centre)
    keep = box.contains(points)
    xyz_text = ", ".join(f"{c:.3f}" for c in centre)
    if not keep.any():
        raise ConfigError(
            f"no point of {name} lies in the crop box around ({xyz_text}) (robot frame "
            f"{_box_text(box.lo, box.hi)}); check --object-xyz, --camera-pose and the depth units"
        )
    kept = points[keep]
    if not np.any(kept[:, 2] > table_top_z(task) + 0.01):
        raise ConfigError(
            f"the crop box around ({xyz_text}) holds only table in {name}: no point above the "
            "table top; pass --object-xyz where the object stands, or check --camera-pose"
        )
    capture = SceneCapture(kept.astype(np.float32), None, camera, -1, -1, centre.copy(), float("nan"))
    info = DepthInfo((width, height), K.copy(), step, len(points), len(kept), object_xyz is not None)
    return capture, info


def _box_text(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> str:
    return ", ".join(f"{a} {lo[k]:.2f}..{hi[k]:.2f}" for k, a in enumerate("xyz"))
