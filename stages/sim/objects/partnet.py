"""Objects from PartNet-Mobility folders (or any hand-made URDF in that layout).

A folder of objects, one sub-folder each (``docs/objects.md`` has the details)::

    DIR/[train|test/]<object>/mobility.urdf
    DIR/[train|test/]<object>/semantics.txt   # "link_1 hinge switch" per moving part
    DIR/[train|test/]<object>/dex.json        # optional overrides, see DEX_JSON_KEYS
    DIR/dex.json                              # optional defaults for every object

The functional part is the first link whose semantic label matches the task's labels
(``TASK_LABELS``) and whose joint moves; the goal point defaults to the surface point of that
link farthest from its hinge axis (a lid's free edge, a bail's apex, a lever's end).
"""

from __future__ import annotations

import hashlib
import json
import logging
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from stages.core.errors import ConfigError, InputNotFoundError
from stages.sim.layout import PLACEMENT_NOISE
from stages.sim.objects.base import (
    FAUCET_TARGET_RAD,
    JOINT_FRICTION_NM,
    LAPTOP_START_Q,
    LID_DONE_Q,
    TOILET_START_Q,
    ObjectInstance,
    Placement,
    nominal_xyz_robot,
)
from stages.sim.objects.builder import SEMANTICS_NAME, URDF_NAME
from stages.sim.objects.prepare import folder_hash, prepared_urdf
from stages.sim.objects.urdf import Joint, UrdfModel, parse_urdf

log = logging.getLogger(__name__)

DEX_JSON = "dex.json"

# Labels PartNet-Mobility (and DexArt's copies of it) give the functional part, best first.
TASK_LABELS: dict[str, tuple[str, ...]] = {
    "laptop": ("screen", "shaft", "lid", "display"),
    "faucet": ("switch", "handle", "lever", "knob"),
    "bucket": ("handle", "bail"),
    "toilet": ("lid", "cover", "seat"),
}

DEX_JSON_KEYS: dict[str, str] = {
    "functional_link": "link name of the functional part",
    "goal_point_local": "[x, y, z] in the functional link frame, metres after scaling",
    "start_q": "joint position at the start of an episode",
    "done_q": "joint position where progress reaches 1",
    "progress_kind": '"linear" or "symmetric"',
    "scale": 'pybullet globalScaling, a number or "auto"',
    "placement": "{xyz_robot, base_yaw_rad, position_noise_m, yaw_noise_rad}",
    "joint_friction_nm": "joint friction torque",
    "fixed_base": "true to fix the base, false for a free body",
    "up": 'the object\'s up axis in its own frame, "+z" (default) or e.g. "+y" (PartNet-Mobility)',
    "front": 'the axis of its own frame that faces the robot, e.g. "-z"; needed with "up"',
}
# Keys of the folder-wide DIR/dex.json only: how objects split when DIR has no train/, test/.
ROOT_KEYS: dict[str, str] = {
    "splits": '{"train": [folder names], "test": [folder names]}',
    "test_fraction": "share of the objects (by a hash of their names) in the test split",
}
PLACEMENT_KEYS = ("xyz_robot", "base_yaw_rad", "position_noise_m", "yaw_noise_rad")

# Largest extent an object of each task is scaled to by "scale": "auto" (our generated ones).
TYPICAL_EXTENT_M: dict[str, float] = {"laptop": 0.33, "faucet": 0.25, "bucket": 0.3, "toilet": 0.55}
CONTINUOUS_RANGE = (-2 * np.pi, 2 * np.pi)
GOAL_SAMPLES = 4000


def _read_json(path: Path, root: bool = False) -> dict[str, Any]:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path} is not valid JSON: {e}") from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a JSON object")
    known = {**DEX_JSON_KEYS, **(ROOT_KEYS if root else {})}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{path}: unknown keys {', '.join(unknown)}; expected some of "
                          f"{', '.join(known)}")
    bad = sorted(set(data.get("placement", {})) - set(PLACEMENT_KEYS))
    if bad:
        raise ConfigError(f"{path}: unknown placement keys {', '.join(bad)}; expected some of "
                          f"{', '.join(PLACEMENT_KEYS)}")
    return data


