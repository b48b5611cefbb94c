"""Solve arm IK for each scene's best reachable dexterous grasp and its pre-grasp.

Example:

    dex solve-ik dexgrasps.zarr --scene scene.zarr --out ik.zarr

Reads a `dex.dexgrasps` artifact (`dex map-grasps`) and the `dex.scenes` artifact it was mapped
on. Per scene, the kept candidates
(`reject_reason` 0) are tried closest to the camera first, `--batch` at a time: batched
pytorch-kinematics IK (float64, damped least squares, several seeds per round, fresh seeds for
the unsolved in each of `--rounds` rounds, within the joint limits) puts the palm frame
(`palm_center`, as `palm_pose` names it) on the grasp pose; the pre-grasp is then solved from
the grasp's solution. The first candidate with both whose arm (the convex collision pieces of
link2 to link6, grown by `--arm-margin`; link_base and link1 stand on the table) holds no point
of the scene's cloud (voxelised to 4 mm) at the grasp and at the pre-grasp wins; map-grasps has
already checked the hand. The hand joints are the candidate's B
(grasp) and its opened pre-shape (pre-grasp).

Writes a `dex.ik` artifact: per scene `grasp_qpos` and `pregrasp_qpos` (22: xArm joint1..6,
then Allegro ff, mf, rf, th j0..j3; NaN where none was reachable), `success`, `candidate` (the
dexgrasps candidate solved, -1 none) and the grasp's `position_error_m` and `rotation_error_rad`
by forward kinematics; meta `arm_collisions` counts per scene the reachable candidates passed
over for the arm. Prints how many scenes were solved and the time per scene.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from stages.core.errors import ConfigError, OutputExistsError, check_finite_fields


@dataclass
class SolveIKConfig:
    dexgrasps: Path  # the dex.dexgrasps artifact
    scene: Path  # the dex.scenes artifact the grasps were mapped on (its cloud checks the arm)
    out: Path  # the dex.ik artifact to write
    batch: int = 8  # candidates per batched IK solve
    # Seed rounds per solve. An unreachable candidate costs every round; 2 rounds of 8 seeds solve
    # 99.6 % of random reachable targets, 8 rounds 100 % (bench/ik.py, 1000 targets).
    rounds: int = 2
    seeds_per_round: int = 8  # IK seeds per target and round
    seed: int = 0  # root of the random IK seeds
    arm_margin: float = 0.005  # a cloud point this close to the arm's collision meshes collides
    overwrite: bool = False  # replace an existing artifact

    def __post_init__(self) -> None:
        check_finite_fields(self)
        for name in ("batch", "rounds", "seeds_per_round"):
            if getattr(self, name) < 1:
                raise ConfigError(f"--{name.replace('_', '-')} must be at least 1, got {getattr(self, name)}")
        if self.arm_margin < 0:
            raise ConfigError(f"--arm-margin must be at least 0, got {self.arm_margin}")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: SolveIKConfig) -> Path:
    import torch

    from stages.core.artifacts import ArtifactWriter, read_artifact
    from stages.grasping.ik import ArmIK
    from stages.grasping.prior import solve_scene

    torch.set_num_threads(1)  # small batched solves: threads cost more than they give
    art = read_artifact(cfg.dexgrasps, "dex.dexgrasps")
    palm_pose, hand_qpos = art.load("palm_pose"), art.load("hand_qpos")
    pregrasp_palm_pose, pregrasp_hand_qpos = art.load("pregrasp_palm_pose"), art.load("pregrasp_hand_qpos")
    reject_reason, camera_distance = art.load("reject_reason"), art.load("camera_distance_m")
    n_scenes = len(palm_pose)
    scenes = read_artifact(cfg.scene, "dex.scenes")
    points, valid = scenes.load("points"), scenes.load("valid")
    if len(points) != n_scenes:
        raise ConfigError(f"{cfg.dexgrasps} has {n_scenes} scenes but {cfg.scene} has "
                          f"{len(points)}; pass the scene artifact the grasps were mapped on")
    ik = ArmIK(seeds_per_round=cfg.seeds_per_round, rounds=cfg.rounds, seed=cfg.seed)
    grasp_qpos = np.full((n_scenes, 22), np.nan)
    pregrasp_qpos = np.full((n_scenes, 22), np.nan)
    candidate = np.full(n_scenes, -1, np.int32)
    position_error = np.full(n_scenes, np.nan)
    rotation_error = np.full(n_scenes, np.nan)
    seconds = np.zeros(n_scenes)
    tried = np.zeros(n_scenes, np.int32)
    arm_collisions = np.zeros(n_scenes, np.int32)
    for i in range(n_scenes):
        start = time.perf_counter()
        result = solve_scene(ik, palm_pose[i], pregrasp_palm_pose[i], reject_reason[i],
                             camera_distance[i], points[i][valid[i]], cfg.batch, cfg.arm_margin)
        seconds[i], tried[i] = time.perf_counter() - start, result.tried
        arm_collisions[i] = result.arm_collisions
        if result.candidate < 0:
            continue
        c = result.candidate
        candidate[i] = c
        grasp_qpos[i] = np.concatenate([result.grasp_arm_qpos, hand_qpos[i, c]])
        pregrasp_qpos[i] = np.concatenate([result.pregrasp_arm_qpos, pregrasp_hand_qpos[i, c]])
        position_error[i], rotation_error[i] = result.position_error_m, result.rotation_error_rad

    success = candidate >= 0
    with ArtifactWriter(cfg.out, schema="dex.ik", stage="solve-ik", config=cfg, inputs=[art, scenes],
                        overwrite=cfg.overwrite) as w:
        w.array("grasp_qpos", grasp_qpos, dims=("scene", "joint"))
        w.array("pregrasp_qpos", pregrasp_qpos, dims=("scene", "joint"))
        w.array("success", success, dims=("scene",))
        w.array("candidate", candidate, dims=("scene",))
        w.array("position_error_m", position_error, dims=("scene",))
        w.array("rotation_error_rad", rotation_error, dims=("scene",))
        w.meta.update({
            "task": art.meta.get("task"),
            "split": art.meta.get("split"),
            "palm_frame": "palm_center",
            "candidates_tried": tried.tolist(),
            "arm_collisions": arm_collisions.tolist(),
        })
        w.provenance["seconds_per_scene"] = seconds.tolist()
    errors = (f"; grasp error max {1000 * np.nanmax(position_error):.3f} mm, "
              f"{np.degrees(np.nanmax(rotation_error)):.3f} deg" if success.any() else "")
    typer.echo(
        f"wrote {cfg.out}: {int(success.sum())}/{n_scenes} scenes reachable"
        f"{errors}; {int(arm_collisions.sum())} reachable candidates passed over for the arm touching "
        f"the scene; IK {np.median(seconds):.3f} s per scene (median, max {seconds.max():.3f} s)"
    )
    return cfg.out


def cli(
    dexgrasps: Annotated[Path, typer.Argument(help="dex.dexgrasps artifact (dex map-grasps).")],
    scene: Annotated[Path, typer.Option(help="dex.scenes artifact the grasps were mapped on; its "
                                               "cloud is checked against the arm.")],
    out: Annotated[Path, typer.Option(help="dex.ik artifact to write.")],
    batch: Annotated[int, typer.Option(help="Candidates per batched IK solve.")] = 8,
    rounds: Annotated[int, typer.Option(help="IK seed rounds per solve.")] = 2,
    seeds_per_round: Annotated[int, typer.Option(help="IK seeds per target and round.")] = 8,
    seed: Annotated[int, typer.Option(help="Root of the random IK seeds.")] = 0,
    arm_margin: Annotated[float, typer.Option(help="Metres: a cloud point this close to the "
                                                   "collision meshes of link2..link6 is a "
                                                   "collision.")] = 0.005,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing artifact.")] = False,
) -> None:
    run(SolveIKConfig(dexgrasps, scene, out, batch, rounds, seeds_per_round, seed, arm_margin, overwrite))
