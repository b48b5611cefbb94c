"""The `dex` command: one sub-command per stage module, nothing else."""

from __future__ import annotations

import functools
import importlib
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Annotated, Any

import typer

from stages.core.errors import DexError, check_finite_option
from stages.core.progress import setup_logging

# Sub-command -> its module under stages/, in the order `dex --help` lists them. A command
# imports only its own module (`main`), so `dex gen-data` does not pay for torch and the
# grasping stack at start-up (about 3 s when every stage was imported).
STAGES: dict[str, str] = {
    "run": "run",
    "inspect": "inspect",
    "objects": "objects",
    "show-object": "show_object",
    "show-scene": "show_scene",
    "gen-data": "gen_data",
    "train-seg": "train_seg",
    "pretrain": "pretrain",
    "capture-scene": "capture_scene",
    "segment": "segment",
    "propose-grasps": "propose_grasps",
    "build-hand-table": "build_hand_table",
    "map-grasps": "map_grasps",
    "solve-ik": "solve_ik",
    "plan-inits": "plan_inits",
    "show-grasps": "show_grasps",
    "train": "train",
    "evaluate": "evaluate",
    "report": "report",
    "show-episode": "show_episode",
}


def _callback(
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


def _register(app: typer.Typer, name: str, module: ModuleType) -> None:
    doc = (module.__doc__ or "").strip()
    short = doc.splitlines()[0] if doc else None
    app.command(name, help=doc, short_help=short)(_one_line_errors(module.cli))


def build_app(only: str | None = None) -> typer.Typer:
    """The `dex` app with every stage's sub-command, or only ``only``'s."""
    app = typer.Typer(
        name="dex",
        help="Dexterous manipulation from a prior dexterous grasp pose: composable stages over Zarr artifacts.",
        no_args_is_help=True,
        add_completion=False,
        rich_markup_mode="markdown",
        pretty_exceptions_enable=False,
    )
    app.callback()(_callback)
    for name, module in STAGES.items():
        if only is None or name == only:
            _register(app, name, importlib.import_module(f"stages.{module}"))
    return app


@functools.cache
def _full_app() -> typer.Typer:
    return build_app()


def __getattr__(name: str) -> Any:
    # `from stages.cli import app`: the app with every stage, built on first use.
    if name == "app":
        return _full_app()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main() -> None:
    """The console entry point: the sub-command named on the command line, only its module
    imported (an unknown name or none: all of them, for the list and click's error)."""
    named = next((a for a in sys.argv[1:] if not a.startswith("-")), None)
    build_app(named if named in STAGES else None)()


if __name__ == "__main__":
    main()
