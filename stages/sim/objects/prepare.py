"""Bring a PartNet-Mobility object into the tasks' conventions without editing its files.

Two things a downloaded object may need before a task can use it, both done once per object
content and cached under ``$DEX_CACHE/objects/partnet/<key>/``:

* **Alignment.** The object frame of every task has z up and the object's front (a lid's free
  edge, a spout, a seat) along the side that faces the robot once the task's base yaw is
  applied. PartNet-Mobility's meshes are y-up with their own front: ``dex.json``'s ``up`` and
  ``front`` (``"+y"``, ``"-z"``, ...; axes of the object's own frame) name them, and the root
  link's elements and the joints hanging from it are turned so that ``up`` becomes +z and
  ``front`` the task's front. Child links keep their frames relative to their joints, so joint
  axes and goal points in link frames are unchanged.
* **A root inertial.** PartNet-Mobility's root link is an empty frame without ``<inertial>``,
  which pybullet loads as 1 kg with a 1 kg m^2 inertia (and warns about): a free body (the
  bucket) could barely turn. It gets ``ROOT_MASS_KG`` and a negligible inertia.
* **Convex decomposition.** pybullet collides a mesh of a moving link as its convex hull: a
  bucket bail (an arc) becomes a solid half disc the fingers cannot get under. Every moving
  link whose collision geometry is far from convex (a hull point more than ``CONCAVE_TOLERANCE``
  of the link's size from its surface) gets its collision meshes replaced by V-HACD's convex
  pieces (pybullet's ``vhacd``).

The prepared URDF names the original meshes by absolute path and the pieces beside it. An
object that needs none of it keeps its own URDF.

The key is the object folder's content hash (every file's relative path and bytes), the
alignment and ``PREPARE_VERSION``; :func:`folder_hash` is also the identity that artifacts
record for a folder of objects, so a run on one object set is never read as one on another.
"""

from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import trimesh

from stages.core.errors import ConfigError
from stages.sim.layout import PLACEMENT_NOISE
from stages.sim.objects.base import cache_root
from stages.sim.objects.builder import URDF_NAME, write_atomically
from stages.sim.objects.urdf import (
    MOVING_JOINT_TYPES,
    UrdfModel,
    parse_urdf,
    pose_matrix,
    resolve_mesh,
)

# Bump when the preparation's output changes: the cache is keyed by it.
PREPARE_VERSION = 1
# A moving link is decomposed when a point of its hull lies farther than this share of its
# largest extent from its surface (a plate with a bevel stays one hull; an arc does not).
CONCAVE_TOLERANCE = 0.03
HULL_SAMPLES = 400
VHACD_RESOLUTION = 50_000  # pybullet's default is 100 000: twice the time, no better fingers
AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
        "+z": (0, 0, 1), "-z": (0, 0, -1)}
PREPARED_URDF = "prepared.urdf"
# PartNet-Mobility's root link is an empty frame with no <inertial>; it gets this much, not
# pybullet's default of 1 kg with a 1 kg m^2 inertia.
ROOT_MASS_KG = 0.001


