"""Evaluate a trained policy on fixed test episodes: per-object and per-task success (dex.eval).

Example:

    dex evaluate runs/laptop-grasp-0.zarr --test-inits inits-test.zarr --episodes-per-object 100 --workers 2 --out eval.zarr
    dex evaluate runs/laptop-grasp-0.zarr --test-inits inits-test-big.zarr --workspace big --out eval-big.zarr

The run's policy acts deterministically (the Gaussian's mean) in the run's own env settings
(hand action, grasp start, reward, horizon) on `--episodes-per-object` placements of every
object of `--split`: the first placements of `--test-inits` (a `dex plan-inits` artifact of
that split and workspace; the run's own `--test-inits` by default), the same for every init
mode; a placement where the grasp prior planned nothing is a failure of the grasp-based modes.
Each episode's env draws come from `--seed`, the episode's object and placement, so the same
command gives the same numbers, and 1 or N `--workers` give the same numbers. Writes a
`dex.eval` artifact (per episode: object, placement, success, final progress, return, length;
per-object and per-task success in meta) and prints the table.
"""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass
class EvaluateConfig:
    run: Path  # dex.run artifact
    out: Path  # dex.eval artifact to write
    test_inits: Path | None = None  # dex.inits of the split (default: the run's --test-inits)
    split: str = "test"
    episodes_per_object: int = 100
    workspace: str = "normal"
    seed: int = 0
    workers: int = 2
    overwrite: bool = False
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones

    def __post_init__(self) -> None:
        check_finite_fields(self)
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
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: EvaluateConfig) -> Path:
    import numpy as np

    from stages.core.artifacts import ArtifactWriter, read_artifact
    from stages.core.schemas import EVAL
    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs
    from stages.rl.evaluation import Evaluator, PolicySpec, episodes_for
    from stages.rl.runs import read_run, run_test_inits
    from stages.sim.objects import objects_identity

    state, run_art = read_run(cfg.run)
    m = state.meta
    if not m.get("complete", False):
        typer.echo(f"note: {cfg.run} is a checkpoint at {m['steps']} of {m['target_steps']} steps",
                   err=True)
    task, mode = m["task"], m["init_mode"]
    settings = RLSettings.from_dict(m["settings"])
    inits = cfg.test_inits
    # A run's own --test-inits were planned for its curve: test objects, normal workspace.
    if inits is None and cfg.split == "test" and cfg.workspace == "normal":
        inits = run_test_inits(run_art)
    if mode != "fixed" and inits is None:
        raise ConfigError(f"{cfg.run} starts from planned grasps; pass --test-inits INITS.zarr of "
                          f"the {cfg.split} split")
    kwargs = env_kwargs(task, cfg.split, mode, inits, settings.env_options(), cfg.workspace,
                        cfg.objects)
    episodes = episodes_for(task, cfg.split, mode, inits, cfg.episodes_per_object, cfg.seed,
                            cfg.objects)
    with Evaluator(cfg.workers) as evaluator:
        results = evaluator.run(PolicySpec(task, kwargs, state.policy), episodes,
                                desc=f"{task} {mode} episodes")
    instance = np.array([e.instance for e in episodes], dtype=np.int32)
    success = results["success"] > 0.5
    per_object = {int(i): float(success[instance == i].mean()) for i in np.unique(instance)}
    inputs = [run_art] + ([read_artifact(inits, "dex.inits")] if inits is not None else [])
    with ArtifactWriter(cfg.out, schema=EVAL.name, stage="evaluate", config=cfg, inputs=inputs,
                        overwrite=cfg.overwrite) as w:
        w.array("instance", instance, dims=("episode",))
        w.array("placement_seed", np.array([e.placement_seed for e in episodes], dtype=np.int32),
                dims=("episode",))
        w.array("reset_seed", np.array([e.reset_seed for e in episodes], dtype=np.int64),
                dims=("episode",))
        w.array("planned", np.array([e.planned for e in episodes], dtype=bool), dims=("episode",))
        w.array("success", success, dims=("episode",))
        w.array("progress", results["progress"], dims=("episode",))
        w.array("return", results["return"], dims=("episode",))
        w.array("length", results["length"].astype(np.int32), dims=("episode",))
        w.array("grasped", results["grasped"] > 0.5, dims=("episode",))
        w.meta.update(task=task, init_mode=mode, split=cfg.split, workspace=cfg.workspace,
                      seed=cfg.seed, run_steps=int(m["steps"]), run_seed=int(m["seed"]),
                      episodes=len(episodes), success=float(success.mean()),
                      planned=float(np.mean([e.planned for e in episodes])),
                      per_object_success=per_object, objects=objects_identity(cfg.objects),
                      trained_on_objects=m.get("objects", {"source": "generated"}),
                      progress=float(results["progress"].mean()))
    rows = ", ".join(f"{i}: {v:.2f}" for i, v in per_object.items())
    typer.echo(f"wrote {cfg.out}: {task} {mode} ({m['steps']} steps, seed {m['seed']}) on "
               f"{len(episodes)} {cfg.split} episodes ({cfg.workspace} workspace): success "
               f"{success.mean():.3f}, mean final progress {results['progress'].mean():.3f}; "
               f"per object {rows}")
    return cfg.out


def cli(
    run_path: Annotated[Path, typer.Argument(metavar="RUN", help="dex.run artifact (dex train).")],
    out: Annotated[Path, typer.Option(help="dex.eval artifact to write.")],
    test_inits: Annotated[Path | None, typer.Option(help="dex.inits of the split (default: the run's).")] = None,
    split: Annotated[str, typer.Option(help="Object instances: test or train.")] = "test",
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones.")] = None,
    episodes_per_object: Annotated[int, typer.Option(help="Episodes per object.")] = 100,
    workspace: Annotated[str, typer.Option(help="Placement area: normal or big (16x).")] = "normal",
    seed: Annotated[int, typer.Option(help="Seed of the episodes' env draws.")] = 0,
    workers: Annotated[int, typer.Option(help="Worker processes (the result does not depend on it).")] = 2,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")] = False,
) -> None:
    run(EvaluateConfig(run=run_path, out=out, test_inits=test_inits, split=split,
                       episodes_per_object=episodes_per_object, workspace=workspace, seed=seed,
                       workers=workers, overwrite=overwrite, objects=objects))
