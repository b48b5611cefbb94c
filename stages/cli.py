"""The `dex` command: one sub-command per stage module, nothing else."""

from __future__ import annotations

import functools
from collections.abc import Callable
from types import ModuleType
from typing import Annotated, Any

import typer

from stages import (
    build_hand_table,
    capture_scene,
    evaluate,
    gen_data,
    inspect,
    map_grasps,
    objects,
    plan_inits,
    pretrain,
    propose_grasps,
    report,
    run,
    segment,
    show_episode,
    show_grasps,
    show_object,
    show_scene,
    solve_ik,
    train,
    train_seg,
)
from stages.core.errors import DexError, check_finite_option
from stages.core.progress import setup_logging

app = typer.Typer(
    name="dex",
    help="Dexterous manipulation from a prior dexterous grasp pose: composable stages over Zarr artifacts.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="markdown",
    pretty_exceptions_enable=False,
)


@app.callback()
def main(
    verbose: Annotated[int, typer.Option("--verbose", "-v", count=True, help="More log output.")] = 0,
) -> None:
    setup_logging(verbose)


def _one_line_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn a ``DexError`` into one line on stderr and the error class's exit code."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            # Every numeric option finite, before the stage reads anything (NaN passes `x < 0`).
            for name, value in kwargs.items():
                check_finite_option(name, value)
            return fn(*args, **kwargs)
        except DexError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(e.exit_code) from None

    return wrapper


def _register(name: str, module: ModuleType) -> None:
    doc = (module.__doc__ or "").strip()
    short = doc.splitlines()[0] if doc else None
    app.command(name, help=doc, short_help=short)(_one_line_errors(module.cli))


_register("run", run)
_register("inspect", inspect)
_register("objects", objects)
_register("show-object", show_object)
_register("show-scene", show_scene)
_register("gen-data", gen_data)
_register("train-seg", train_seg)
_register("pretrain", pretrain)
_register("capture-scene", capture_scene)
_register("segment", segment)
_register("propose-grasps", propose_grasps)
_register("build-hand-table", build_hand_table)
_register("map-grasps", map_grasps)
_register("solve-ik", solve_ik)
_register("plan-inits", plan_inits)
_register("show-grasps", show_grasps)
_register("train", train)
_register("evaluate", evaluate)
_register("report", report)
_register("show-episode", show_episode)


if __name__ == "__main__":
    app()
