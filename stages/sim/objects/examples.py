"""Hand-made objects in PartNet-Mobility's raw layout, one per task and variant.

No generator made them: their shapes are drawn here by hand, unlike the procedural families
(a wedge laptop with a hinge barrel and a lip on its lid, a faucet with a T lever on a hub, a
bucket whose bail is one arc-shaped mesh, some with a grip, a toilet with a hinged seat ring
under its lid). They are written the way downloaded PartNet-Mobility objects come:

* meshes under ``textured_objs/`` (several per link), y up, the front along +z, normalised to
  about 1 unit across (``dex.json``: ``{"up": "+y", "front": "+z", "scale": "auto"}``);
* a ``base`` root link with no geometry, the body hanging from it on a fixed joint, moving
  parts as ``link_0``, ``link_1`` ... and ``semantics.txt`` naming several parts;
* the moving part's collision is its concave visual mesh (a bail arc, a T lever, a seat ring),
  which a task only collides correctly after convex decomposition (`prepare`).

They serve the tests (every stage with ``--objects``), ``bench/generalisation.py`` (PointNet1
and the grasp prior on objects from outside the families) and ``docs/objects.md``'s worked
example::

    python -m stages.sim.objects.examples out/handmade          # all four tasks, 2 + 1 each
    dex objects --task bucket --objects out/handmade/bucket --split test
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from stages.sim.objects.builder import num, nums, prism, ring_prism, rounded_rect, tube, write_obj
from stages.sim.objects.prepare import alignment

# Design frame (the task's object frame: z up, the front as base.py says) -> raw PartNet
# frame (y up, front +z): the inverse of the turn `prepare` applies for this dex.json.
# Applied to every vertex, joint origin and axis.
RAW_UP, RAW_FRONT = "+y", "+z"


def _to_raw(task: str) -> np.ndarray:
    return alignment(task, RAW_UP, RAW_FRONT, Path("examples"))[:3, :3].T


@dataclass
class Part:
    name: str  # link_0, link_1, ...
    label: str  # semantics.txt label
    meshes: list[trimesh.Trimesh]  # design frame, object coordinates
    joint: str = "fixed"  # URDF joint type to the parent
    parent: str = "base"
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # joint origin, design frame
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    limits: tuple[float, float] = (0.0, 0.0)
    mass_kg: float = 0.5
    semantic_joint: str = field(default="static")


def _mix(low: float, high: float, variant: int) -> float:
    """A size between ``low`` and ``high`` that differs from variant to variant (golden ratio steps)."""
    return low + (high - low) * ((variant * 0.6180339887) % 1.0)


def _box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents).apply_translation(centre)


def _cyl(radius, length, centre, axis=(0, 0, 1), sections=24) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=radius, height=length, sections=sections)
    m.apply_transform(trimesh.geometry.align_vectors((0, 0, 1), axis))
    return m.apply_translation(centre)


def laptop(variant: int) -> list[Part]:
    w = _mix(0.28, 0.38, variant)  # along y
    d = 0.7 * w  # along x
    wedge = trimesh.convex.convex_hull(np.array(
        [[x, y, z] for x in (-d / 2, d / 2) for y in (-w / 2, w / 2)
         for z in (0.0, 0.012 if x < 0 else 0.022)]))
    pad = _box((0.3 * d, 0.3 * w, 0.002), (-0.3 * d, 0.0, 0.013))  # a touch pad on the deck
    hinge = (d / 2 - 0.008, 0.0, 0.026)
    lid_plate = _box((d, w, 0.007), (hinge[0] - d / 2, 0.0, hinge[2] + 0.002))
    barrel = _cyl(0.009, 0.8 * w, hinge, axis=(0, 1, 0), sections=12)
    lip = _box((0.006, 0.5 * w, 0.012), (hinge[0] - d + 0.003, 0.0, hinge[2] - 0.004))
    return [
        Part("link_1", "base_body", [wedge, pad]),
        Part("link_0", "screen", [trimesh.util.concatenate([lid_plate, barrel, lip])], "revolute",
             "link_1", hinge, (0, 1, 0), (0.0, 2.2), 0.3, "hinge"),
    ]


def faucet(variant: int) -> list[Part]:
    h = _mix(0.15, 0.22, variant)
    column = _cyl(0.024, h, (0.0, 0.0, h / 2))
    foot = _cyl(0.04, 0.012, (0.0, 0.0, 0.006))
    spout = tube(np.array([[0.0, 0.0, h - 0.03], [-0.06, 0.0, h - 0.01], [-0.12, 0.0, h - 0.04]]), 0.011)
    hub_at = (0.0, 0.0, h + 0.012)
    hub = _cyl(0.016, 0.024, hub_at)
    bar = _box((0.016, 0.11, 0.012), (0.03, 0.0, h + 0.02))  # a T: the bar across, behind the axis
    stem = _box((0.04, 0.012, 0.012), (0.015, 0.0, h + 0.02))
    return [
        Part("link_2", "faucet_base", [column, foot, spout]),
        Part("link_0", "switch", [trimesh.util.concatenate([hub, stem, bar])], "revolute", "link_2",
             hub_at, (0, 0, 1), (-2.0, 2.0), 0.15, "hinge"),
        # A second switch (PartNet faucets often have two): locked by spawn, found after link_0.
        Part("link_1", "switch", [_cyl(0.01, 0.02, (0.0, 0.03, h - 0.06), axis=(0, 1, 0))],
             "revolute", "link_2", (0.0, 0.04, h - 0.06), (0, 1, 0), (-1.0, 1.0), 0.05, "hinge"),
    ]


def bucket(variant: int) -> list[Part]:
    r, h = _mix(0.085, 0.12, variant), _mix(0.17, 0.24, variant + 3)
    wall = ring_prism(rounded_rect(2 * r, 2 * r, r), rounded_rect(2 * r - 0.01, 2 * r - 0.01, r - 0.005),
                      0.0, h)
    bottom = _cyl(r, 0.008, (0.0, 0.0, 0.004), sections=32)
    pivot = (0.0, 0.0, h - 0.02)
    # The arc rises 1.1 of its half-width: laid down on its stop it clears the round wall.
    t = np.linspace(0.0, np.pi, 25)
    arc = np.stack([np.zeros_like(t), (r + 0.008) * np.cos(t), (r + 0.008) * np.sin(t) * 1.1], axis=1)
    bail = tube(arc + np.asarray(pivot), 0.007)
    if variant % 2:  # a wooden grip over the middle of the arc
        mid = np.linspace(0.4 * np.pi, 0.6 * np.pi, 7)
        grip = np.stack([np.zeros_like(mid), (r + 0.008) * np.cos(mid), (r + 0.008) * np.sin(mid) * 1.1], axis=1)
        bail = trimesh.util.concatenate([bail, tube(grip + np.asarray(pivot), 0.012)])
    return [
        Part("link_1", "bucket_body", [wall, bottom], mass_kg=1.4),
        Part("link_0", "handle", [bail], "revolute", "link_1", pivot, (0, 1, 0), (-1.45, 1.45), 0.1,
             "hinge"),
    ]


def toilet(variant: int) -> list[Part]:
    a = _mix(0.13, 0.17, variant)  # seat half-width (x); half-length 1.2 a along y
    top = 0.34
    bowl = trimesh.convex.convex_hull(np.vstack([
        np.c_[rounded_rect(1.6 * a, 2.0 * a, 0.5 * a), np.zeros(20)] + (0, -0.05, 0),
        np.c_[rounded_rect(2 * a, 2.4 * a, 0.8 * a), np.full(20, top)] + (0, -0.05, 0)]))
    tank = _box((2.2 * a, 0.16, 0.36), (0.0, 1.2 * a + 0.03, top + 0.12))
    hinge = (0.0, 1.2 * a - 0.05 - 0.02, top + 0.01)
    outline = rounded_rect(2 * a, 2.4 * a, 0.9 * a) + (0, -0.05)
    seat = ring_prism(outline, 0.6 * outline + (0, -0.02), top + 0.002, top + 0.018)
    lid = prism(outline * 1.02, top + 0.02, top + 0.034)
    tab = _box((0.05, 0.012, 0.03), (0.0, -0.05 - 1.22 * a - 0.004, top + 0.018))
    return [
        Part("link_2", "toilet_body", [bowl, tank], mass_kg=5.0),
        Part("link_1", "seat", [seat], "revolute", "link_2", hinge, (-1, 0, 0), (0.0, 1.8), 0.3, "hinge"),
        Part("link_0", "lid", [trimesh.util.concatenate([lid, tab])], "revolute", "link_2", hinge,
             (-1, 0, 0), (0.0, 1.8), 0.3, "hinge"),
    ]


MAKERS = {"laptop": laptop, "faucet": faucet, "bucket": bucket, "toilet": toilet}


def _inertial(mesh: trimesh.Trimesh, mass_kg: float, k: float) -> str:
    c = mesh.bounds.mean(axis=0)
    ext = np.ptp(mesh.vertices, axis=0) / k
    i = mass_kg / 12 * np.array([ext[1] ** 2 + ext[2] ** 2, ext[0] ** 2 + ext[2] ** 2, ext[0] ** 2 + ext[1] ** 2])
    return (f'    <inertial><origin xyz="{nums(c)}" rpy="0 0 0"/><mass value="{num(mass_kg)}"/>'
            f'<inertia ixx="{num(i[0])}" ixy="0" ixz="0" iyy="{num(i[1])}" iyz="0" izz="{num(i[2])}"/></inertial>\n')


def write_object(task: str, variant: int, folder: Path, size: float = 1.0) -> Path:
    """Write hand-made object ``variant`` of ``task`` into ``folder`` (PartNet's raw layout).

    ``size`` is the largest extent in raw units (PartNet-Mobility normalises to about 1).
    """
    parts = MAKERS[task](variant)
    turn = _to_raw(task)
    everything = trimesh.util.concatenate([m for p in parts for m in p.meshes])
    k = size / float(np.ptp(everything.vertices, axis=0).max())

    def raw(v) -> np.ndarray:
        return (np.asarray(v, float) @ turn.T) * k

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "textured_objs").mkdir(exist_ok=True)
    frames = {"base": np.zeros(3)} | {p.name: np.asarray(p.origin, float) for p in parts}
    links, joints, n_obj = ['  <link name="base"/>\n'], [], 0
    for part in parts:
        xml = [f'  <link name="{part.name}">\n']
        link_meshes = []
        for mesh in part.meshes:
            local = trimesh.Trimesh(raw(mesh.vertices - frames[part.name]), mesh.faces, process=False)
            link_meshes.append(local)
            name = f"textured_objs/original-{n_obj}.obj"
            n_obj += 1
            write_obj(local, folder / name)
            for tag in ("visual", "collision"):
                xml.append(f'    <{tag} name="{part.name}_{n_obj}"><origin xyz="0 0 0"/>'
                           f'<geometry><mesh filename="{name}"/></geometry></{tag}>\n')
        # Real masses (many downloads lack <inertial>); the inertia is the real object's, the
        # centre of mass in raw units.
        xml.append(_inertial(trimesh.util.concatenate(link_meshes), part.mass_kg, k))
        xml.append("  </link>\n")
        links.append("".join(xml))
        origin = raw(np.asarray(part.origin) - frames[part.parent])
        limit = (f'<limit lower="{num(part.limits[0])}" upper="{num(part.limits[1])}" effort="10" velocity="10"/>'
                 if part.joint != "fixed" else "")
        joints.append(f'  <joint name="joint_{part.name.split("_")[1]}" type="{part.joint}">'
                      f'<origin xyz="{nums(origin)}" rpy="0 0 0"/>'
                      f'<axis xyz="{nums(np.asarray(part.axis, float) @ turn.T)}"/>'
                      f'<parent link="{part.parent}"/><child link="{part.name}"/>{limit}</joint>\n')
    (folder / "mobility.urdf").write_text(f'<?xml version="1.0"?>\n<robot name="{task}-handmade-{variant}">\n'
                                          + "".join(links) + "".join(joints) + "</robot>\n")
    (folder / "semantics.txt").write_text("".join(f"{p.name} {p.semantic_joint} {p.label}\n" for p in parts))
    return folder


def write_object_set(root: Path, task: str, n_train: int = 2, n_test: int = 1) -> Path:
    """``root/train/<id>``, ``root/test/<id>`` of hand-made ``task`` objects and the folder-wide
    ``dex.json`` that brings them into the task's frame (up, front, scale)."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "dex.json").write_text(json.dumps({"up": RAW_UP, "front": RAW_FRONT, "scale": "auto"}, indent=2) + "\n")
    for split, n, first in (("train", n_train, 0), ("test", n_test, n_train)):
        for v in range(first, first + n):
            write_object(task, v, root / split / str(9000 + v))
    return root


def main(argv: list[str]) -> None:
    root = Path(argv[0]) if argv else Path("out/handmade")
    for task in MAKERS:
        write_object_set(root / task, task)
    print(f"wrote hand-made objects for {', '.join(MAKERS)} under {root}")


if __name__ == "__main__":
    main(sys.argv[1:])
