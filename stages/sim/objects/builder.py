"""Building blocks of the procedural object generators: meshes, collision shapes, URDF writing.

A generator describes an object as an :class:`ObjectModel` (links with one visual mesh each and
a list of convex collision shapes, one functional joint) and :func:`write_model` turns it into a
folder in PartNet-Mobility's layout (``mobility.urdf``, ``semantics.txt``, ``meshes/*.obj``).
Every number is written with a fixed format and meshes without headers or timestamps, so the
same model gives the same bytes.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from trimesh.exchange.obj import export_obj

from stages.sim.objects.urdf import pose_matrix

URDF_NAME = "mobility.urdf"
SEMANTICS_NAME = "semantics.txt"
PARAMS_NAME = "params.json"
MESH_DIR = "meshes"
LATERAL_FRICTION = 1.0  # pybullet-physics.md: 1.0 on hand and object links worked


def num(x: float) -> str:
    """A float as URDF text: 8 significant digits, never ``-0``."""
    text = f"{float(x):.8g}"
    return "0" if text in ("-0", "0") else text


def nums(values: Sequence[float]) -> str:
    return " ".join(num(v) for v in values)


# --- 2-D outlines (counter-clockwise, closed implicitly) -----------------------------------


def ellipse(a: float, b: float, n: int = 40) -> np.ndarray:
    """(n, 2) points of the ellipse with half-axes ``a`` (x) and ``b`` (y)."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.stack([a * np.cos(t), b * np.sin(t)], axis=1)


def rounded_rect(width_x: float, depth_y: float, radius: float, n_corner: int = 5) -> np.ndarray:
    """(4 n_corner, 2) outline of a centred rectangle with rounded corners."""
    radius = min(radius, 0.49 * min(width_x, depth_y))
    hx, hy = width_x / 2 - radius, depth_y / 2 - radius
    pts = []
    for k, (cx, cy) in enumerate(((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))):
        for t in np.linspace(0, np.pi / 2, n_corner) + k * np.pi / 2:
            pts.append((cx + radius * np.cos(t), cy + radius * np.sin(t)))
    return np.asarray(pts)


# --- meshes ---------------------------------------------------------------------------------


