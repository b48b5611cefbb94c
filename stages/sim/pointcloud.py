"""Labelled point clouds of pybullet bodies seen by a `Camera`, and DexArt's cloud processing.

Two renderers give the same cloud, one point per occupied pixel, in the robot base frame:

- `render_cloud`, the reference: pybullet's TinyRenderer depth buffer and segmentation mask,
  back-projected. About 10 ms for a 64x64 frame, whatever is in view.
- `CloudSensor.render`, the fast path (about 1 ms for a 64x64 frame of the robot and an
  object): every link's visual (or collision) surface is sampled once (more samples are added
  only when a closer or finer camera needs them); a frame fetches the link poses, moves the
  samples that face the camera into its frame, projects them and keeps the nearest per pixel
  with a numpy z-buffer, correcting silhouettes to the renderer's pixel-centre rule. The kept
  sample is then moved along its tangent plane onto the pixel's centre ray, where the renderer
  would have hit the surface, so both paths agree to well under a millimetre inside surfaces.
  It is built for small images: at 320x240 it is only about as fast as TinyRenderer.

`sample_cloud` crops, downsamples to a fixed size and adds DexArt's multiplicative noise.

Example::

    sensor = CloudSensor([(robot_id, robot_labels), (object_id, {-1: 1, 0: 2})],
                         robot_base_pos=ROBOT_BASE_POS["laptop"])
    points, labels = sensor.render(rl_camera("laptop").jittered(rng))
    obs_points, obs_labels = sample_cloud(points, labels, rng, box=crop_box("laptop"))
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple, TypeAlias

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from stages.core.errors import ConfigError, SimulationError
from stages.sim.bullet import p
from stages.sim.cameras import Camera, CropBox
from stages.sim.layout import PointLabel

logger = logging.getLogger(__name__)

Labeler: TypeAlias = Callable[[int, int], int] | Mapping[tuple[int, int], int]
"""Maps (body id, link index) to a `PointLabel`; the base link is -1. A Mapping's missing keys
are BACKGROUND."""

LinkLabels: TypeAlias = int | Mapping[int, int]
"""One label for every link of a body, or a label per link index (-1 is the base)."""

# Surface samples per pixel footprint that a fast frame aims for: with random (Poisson) samples
# a pixel stays empty with probability exp(-4), about 2 %.
SAMPLES_PER_PIXEL = 4.0
# Enough for the 64x64 RL camera down to 0.4 m from a surface (see `required_points_per_m2`);
# a sensor grows a link's samples on demand up to the maximum, enough for the 320x240 initial
# camera (58 deg field of view) down to 0.43 m.
DEFAULT_POINTS_PER_M2 = 55_000.0
MAX_POINTS_PER_M2 = 1_000_000.0
# DexArt: each cloud point is scaled by 1 + N(0, 1) * 0.005 in the robot base frame.
CLOUD_NOISE_STD = 0.005
CLOUD_POINTS = 512

_SEG_BODY_MASK = (1 << 24) - 1
# OpenGL's camera looks down -z with y up; OpenCV's (ours) looks down +z with y down.
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
# A kept sample moves onto its pixel's centre ray only along a surface not seen edge-on, and by
# at most this many pixel footprints; otherwise the sample itself is emitted.
_MIN_SNAP_COS = 0.1
_MAX_SNAP_PIXELS = 2.0
# A straight edge covers a pixel's centre exactly when the part of the pixel it covers has its
# centroid within 0.25 px of the centre; 0.3 allows for the scatter of a centroid of a few
# samples, which otherwise erodes silhouettes (tuned against TinyRenderer's pixel counts).
_EDGE_CENTROID_PX = 0.3
# Samples this many pixel footprints behind a pixel's nearest one still count as its surface.
_FRONT_DEPTH_PIXELS = 3.0


class RenderedCloud(NamedTuple):
    """A cloud from `render_cloud`: one point per pixel that sees a body, in pixel order."""

    points: NDArray[np.float32]  # (M, 3) robot base frame
    labels: NDArray[np.int8]  # (M,) PointLabel
    body: NDArray[np.int32]  # (M,) pybullet body id
    link: NDArray[np.int32]  # (M,) link index, -1 for the base


def required_points_per_m2(
    camera: Camera, distance_m: float, samples_per_pixel: float = SAMPLES_PER_PIXEL
) -> float:
    """Sample density a `CloudSensor` needs so ``camera`` sees dense surfaces ``distance_m`` away.

    A pixel's footprint on a surface facing the camera at distance d is (d / f)^2 square metres.
    """
    return samples_per_pixel * (camera.fy / distance_m) ** 2


def _world_from_robot(robot_base_pos: ArrayLike) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, 3] = np.asarray(robot_base_pos, dtype=np.float64)
    return T


def _quat_matrices(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(L, 3, 3) rotation matrices of (L, 4) unit quaternions in pybullet's (x, y, z, w) order."""
    x, y, z, w = q.T
    return np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    ).reshape(-1, 3, 3)  # fmt: skip


