"""The `dex` command: one sub-command per stage module, nothing else."""

from __future__ import annotations

import sys
from types import ModuleType
from typing import Annotated, Any

import typer

from stages import inspect, run
from stages.core.errors import DexError
from stages.core.progress import setup_logging


class DexApp(typer.Typer):
    """Typer app that turns a ``DexError`` into one line on stderr and the error's exit code."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        try:
            return super().__call__(*args, **kwargs)
        except DexError as e:
            typer.echo(f"error: {e}", err=True)
            sys.exit(e.exit_code)


app = DexApp(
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


def _register(name: str, module: ModuleType) -> None:
    doc = (module.__doc__ or "").strip()
    app.command(name, help=doc, short_help=doc.splitlines()[0] if doc else None)(module.cli)


_register("run", run)
_register("inspect", inspect)