def folder_hash(folder: Path) -> str:
    """SHA-256 of every file under ``folder``: relative paths and bytes, in sorted order."""
    h = hashlib.sha256()
    for path in sorted(p for p in Path(folder).rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix().encode()
        h.update(len(rel).to_bytes(8, "little") + rel)
        data = path.read_bytes()
        h.update(len(data).to_bytes(8, "little") + data)
    return "sha256:" + h.hexdigest()


def check_axis(name: str, value: str, where: Path) -> np.ndarray:
    if value not in AXES:
        raise ConfigError(f"{where}: {name} must be one of {', '.join(AXES)}, got {value!r}")
    return np.asarray(AXES[value], float)


def task_front(task: str) -> np.ndarray:
    """The object-frame direction that faces the robot once the task's base yaw is applied."""
    yaw = PLACEMENT_NOISE[task].base_yaw_rad
    return np.array([-np.cos(yaw), np.sin(yaw), 0.0]).round(12) + 0.0


def alignment(task: str, up: str, front: str, where: Path) -> np.ndarray:
    """The rotation (4x4) that takes ``up`` to +z and ``front`` to the task's front."""
    u, f = check_axis("up", up, where), check_axis("front", front, where)
    if abs(u @ f) > 0:
        raise ConfigError(f"{where}: up {up} and front {front} must be perpendicular axes")
    t, z = task_front(task), np.array([0.0, 0.0, 1.0])
    src = np.column_stack([f, np.cross(u, f), u])
    dst = np.column_stack([t, np.cross(z, t), z])
    out = np.eye(4)
    out[:3, :3] = dst @ src.T
    return out


def _concave(mesh: trimesh.Trimesh) -> bool:
    """Whether a point of the hull is farther than the tolerance from the mesh's surface
    (measured against a dense sample of that surface)."""
    from scipy.spatial import cKDTree

    extent = float(np.ptp(mesh.vertices, axis=0).max())
    hull_points, _ = trimesh.sample.sample_surface(mesh.convex_hull, HULL_SAMPLES, seed=0)
    surface, _ = trimesh.sample.sample_surface(mesh, 40 * HULL_SAMPLES, seed=1)
    distance, _ = cKDTree(np.vstack([surface, mesh.vertices])).query(hull_points)
    return bool(distance.max() > CONCAVE_TOLERANCE * extent)


def read_obj_pieces(path: Path) -> list[trimesh.Trimesh]:
    """The objects (``o`` groups) of an OBJ file as separate meshes (V-HACD writes one per hull)."""
    vertices: list[list[float]] = []
    pieces: list[list[list[int]]] = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "o" or (parts[0] == "f" and not pieces):
            pieces.append([])
        if parts[0] == "v":
            vertices.append([float(v) for v in parts[1:4]])
        elif parts[0] == "f":
            pieces[-1].append([int(v.split("/")[0]) - 1 for v in parts[1:]])
    v = np.asarray(vertices)
    out = []
    for faces in pieces:
        if faces:
            f = np.asarray(faces)
            used, inverse = np.unique(f, return_inverse=True)
            out.append(trimesh.Trimesh(v[used], inverse.reshape(f.shape), process=False))
    return out


def decompose(mesh: trimesh.Trimesh, workdir: Path) -> list[trimesh.Trimesh]:
    """V-HACD's convex pieces of ``mesh`` (pybullet's ``vhacd``; its progress is dropped)."""
    from stages.sim.bullet import p, silenced

    src, dst = workdir / "vhacd-in.obj", workdir / "vhacd-out.obj"
    mesh.export(src)
    with silenced():
        p.vhacd(str(src), str(dst), str(workdir / "vhacd.log"), resolution=VHACD_RESOLUTION)
    pieces = read_obj_pieces(dst)
    for tmp in (src, dst, workdir / "vhacd.log"):
        tmp.unlink(missing_ok=True)
    if not pieces:
        raise ConfigError(f"V-HACD found no convex pieces in a mesh of {len(mesh.faces)} faces")
    return pieces


def _set_origin(elem: ET.Element, pose: np.ndarray) -> None:
    origin = elem.find("origin")
    if origin is None:
        origin = ET.SubElement(elem, "origin")
    rpy = trimesh.transformations.euler_from_matrix(pose, axes="sxyz")
    origin.set("xyz", " ".join(f"{v:.9g}" for v in pose[:3, 3] + 0.0))
    origin.set("rpy", " ".join(f"{v:.9g}" for v in np.asarray(rpy) + 0.0))


def _origin_of(elem: ET.Element) -> np.ndarray:
    origin = elem.find("origin")
    if origin is None:
        return np.eye(4)
    floats = [tuple(float(v) for v in (origin.get(k) or "0 0 0").split()) for k in ("xyz", "rpy")]
    return pose_matrix(*floats)


def _prepare(folder: Path, model: UrdfModel, turn: np.ndarray | None, out: Path) -> bool:
    """Write ``out/prepared.urdf`` (and pieces) if the object needs it; True if written."""
    moving = {j.child for j in model.joints.values() if j.type in MOVING_JOINT_TYPES}
    concave = sorted(link for link in moving if (m := model.link_mesh(link, collision=True)) is not None
                     and any(g.kind == "mesh" for g in model.collisions[link]) and _concave(m))
    tree = ET.parse(model.path)
    robot = tree.getroot()
    links = {link.get("name", ""): link for link in robot.findall("link")}
    massless_root = links[model.root].find("inertial") is None
    if turn is None and not concave and not massless_root:
        return False
    if massless_root:  # pybullet would give it 1 kg and a 1 kg m^2 inertia: a free body barely turns
        inertial = ET.SubElement(links[model.root], "inertial")
        ET.SubElement(inertial, "mass", value=str(ROOT_MASS_KG))
        ET.SubElement(inertial, "inertia", ixx="1e-7", ixy="0", ixz="0", iyy="1e-7", iyz="0", izz="1e-7")
    for mesh in robot.iter("mesh"):  # the prepared URDF lives elsewhere: absolute paths
        mesh.set("filename", str(resolve_mesh(folder, mesh.get("filename", "")).resolve()))
    if turn is not None:
        for elem in [*links[model.root].findall("visual"), *links[model.root].findall("collision"),
                     *links[model.root].findall("inertial")]:
            _set_origin(elem, turn @ _origin_of(elem))
        for joint in robot.findall("joint"):
            parent = joint.find("parent")
            if parent is not None and parent.get("link") == model.root:
                _set_origin(joint, turn @ _origin_of(joint))
    for name in concave:
        link = links[name]
        mesh = trimesh.util.concatenate([g.to_trimesh() for g in model.collisions[name] if g.kind == "mesh"])
        for elem in link.findall("collision"):
            geom = elem.find("geometry")
            if geom is not None and geom.find("mesh") is not None:
                link.remove(elem)
        for k, piece in enumerate(decompose(mesh, out)):
            file = out / f"{name}-convex-{k:02d}.obj"
            piece.export(file)
            elem = ET.SubElement(link, "collision")
            ET.SubElement(ET.SubElement(elem, "geometry"), "mesh", filename=file.name)
    ET.indent(tree)
    tree.write(out / PREPARED_URDF, encoding="unicode")
    (out / "prepare.json").write_text(json.dumps({"decomposed": concave, "aligned": turn is not None,
                                                  "root_inertial_added": massless_root}))
    return True


def prepared_urdf(folder: Path, task: str, up: str, front: str | None) -> Path:
    """The URDF to load for the object in ``folder``: its own, or a prepared copy (cached).

    Args:
        folder: the object's folder (``mobility.urdf`` and its meshes).
        task: whose front ``front`` is turned to.
        up: the object's up axis in its own frame (``"+z"`` leaves it).
        front: the object's front in its own frame; None keeps its horizontal orientation
            (only with ``up`` +z).
    """
    model = parse_urdf(folder / URDF_NAME)
    if front is None:
        if up != "+z":
            raise ConfigError(f"{folder / 'dex.json'}: up {up} needs the object's front too, as "
                              '"front": "+x" (the axis of its own frame that should face the robot)')
        turn = None
    else:
        turn = alignment(task, up, front, folder / "dex.json")
        if np.allclose(turn, np.eye(4)):
            turn = None
    content = folder_hash(folder)
    # The prepared URDF names the folder's meshes by path: a moved folder is prepared again.
    key = hashlib.sha256(json.dumps([content, str(folder.resolve()), PREPARE_VERSION, None if turn is None else
                                     turn.round(9).tolist()]).encode()).hexdigest()[:20]
    cached = cache_root() / "objects" / "partnet" / key
    if not (cached / "prepare.json").is_file():
        def build(tmp: Path) -> None:
            if not _prepare(folder, model, turn, tmp):
                (tmp / "prepare.json").write_text(json.dumps({"decomposed": [], "aligned": False}))
        write_atomically(cached, build)
    return cached / PREPARED_URDF if (cached / PREPARED_URDF).is_file() else folder / URDF_NAME