def _pose_matrix(pos: Sequence[float], quat: Sequence[float]) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = _quat_matrices(np.asarray([quat], dtype=np.float64))[0]
    T[:3, 3] = pos
    return T


def _resolve_labeler(labeler: Labeler) -> Callable[[int, int], int]:
    if isinstance(labeler, Mapping):
        table = dict(labeler)
        return lambda body, link: table.get((body, link), int(PointLabel.BACKGROUND))
    return labeler


def render_cloud(
    camera: Camera,
    labeler: Labeler,
    *,
    client: int = 0,
    robot_base_pos: ArrayLike = (0.0, 0.0, 0.0),
) -> RenderedCloud:
    """Render ``camera`` with TinyRenderer and back-project every pixel that sees a body.

    Args:
        camera: The camera; its pose is in the robot base frame.
        labeler: Label of each (body id, link index) hit.
        client: pybullet physics client id.
        robot_base_pos: World position of the robot base frame (``layout.ROBOT_BASE_POS``).

    Returns:
        The labelled cloud in the robot base frame, one point per hit pixel in row-major order.
    """
    w, h = camera.width, camera.height
    T_world_gl = _world_from_robot(robot_base_pos) @ camera.T_robot_cam @ _GL_FROM_CV
    # pybullet takes column-major 4x4 matrices.
    view = np.linalg.inv(T_world_gl).T.reshape(-1).tolist()
    proj = p.computeProjectionMatrixFOV(
        fov=camera.fovy_deg, aspect=w / h, nearVal=camera.near, farVal=camera.far
    )
    _, _, _, depth_buffer, seg = p.getCameraImage(
        w,
        h,
        viewMatrix=view,
        projectionMatrix=proj,
        renderer=p.ER_TINY_RENDERER,
        flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
        physicsClientId=client,
    )
    depth_buffer = np.asarray(depth_buffer, dtype=np.float64).reshape(-1)
    seg = np.asarray(seg, dtype=np.int64).reshape(-1)
    pixel = np.flatnonzero((seg >= 0) & (depth_buffer < 1.0))
    d = depth_buffer[pixel]
    near, far = camera.near, camera.far
    # Invert OpenGL's perspective depth mapping to metric depth along the optical axis.
    z = far * near / (far - (far - near) * d)
    K = camera.K
    pc = np.column_stack(
        [(pixel % w - K[0, 2]) * z / K[0, 0], (pixel // w - K[1, 2]) * z / K[1, 1], z]
    )
    points = pc @ camera.T_robot_cam[:3, :3].T + camera.T_robot_cam[:3, 3]

    values = seg[pixel]
    body = (values & _SEG_BODY_MASK).astype(np.int32)
    link = ((values >> 24) - 1).astype(np.int32)
    uniq, inverse = np.unique(values, return_inverse=True)
    label_of = _resolve_labeler(labeler)
    lut = np.array(
        [label_of(int(v & _SEG_BODY_MASK), int((v >> 24) - 1)) for v in uniq], dtype=np.int8
    )
    return RenderedCloud(points.astype(np.float32), lut[inverse.reshape(-1)], body, link)


# The surfaces of pybullet shapes, per process: an env rebuilds its world at every reset, and
# loading the same robot and object meshes again was a third of a reset. Keyed by the shape's
# type, dimensions and file (with the file's mtime and size, so an edited mesh is reloaded);
# the arrays are read-only and what `_shape_mesh` would build afresh, so nothing changes.
_SHAPES: dict[tuple, tuple[NDArray[np.float64], NDArray[np.int64]] | None] = {}
_SHAPES_MAX = 4096


def _shape_surface(geometry: int, dims: Sequence[float], filename: bytes, where: str
                   ) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    """(vertices, faces) of one pybullet shape in its own frame (see `_shape_mesh`), cached."""
    key: tuple = (geometry, tuple(float(d) for d in dims), filename)
    if geometry == p.GEOM_MESH:
        try:
            stat = Path(filename.decode()).stat()
            key += (stat.st_mtime_ns, stat.st_size)
        except (OSError, ValueError):  # missing: _shape_mesh says so
            return _surface_of(_shape_mesh(geometry, dims, filename, where))
    if key not in _SHAPES:
        if len(_SHAPES) >= _SHAPES_MAX:
            _SHAPES.clear()
        _SHAPES[key] = _surface_of(_shape_mesh(geometry, dims, filename, where))
    return _SHAPES[key]


def _surface_of(mesh: trimesh.Trimesh | None) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    if mesh is None:
        return None
    vertices, faces = np.array(mesh.vertices, dtype=np.float64), np.array(mesh.faces, dtype=np.int64)
    vertices.flags.writeable = faces.flags.writeable = False
    return vertices, faces


def _shape_mesh(geometry: int, dims: Sequence[float], filename: bytes, where: str
                ) -> trimesh.Trimesh | None:
    """The surface of one pybullet shape in its own frame; None for unbounded shapes."""
    if geometry == p.GEOM_BOX:
        return trimesh.creation.box(extents=dims[:3])
    if geometry == p.GEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=3, radius=dims[0])
    # pybullet reports cylinders and capsules as (length, radius), along z.
    if geometry == p.GEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=dims[1], height=dims[0], sections=48)
    if geometry == p.GEOM_CAPSULE:
        return trimesh.creation.capsule(height=dims[0], radius=dims[1])
    if geometry == p.GEOM_MESH:
        path = Path(filename.decode())
        if not filename or not path.is_file():
            raise SimulationError(
                f"cannot sample {where}: mesh file {str(path)!r} not found (pybullet reports "
                "mesh paths as resolved when the URDF was loaded; load URDFs by absolute path)"
            )
        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as err:  # trimesh raises many types for unreadable files
            raise SimulationError(f"cannot sample {where}: {path} does not load ({err})") from err
        return trimesh.Trimesh(mesh.vertices * np.asarray(dims[:3]), mesh.faces, process=False)
    logger.debug("not sampling %s: geometry type %d is unbounded or unsupported", where, geometry)
    return None


