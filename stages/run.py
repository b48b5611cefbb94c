"""Run the pipeline in pipeline.toml: every stale stage, in dependency order.

Example:

    dex run                               # pipeline.toml, its default profile
    dex run pipeline.toml --profile quick --dry-run
    dex run --only objects --force        # one stage (all its fan-outs), even if up to date
    dex run --from show-object            # a stage and everything downstream of it
    dex run --executor ray                # ready stages in parallel on a local Ray (the 'ray' extra)
    RAY_ADDRESS=head:6379 dex run --executor ray --profile paper   # ... on a Ray cluster

A stage reruns only when its command, its params, one of its deps or one of its outs changed;
``pipeline.lock`` beside the pipeline file records what ran. Reads pipeline.toml, writes the
stages' outs and pipeline.lock.

``--executor ray`` submits every ready, stale stage as a Ray task (each taking its stage's
``resources`` from pipeline.toml, default one CPU): a local Ray of ``--ray-cpus`` CPUs started
for the run, or the cluster at ``RAY_ADDRESS``, whose machines must see the pipeline's folder at
the same path (see `stages.core.ray_executor`). Staleness, the lock and the restoring of a
failed stage's outputs are the same under both executors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import ConfigError
from stages.core.pipeline import EXECUTORS, RunReport, load_pipeline, make_executor, run_pipeline


@dataclass
class RunConfig:
    pipeline: Path = Path("pipeline.toml")  # the pipeline file
    profile: str | None = None  # parameter profile; None uses [pipeline].default_profile
    only: str | None = None  # run just this stage (or fan-out group)
    from_stage: str | None = None  # run this stage and all stages downstream of it
    dry_run: bool = False  # print what would run and why, run nothing
    force: bool = False  # run the selected stages even when up to date
    executor: str = "local"  # local (one stage at a time) or ray (ready stages in parallel)
    ray_cpus: int | None = None  # CPUs of the local Ray (default: all); not with RAY_ADDRESS

    def __post_init__(self) -> None:
        if self.executor not in EXECUTORS:
            raise ConfigError(f"unknown executor {self.executor!r}; expected one of {', '.join(EXECUTORS)}")
        if self.ray_cpus is not None and self.executor != "ray":
            raise ConfigError("--ray-cpus goes with --executor ray")


def run(cfg: RunConfig) -> RunReport:
    pipe = load_pipeline(cfg.pipeline, cfg.profile)
    start = time.perf_counter()
    options = {"num_cpus": cfg.ray_cpus} if cfg.executor == "ray" else {}
    executor = None if cfg.dry_run else make_executor(cfg.executor, **options)
    try:
        report = run_pipeline(
            pipe, only=cfg.only, from_stage=cfg.from_stage, force=cfg.force, dry_run=cfg.dry_run,
            echo=lambda line: typer.echo(line, err=True), executor=executor,
        )
    finally:
        if executor is not None:
            executor.close()
    profile = f" (profile {pipe.profile})" if pipe.profile else ""
    if cfg.dry_run:
        typer.echo(f"dry run{profile}: {len(report.would_run)} stage(s) would run, "
                   f"{len(report.up_to_date)} up to date")
    elif not report.ran:
        typer.echo(f"nothing to run{profile}: all {len(report.up_to_date)} selected stage(s) up to date")
    else:
        typer.echo(f"ran {len(report.ran)} stage(s){profile} in {time.perf_counter() - start:.1f} s, "
                   f"{len(report.up_to_date)} up to date; lock: {pipe.lock_path}")
    return report


def cli(
    pipeline: Annotated[Path, typer.Argument(help="Pipeline file.")] = Path("pipeline.toml"),
    profile: Annotated[str | None, typer.Option(help="Parameter profile (e.g. quick, paper).")] = None,
    only: Annotated[str | None, typer.Option(help="Run only this stage.")] = None,
    from_stage: Annotated[
        str | None, typer.Option("--from", help="Run this stage and everything downstream.")
    ] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Show what would run.")] = False,
    force: Annotated[bool, typer.Option("--force", help="Run even if up to date.")] = False,
    executor: Annotated[str, typer.Option(
        help="local: one stage at a time; ray: ready stages in parallel as Ray tasks (a local "
             "Ray, or the cluster at RAY_ADDRESS; needs the 'ray' extra).")] = "local",
    ray_cpus: Annotated[int | None, typer.Option(help="CPUs of the local Ray (default: all).")] = None,
) -> None:
    run(RunConfig(pipeline, profile, only, from_stage, dry_run, force, executor, ray_cpus))