def prism(outline: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """A closed prism over a convex counter-clockwise ``outline`` from ``z0`` to ``z1``."""
    n = len(outline)
    verts = np.vstack([np.c_[outline, np.full(n, z0)], np.c_[outline, np.full(n, z1)]])
    faces = []
    for i in range(1, n - 1):  # fan caps: fine for convex outlines
        faces.append((0, i + 1, i))
        faces.append((n, n + i, n + i + 1))
    for i in range(n):
        j = (i + 1) % n
        faces.append((i, j, n + j))
        faces.append((i, n + j, n + i))
    return trimesh.Trimesh(verts, np.asarray(faces), process=False)


def ring_prism(outer: np.ndarray, inner: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """A closed ring between two outlines with the same point count (a seat, a rim)."""
    n = len(outer)
    verts = np.vstack([np.c_[outer, np.full(n, z0)], np.c_[outer, np.full(n, z1)],
                       np.c_[inner, np.full(n, z0)], np.c_[inner, np.full(n, z1)]])
    ob, ot, ib, it = 0, n, 2 * n, 3 * n
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [(ob + i, ob + j, ot + j), (ob + i, ot + j, ot + i)]  # outer wall
        faces += [(ib + j, ib + i, it + i), (ib + j, it + i, it + j)]  # inner wall
        faces += [(ot + i, ot + j, it + j), (ot + i, it + j, it + i)]  # top
        faces += [(ob + j, ob + i, ib + i), (ob + j, ib + i, ib + j)]  # bottom
    return trimesh.Trimesh(verts, np.asarray(faces), process=False)


def tube(path: np.ndarray, radius: float, sections: int = 10) -> trimesh.Trimesh:
    """A capped tube of ``radius`` along the (n, 3) polyline ``path``."""
    path = np.asarray(path, dtype=float)
    tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    # Parallel transport keeps the rings from twisting along the bend.
    ref = np.array([0.0, 0.0, 1.0]) if abs(tangents[0][2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tangents[0], ref)
    normal /= np.linalg.norm(normal)
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    rings = []
    for p, tan in zip(path, tangents, strict=True):
        normal -= tan * (normal @ tan)
        normal /= np.linalg.norm(normal)
        binormal = np.cross(tan, normal)
        rings.append(p + radius * (np.outer(np.cos(t), normal) + np.outer(np.sin(t), binormal)))
    n, m = len(path), sections
    verts = np.vstack([np.vstack(rings), path[0], path[-1]])
    faces = []
    for r in range(n - 1):
        for i in range(m):
            a, b = r * m + i, r * m + (i + 1) % m
            faces += [(a, b, b + m), (a, b + m, a + m)]
    start, end = n * m, n * m + 1
    for i in range(m):
        faces.append((start, (i + 1) % m, i))
        faces.append((end, (n - 1) * m + i, (n - 1) * m + (i + 1) % m))
    return trimesh.Trimesh(verts, np.asarray(faces), process=False)


def loft(loops: Sequence[np.ndarray]) -> trimesh.Trimesh:
    """Join closed (n, 3) loops with the same point count, capping the first and the last.

    A container is one loft: outer bottom, outer top (rim), inner top, inner bottom.
    """
    n = len(loops[0])
    verts = np.vstack([*loops, [loops[0].mean(0)], [loops[-1].mean(0)]])
    faces = []
    for k in range(len(loops) - 1):
        for i in range(n):
            j = (i + 1) % n
            a, b, c, d = k * n + i, k * n + j, (k + 1) * n + j, (k + 1) * n + i
            faces += [(a, b, c), (a, c, d)]
    first, last = len(loops) * n, len(loops) * n + 1
    for i in range(n):
        j = (i + 1) % n
        faces.append((first, j, i))
        faces.append((last, (len(loops) - 1) * n + i, (len(loops) - 1) * n + j))
    return trimesh.Trimesh(verts, np.asarray(faces), process=False)


def at_z(outline: np.ndarray, z: float) -> np.ndarray:
    """A 2-D outline lifted to height ``z``."""
    return np.c_[outline, np.full(len(outline), z)]


def rounded(value: float, digits: int = 4) -> float:
    """A sampled parameter rounded for params.json (0.1 mm / 0.1 mrad)."""
    return round(float(value), digits)


def revolve(profile_rz: np.ndarray, sections: int = 32, scale_y: float = 1.0) -> trimesh.Trimesh:
    """Revolve a closed (radius, z) profile about z; ``scale_y`` squashes it into an ellipse."""
    mesh = trimesh.creation.revolve(np.asarray(profile_rz), sections=sections)
    if scale_y != 1.0:
        mesh.apply_scale((1.0, scale_y, 1.0))
    return mesh


def rpy_from_z(direction: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy that turns a shape's z axis onto ``direction``."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    return (0.0, float(np.arccos(np.clip(d[2], -1.0, 1.0))), float(np.arctan2(d[1], d[0])))


# --- collision shapes -----------------------------------------------------------------------


@dataclass(frozen=True)
class Shape:
    """A convex collision shape of a link, in the link frame."""

    kind: str  # "box", "cylinder", "capsule", "sphere" or "mesh" (a convex piece)
    size: tuple[float, ...] = ()  # box extents, (radius, length) or (radius,)
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mesh: trimesh.Trimesh | None = None  # the piece itself, for kind "mesh"

    def to_trimesh(self) -> trimesh.Trimesh:
        """The shape as a closed mesh in the link frame (for mass properties)."""
        if self.kind == "mesh":
            assert self.mesh is not None
            return self.mesh.convex_hull
        if self.kind == "box":
            mesh = trimesh.creation.box(extents=self.size)
        elif self.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=self.size[0], height=self.size[1], sections=24)
        elif self.kind == "capsule":
            mesh = trimesh.creation.capsule(height=self.size[1], radius=self.size[0], count=[12, 12])
        else:
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=self.size[0])
        mesh.apply_transform(pose_matrix(self.xyz, self.rpy))
        return mesh


def box(extents: Sequence[float], xyz: Sequence[float] = (0, 0, 0),
        rpy: Sequence[float] = (0, 0, 0)) -> Shape:
    return Shape("box", tuple(map(float, extents)), _t3(xyz), _t3(rpy))


def cylinder(radius: float, length: float, xyz: Sequence[float] = (0, 0, 0),
             rpy: Sequence[float] = (0, 0, 0)) -> Shape:
    return Shape("cylinder", (float(radius), float(length)), _t3(xyz), _t3(rpy))


def capsule_between(a: Sequence[float], b: Sequence[float], radius: float) -> Shape:
    """A capsule whose segment runs from ``a`` to ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return Shape("capsule", (float(radius), float(np.linalg.norm(b - a))), _t3((a + b) / 2),
                 rpy_from_z(b - a))


def convex_piece(mesh: trimesh.Trimesh) -> Shape:
    return Shape("mesh", mesh=mesh)


def _t3(v: Sequence[float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def tilted_box_ring(points_bottom: np.ndarray, points_top: np.ndarray, thickness: float,
                    z0: float, z1: float) -> list[Shape]:
    """Boxes along a closed polygon that may widen upwards: a wall as convex pieces.

    Each box spans one polygon edge (bottom edge to top edge) with the given wall
    ``thickness`` inwards, so a concave container is a set of convex shapes.
    """
    shapes = []
    n = len(points_bottom)
    for i in range(n):
        j = (i + 1) % n
        pb, pt = (points_bottom[i] + points_bottom[j]) / 2, (points_top[i] + points_top[j]) / 2
        edge = points_top[j] - points_top[i]
        length = float(np.linalg.norm(edge)) * 1.04  # overlap a little: no gaps at the corners
        outward = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
        centre_b = pb - outward * thickness / 2
        centre_t = pt - outward * thickness / 2
        rise = np.array([*(centre_t - centre_b), z1 - z0])
        x_axis = np.array([*edge / np.linalg.norm(edge), 0.0])
        z_axis = rise - x_axis * (rise @ x_axis)
        z_axis /= np.linalg.norm(z_axis)
        height = float(rise @ z_axis)
        y_axis = np.cross(z_axis, x_axis)
        rot = np.eye(4)
        rot[:3, :3] = np.stack([x_axis, y_axis, z_axis], axis=1)
        rpy = trimesh.transformations.euler_from_matrix(rot, axes="sxyz")
        centre = np.array([*(centre_b + centre_t) / 2, (z0 + z1) / 2])
        shapes.append(box((length, thickness, height), centre, rpy))
    return shapes


# --- the object model -----------------------------------------------------------------------


@dataclass
class LinkSpec:
    """One link: a visual mesh, convex collision shapes and a mass."""

    name: str
    visual: trimesh.Trimesh
    collisions: list[Shape]
    mass_kg: float
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)


@dataclass
class JointSpec:
    """The functional joint, from the base link to the functional link."""

    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    type: str = "revolute"
    effort: float = 50.0
    velocity: float = 5.0


@dataclass
class ObjectModel:
    """Everything a generator decides about one instance."""

    name: str
    base: LinkSpec
    functional: LinkSpec
    joint: JointSpec
    labels: dict[str, str]  # PartNet-Mobility semantic label per link name
    goal_point_local: tuple[float, float, float]  # in the functional link frame
    start_q: float
    done_q: float
    progress_kind: str  # "linear" or "symmetric", see ObjectInstance.progress
    fixed_base: bool
    joint_friction_nm: float
    extra: dict[str, Any] = field(default_factory=dict)  # derived values worth recording

    @property
    def links(self) -> list[LinkSpec]:
        return [self.base, self.functional]


def mass_properties(shapes: Sequence[Shape], mass_kg: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass and inertia tensor (about it) of ``shapes`` at uniform density."""
    meshes = [s.to_trimesh() for s in shapes]
    volumes = np.array([m.volume for m in meshes])
    centres = np.array([m.center_mass for m in meshes])
    com = (volumes[:, None] * centres).sum(0) / volumes.sum()
    inertia = np.zeros((3, 3))
    for mesh, vol, c in zip(meshes, volumes, centres, strict=True):
        d = c - com
        # trimesh's moment_inertia is about the piece's own centre at density 1 (mass = volume).
        inertia += mesh.moment_inertia + vol * (d @ d * np.eye(3) - np.outer(d, d))
    return com, inertia * mass_kg / volumes.sum()


def _geometry_xml(shape: Shape, mesh_file: str | None) -> str:
    if shape.kind == "mesh":
        return f'<mesh filename="{mesh_file}"/>'
    if shape.kind == "box":
        return f'<box size="{nums(shape.size)}"/>'
    if shape.kind in ("cylinder", "capsule"):
        return f'<{shape.kind} radius="{num(shape.size[0])}" length="{num(shape.size[1])}"/>'
    return f'<sphere radius="{num(shape.size[0])}"/>'


def _link_xml(link: LinkSpec, folder: Path) -> str:
    mesh_dir = folder / MESH_DIR
    visual_file = f"{MESH_DIR}/{link.name}.obj"
    write_obj(link.visual, mesh_dir / f"{link.name}.obj")
    com, inertia = mass_properties(link.collisions, link.mass_kg)
    lines = [
        f'  <link name="{link.name}">',
        "    <inertial>",
        f'      <origin xyz="{nums(com)}" rpy="0 0 0"/>',
        f'      <mass value="{num(link.mass_kg)}"/>',
        f'      <inertia ixx="{num(inertia[0, 0])}" ixy="{num(inertia[0, 1])}" '
        f'ixz="{num(inertia[0, 2])}" iyy="{num(inertia[1, 1])}" iyz="{num(inertia[1, 2])}" '
        f'izz="{num(inertia[2, 2])}"/>',
        "    </inertial>",
        "    <visual>",
        '      <origin xyz="0 0 0" rpy="0 0 0"/>',
        f'      <geometry><mesh filename="{visual_file}"/></geometry>',
        f'      <material name="{link.name}_color"><color rgba="{nums(link.rgba)}"/></material>',
        "    </visual>",
    ]
    for i, shape in enumerate(link.collisions):
        mesh_file = None
        if shape.kind == "mesh":
            assert shape.mesh is not None
            mesh_file = f"{MESH_DIR}/{link.name}_collision_{i}.obj"
            write_obj(shape.mesh.convex_hull, folder / mesh_file)
        lines += [
            "    <collision>",
            f'      <origin xyz="{nums(shape.xyz)}" rpy="{nums(shape.rpy)}"/>',
            f"      <geometry>{_geometry_xml(shape, mesh_file)}</geometry>",
            "    </collision>",
        ]
    lines += [
        f'    <contact><lateral_friction value="{num(LATERAL_FRICTION)}"/></contact>',
        "  </link>",
    ]
    return "\n".join(lines)


def _joint_xml(joint: JointSpec) -> str:
    return "\n".join([
        f'  <joint name="{joint.name}" type="{joint.type}">',
        f'    <parent link="{joint.parent}"/>',
        f'    <child link="{joint.child}"/>',
        f'    <origin xyz="{nums(joint.xyz)}" rpy="{nums(joint.rpy)}"/>',
        f'    <axis xyz="{nums(joint.axis)}"/>',
        f'    <limit lower="{num(joint.lower)}" upper="{num(joint.upper)}" '
        f'effort="{num(joint.effort)}" velocity="{num(joint.velocity)}"/>',
        "  </joint>",
    ])


def write_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """Write ``mesh`` as a header-less OBJ with 6-decimal vertices (byte-stable)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = export_obj(mesh, include_normals=False, include_color=False, include_texture=False,
                      digits=6, header=None)
    path.write_text(text)


def write_model(model: ObjectModel, folder: Path, params: dict[str, Any]) -> None:
    """Write ``model`` into ``folder`` in PartNet-Mobility's layout, plus ``params.json``."""
    folder.mkdir(parents=True, exist_ok=True)
    body = [_link_xml(link, folder) for link in model.links]
    urdf = "\n".join(['<?xml version="1.0"?>', f'<robot name="{model.name}">', *body,
                      _joint_xml(model.joint), "</robot>", ""])
    (folder / URDF_NAME).write_text(urdf)
    semantics = [
        f"{model.base.name} static {model.labels[model.base.name]}",
        f"{model.functional.name} hinge {model.labels[model.functional.name]}",
    ]
    (folder / SEMANTICS_NAME).write_text("\n".join(semantics) + "\n")
    (folder / PARAMS_NAME).write_text(json.dumps(params, indent=1, sort_keys=True) + "\n")


def write_atomically(final: Path, write: Callable[[Path], None]) -> Path:
    """Create folder ``final`` by ``write(tmp)`` into a temporary sibling and one rename.

    Concurrent workers may race: the first rename wins and the others discard their copy, so
    ``final`` is either absent or complete.
    """
    if final.is_dir():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.partial-", dir=final.parent))
    try:
        write(tmp)
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a shared cache should be readable
        os.rename(tmp, final)
    except OSError:
        if not final.is_dir():
            raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final
