"""A small URDF reader: the kinematic tree, forward kinematics and each link's meshes.

It serves the object loaders (nominal placement, default goal points of PartNet-Mobility
objects) and drawing, without a physics engine. It understands what articulated-object URDFs
use: fixed, revolute, continuous and prismatic joints, and visual/collision elements of mesh,
box, cylinder, sphere and capsule geometry with an ``<origin>``.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from stages.core.errors import InputNotFoundError, SimulationError

log = logging.getLogger(__name__)

MOVING_JOINT_TYPES = ("revolute", "continuous", "prismatic")


def pose_matrix(xyz: tuple[float, ...] | np.ndarray, rpy: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """4x4 transform of a URDF ``<origin xyz rpy>`` (rpy: fixed-axis roll, pitch, yaw)."""
    t = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
    t[:3, 3] = xyz
    return t


def joint_motion(joint_type: str, axis: np.ndarray, q: float) -> np.ndarray:
    """4x4 motion of a joint at position ``q`` about/along its unit ``axis`` (joint frame)."""
    if joint_type in ("revolute", "continuous"):
        return trimesh.transformations.rotation_matrix(q, axis)
    motion = np.eye(4)
    if joint_type == "prismatic":
        motion[:3, 3] = np.asarray(axis) * q
    return motion


@dataclass(frozen=True)
class Geometry:
    """One visual or collision element of a link, in the link frame."""

    kind: str  # "mesh", "box", "cylinder", "sphere", "capsule"
    origin: np.ndarray  # 4x4 element pose in the link frame
    size: tuple[float, ...] = ()  # box sizes, (radius, length) or (radius,)
    filename: Path | None = None  # resolved mesh path
    scale: tuple[float, ...] = (1.0, 1.0, 1.0)

    def to_trimesh(self) -> trimesh.Trimesh:
        """This element as a mesh in the link frame."""
        if self.kind == "mesh":
            assert self.filename is not None
            loaded = trimesh.load(self.filename, force="mesh", process=False)
            mesh = trimesh.Trimesh(loaded.vertices * np.asarray(self.scale), loaded.faces, process=False)
        elif self.kind == "box":
            mesh = trimesh.creation.box(extents=self.size)
        elif self.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=self.size[0], height=self.size[1], sections=16)
        elif self.kind == "capsule":
            mesh = trimesh.creation.capsule(height=self.size[1], radius=self.size[0], count=[8, 8])
        else:
            mesh = trimesh.creation.icosphere(subdivisions=1, radius=self.size[0])
        mesh.apply_transform(self.origin)
        return mesh


@dataclass(frozen=True)
class Joint:
    """A URDF joint."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # 4x4 child joint frame in the parent link frame
    axis: np.ndarray  # unit axis in the joint (= child link) frame
    lower: float | None
    upper: float | None


