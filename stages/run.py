"""Run the pipeline in pipeline.toml: every stale stage, in dependency order.

Example:

    dex run                               # pipeline.toml, its default profile
    dex run pipeline.toml --profile quick --dry-run
    dex run --only objects --force        # one stage (all its fan-outs), even if up to date
    dex run --from show-object            # a stage and everything downstream of it

A stage reruns only when its command, its params, one of its deps or one of its outs changed;
``pipeline.lock`` beside the pipeline file records what ran. Reads pipeline.toml, writes the
stages' outs and pipeline.lock.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.pipeline import RunReport, load_pipeline, run_pipeline


@dataclass
class RunConfig:
    pipeline: Path = Path("pipeline.toml")  # the pipeline file
    profile: str | None = None  # parameter profile; None uses [pipeline].default_profile
    only: str | None = None  # run just this stage (or fan-out group)
    from_stage: str | None = None  # run this stage and all stages downstream of it
    dry_run: bool = False  # print what would run and why, run nothing
    force: bool = False  # run the selected stages even when up to date


def run(cfg: RunConfig) -> RunReport:
    pipe = load_pipeline(cfg.pipeline, cfg.profile)
    start = time.perf_counter()
    report = run_pipeline(
        pipe, only=cfg.only, from_stage=cfg.from_stage, force=cfg.force, dry_run=cfg.dry_run,
        echo=lambda line: typer.echo(line, err=True),
    )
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
) -> None:
    run(RunConfig(pipeline, profile, only, from_stage, dry_run, force))
