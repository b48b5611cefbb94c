"""Planned initial grasps (``dex.inits``) as the grasp-based init modes read them.

A row is one placement ``(instance, seed)``: the object where ``placement_rng(task, split,
instance, seed)`` put it when the grasp was planned, and three start states of the robot
(``grasp_qpos``, ``mgp_qpos``, ``mgpr_qpos``). The environment re-places the object from the
same seed and refuses a row whose stored placement differs (another workspace, other objects).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stages.core.artifacts import Artifact, ArtifactWriter, read_artifact
from stages.core.errors import ConfigError
from stages.core.schemas import INITS

QPOS_ARRAY = {"grasp": "grasp_qpos", "mgp": "mgp_qpos", "mgpr": "mgpr_qpos"}
INIT_ARRAYS: tuple[str, ...] = tuple(INITS.arrays)  # every array of a row, as the schema lists them
# Placements are recomputed from the seed: only float round-off may differ.
PLACEMENT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class InitialGrasps:
    """The rows of a ``dex.inits`` artifact, in memory (they are small)."""

    path: Path
    task: str
    split: str
    instance: NDArray[np.int32]  # (N,)
    seed: NDArray[np.int32]  # (N,) placement seed
    object_xyz: NDArray[np.float64]  # (N, 3) robot base frame
    object_yaw: NDArray[np.float64]  # (N,)
    palm_pose: NDArray[np.float64]  # (N, 4, 4) palm_center frame, robot base frame
    qpos: dict[str, NDArray[np.float64]]  # init mode -> (N, 22)
    valid: NDArray[np.bool_]  # (N,)
    pregrasp_qpos: NDArray[np.float64]  # (N, 22) the grasp's approach start
    hand_type: NDArray[np.int8]  # (N,) HandType of the grasp

    @classmethod
    def read(cls, path: Path, task: str, split: str, objects_dir: Path | None = None) -> InitialGrasps:
        """Read and check an artifact planned for ``task``, ``split`` and the objects in
        ``objects_dir`` (None: the generated families)."""
        from stages.sim.objects import check_same_objects

        art = read_artifact(path, "dex.inits")
        check_same_objects(art.meta.get("objects"), objects_dir, Path(path))
        found = (art.meta.get("task"), art.meta.get("split"))
        if found != (task, split):
            raise ConfigError(f"{path} holds grasps for task {found[0]!r}, split {found[1]!r}; "
                              f"this environment is {task!r}, {split!r}: pass the matching "
                              "inits_path or split")
        qpos = {mode: art.load(name).astype(np.float64) for mode, name in QPOS_ARRAY.items()}
        return cls(Path(path), task, split, art.load("instance"), art.load("seed"),
                   art.load("object_xyz"), art.load("object_yaw"), art.load("palm_pose"), qpos,
                   art.load("valid").astype(bool), art.load("pregrasp_qpos").astype(np.float64),
                   art.load("hand_type"))

    def startable(self, mode: str) -> NDArray[np.bool_]:
        """(N,) rows init mode ``mode`` can start from: a valid grasp whose ``mode`` start is
        finite. MGP's start (the pre-grasp position at the home palm rotation) can be out of the
        arm's reach where the grasp itself is not; the planner stores NaN there."""
        return self.valid & np.isfinite(self.qpos[mode]).all(axis=1)

    def rows(self, instances: tuple[int, ...], mode: str = "grasp") -> NDArray[np.intp]:
        """Rows of ``instances`` that ``mode`` can start from; raises if there is none."""
        ok = self.startable(mode)
        rows = np.flatnonzero(ok & np.isin(self.instance, instances))
        if len(rows) == 0:
            raise ConfigError(f"{self.path} has no {mode} start for instances {list(instances)}; "
                              f"it has {mode} starts for {sorted(set(self.instance[ok].tolist()))}")
        return rows

    def lookup(self, instance: int, seed: int, mode: str = "grasp") -> int:
        """The row of placement ``(instance, seed)``, if ``mode`` can start from it."""
        hits = np.flatnonzero((self.instance == instance) & (self.seed == seed) & self.startable(mode))
        if len(hits) == 0:
            raise ConfigError(f"{self.path} has no {mode} start for instance {instance}, placement "
                              f"seed {seed}; omit the placement seed to draw a planned one")
        return int(hits[0])

    def check_placement(self, row: int, xyz: NDArray[np.float64], yaw: float) -> None:
        """Raise unless the placement drawn now is the one the grasp was planned for."""
        stored_xyz, stored_yaw = self.object_xyz[row], float(self.object_yaw[row])
        d_yaw = abs(np.arctan2(np.sin(yaw - stored_yaw), np.cos(yaw - stored_yaw)))
        if np.abs(stored_xyz - xyz).max() > PLACEMENT_TOLERANCE or d_yaw > PLACEMENT_TOLERANCE:
            raise ConfigError(
                f"{self.path}: instance {self.instance[row]}, seed {self.seed[row]} was planned "
                f"with the object at {np.round(stored_xyz, 4).tolist()}, yaw {stored_yaw:.4f}, "
                f"but this environment places it at {np.round(xyz, 4).tolist()}, yaw {yaw:.4f}; "
                "the artifact was planned for another workspace or object set: pass the same "
                "workspace and objects_dir, or re-plan it with dex plan-inits"
            )


def write_inits_rows(
    out: str | os.PathLike[str],
    rows: dict[str, NDArray[Any]],
    *,
    stage: str,
    config: Any,
    meta: dict[str, Any],
    inputs: Sequence[Artifact] = (),
    overwrite: bool = False,
) -> Artifact:
    """Write rows (one array per name of ``INIT_ARRAYS``) as a ``dex.inits`` artifact, each
    with the schema's axis names and dtype; ``meta`` must name the ``task`` and ``split``."""
    with ArtifactWriter(out, schema=INITS.name, stage=stage, config=config, inputs=inputs,
                        overwrite=overwrite) as w:
        for name, spec in INITS.arrays.items():
            w.array(name, np.asarray(rows[name]).astype(spec.dtype), dims=spec.dims)
        w.meta.update(meta)
    return read_artifact(out, INITS.name)