def read_semantics(path: Path) -> list[tuple[str, str, str]]:
    """``(link, joint_type, label)`` per line of a PartNet-Mobility ``semantics.txt``."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 3:
            rows.append((parts[0], parts[1], "_".join(parts[2:])))
    return rows


def _label_matches(label: str, wanted: str) -> bool:
    label = label.lower()
    return label == wanted or wanted in label.replace("-", "_").split("_")


def find_functional_link(task: str, model: UrdfModel, semantics: list[tuple[str, str, str]],
                         folder: Path) -> str:
    """The first link labelled with one of the task's labels whose joint moves."""
    for wanted in TASK_LABELS[task]:
        for link, _, label in semantics:
            joint = model.joint_of_child(link)
            if _label_matches(label, wanted) and joint is not None and joint.type != "fixed":
                return link
    labels = ", ".join(sorted({f"{link}: {label}" for link, _, label in semantics})) or "none"
    raise ConfigError(
        f"{folder}: no moving link labelled {' or '.join(TASK_LABELS[task])} in {SEMANTICS_NAME} "
        f"(found {labels}); name it in {folder / DEX_JSON} as {{\"functional_link\": \"link_0\"}}"
    )


def default_goal_point(mesh: trimesh.Trimesh, joint: Joint) -> np.ndarray:
    """Surface point of ``mesh`` (link frame) farthest from the joint's axis, centred along it.

    Surface samples within 97 % of the largest distance from the axis form the far band (a
    lid's free edge, a bail's apex, a lever's end); the sample nearest the band's mean is the
    goal. Where the band goes round the axis (a cross or knob handle: its mean falls near the
    axis, the hub), only the band's samples within 45 degrees of the farthest one, around the
    axis, count: one arm's end, the same one every time (the samples are seeded). A prismatic
    part gets the sample nearest its bounding-box centre.
    """
    points, _ = trimesh.sample.sample_surface(mesh, GOAL_SAMPLES, seed=0)
    if joint.type == "prismatic":
        target = mesh.bounds.mean(axis=0)
    else:
        radial = points - np.outer(points @ joint.axis, joint.axis)
        dist = np.linalg.norm(radial, axis=1)
        band = dist >= 0.97 * dist.max()
        target = points[band].mean(axis=0)
        if np.linalg.norm(target - (target @ joint.axis) * joint.axis) < 0.5 * dist.max():
            far = radial[np.argmax(dist)] / dist.max()
            side = band & (radial @ far >= np.cos(np.pi / 4) * dist)
            target = points[side].mean(axis=0)
    return points[np.argmin(np.linalg.norm(points - target, axis=1))]


def _default_states(task: str, lower: float, upper: float) -> tuple[float, float, str]:
    """(start_q, done_q, progress_kind) by the task's convention (see base.py)."""
    if task in ("laptop", "toilet"):
        start = LAPTOP_START_Q if task == "laptop" else TOILET_START_Q
        return min(lower + start, upper), min(lower + LID_DONE_Q, upper), "linear"
    if task == "faucet":
        start = float(np.clip(0.0, lower, upper))
        up = start + FAUCET_TARGET_RAD
        return start, (up if upper - start >= start - lower else start - FAUCET_TARGET_RAD), "linear"
    # Bucket: the handle starts down on the stop farther from 0 and is done upright at 0.
    start = lower if abs(lower) > abs(upper) else upper
    return start, float(np.clip(0.0, lower, upper)), "symmetric"


