"""Show an artifact: its header, its arrays and the tree of inputs it came from.

Example:

    dex inspect data/faucet/objects.zarr
    dex inspect data/faucet/objects.zarr --verify     # recompute the content hash too
    dex inspect data/faucet/objects.zarr --json       # the header as JSON

Reads any dex artifact, every chunk of it (each chunk's checksum is checked: a damaged one is
the one-line "damaged artifact" error, exit 7); writes nothing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table
from rich.tree import Tree

from stages.core.artifacts import Artifact, read_artifact
from stages.core.errors import DexError


@dataclass
class InspectConfig:
    artifact: Path  # the artifact to show
    verify: bool = False  # recompute the content hash and compare it with the header's
    as_json: bool = False  # print the header and array descriptions as JSON


def describe(art: Artifact) -> dict[str, Any]:
    """Header, meta and array descriptions of ``art`` as plain values."""
    arrays = {
        name: {
            "shape": list(arr.shape),
            "dtype": str(arr.dtype),
            "chunks": list(arr.chunks),
            "dims": list(arr.metadata.dimension_names or []),
        }
        for name, arr in art.arrays()
    }
    return {"path": str(art.path), "header": art.header, "meta": art.meta, "arrays": arrays}


def input_tree(art: Artifact, tree: Tree, seen: frozenset[str] = frozenset()) -> None:
    """Add the inputs of ``art`` to ``tree``, recursing into the ones still on disk."""
    for inp in art.header.get("inputs", []):
        label = f"{inp['path']}  [dim]{inp['schema']} {inp['content_hash'][:19]}[/dim]"
        path = Path(inp["path"])
        if not path.is_absolute():
            path = Path.cwd() / path
        if str(path) in seen:
            tree.add(label + "  (cycle)")
            continue
        try:
            child = read_artifact(path, check_chunks=False)
        except DexError as e:
            tree.add(f"{label}  [yellow]({e})[/yellow]")
            continue
        note = "" if child.header["content_hash"] == inp["content_hash"] else "  [yellow](changed since)[/yellow]"
        input_tree(child, tree.add(label + note), seen | {str(path)})


def run(cfg: InspectConfig, console: Console | None = None) -> dict[str, Any]:
    console = console or Console()
    art = read_artifact(cfg.artifact)
    if cfg.verify:
        art.verify()
    else:
        art.check_chunks()
    info = describe(art)
    if cfg.as_json:
        console.print_json(json.dumps(info))
        return info
    h = art.header
    console.print(f"[bold]{art.path}[/bold]  {h['schema']} v{h['schema_version']}")
    for key in ("stage", "created_at", "dex_version", "git_commit", "content_hash"):
        console.print(f"  {key:13s} {h.get(key)}")
    if cfg.verify:
        console.print("  [green]content hash verified[/green]")
    if art.meta:
        console.print(f"  meta          {json.dumps(art.meta, sort_keys=True)[:400]}")
    console.print(f"  config        {json.dumps(h.get('config', {}), sort_keys=True)[:400]}")
    table = Table("array", "shape", "dtype", "chunks", "axes")
    for name, a in info["arrays"].items():
        table.add_row(name, str(tuple(a["shape"])), a["dtype"], str(tuple(a["chunks"])), ", ".join(a["dims"]))
    console.print(table)
    tree = Tree(f"inputs of {art.path.name}")
    input_tree(art, tree)
    console.print(tree if h.get("inputs") else "no inputs")
    return info


def cli(
    artifact: Annotated[Path, typer.Argument(help="Artifact (a .zarr directory) to show.")],
    verify: Annotated[bool, typer.Option("--verify", help="Recompute the content hash.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
) -> None:
    run(InspectConfig(artifact=artifact, verify=verify, as_json=as_json))