@dataclass
class UrdfModel:
    """The parsed tree of one URDF."""

    path: Path
    name: str
    root: str
    links: list[str]
    joints: dict[str, Joint]  # by joint name
    visuals: dict[str, list[Geometry]] = field(default_factory=dict)
    collisions: dict[str, list[Geometry]] = field(default_factory=dict)

    def joint_of_child(self, link: str) -> Joint | None:
        """The joint whose child is ``link`` (None for the root)."""
        for joint in self.joints.values():
            if joint.child == link:
                return joint
        return None

    def moving_joints(self) -> list[Joint]:
        return [j for j in self.joints.values() if j.type in MOVING_JOINT_TYPES]

    def link_poses(self, q: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """Pose (4x4, in the root link frame) of every link, with joints at ``q`` (default 0)."""
        q = q or {}
        children: dict[str, list[Joint]] = {}
        for joint in self.joints.values():
            children.setdefault(joint.parent, []).append(joint)
        poses = {self.root: np.eye(4)}
        stack = [self.root]
        while stack:
            parent = stack.pop()
            for joint in children.get(parent, []):
                motion = joint_motion(joint.type, joint.axis, q.get(joint.name, 0.0))
                poses[joint.child] = poses[parent] @ joint.origin @ motion
                stack.append(joint.child)
        return poses

    def link_mesh(self, link: str, collision: bool = False) -> trimesh.Trimesh | None:
        """All visual (or collision) elements of ``link`` as one mesh in the link frame."""
        elements = (self.collisions if collision else self.visuals).get(link, [])
        meshes = [g.to_trimesh() for g in elements]
        if not meshes:
            return None
        return trimesh.util.concatenate(meshes)


def _floats(text: str | None, default: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split()) if text else default


def _origin(elem: ET.Element | None) -> np.ndarray:
    if elem is None:
        return np.eye(4)
    return pose_matrix(_floats(elem.get("xyz"), (0.0, 0.0, 0.0)), _floats(elem.get("rpy"), (0.0, 0.0, 0.0)))


def resolve_mesh(urdf_dir: Path, filename: str) -> Path:
    # PartNet-Mobility writes paths relative to the URDF; `package://` URIs are resolved the same way.
    rel = filename.removeprefix("package://").removeprefix("file://")
    path = urdf_dir / rel
    if not path.exists() and filename.startswith("package://"):
        path = urdf_dir / Path(rel).relative_to(Path(rel).parts[0])
    return path


def _geometries(link: ET.Element, tag: str, urdf_dir: Path) -> list[Geometry]:
    out = []
    for elem in link.findall(tag):
        geom = elem.find("geometry")
        if geom is None or len(geom) == 0:
            continue
        shape = geom[0]
        origin = _origin(elem.find("origin"))
        if shape.tag == "mesh":
            path = resolve_mesh(urdf_dir, shape.get("filename", ""))
            if not path.exists():
                raise InputNotFoundError(f"mesh {path} named by {urdf_dir} does not exist")
            scale = _floats(shape.get("scale"), (1.0, 1.0, 1.0))
            out.append(Geometry("mesh", origin, filename=path, scale=scale))
        elif shape.tag == "box":
            out.append(Geometry("box", origin, _floats(shape.get("size"), (0.0, 0.0, 0.0))))
        elif shape.tag in ("cylinder", "capsule"):
            size = (float(shape.get("radius", 0)), float(shape.get("length", 0)))
            out.append(Geometry(shape.tag, origin, size))
        elif shape.tag == "sphere":
            out.append(Geometry("sphere", origin, (float(shape.get("radius", 0)),)))
        else:
            log.debug("ignoring %s geometry %r in %s", tag, shape.tag, urdf_dir)
    return out


def parse_urdf(path: Path) -> UrdfModel:
    """Read the URDF at ``path``.

    Raises:
        InputNotFoundError: the file or a mesh it names is missing.
        SimulationError: the file is not a URDF with one tree.
    """
    if not path.is_file():
        raise InputNotFoundError(f"{path} does not exist; pass a folder with a mobility.urdf")
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise SimulationError(f"{path} is not valid XML: {e}") from e
    if robot.tag != "robot":
        raise SimulationError(f"{path} is not a URDF (root element <{robot.tag}>, expected <robot>)")
    links = [link.get("name", "") for link in robot.findall("link")]
    joints: dict[str, Joint] = {}
    for j in robot.findall("joint"):
        axis_elem = j.find("axis")
        axis = np.asarray(_floats(None if axis_elem is None else axis_elem.get("xyz"), (1.0, 0.0, 0.0)))
        limit = j.find("limit")
        lower = float(limit.get("lower")) if limit is not None and limit.get("lower") else None
        upper = float(limit.get("upper")) if limit is not None and limit.get("upper") else None
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise SimulationError(f"{path}: joint {j.get('name')!r} lacks a parent or child")
        joints[j.get("name", "")] = Joint(
            name=j.get("name", ""),
            type=j.get("type", "fixed"),
            parent=parent.get("link", ""),
            child=child.get("link", ""),
            origin=_origin(j.find("origin")),
            axis=axis / (np.linalg.norm(axis) or 1.0),
            lower=lower,
            upper=upper,
        )
    roots = set(links) - {j.child for j in joints.values()}
    if len(roots) != 1:
        raise SimulationError(f"{path}: expected one root link, found {sorted(roots)}")
    urdf_dir = path.parent
    model = UrdfModel(path=path, name=robot.get("name", path.stem), root=roots.pop(), links=links,
                      joints=joints)
    for link in robot.findall("link"):
        name = link.get("name", "")
        model.visuals[name] = _geometries(link, "visual", urdf_dir)
        model.collisions[name] = _geometries(link, "collision", urdf_dir)
    return model