def _sample_triangles(
    triangles: NDArray[np.float64], count: int, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``count`` independent area-uniform samples on (F, 3, 3) triangles, with face normals.

    The normals point outward for consistently wound meshes. As the samples are independent,
    any prefix of them is itself an area-uniform sample. Sample i takes the generator's doubles
    3i to 3i + 2, so drawing n then m samples gives the n + m of one draw: a sensor whose links
    grew in steps (cameras seen earlier) renders what a fresh one does.
    """
    edge1 = triangles[:, 1] - triangles[:, 0]
    edge2 = triangles[:, 2] - triangles[:, 0]
    cross = np.cross(edge1, edge2)
    double_area = np.linalg.norm(cross, axis=1)
    u = rng.random((count, 3))
    face = np.searchsorted(np.cumsum(double_area), u[:, 0] * double_area.sum())
    face = np.minimum(face, len(triangles) - 1)
    # Folding the unit square onto the triangle keeps the density uniform.
    a, b = u[:, 1].copy(), u[:, 2].copy()
    flip = a + b > 1.0
    a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
    points = triangles[face, 0] + a[:, None] * edge1[face] + b[:, None] * edge2[face]
    normals = cross[face] / np.maximum(double_area[face], 1e-30)[:, None]
    return points, normals


@dataclass(frozen=True)
class _LinkSurface:
    """One link's surface triangles, in the link's inertial (centre of mass) frame."""

    body: int
    link: int
    label: int
    triangles: NDArray[np.float64]  # (F, 3, 3)
    area_m2: float
    rng: np.random.Generator  # continues the link's sample sequence when it grows


class CloudSensor:
    """Fast labelled depth clouds of a fixed set of pybullet bodies (see the module docstring).

    Build it once per world, after loading the bodies (rebuild it if bodies are added or
    removed); call `render` at every step. Each link's surface is sampled at construction with
    ``points_per_m2``; a frame uses only as many of a link's samples as its distance from the
    camera needs (``SAMPLES_PER_PIXEL`` per pixel footprint) and skips links outside the view,
    so the cost follows what the camera sees. When a camera needs more samples of a link than
    it has (a closer or finer camera), the link gets more, once, up to ``max_points_per_m2``.
    Rendering is deterministic given the seed and the sequence of cameras.

    Leave out bodies that only the crop box would remove and that hide nothing inside it (table,
    floor, robot pedestal): a large table is most of a scene's surface, hence of its samples.
    Planes and heightfields are never sampled. Spheres, capsules and cylinders are sampled as the
    true shapes; TinyRenderer draws them as coarse hulls that lie up to about 7 % of the radius
    inside (capsule ends as cones), so `render_reference` differs from `render` there.

    Args:
        bodies: ``(body_id, labels)`` pairs; ``labels`` is one `PointLabel` for the whole body or
            a mapping from link index (-1 for the base) to label covering every link with shapes.
        client: pybullet physics client id.
        robot_base_pos: World position of the robot base frame (``layout.ROBOT_BASE_POS``).
        points_per_m2: Initial surface sample density.
        max_points_per_m2: Density a link may grow to; bounds memory (28 bytes a sample).
        geometry: Sample the shapes TinyRenderer draws ("visual") or the physics ones ("collision").
        seed: Seed of the surface sampling.

    Raises:
        ConfigError: A link with shapes has no label, no body has any shape, or a density is
            not positive.
        SimulationError: A mesh file is missing or unreadable.
    """

    def __init__(
        self,
        bodies: Sequence[tuple[int, LinkLabels]],
        *,
        client: int = 0,
        robot_base_pos: ArrayLike = (0.0, 0.0, 0.0),
        points_per_m2: float = DEFAULT_POINTS_PER_M2,
        max_points_per_m2: float = MAX_POINTS_PER_M2,
        geometry: Literal["visual", "collision"] = "visual",
        seed: int = 0,
    ) -> None:
        if geometry not in ("visual", "collision"):
            raise ConfigError(f"unknown geometry {geometry!r}; expected one of visual, collision")
        if not 0 < points_per_m2 <= max_points_per_m2:
            raise ConfigError(
                f"need 0 < points_per_m2 <= max_points_per_m2, got {points_per_m2} and "
                f"{max_points_per_m2}"
            )
        self.client = client
        self.max_points_per_m2 = float(max_points_per_m2)
        self._T_robot_world = np.linalg.inv(_world_from_robot(robot_base_pos))
        self._labels_by_key: dict[tuple[int, int], int] = {}
        self._short_warned = False
        self._surfaces: list[_LinkSurface] = []
        for order, (body, labels) in enumerate(bodies):
            for link, triangles in self._link_triangles(body, geometry).items():
                label = self._link_label(body, link, labels)
                self._labels_by_key[(body, link)] = label
                cross = np.cross(
                    triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
                )
                area = 0.5 * float(np.linalg.norm(cross, axis=1).sum())
                rng = np.random.default_rng([seed, order, link + 1])
                self._surfaces.append(_LinkSurface(body, link, label, triangles, area, rng))
        if not self._surfaces:
            raise ConfigError("CloudSensor got no body with a shape to sample; pass body ids")
        self._queries = self._pose_queries()
        self._link_labels = np.array([s.label for s in self._surfaces], dtype=np.int8)
        self._area = np.array([s.area_m2 for s in self._surfaces])
        # Bounding boxes in the links' inertial frames.
        lo = np.array([s.triangles.min(axis=(0, 1)) for s in self._surfaces])
        hi = np.array([s.triangles.max(axis=(0, 1)) for s in self._surfaces])
        self._centre = 0.5 * (lo + hi)
        self._half = 0.5 * (hi - lo)
        self._count = np.zeros(len(self._surfaces), dtype=np.intp)
        self._points = np.empty((0, 3), np.float32)
        self._normals = np.empty((0, 3), np.float32)
        self._grow(np.maximum(1, np.ceil(self._area * points_per_m2).astype(np.intp)))

    @property
    def labeler(self) -> dict[tuple[int, int], int]:
        """The (body id, link index) -> label map, for `render_cloud`."""
        return dict(self._labels_by_key)

    @property
    def num_samples(self) -> int:
        """Surface samples held now, over all links."""
        return len(self._points)

    def _link_triangles(self, body: int, geometry: str) -> dict[int, NDArray[np.float64]]:
        """(F, 3, 3) surface triangles of each link of ``body``, in the link's inertial frame."""
        c = self.client
        shapes: list[tuple[int, int, tuple[float, ...], bytes, NDArray[np.float64]]] = []
        if geometry == "visual":
            for shape in p.getVisualShapeData(body, physicsClientId=c):
                link = shape[1]
                # Visual frames are given in the link (URDF joint) frame; move them to the
                # inertial frame, whose world pose getLinkState and getBasePosition report.
                inertial_pos, inertial_orn = p.getDynamicsInfo(body, link, physicsClientId=c)[3:5]
                T_inertial_link = np.linalg.inv(_pose_matrix(inertial_pos, inertial_orn))
                T = T_inertial_link @ _pose_matrix(shape[5], shape[6])
                shapes.append((link, shape[2], shape[3], shape[4], T))
        else:
            for link in range(-1, p.getNumJoints(body, physicsClientId=c)):
                # Collision frames are already in the inertial frame. Entry 1 (link index) is
                # garbage for compound shapes, so the queried link is used.
                for shape in p.getCollisionShapeData(body, link, physicsClientId=c):
                    T = _pose_matrix(shape[5], shape[6])
                    shapes.append((link, shape[2], shape[3], shape[4], T))
        per_link: dict[int, list[NDArray[np.float64]]] = {}
        for link, geom, dims, filename, T in shapes:
            surface = _shape_surface(geom, dims, filename, f"body {body} link {link}")
            if surface is not None:
                vertices, faces = surface
                triangles = vertices[faces] @ T[:3, :3].T + T[:3, 3]
                per_link.setdefault(link, []).append(triangles)
        return {link: np.concatenate(tris) for link, tris in sorted(per_link.items())}

    def _link_label(self, body: int, link: int, labels: LinkLabels) -> int:
        if isinstance(labels, Mapping):
            if link not in labels:
                name = (
                    p.getBodyInfo(body, physicsClientId=self.client)[0]
                    if link < 0
                    else p.getJointInfo(body, link, physicsClientId=self.client)[12]
                ).decode()
                raise ConfigError(
                    f"body {body} link {link} ({name}) has shapes but no label; add it to the "
                    f"body's labels (labelled links: {sorted(labels)})"
                )
            return int(labels[link])
        return int(labels)

    def _pose_queries(self) -> list[tuple[int, int | None, NDArray[np.intp], list[int]]]:
        """Per body: its base's row, its other links' rows and their link indices.

        A frame asks pybullet once per body: getBasePositionAndOrientation for the base and one
        batched getLinkStates for the rest.
        """
        rows_by_body: dict[int, list[int]] = {}
        for row, s in enumerate(self._surfaces):
            rows_by_body.setdefault(s.body, []).append(row)
        queries = []
        for body, rows in rows_by_body.items():
            base_row = next((r for r in rows if self._surfaces[r].link < 0), None)
            link_rows = [r for r in rows if self._surfaces[r].link >= 0]
            links = [self._surfaces[r].link for r in link_rows]
            queries.append((body, base_row, np.array(link_rows, dtype=np.intp), links))
        return queries

    def _grow(self, counts: NDArray[np.intp]) -> None:
        """Give each link ``counts`` samples (at least as many as now), new ones appended.

        All links' samples are stacked in link order, so a frame touches a few contiguous
        arrays; growing restacks them.
        """
        start = np.concatenate([[0], np.cumsum(self._count)[:-1]])
        points, normals = [], []
        for row, surface in enumerate(self._surfaces):
            old = slice(start[row], start[row] + self._count[row])
            points.append(self._points[old])
            normals.append(self._normals[old])
            if counts[row] > self._count[row]:
                new = _sample_triangles(
                    surface.triangles, int(counts[row] - self._count[row]), surface.rng
                )
                points.append(new[0].astype(np.float32))
                normals.append(new[1].astype(np.float32))
        self._count = np.maximum(counts, self._count)
        self._start = np.concatenate([[0], np.cumsum(self._count)[:-1]])
        self._points = np.concatenate(points)
        self._normals = np.concatenate(normals)
        self._normal_dot_point = np.einsum("ij,ij->i", self._normals, self._points)
        logger.debug("CloudSensor: %d links, %d samples", len(self._count), len(self._points))

    def _inertial_poses(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World positions (L, 3) and rotations (L, 3, 3) of every sampled link's inertial frame."""
        n = len(self._surfaces)
        pos = np.empty((n, 3))
        quat = np.empty((n, 4))
        c = self.client
        for body, base_row, link_rows, links in self._queries:
            if base_row is not None:
                pos[base_row], quat[base_row] = p.getBasePositionAndOrientation(
                    body, physicsClientId=c
                )
            if links:
                states = p.getLinkStates(body, links, physicsClientId=c)
                pos[link_rows] = [s[0] for s in states]
                quat[link_rows] = [s[1] for s in states]
        return pos, _quat_matrices(quat)

    def render(self, camera: Camera) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """The labelled cloud ``camera`` sees now: one point per occupied pixel.

        Args:
            camera: The camera; its pose is in the robot base frame.

        Returns:
            ``points`` (M, 3) float32 in the robot base frame and ``labels`` (M,) int8
            `PointLabel` values, in row-major pixel order.
        """
        pos, rot = self._inertial_poses()
        T_cam_world = camera.T_cam_robot @ self._T_robot_world
        R_cw, t_cw = T_cam_world[:3, :3], T_cam_world[:3, 3]
        R = R_cw @ rot  # (L, 3, 3) link inertial frame -> camera
        t = pos @ R_cw.T + t_cw
        camera_in_link = -np.einsum("lji,lj->li", R, t)
        counts = self._counts_in_view(
            camera, np.einsum("lij,lj->li", R, self._centre) + t, camera_in_link
        )
        rows = np.flatnonzero(counts)
        if len(rows) == 0:
            return np.empty((0, 3), np.float32), np.empty(0, np.int8)

        # Keep the samples whose surface faces the camera (TinyRenderer culls back faces too),
        # n . (camera - p) > 0 in the link's frame with n . p precomputed, and move them into
        # the camera frame, link by link, into one buffer.
        eye = camera_in_link.astype(np.float32)
        R32, t32 = R.astype(np.float32), t.astype(np.float32)
        total = int(counts.sum())
        pts = np.empty((total, 3), np.float32)
        sample = np.empty(total, np.intp)
        sizes = np.empty(len(rows), np.intp)
        end = 0
        for i, row in enumerate(rows):
            first = slice(self._start[row], self._start[row] + counts[row])
            facing = np.flatnonzero(self._normals[first] @ eye[row] > self._normal_dot_point[first])
            facing += self._start[row]
            begin, end = end, end + len(facing)
            sample[begin:end] = facing
            np.matmul(self._points[facing], R32[row].T, out=pts[begin:end])
            pts[begin:end] += t32[row]
            sizes[i] = len(facing)
        pts, sample = pts[:end], sample[:end]
        point_row = np.repeat(rows, sizes)

        owner, pixel = self._visible(camera, pts, point_row)
        link_row = point_row[owner]
        normal = np.einsum("nij,nj->ni", R[link_row], self._normals[sample[owner]])
        pc = self._onto_pixel_rays(camera, pts[owner].astype(np.float64), normal, pixel)
        T = camera.T_robot_cam
        points = pc @ T[:3, :3].T + T[:3, 3]
        return points.astype(np.float32), self._link_labels[link_row]

    def _counts_in_view(
        self,
        camera: Camera,
        centre: NDArray[np.float64],
        camera_in_link: NDArray[np.float64],
    ) -> NDArray[np.intp]:
        """Samples to use per link: 0 outside the view frustum, else what its distance needs.

        Args:
            camera: The camera.
            centre: (L, 3) centres of the links' bounding boxes in the camera frame.
            camera_in_link: (L, 3) the camera's position in each link's inertial frame.

        Links short of samples grow first.
        """
        K = camera.K
        f = K[0, 0]
        # Inward normals of the four side planes of the frustum, through the optical centre.
        left, right = (-0.5 - K[0, 2]) / f, (camera.width - 0.5 - K[0, 2]) / f
        top, bottom = (-0.5 - K[1, 2]) / f, (camera.height - 0.5 - K[1, 2]) / f
        planes = np.array(
            [[1.0, 0.0, -left], [-1.0, 0.0, right], [0.0, 1.0, -top], [0.0, -1.0, bottom]]
        )
        planes /= np.linalg.norm(planes, axis=1, keepdims=True)
        r = np.linalg.norm(self._half, axis=1)
        z = centre[:, 2]
        inside = np.all(centre @ planes.T >= -r[:, None], axis=1)
        inside &= (z + r > camera.near) & (z - r < camera.far)
        # Dense enough for the link's nearest possible point: the nearest of its bounding box.
        gap = np.maximum(np.abs(camera_in_link - self._centre) - self._half, 0.0)
        distance = np.maximum(np.linalg.norm(gap, axis=1), camera.near)
        need = np.ceil(self._area * SAMPLES_PER_PIXEL * (f / distance) ** 2).astype(np.intp)
        cap = np.ceil(self._area * self.max_points_per_m2).astype(np.intp)
        short = inside & (need > self._count) & (self._count < cap)
        if np.any(short):
            # Some headroom, so that a jittered or moving camera does not grow them again.
            self._grow(np.where(short, np.minimum(need + need // 2, cap), self._count))
        # Warn only where even the link's middle is too close for the cap.
        middle = np.linalg.norm(camera_in_link - self._centre, axis=1)
        starved = inside & (self._area * required_points_per_m2(camera, middle) > cap)
        if not self._short_warned and np.any(starved):
            self._short_warned = True
            logger.warning(
                "CloudSensor: a link %.2f m from the camera needs more than max_points_per_m2 "
                "= %.0f samples per m^2, so its cloud has holes",
                middle[starved].min(),
                self.max_points_per_m2,
            )
        return np.where(inside, np.minimum(need, self._count), 0)

    @staticmethod
    def _visible(
        camera: Camera, pts: NDArray[np.float32], point_row: NDArray[np.intp]
    ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The sample each pixel shows (index into ``pts``), and the pixels that show one.

        A z-buffer keeps the nearest sample per pixel. That alone fattens every silhouette: a
        pixel that a surface only grazes still catches a sample of it, where a renderer, which
        tests the pixel centre, shows what lies behind. So at silhouette pixels (a 4-neighbour
        shows another link or nothing) the front surface's samples in the pixel vote: if their
        centroid is more than `_EDGE_CENTROID_PX` off the centre, the surface misses the centre
        and the pixel shows the nearest sample behind that surface instead. If it does not, the
        pixel shows the front sample nearest its centre, the likeliest to lie on the face that
        the centre ray hits (it is moved onto that ray later).
        """
        K = camera.K
        w, h = camera.width, camera.height
        n_pix = w * h
        z = pts[:, 2]
        idx = np.flatnonzero((z > camera.near) & (z < camera.far))
        q = pts[idx]
        zq = q[:, 2]
        inv_z = 1.0 / zq
        # +0.5 turns rounding into truncation; pixel centres are at integer coordinates.
        u = q[:, 0] * inv_z * K[0, 0] + (K[0, 2] + 0.5)
        v = q[:, 1] * inv_z * K[1, 1] + (K[1, 2] + 0.5)
        ok = (u >= 0.0) & (u < w) & (v >= 0.0) & (v < h)
        idx, zq, u, v = idx[ok], zq[ok], u[ok], v[ok]
        iu, iv = u.astype(np.intp), v.astype(np.intp)
        pix = iv * w + iu
        off_u, off_v = u - iu - 0.5, v - iv - 0.5  # from the pixel centre, in pixels
        row = point_row[idx]

        depth = np.full(n_pix, np.inf, dtype=np.float32)
        np.minimum.at(depth, pix, zq)
        owner = np.full(n_pix, -1, dtype=np.intp)
        nearest = np.flatnonzero(zq == depth[pix])
        owner[pix[nearest]] = nearest
        shown = np.full(n_pix, -1, dtype=np.intp)
        occupied = owner >= 0
        shown[occupied] = row[owner[occupied]]

        img = np.pad(shown.reshape(h, w), 1, constant_values=-1)
        mid = img[1:-1, 1:-1]
        edge = (mid >= 0) & (
            (img[:-2, 1:-1] != mid) | (img[2:, 1:-1] != mid)
            | (img[1:-1, :-2] != mid) | (img[1:-1, 2:] != mid)
        )  # fmt: skip
        edge = edge.reshape(-1)
        # The front surface: the shown link's samples less than a few pixel footprints behind
        # the nearest one (a slanted surface spans some depth within one pixel).
        front = (row == shown[pix]) & (
            zq - depth[pix] <= _FRONT_DEPTH_PIXELS * depth[pix] / K[0, 0]
        )
        vote = np.flatnonzero(edge[pix] & front)
        count = np.bincount(pix[vote], minlength=n_pix)
        du = np.bincount(pix[vote], off_u[vote], minlength=n_pix)
        dv = np.bincount(pix[vote], off_v[vote], minlength=n_pix)
        misses = edge & (du * du + dv * dv > (_EDGE_CENTROID_PX * count) ** 2)

        # Silhouette pixels the front surface covers: its sample nearest the centre.
        kept = vote[~misses[pix[vote]]]
        r2 = off_u[kept] ** 2 + off_v[kept] ** 2
        best = np.full(n_pix, np.inf, dtype=r2.dtype)
        np.minimum.at(best, pix[kept], r2)
        kept = kept[r2 == best[pix[kept]]]
        owner[pix[kept]] = kept

        # Silhouette pixels it misses: the nearest sample behind it.
        behind = np.flatnonzero(misses[pix] & ~front)
        owner[misses] = -1
        depth.fill(np.inf)
        np.minimum.at(depth, pix[behind], zq[behind])
        behind = behind[zq[behind] == depth[pix[behind]]]
        owner[pix[behind]] = behind
        pixel = np.flatnonzero(owner >= 0)
        return idx[owner[pixel]], pixel

    @staticmethod
    def _onto_pixel_rays(
        camera: Camera,
        pc: NDArray[np.float64],
        normal: NDArray[np.float64],
        pixel: NDArray[np.intp],
    ) -> NDArray[np.float64]:
        """Move camera-frame samples along their tangent planes onto their pixels' centre rays."""
        K = camera.K
        ray = np.column_stack(
            [
                (pixel % camera.width - K[0, 2]) / K[0, 0],
                (pixel // camera.width - K[1, 2]) / K[1, 1],
                np.ones(len(pixel)),
            ]
        )
        along = np.einsum("ij,ij->i", normal, ray)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.einsum("ij,ij->i", normal, pc) / along
        snapped = ray * depth[:, None]
        footprint = pc[:, 2] / K[0, 0]
        ok = (np.abs(along) > _MIN_SNAP_COS * np.linalg.norm(ray, axis=1)) & (depth > 0)
        ok &= np.linalg.norm(snapped - pc, axis=1) < _MAX_SNAP_PIXELS * footprint
        return np.where(ok[:, None], snapped, pc)

    def render_reference(self, camera: Camera) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """The same cloud from TinyRenderer (`render_cloud`), labelled by this sensor's labels.

        Bodies not given to the sensor appear too, as BACKGROUND.
        """
        cloud = render_cloud(
            camera,
            self._labels_by_key,
            client=self.client,
            robot_base_pos=-self._T_robot_world[:3, 3],
        )
        return cloud.points, cloud.labels


def sample_cloud(
    points: ArrayLike,
    labels: ArrayLike,
    rng: np.random.Generator,
    *,
    box: CropBox | None = None,
    n: int = CLOUD_POINTS,
    noise_std: float = CLOUD_NOISE_STD,
) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
    """DexArt's observation cloud: crop, resample to ``n`` points, multiplicative noise.

    Args:
        points: (M, 3) points in the robot base frame.
        labels: (M,) labels of the points.
        rng: Source of the subset and the noise; the same state gives the same cloud.
        box: Crop box in the robot base frame (`cameras.crop_box`); None keeps every point.
        n: Points in the result. With fewer than ``n`` after the crop, every point is kept and
            random repeats fill the rest; with none, the cloud is ``n`` BACKGROUND zeros.
        noise_std: Standard deviation of the per-point scale factor around 1.

    Returns:
        ``points`` (n, 3) float32 and ``labels`` (n,) int8.
    """
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    labels = np.asarray(labels, dtype=np.int8).reshape(-1)
    if len(points) != len(labels):
        raise ConfigError(f"got {len(points)} points but {len(labels)} labels")
    kept = np.flatnonzero(box.contains(points)) if box is not None else np.arange(len(points))
    if len(kept) == 0:
        logger.debug("sample_cloud: no point in the crop box; returning zeros")
        return np.zeros((n, 3), np.float32), np.full(n, PointLabel.BACKGROUND, np.int8)
    if len(kept) >= n:
        chosen = rng.choice(kept, size=n, replace=False)
    else:
        chosen = np.concatenate([kept, rng.choice(kept, size=n - len(kept))])
    scale = 1.0 + noise_std * rng.standard_normal(n)
    return (points[chosen] * scale[:, None]).astype(np.float32), labels[chosen]
