"""Plan the grasp prior for many placements: the start states of the grasp-based init modes.

Example:

    dex plan-inits --task laptop --split train --n 2000 --model models/laptop-seg.zarr --out inits.zarr
    dex plan-inits --task laptop --split test --n 24 --oracle-seg --workers 2 --out inits-test.zarr

    # one shard per machine, then merge (same content hash as one run)
    dex plan-inits --task laptop --n 2000 --model M.zarr --shard 0/4 --out shard0.zarr
    dex plan-inits --merge shard*.zarr --out inits.zarr

Placement k is instance k mod I of the split (I instances: `--instance`, repeatable, default all)
at placement seed `--seed` + k div I, placed and captured by the initial camera as `dex
capture-scene` does. Each goes through the whole of phase one, the steps of `dex segment` -> `dex
propose-grasps` -> `dex map-grasps` -> `dex solve-ik` with their defaults (scene index k seeds the
random steps, as scene k of an artifact in those stages): the functional part by the `--model` net
(or the ground truth with `--oracle-seg`), two-finger grasps by `--proposer`, one dexterous grasp
per `--hand-types` entry each (the paper's four by default; front_pinch, ours, adds the lids' grasp
with the palm on the free edge, which the laptop's "grasped" rule needs and the paper's four never
give there, and back_hook, ours, the palm on the lid's top face with the fingertips curled under
its free edge), the collision check, the one closest to the camera (`--choose camera`, the paper's
rule) or with its palm closest to the functional part's goal point (`--choose goal`) or with its
palm face closest to the functional part (`--choose palm`), that the arm reaches with its links
clear of the scene cloud. The goal rule exists because the toilet's "grasped" needs the palm within
0.1 m of the goal point, and the camera's choice put it 0.19-0.38 m away on 12 of 12 train scenes,
where 9 of them had collision-free candidates within 0.1 m. Besides the grasp (`grasp_qpos`: arm by
IK, hand B) each row holds its pre-grasp and the starts of the weaker priors: MGP (pre-grasp palm
position, home palm rotation, open hand) and MGPR (pre-grasp palm pose, open hand). `valid` is
False where no grasp was found. On 24 laptop train placements, `--hand-types
power_wrap,pinch,tripod,hook,front_pinch --choose palm` chose the front pinch 16 times, its
executed start with the palm 1-4 cm from the lid (the pinch's: 6-9 cm). `--prefer-hand-types`
(ours) lets the listed types win over the others wherever one of them is collision-free and
reachable, the rule ordering each group: the bucket's camera choice was a pinch or tripod on the
bail on 400 of 400 train placements, and these let go of the bail when the arm lifts, where power
wraps hold it (`bench/bucket_lift.py`, the hand held at B and the palm driven straight up at
0.15 m/s: 0 of 20 camera-chosen train starts lifted to success, 11 of 13 power wraps).

Writes a `dex.inits` artifact keyed by (instance, placement seed), which the task environments
read (`init_mode="grasp" | "mgp" | "mgpr"`, `inits_path=`). Placement k depends on k alone, so
the artifact is the same for any `--workers` and any sharding. Prints the share planned, the
reject reasons, the candidates passed over for the arm and the seconds per step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from stages.core.errors import ConfigError, InputNotFoundError, OutputExistsError
from stages.grasping.hand_map import DEFAULT_HAND_TYPES
from stages.grasping.proposers import DEFAULT_CONTACTS
from stages.sim.layout import TASKS

if TYPE_CHECKING:
    from stages.grasping.planning import PlanSpec


@dataclass
class PlanInitsConfig:
    out: Path  # the dex.inits artifact to write
    task: str | None = None  # laptop, faucet, bucket or toilet (not with --merge)
    split: str = "train"  # which object instances
    n: int = 100  # placements in the whole plan (all shards)
    instances: list[int] = field(default_factory=list)  # instance indices, cycled; empty: all
    seed: int = 0  # placement seed of the first round over the instances
    big: bool = False  # place in the 16x workspace
    model: Path | None = None  # dex train-seg model of the task
    oracle_seg: bool = False  # the ground-truth functional part instead of a model's
    proposer: str = "antipodal"  # two-finger grasp backend
    choose: str = "camera"  # the winning candidate: closest to the camera (paper), goal or palm
    hand_types: str = DEFAULT_HAND_TYPES  # each two-finger grasp's hand types (the paper's four)
    prefer_hand_types: str = ""  # comma-separated types that win over the others (empty: none)
    max_grasps: int = 50  # most two-finger grasps per placement
    contacts: int | None = None  # the antipodal proposer's first contacts (None: its default)
    grasp_seed: int = 0  # root seed of the proposer, the segmenter's draws and the IK seeds
    workers: int = 1  # worker processes
    shard: str | None = None  # "i/n": plan shard i of n
    merge: list[Path] = field(default_factory=list)  # shards to merge instead of planning
    overwrite: bool = False  # replace an existing output
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones

    def __post_init__(self) -> None:
        if self.merge:
            if self.task is not None or self.shard is not None or self.objects is not None:
                raise ConfigError("--merge takes the shard artifacts and --out only; leave out "
                                  "--task, --shard and --objects")
        else:
            if self.task is None:
                raise ConfigError(f"pass --task (one of {', '.join(TASKS)}), or --merge SHARDS")
            if (self.model is None) == (not self.oracle_seg):
                raise ConfigError("pass either --model MODEL.zarr (dex train-seg) or --oracle-seg")
            if self.model is not None and not self.model.exists():
                raise InputNotFoundError(f"{self.model} does not exist; train one with "
                                         f"`dex train-seg` or pass --oracle-seg")
            if self.max_grasps < 1:
                raise ConfigError(f"--max-grasps must be at least 1, got {self.max_grasps}")
            from stages.grasping.proposers import check_proposer

            check_proposer(self.proposer)
            from stages.grasping.prior import CHOOSE_RULES
            from stages.sim.tasks.config import check_choice

            check_choice("choose", self.choose, CHOOSE_RULES)
            self.spec()  # checks task, split, n, instances and hand types
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")

    def spec(self) -> PlanSpec:
        from stages.grasping.hand_map import split_hand_types
        from stages.grasping.planning import PlanSpec
        from stages.grasping.prior import IKSettings, MapSettings, PriorSettings

        assert self.task is not None
        prior = PriorSettings(proposer=self.proposer, choose=self.choose,
                              prefer_hand_types=split_hand_types(self.prefer_hand_types),
                              max_grasps=self.max_grasps, contacts=self.contacts,
                              seed=self.grasp_seed, mapping=MapSettings(hand_types=split_hand_types(self.hand_types)),
                              ik=IKSettings(seed=self.grasp_seed))
        return PlanSpec(self.task, self.split, self.n, tuple(self.instances), self.seed, self.big,
                        self.model, prior, self.objects)


def run(cfg: PlanInitsConfig) -> Path:
    import numpy as np

    from stages.core.artifacts import read_artifact
    from stages.datasets.parallel import Shard
    from stages.grasping.hand_map import HAND_TYPE_NAMES, RejectReason
    from stages.grasping.planning import merge_inits, plan_placements, write_inits
    from stages.grasping.prior import STEPS

    timing = ""
    if cfg.merge:
        art = merge_inits(cfg.merge, cfg.out, config=cfg, overwrite=cfg.overwrite)
    else:
        spec = cfg.spec()
        shard = Shard.parse(cfg.shard) if cfg.shard else Shard(0, 1)
        indices = shard.indices(spec.n)
        rows = plan_placements(spec, indices, workers=cfg.workers)
        inputs = [read_artifact(spec.prior.table_path, "dex.hand_table")]
        if spec.model is not None:
            inputs.append(read_artifact(spec.model, "dex.model"))
        art = write_inits(cfg.out, spec.identity(), rows.arrays, stage="plan-inits", config=cfg,
                          covered=(indices.start, indices.stop), inputs=inputs,
                          reject_counts=rows.reject_counts, arm_collisions=rows.arm_collisions,
                          overwrite=cfg.overwrite)
        per_step = ", ".join(f"{s} {np.median(rows.seconds[s]):.3f}" for s in STEPS)
        total = np.median(sum(rows.seconds[s] for s in STEPS))
        timing = f"; median s per placement: {per_step} (total {total:.3f}, capture excluded)"
    m = art.meta
    valid, n_rows = m["valid_count"], len(art.load("valid"))
    rejects = m.get("reject_counts", {})
    reject_text = ", ".join(f"{k} {v}" for k, v in rejects.items() if k != RejectReason.NONE.name.lower())
    start, stop = m["placement_range"]
    typer.echo(
        f"wrote {cfg.out}: {m['task']} {m['split']}, placements {start}..{stop - 1} of {m['n']}; "
        f"grasp planned for {valid}/{n_rows} ({valid / max(n_rows, 1):.1%}); hand types "
        f"{dict(zip(HAND_TYPE_NAMES, m['hand_type_counts'], strict=False))}; "
        f"candidates rejected: {reject_text or 'n/a'}; reachable but the arm touched the scene: "
        f"{m.get('arm_collisions', 'n/a')}{timing}"
    )
    return cfg.out


def cli(
    out: Annotated[Path, typer.Option(help="dex.inits artifact to write.")],
    shards: Annotated[list[Path] | None, typer.Argument(help="With --merge: the shard artifacts.")] = None,
    task: Annotated[str | None, typer.Option(help=f"Task: {', '.join(TASKS)}.")] = None,
    split: Annotated[str, typer.Option(help="Object instances: train or test.")] = "train",
    n: Annotated[int, typer.Option(help="Placements in the whole plan.")] = 100,
    instance: Annotated[list[int] | None, typer.Option(help="Instance index (repeatable; default: all).")] = None,
    seed: Annotated[int, typer.Option(help="Placement seed of the first round over the instances.")] = 0,
    big: Annotated[bool, typer.Option("--big", help="16x placement area.")] = False,
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones.")] = None,
    model: Annotated[Path | None, typer.Option(help="dex.model from dex train-seg.")] = None,
    oracle_seg: Annotated[bool, typer.Option("--oracle-seg", help="Ground-truth functional part.")] = False,
    proposer: Annotated[str, typer.Option(help="Two-finger grasp backend.")] = "antipodal",
    choose: Annotated[str, typer.Option(help="Winning grasp: camera (closest to it, the paper's), goal (palm closest to the goal point) or palm (palm face closest to the functional part).")] = "camera",
    hand_types: Annotated[str, typer.Option(help="Comma-separated hand types each two-finger grasp maps to: the paper's four (default), or with front_pinch (ours: the palm on a lid's edge, fingers under it) or back_hook (ours: the palm on a lid's top face, fingertips curled under its edge).")] = DEFAULT_HAND_TYPES,
    prefer_hand_types: Annotated[str, typer.Option(help="Comma-separated hand types (of --hand-types) that win over the others where one is collision-free and reachable (ours; default: none).")] = "",
    max_grasps: Annotated[int, typer.Option(help="Most two-finger grasps per placement.")] = 50,
    contacts: Annotated[int | None, typer.Option(help=f"First contacts the antipodal proposer samples on the functional part (default {DEFAULT_CONTACTS}; ours). More find the grasps at a lid's free edge that the back hook needs.")] = None,
    grasp_seed: Annotated[int, typer.Option(help="Root seed of proposer, segmenter and IK.")] = 0,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 1,
    shard: Annotated[str | None, typer.Option(help="Plan shard i of n, as i/n.")] = None,
    merge: Annotated[bool, typer.Option("--merge", help="Merge the SHARDS into --out.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")] = False,
) -> None:
    from stages.datasets.parallel import merge_paths

    run(PlanInitsConfig(out=out, task=task, split=split, n=n, instances=list(instance or []),
                        seed=seed, big=big, model=model, oracle_seg=oracle_seg, proposer=proposer,
                        choose=choose, hand_types=hand_types,
                        prefer_hand_types=prefer_hand_types, max_grasps=max_grasps, contacts=contacts, grasp_seed=grasp_seed, workers=workers, shard=shard,
                        merge=merge_paths(shards, merge, "plan-inits"), overwrite=overwrite,
                        objects=objects))
