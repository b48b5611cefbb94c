"""Capture initial-camera scenes of placed objects (phase one's input) as a `dex.scenes` artifact.

Example:

    dex capture-scene --task laptop --split test --instance 3 --seed 0 --out scene.zarr
    dex capture-scene --task laptop --split test --instance 3 --instance 5 --n 4 --out scenes.zarr
    dex capture-scene --depth frame.png --intrinsics K.json --camera-pose T.json --task laptop --out scene.zarr

Simulated (the default): for each instance (`--instance`, repeatable; default every instance of
the split) and each of `--n` placement seeds `--seed`, `--seed + 1`, ...: the object is placed as
`placement_rng(task, split, instance, seed)` places it (the task environments re-place it the
same way), its functional part at the start state, the robot retracted; the initial camera
(320x240) aims at it with DexArt's pose jitter and its cloud is cut to the box around the
object, table rim included. Stores per scene the points in the robot base and camera frames
(padded; `valid` marks real points), the ground-truth labels, the camera's K, pose and image
size, and the placement. `dex segment` adds the functional-part mask.

Real (`--depth`): one scene from a real depth frame, for phase one (segment --model,
propose-grasps, map-grasps, solve-ik) on a real RGB-D camera. `--depth` is a 16-bit PNG in
millimetres (0 = no reading; other units with `--depth-scale`, metres per unit) or a .npy of
float metres (0, NaN, inf = no reading), undistorted. `--intrinsics` is JSON
`{"fx":..,"fy":..,"cx":..,"cy":..}` or `{"K": [[fx,0,cx],[0,fy,cy],[0,0,1]]}`, with optional
"width" and "height" that must be the image's. `--camera-pose` is JSON `{"T_robot_cam": 4x4}`
(or a bare 4x4): the OpenCV optical frame (x right, y down, z forward) in the robot base frame,
metres. The frame is decimated to at most 320x240 (`--stride`, default the smallest that does:
2 for 640x480; the stored K and image size are the decimated image's), back-projected, moved to
the robot frame, readings beyond `--max-depth` m dropped, and cut to the simulated scenes' box:
0.3 m either side of the object in x and y, 1 cm below to 0.9 m above the task's table top
(the real table must be at the task's table height in the robot frame). The object is at
`--object-xyz X Y Z` (robot frame) if given; otherwise the crop is centred on the median x, y of
the points above the table inside the task's workspace box (x 0.15..1.2 m, the table's width),
refined once over those within 0.3 m of it. Labels are unknown (-1, so `dex segment
--oracle-seg` refuses the scene), instance and seed are -1, the object yaw NaN, the split
"real" and meta source "depth". Sim-only options (--split, --instance, --seed, --n, --big) do
not apply.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import (
    ConfigError,
    InputNotFoundError,
    OutputExistsError,
    check_finite_fields,
)
from stages.sim.layout import TASKS, check_task
from stages.sim.objects import check_instances, instance_count, objects_identity

DEPTH_SPLIT = "real"  # the split a depth capture is stored under
SIM_ONLY_FIELDS = ("split", "instances", "seed", "n", "big")


@dataclass
class CaptureSceneConfig:
    task: str  # one of laptop, faucet, bucket, toilet
    out: Path  # the dex.scenes artifact to write
    split: str = "test"  # train or test
    instances: list[int] = field(default_factory=list)  # instance indices; empty: all of the split
    seed: int = 0  # first placement seed
    n: int = 1  # placements per instance: seeds seed .. seed + n - 1
    big: bool = False  # place in the 16x "big" workspace
    overwrite: bool = False  # replace an existing artifact
    depth: Path | None = None  # a real depth frame (.png, .npy) instead of simulation
    intrinsics: Path | None = None  # K.json of --depth
    camera_pose: Path | None = None  # T.json of --depth: T_robot_cam
    depth_scale: float | None = None  # metres per PNG unit; None: 0.001 (millimetres)
    max_depth: float | None = None  # drop readings farther than this, m; None: keep all
    object_xyz: tuple[float, float, float] | None = None  # crop centre, robot frame; None: estimate
    stride: int = 0  # pixel decimation of --depth; 0: the smallest within 320x240
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones

    def __post_init__(self) -> None:
        check_finite_fields(self)
        check_task(self.task)
        if self.depth is None:
            self._check_sim()
        else:
            self._check_depth()
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")

    def _check_sim(self) -> None:
        depth_only = [name for name, unset in (
            ("--intrinsics", self.intrinsics is None), ("--camera-pose", self.camera_pose is None),
            ("--depth-scale", self.depth_scale is None), ("--max-depth", self.max_depth is None),
            ("--object-xyz", self.object_xyz is None), ("--stride", self.stride == 0),
        ) if not unset]
        if depth_only:
            raise ConfigError(f"options for a real frame only: {', '.join(depth_only)}; pass "
                              "--depth FRAME too, or drop them")
        check_instances(self.split, self.instances, self.objects)
        if self.n < 1:
            raise ConfigError(f"--n must be at least 1, got {self.n}")

    def _check_depth(self) -> None:
        sim_only = [name for name, unset in (
            ("--split", self.split == "test"), ("--instance", not self.instances),
            ("--seed", self.seed == 0), ("--n", self.n == 1), ("--big", not self.big),
            ("--objects", self.objects is None),
        ) if not unset]
        if sim_only:
            raise ConfigError(f"options for simulated scenes only: {', '.join(sim_only)}; drop "
                              "them with --depth")
        missing = [text for text, path in (
            ("--intrinsics K.json (the frame's intrinsics)", self.intrinsics),
            ("--camera-pose T.json (its optical frame in the robot base frame)", self.camera_pose),
        ) if path is None]
        if missing:
            raise ConfigError(f"--depth needs {' and '.join(missing)}")
        for option, path in (("--depth", self.depth), ("--intrinsics", self.intrinsics),
                             ("--camera-pose", self.camera_pose)):
            assert path is not None
            if not Path(path).exists():
                raise InputNotFoundError(f"{path} does not exist; pass an existing file to {option}")
        for option, value in (("--depth-scale", self.depth_scale), ("--max-depth", self.max_depth)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{option} must be a positive number, got {value}")
        if self.object_xyz is not None and (
            len(self.object_xyz) != 3 or not all(math.isfinite(float(c)) for c in self.object_xyz)
        ):
            raise ConfigError(f"--object-xyz must be three finite numbers X Y Z (robot frame, m), "
                              f"got {self.object_xyz}")
        if self.stride < 0:
            raise ConfigError(f"--stride must be 0 (automatic) or more, got {self.stride}")

    def instance_list(self) -> list[int]:
        return list(self.instances) or list(range(instance_count(self.split, self.objects)))


def run(cfg: CaptureSceneConfig) -> Path:
    if cfg.depth is not None:
        return _run_depth(cfg)
    from stages.datasets.scenes import capture_sim_scenes, write_scenes

    seeds = list(range(cfg.seed, cfg.seed + cfg.n))
    captures = capture_sim_scenes(cfg.task, cfg.split, cfg.instance_list(), seeds, big=cfg.big,
                                  objects_dir=cfg.objects)
    art = write_scenes(cfg.out, captures, task=cfg.task, split=cfg.split, stage="capture-scene",
                       config=cfg, overwrite=cfg.overwrite,
                       meta={"big": cfg.big, "objects": objects_identity(cfg.objects)})
    valid = art.load("valid").sum(axis=1)
    typer.echo(
        f"wrote {cfg.out}: {len(captures)} {cfg.task} {cfg.split} scenes "
        f"({len(cfg.instance_list())} instances x {cfg.n} placements), "
        f"{int(valid.min())}..{int(valid.max())} points each"
    )
    return cfg.out


def _run_depth(cfg: CaptureSceneConfig) -> Path:
    from stages.datasets.depth import depth_capture, read_camera_pose, read_depth, read_intrinsics
    from stages.datasets.scenes import write_scenes

    assert cfg.depth is not None and cfg.intrinsics is not None and cfg.camera_pose is not None
    depth = read_depth(cfg.depth, cfg.depth_scale)
    K, size = read_intrinsics(cfg.intrinsics)
    height, width = depth.shape
    if size is not None and size != (width, height):
        raise ConfigError(f"{cfg.depth} is {width}x{height} but {cfg.intrinsics} is for "
                          f"{size[0]}x{size[1]}; pass the intrinsics of this depth stream (or "
                          "scale K to the image)")
    T = read_camera_pose(cfg.camera_pose)
    capture, info = depth_capture(cfg.task, depth, K, T, object_xyz=cfg.object_xyz,
                                  max_depth=cfg.max_depth, stride=cfg.stride, name=str(cfg.depth))
    meta = {"depth": {"path": str(cfg.depth), **info.meta(), "depth_scale_m": cfg.depth_scale,
                      "max_depth_m": cfg.max_depth}}
    # The sim-only fields stay at their defaults here; the record leaves them out.
    config = {k: v for k, v in asdict(cfg).items() if k not in SIM_ONLY_FIELDS}
    write_scenes(cfg.out, [capture], task=cfg.task, split=DEPTH_SPLIT, stage="capture-scene",
                 config=config, source="depth", overwrite=cfg.overwrite, meta=meta)
    cam = capture.camera
    centre = ", ".join(f"{c:.3f}" for c in capture.object_xyz)
    typer.echo(
        f"wrote {cfg.out}: 1 {cfg.task} scene from {cfg.depth} ({width}x{height}, stride "
        f"{info.stride}: {cam.width}x{cam.height}), {info.kept} of {info.readings} points in the "
        f"crop around ({centre}) ({'given' if info.centre_given else 'estimated'})"
    )
    return cfg.out


def cli(
    task: Annotated[str, typer.Option(help=f"Task: {', '.join(TASKS)}.")],
    out: Annotated[Path, typer.Option(help="dex.scenes artifact to write.")],
    split: Annotated[str | None, typer.Option(help="train or test (default test). Simulated only.")] = None,
    instance: Annotated[list[int] | None, typer.Option(
        help="Instance index (repeatable; default: all). Simulated only.")] = None,
    seed: Annotated[int | None, typer.Option(help="First placement seed (default 0). Simulated only.")] = None,
    n: Annotated[int | None, typer.Option(
        help="Placements per instance (seeds seed..seed+n-1; default 1). Simulated only.")] = None,
    big: Annotated[bool, typer.Option("--big", help="16x placement area. Simulated only.")] = False,
    objects: Annotated[Path | None, typer.Option(
        help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones. Simulated only.")] = None,
    depth: Annotated[Path | None, typer.Option(
        help="Real depth frame: 16-bit PNG (mm, 0 = none) or .npy (m) instead of simulating.")] = None,
    intrinsics: Annotated[Path | None, typer.Option(
        help="With --depth: K.json, {fx, fy, cx, cy} or {K}, optional width, height.")] = None,
    camera_pose: Annotated[Path | None, typer.Option(
        help="With --depth: T.json, {T_robot_cam: 4x4}, optical frame in the robot base frame.")] = None,
    depth_scale: Annotated[float | None, typer.Option(
        help="With a PNG --depth: metres per unit (default 0.001).")] = None,
    max_depth: Annotated[float | None, typer.Option(
        help="With --depth: drop readings farther than this (m).")] = None,
    object_xyz: Annotated[tuple[float, float, float] | None, typer.Option(
        help="With --depth: object position X Y Z, robot frame (default: estimated).")] = None,
    stride: Annotated[int | None, typer.Option(
        help="With --depth: keep every stride-th pixel (default: the smallest within 320x240).")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing artifact.")] = False,
) -> None:
    if depth is not None:
        # Sim-only options given explicitly are refused even at their default values.
        given = [name for name, value in (("--split", split), ("--instance", instance or None),
                                          ("--seed", seed), ("--n", n), ("--big", big or None),
                                          ("--objects", objects))
                 if value is not None]
        if given:
            raise ConfigError(f"options for simulated scenes only: {', '.join(given)}; drop "
                              "them with --depth")
    elif stride is not None:
        raise ConfigError("options for a real frame only: --stride; pass --depth FRAME too, or "
                          "drop them")
    run(CaptureSceneConfig(
        task, out, "test" if split is None else split, list(instance or []),
        0 if seed is None else seed, 1 if n is None else n, big, overwrite,
        depth=depth, intrinsics=intrinsics, camera_pose=camera_pose, depth_scale=depth_scale,
        max_depth=max_depth, object_xyz=tuple(object_xyz) if object_xyz is not None else None,
        stride=0 if stride is None else stride, objects=objects,
    ))