def load_partnet_instance(folder: Path, task: str, split: str = "train", index: int = 0,
                          defaults: dict[str, Any] | None = None) -> ObjectInstance:
    """One object folder in PartNet-Mobility's layout as an :class:`ObjectInstance`.

    Args:
        folder: the object's folder (``mobility.urdf``, ``semantics.txt``, optional ``dex.json``).
        task: which task's conventions apply.
        split: recorded on the instance.
        index: recorded on the instance.
        defaults: dex.json values that the folder's own dex.json overrides.
    """
    cfg = {**(defaults or {}), **_read_json(folder / DEX_JSON)}
    up, front = str(cfg.get("up", "+z")), cfg.get("front")
    urdf_path = prepared_urdf(folder, task, up, None if front is None else str(front))
    model = parse_urdf(urdf_path)
    link = cfg.get("functional_link") or find_functional_link(
        task, model, read_semantics(folder / SEMANTICS_NAME), folder)
    joint = model.joint_of_child(link)
    if link not in model.links or joint is None or joint.type == "fixed":
        raise ConfigError(f"{folder}: functional link {link!r} is not a link on a moving joint; "
                          f"moving links: {', '.join(j.child for j in model.moving_joints()) or 'none'}")
    if joint.type == "continuous" or joint.lower is None or joint.upper is None:
        lower, upper = CONTINUOUS_RANGE
    else:
        lower, upper = joint.lower, joint.upper
    start_q, done_q, kind = _default_states(task, lower, upper)
    start_q = float(cfg.get("start_q", start_q))
    done_q = float(cfg.get("done_q", done_q))
    kind = cfg.get("progress_kind", kind)
    if done_q == start_q or kind not in ("linear", "symmetric"):
        raise ConfigError(f"{folder}: progress needs start_q != done_q and progress_kind linear or "
                          f"symmetric (got {start_q}, {done_q}, {kind!r}); fix {DEX_JSON}")

    poses = model.link_poses({joint.name: start_q})
    meshes = {name: model.link_mesh(name) or model.link_mesh(name, collision=True) for name in model.links}
    placed = [m.copy().apply_transform(poses[name]) for name, m in meshes.items() if m is not None]
    if meshes[link] is None or not placed:
        raise ConfigError(f"{folder}: link {link!r} has no geometry to find a goal point on")
    bounds = trimesh.util.concatenate(placed).bounds
    scale = cfg.get("scale", 1.0)
    extent = float((bounds[1] - bounds[0]).max())
    if scale == "auto":
        scale = TYPICAL_EXTENT_M[task] / extent
    scale = float(scale)
    if not 0.5 < extent * scale / TYPICAL_EXTENT_M[task] < 2.0:
        log.warning("%s is %.2f m across at scale %.3g, a %s is about %.2f m; set \"scale\" in %s",
                    folder, extent * scale, scale, task, TYPICAL_EXTENT_M[task], DEX_JSON)

    goal = np.asarray(cfg["goal_point_local"], float) if "goal_point_local" in cfg else \
        default_goal_point(meshes[link], joint) * scale

    def goal_in_object(q: float) -> np.ndarray:
        pose = model.link_poses({joint.name: q})[link]
        return (pose @ np.array([*(goal / scale), 1.0]))[:3] * scale

    rest_z = float(bounds[0][2]) * scale
    placement = Placement.for_task(task, nominal_xyz_robot(task, goal_in_object(start_q),
                                                           goal_in_object(done_q), rest_z))
    over = cfg.get("placement", {})
    noise = PLACEMENT_NOISE[task]
    placement = Placement(
        nominal_xyz_robot=tuple(float(v) for v in over.get("xyz_robot", placement.nominal_xyz_robot)),
        base_yaw_rad=float(over.get("base_yaw_rad", noise.base_yaw_rad)),
        position_noise_m=float(over.get("position_noise_m", noise.position_m)),
        yaw_noise_rad=float(over.get("yaw_noise_rad", noise.yaw_rad)),
    )
    return ObjectInstance(
        task=task,
        split=split,
        index=index,
        name=folder.name,
        params={"folder": folder.name, "scale": round(scale, 6), "extent_m": round(extent * scale, 4),
                "links": len(model.links), "moving_joints": len(model.moving_joints()),
                "up": up, "front": front, "prepared": urdf_path.name != URDF_NAME,
                **({"convex_pieces": n_pieces} if (n_pieces := _pieces(model, link)) else {})},
        urdf_path=urdf_path,
        fixed_base=bool(cfg.get("fixed_base", task != "bucket")),
        functional_link=link,
        functional_joint=joint.name,
        joint_range=(float(lower), float(upper)),
        start_q=start_q,
        done_q=done_q,
        progress_kind=kind,
        goal_point_local=tuple(round(float(v), 6) for v in goal),
        joint_friction_nm=float(cfg.get("joint_friction_nm", 0.0 if task == "bucket" else JOINT_FRICTION_NM)),
        placement=placement,
        rest_z=rest_z,
        scale=scale,
        source="partnet",
    )


def _pieces(model: UrdfModel, link: str) -> int:
    """How many V-HACD pieces the functional link's collision is made of (0: its own meshes)."""
    return sum(1 for g in model.collisions.get(link, []) if g.filename is not None
               and "-convex-" in g.filename.name)


def _check_root(root: Path) -> None:
    if not root.is_dir():
        raise InputNotFoundError(f"{root} does not exist; pass a folder of PartNet-Mobility objects")


def _sort_key(path: Path) -> tuple[int, int, str]:
    return (0, int(path.name), "") if path.name.isdigit() else (1, 0, path.name)


def _split_by_config(root: Path, folders: list[Path], split: str, cfg: dict[str, Any]) -> list[Path]:
    """The folders of ``split`` by the root dex.json's "splits" lists or "test_fraction"."""
    where = root / DEX_JSON
    if "splits" in cfg:
        splits = cfg["splits"]
        if not isinstance(splits, dict) or not set(splits) <= {"train", "test"}:
            raise ConfigError(f'{where}: "splits" must be {ROOT_KEYS["splits"]}')
        names = [str(n) for n in splits.get(split, [])]
        by_name = {f.name: f for f in folders}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise ConfigError(f'{where}: "splits" names {", ".join(missing)}, which {root} does '
                              f"not hold; objects there: {', '.join(by_name)}")
        if not names:
            raise ConfigError(f'{where}: "splits" lists no {split} objects; add some to "{split}"')
        return [by_name[n] for n in names]
    fraction = cfg["test_fraction"]
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction < 1:
        raise ConfigError(f'{where}: "test_fraction" must be a number between 0 and 1, got {fraction!r}')
    if len(folders) < 2:
        raise ConfigError(f'{where}: "test_fraction" needs at least 2 objects in {root}, found {len(folders)}')
    ranked = sorted(folders, key=lambda f: hashlib.sha256(f.name.encode()).hexdigest())
    n_test = min(max(1, round(fraction * len(folders))), len(folders) - 1)
    chosen = set(ranked[:n_test]) if split == "test" else set(ranked[n_test:])
    return [f for f in folders if f in chosen]


