"""Evaluate a trained policy on fixed test episodes: per-object and per-task success (dex.eval).

Example:

    dex evaluate runs/laptop-grasp-0.zarr --test-inits inits-test.zarr --episodes-per-object 100 --workers 2 --out eval.zarr
    dex evaluate runs/laptop-grasp-0.zarr --test-inits inits-test-big.zarr --workspace big --out eval-big.zarr
    # one shard of the episodes per machine, then merge (same content hash as one run)
    dex evaluate runs/laptop-grasp-0.zarr --test-inits inits-test.zarr --shard 0/4 --out eval-0.zarr
    dex evaluate --merge eval-*.zarr --out eval.zarr

The run's policy acts deterministically (the Gaussian's mean) in the run's own env settings
(hand action, grasp start, reward, horizon) on `--episodes-per-object` placements of every
object of `--split`: the first placements of `--test-inits` (a `dex plan-inits` artifact of
that split and workspace; by default, on the test split in the normal workspace, the run's
own `--test-inits`), the same for every init mode; a placement where the grasp prior planned
nothing is a failure of the grasp-based modes (and one where MGP's start, the grasp's
position at the home palm rotation, is out of the arm's reach, a failure of MGP).
Each episode's env draws come from `--seed`, the episode's object and placement, so the same
command gives the same numbers, and 1 or N `--workers` give the same numbers; `--shard i/n`
plays the i-th of n contiguous parts of the episode list, and `--merge` joins the shards into
the artifact one run would have written (the same content hash). Writes a
`dex.eval` artifact (per episode: object, placement, the planned grasp's hand type, success,
final progress, return, length; per-object, per-hand-type and per-task success in meta) and
prints the table. Success by the start's hand type says what the prior's choice costs: the
bucket's power wraps on the bail lift, its pinches and tripods let go (bench/bucket_lift.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import (
    ConfigError,
    InputNotFoundError,
    OutputExistsError,
    check_finite_fields,
    check_range,
)

# Per-episode arrays of a dex.eval artifact (its "episode" axis).
EPISODE_ARRAYS = ("instance", "placement_seed", "reset_seed", "planned", "hand_type", "success",
                  "progress", "return", "length", "grasped")
# What every shard of one evaluation shares (meta keys).
_IDENTITY = ("task", "init_mode", "split", "workspace", "seed", "run_steps", "run_seed",
             "episodes_total", "objects", "trained_on_objects", "run_hash", "inits_hash")


@dataclass
class EvaluateConfig:
    run: Path | None  # dex.run artifact (None with --merge)
    out: Path  # dex.eval artifact to write
    test_inits: Path | None = None  # dex.inits of the split (default: the run's --test-inits)
    split: str = "test"
    episodes_per_object: int = 100
    workspace: str = "normal"
    seed: int = 0
    workers: int = 2
    overwrite: bool = False
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones
    shard: str | None = None  # "i/n": evaluate shard i of n of the episodes
    merge: list[Path] = field(default_factory=list)  # shards to merge instead of evaluating

    def __post_init__(self) -> None:
        check_finite_fields(self)
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")
        if self.merge:
            if self.run is not None or self.shard is not None or self.test_inits is not None:
                raise ConfigError("--merge takes the shard artifacts and --out only; leave out "
                                  "RUN, --shard and --test-inits")
            for path in self.merge:
                if not path.exists():
                    raise InputNotFoundError(f"{path} does not exist; write the shards with "
                                             "`dex evaluate RUN --shard i/n`")
            return
        if self.run is None:
            raise ConfigError("dex evaluate needs RUN (a dex train artifact), or --merge SHARDS")
        if self.shard is not None:
            from stages.datasets.parallel import Shard

            Shard.parse(self.shard)
        from stages.sim.objects import check_split
        from stages.sim.tasks.config import WORKSPACES, check_choice

        check_split(self.split)
        check_choice("workspace", self.workspace, WORKSPACES)
        check_range("--episodes-per-object", self.episodes_per_object, low=1)
        check_range("--workers", self.workers, low=1, high=64)
        check_range("--seed", self.seed, low=0)
        if not self.run.exists():
            raise InputNotFoundError(f"{self.run} does not exist; train one with `dex train`")
        if self.test_inits is not None and not self.test_inits.exists():
            raise InputNotFoundError(f"{self.test_inits} does not exist; plan it with "
                                     f"`dex plan-inits --split {self.split}`")


def run(cfg: EvaluateConfig) -> Path:
    if cfg.merge:
        art = _merge(cfg)
    else:
        art = _evaluate(cfg)
    m = art.meta
    rows = ", ".join(f"{i}: {v:.2f}" for i, v in m["per_object_success"].items())
    start, stop = m["episode_range"]
    part = "" if (start, stop) == (0, m["episodes_total"]) else (
        f" (episodes {start}..{stop - 1} of {m['episodes_total']})")
    types = "; ".join(f"{name} {v['success']:.2f} of {v['episodes']}"
                      for name, v in m.get("per_hand_type_success", {}).items())
    typer.echo(f"wrote {cfg.out}: {m['task']} {m['init_mode']} ({m['run_steps']} steps, seed "
               f"{m['run_seed']}) on {m['episodes']} {m['split']} episodes{part} ({m['workspace']} "
               f"workspace): success {m['success']:.3f}, mean final progress {m['progress']:.3f}; "
               f"per object {rows}" + (f"; per start hand type {types}" if types else ""))
    return cfg.out


def _evaluate(cfg: EvaluateConfig):
    import numpy as np

    from stages.core.artifacts import read_artifact
    from stages.datasets.parallel import Shard
    from stages.rl.evaluation import Evaluator, episodes_for, run_policy_spec
    from stages.rl.runs import read_run
    from stages.sim.objects import objects_identity

    assert cfg.run is not None
    state, run_art = read_run(cfg.run)
    m = state.meta
    if not m.get("complete", False):
        typer.echo(f"note: {cfg.run} is a checkpoint at {m['steps']} of {m['target_steps']} steps",
                   err=True)
    task, mode = m["task"], m["init_mode"]
    spec, inits = run_policy_spec(state, run_art, cfg.split, cfg.workspace, cfg.test_inits,
                                  cfg.objects)
    episodes = episodes_for(task, cfg.split, mode, inits, cfg.episodes_per_object, cfg.seed,
                            cfg.objects)
    total = len(episodes)
    chosen = (Shard.parse(cfg.shard) if cfg.shard else Shard(0, 1)).indices(total)
    episodes = episodes[chosen.start:chosen.stop]
    with Evaluator(cfg.workers) as evaluator:
        results = evaluator.run(spec, episodes, desc=f"{task} {mode} episodes")
    arrays = {
        "instance": np.array([e.instance for e in episodes], dtype=np.int32),
        "placement_seed": np.array([e.placement_seed for e in episodes], dtype=np.int32),
        "reset_seed": np.array([e.reset_seed for e in episodes], dtype=np.int64),
        "planned": np.array([e.planned for e in episodes], dtype=bool),
        "hand_type": np.array([e.hand_type for e in episodes], dtype=np.int8),
        "success": results["success"] > 0.5,
        "progress": results["progress"],
        "return": results["return"],
        "length": results["length"].astype(np.int32),
        "grasped": results["grasped"] > 0.5,
    }
    inputs = [run_art] + ([read_artifact(inits, "dex.inits")] if inits is not None else [])
    identity = {"task": task, "init_mode": mode, "split": cfg.split, "workspace": cfg.workspace,
                "seed": cfg.seed, "run_steps": int(m["steps"]), "run_seed": int(m["seed"]),
                "episodes_total": total, "objects": objects_identity(cfg.objects),
                "trained_on_objects": m.get("objects", {"source": "generated"}),
                "run_hash": run_art.header["content_hash"],
                "inits_hash": inputs[1].header["content_hash"] if inits is not None else None}
    return _write(cfg, identity, arrays, (chosen.start, chosen.stop), inputs)


def _write(cfg: EvaluateConfig, identity: dict, arrays: dict, covered: tuple[int, int], inputs):
    """The dex.eval artifact of ``arrays`` (episodes ``covered`` of the evaluation)."""
    import numpy as np

    from stages.core.artifacts import ArtifactWriter, read_artifact
    from stages.core.schemas import EVAL
    from stages.grasping.hand_map import HandType

    success, instance, hand_type = arrays["success"], arrays["instance"], arrays["hand_type"]
    per_object = {int(i): float(success[instance == i].mean()) for i in np.unique(instance)}
    # Episodes whose start is a planned grasp, by its hand type (none for the fixed start).
    per_type = {HandType(int(t)).name.lower(): {"episodes": int((hand_type == t).sum()),
                                                "success": float(success[hand_type == t].mean())}
                for t in np.unique(hand_type) if t >= 0}
    with ArtifactWriter(cfg.out, schema=EVAL.name, stage="evaluate", config=cfg, inputs=inputs,
                        overwrite=cfg.overwrite) as w:
        for name in EPISODE_ARRAYS:
            w.array(name, arrays[name], dims=("episode",))
        w.meta.update(identity, episode_range=list(covered), episodes=len(success),
                      success=float(success.mean()), planned=float(arrays["planned"].mean()),
                      per_object_success=per_object, per_hand_type_success=per_type,
                      progress=float(arrays["progress"].mean()))
    return read_artifact(cfg.out, EVAL.name)


def _merge(cfg: EvaluateConfig):
    """Join shards of one evaluation, in episode order, into the whole evaluation."""
    import numpy as np

    from stages.core.artifacts import read_artifact
    from stages.core.schemas import EVAL
    from stages.datasets.parallel import check_coverage

    arts = [read_artifact(path, EVAL.name) for path in cfg.merge]
    first = arts[0]
    for art in arts:
        missing = [k for k in (*_IDENTITY, "episode_range") if k not in art.meta]
        if missing:
            raise ConfigError(f"{art.path} has no {missing[0]!r} (written before dex evaluate had "
                              "--shard); evaluate it again to merge it")
    for art in arts[1:]:
        differ = [k for k in _IDENTITY if art.meta[k] != first.meta[k]]
        if differ:
            raise ConfigError(f"{art.path} is a shard of another evaluation than {first.path} "
                              f"({differ[0]} differs); merge shards of one run, inits and seed")
    order = check_coverage([(a.path, *a.meta["episode_range"]) for a in arts],
                           int(first.meta["episodes_total"]), "episodes")
    ordered = [arts[i] for i in order]
    arrays = {name: np.concatenate([a.load(name) for a in ordered]) for name in EPISODE_ARRAYS}
    identity = {k: first.meta[k] for k in _IDENTITY}
    return _write(cfg, identity, arrays, (0, int(first.meta["episodes_total"])), ordered)


def cli(
    out: Annotated[Path, typer.Option(help="dex.eval artifact to write.")],
    run_path: Annotated[Path | None, typer.Argument(metavar="RUN", help="dex.run artifact (dex train).")] = None,
    shards: Annotated[list[Path] | None, typer.Argument(help="With --merge: the shard artifacts.")] = None,
    test_inits: Annotated[Path | None, typer.Option(help="dex.inits of the split (default: the run's).")] = None,
    split: Annotated[str, typer.Option(help="Object instances: test or train.")] = "test",
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones.")] = None,
    episodes_per_object: Annotated[int, typer.Option(help="Episodes per object.")] = 100,
    workspace: Annotated[str, typer.Option(help="Placement area: normal or big (16x).")] = "normal",
    seed: Annotated[int, typer.Option(help="Seed of the episodes' env draws.")] = 0,
    workers: Annotated[int, typer.Option(help="Worker processes (the result does not depend on it).")] = 2,
    shard: Annotated[str | None, typer.Option(help="Evaluate shard i of n of the episodes, as i/n.")] = None,
    merge: Annotated[bool, typer.Option("--merge", help="Merge the shard artifacts given as arguments.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")] = False,
) -> None:
    from stages.datasets.parallel import merge_paths

    # Typer fills the first argument first: with --merge, every path is a shard.
    paths = [p for p in (run_path, *(shards or [])) if p is not None]
    if merge:
        run_path, shard_paths = None, merge_paths(paths, merge, "evaluate")
    else:
        if len(paths) > 1:
            raise ConfigError("dex evaluate takes one RUN; to join shards pass --merge")
        shard_paths = []
    run(EvaluateConfig(run=run_path, out=out, test_inits=test_inits, split=split,
                       episodes_per_object=episodes_per_object, workspace=workspace, seed=seed,
                       workers=workers, overwrite=overwrite, objects=objects, shard=shard,
                       merge=shard_paths))
