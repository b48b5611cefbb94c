"""The object registry: instances by (task, split, index), generated on first use and cached.

A generated instance lives in ``$DEX_CACHE/objects/v{GENERATOR_VERSION}/{task}/{split}/{index:03d}``
(PartNet-Mobility layout). Its shape comes from a seed derived from ``(task, split, index)``
alone, so every process and machine builds the same files, and train and test never share one.
With ``objects_dir`` the instances come from a folder of PartNet-Mobility objects instead.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np

from stages.core.errors import ConfigError
from stages.core.seeding import rng_for
from stages.sim.layout import check_task
from stages.sim.objects import bucket, faucet, laptop, toilet
from stages.sim.objects.base import (
    GENERATOR_VERSION,
    N_INSTANCES,
    ObjectInstance,
    Placement,
    cache_root,
    check_split,
    nominal_xyz_robot,
)
from stages.sim.objects.builder import URDF_NAME, ObjectModel, write_atomically, write_model
from stages.sim.objects.partnet import list_partnet_instances
from stages.sim.objects.urdf import joint_motion, pose_matrix

GENERATORS: dict[str, ModuleType] = {"laptop": laptop, "faucet": faucet, "bucket": bucket,
                                     "toilet": toilet}


def _check_index(split: str, index: int, count: int) -> None:
    if not 0 <= index < count:
        raise ConfigError(f"instance index {index} is out of range for the {split} split; "
                          f"expected 0 to {count - 1}")


def generated_folder(task: str, split: str, index: int) -> Path:
    """Cache folder of a generated instance (it may not exist yet)."""
    return cache_root() / "objects" / f"v{GENERATOR_VERSION}" / task / split / f"{index:03d}"


def instance_params(task: str, split: str, index: int) -> dict:
    """The shape parameters of a generated instance (cheap: no meshes are built)."""
    rng = rng_for("dex.objects", task, split, index)
    return GENERATORS[task].sample_params(rng, index)


def _goal_in_object(model: ObjectModel, q: float) -> np.ndarray:
    j = model.joint
    pose = pose_matrix(j.xyz, j.rpy) @ joint_motion(j.type, np.asarray(j.axis, float), q)
    return (pose @ np.array([*model.goal_point_local, 1.0]))[:3]


def _generate(task: str, split: str, index: int) -> ObjectInstance:
    params = instance_params(task, split, index)
    name = f"{task}-{split}-{index:03d}"
    model = GENERATORS[task].build(params, name)
    folder = write_atomically(generated_folder(task, split, index),
                              lambda tmp: write_model(model, tmp, params))
    xyz = nominal_xyz_robot(task, _goal_in_object(model, model.start_q),
                            _goal_in_object(model, model.done_q), rest_z=0.0)
    j = model.joint
    return ObjectInstance(
        task=task,
        split=split,
        index=index,
        name=name,
        params=params,
        urdf_path=folder / URDF_NAME,
        fixed_base=model.fixed_base,
        functional_link=model.functional.name,
        functional_joint=j.name,
        joint_range=(float(j.lower), float(j.upper)),
        start_q=float(model.start_q),
        done_q=float(model.done_q),
        progress_kind=model.progress_kind,
        goal_point_local=tuple(round(float(v), 6) + 0.0 for v in model.goal_point_local),
        joint_friction_nm=model.joint_friction_nm,
        placement=Placement.for_task(task, xyz),
        extra=dict(model.extra),
    )


def get_instance(task: str, split: str, index: int, objects_dir: Path | None = None) -> ObjectInstance:
    """One instance, generating its files on first use.

    Args:
        task: laptop, faucet, bucket or toilet.
        split: train or test.
        index: 0 to ``N_INSTANCES[split] - 1`` (or the number of objects in ``objects_dir``).
        objects_dir: a folder of PartNet-Mobility objects to use instead of the generated ones.

    Raises:
        UnknownNameError: unknown task or split.
        ConfigError: the index is out of range.
    """
    check_task(task)
    check_split(split)
    if objects_dir is not None:
        found = list_partnet_instances(objects_dir, task, split)
        _check_index(split, index, len(found))
        return found[index]
    _check_index(split, index, N_INSTANCES[split])
    return _generate(task, split, index)


def list_instances(task: str, split: str, objects_dir: Path | None = None) -> list[ObjectInstance]:
    """Every instance of ``task`` in ``split`` (see :func:`get_instance`)."""
    check_task(task)
    check_split(split)
    if objects_dir is not None:
        return list_partnet_instances(objects_dir, task, split)
    return [_generate(task, split, i) for i in range(N_INSTANCES[split])]