_WARNED: set[Path] = set()  # folders already warned about having no splits


def object_folders(root: Path, split: str) -> tuple[Path, list[Path]]:
    """The folder that holds the objects (``root/split`` if it exists, else ``root``) and the
    objects of ``split``: the root dex.json's "splits" or "test_fraction" divide a folder
    without split folders; without them every split reads every object (with a warning)."""
    _check_root(root)
    base = root / split if (root / split).is_dir() else root
    if (base / URDF_NAME).is_file():
        return base, [base]
    folders = sorted((p for p in base.iterdir() if (p / URDF_NAME).is_file()), key=_sort_key)
    if not folders:
        other = "test" if split == "train" else "train"
        hint = (f" (it has {other}/ but no {split}/)" if (root / other).is_dir() else
                "" if any(base.iterdir()) else " (the folder is empty)")
        raise InputNotFoundError(f"no object folders with a {URDF_NAME} in {base}{hint}; expected "
                                 f"{base}/<object>/{URDF_NAME} (PartNet-Mobility layout)")
    if base == root:
        cfg = _read_json(root / DEX_JSON, root=True)
        if "splits" in cfg or "test_fraction" in cfg:
            return base, _split_by_config(root, folders, split, cfg)
        if root not in _WARNED:
            _WARNED.add(root)
            log.warning("%s has no train/ and test/ folders and no \"splits\" in %s: every split "
                        "reads the same %d objects", root, DEX_JSON, len(folders))
    return base, folders


def list_partnet_instances(root: Path, task: str, split: str) -> list[ObjectInstance]:
    """Every object under ``root`` (``root/split`` when it exists), in folder-name order.
    Loaded once per process while the folder's files stay as they are."""
    root = Path(root).resolve()
    _check_root(root)
    return list(_instances(root, task, split, _signature(root)))


def _signature(root: Path) -> tuple[tuple[str, int, int], ...]:
    """Every file's relative path, size and modification time: what a change would touch."""
    return tuple(sorted((p.relative_to(root).as_posix(), (st := p.stat()).st_size, st.st_mtime_ns)
                        for p in root.rglob("*") if p.is_file()))


@lru_cache(maxsize=64)
def _instances(root: Path, task: str, split: str, signature: tuple) -> tuple[ObjectInstance, ...]:
    base, folders = object_folders(root, split)
    defaults = {k: v for k, v in _read_json(root / DEX_JSON, root=True).items() if k not in ROOT_KEYS}
    if base != root:
        defaults |= _read_json(base / DEX_JSON)
    return tuple(load_partnet_instance(f, task, split, i, defaults) for i, f in enumerate(folders))


def objects_identity(root: Path | None) -> dict[str, Any]:
    """What artifacts record about where their objects came from (content only, no paths):
    the generated families' version, or a folder's content hash and object count."""
    if root is None:
        from stages.sim.objects.base import GENERATOR_VERSION

        return {"source": "generated", "generator_version": GENERATOR_VERSION}
    root = Path(root).resolve()
    _check_root(root)
    return {"source": "partnet", "content_hash": _root_hash(root, _signature(root))}


@lru_cache(maxsize=16)
def _root_hash(root: Path, signature: tuple) -> str:
    return folder_hash(root)


def check_same_objects(recorded: dict[str, Any] | None, root: Path | None, what: Path) -> None:
    """Raise unless ``recorded`` (an artifact's ``meta["objects"]``; None: made before objects
    were recorded, from the generated families) is the object set at ``root``."""
    recorded = recorded or {"source": "generated"}
    now = objects_identity(root)
    same = recorded.get("source") == now["source"] and recorded.get("content_hash") == now.get("content_hash")
    if not same:
        def say(ident: dict[str, Any]) -> str:
            return ("the generated objects" if ident.get("source") == "generated" else
                    f"a folder of objects with content {str(ident.get('content_hash'))[:19]}")
        raise ConfigError(f"{what} was made from {say(recorded)}, but this run uses {say(now)}; "
                          "pass the --objects it was made with, or remake it")
