"""Content hashes of files, directories and artifacts (for pipeline.lock and headers)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import zarr

from stages.core.artifacts import HEADER_KEY, META_KEY, hash_group


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def tree_hash(path: Path) -> str:
    """Hash of every file's relative path and bytes under ``path``, in sorted order."""
    h = hashlib.sha256()
    for root, dirs, files in os.walk(path):
        dirs.sort()
        for name in sorted(files):
            f = Path(root) / name
            h.update(str(f.relative_to(path)).encode() + b"\0" + file_hash(f).encode())
    return "sha256:" + h.hexdigest()


def path_hash(path: str | os.PathLike[str]) -> str | None:
    """Content hash of a file, a dex artifact (provenance excluded) or a directory; None if absent.

    A dex artifact is hashed by its content, so rewriting it with the same values (a new
    ``created_at``) does not make the stages downstream of it stale.
    """
    p = Path(path)
    if not p.exists():
        return None
    if p.is_file():
        return file_hash(p)
    if (p / "zarr.json").is_file():
        try:
            group = zarr.open_group(str(p), mode="r", zarr_format=3)
            header = group.attrs.get(HEADER_KEY)
            if header is not None:
                return hash_group(
                    group, header["schema"], int(header["schema_version"]), group.attrs.get(META_KEY, {})
                )
        except Exception:  # a damaged artifact still gets a hash: its bytes
            pass
    return tree_hash(p)
