"""The artifact contract: one Zarr (v3) group per artifact, with a typed header.

Every artifact's group attributes hold::

    dex:  {schema, schema_version, dex_version, stage, created_at, config, inputs, git_commit,
           provenance (timings, host), content_hash}
    meta: {...}   # artifact-specific values (part of the content, unlike the header)

Writing is atomic: an :class:`ArtifactWriter` builds the group under a hidden temporary sibling
(``.NAME.partial-XXXX``) and renames it onto the final path only when complete, so a crash leaves
no artifact at the final path and any previous one intact. An existing output is refused unless
``overwrite=True``.

Replacing an existing artifact is two renames (the old one aside, the new one in); a crash
between them leaves the old artifact under ``.NAME.old-XXXX``, and the next write or read of
``NAME`` puts it back (:func:`recover`). Unfinished ``.partial-`` writes of processes that are
gone are deleted then too.

Reading (:func:`read_artifact`) checks that the path is a dex artifact of the expected schema and
version, that the schema's required arrays are there, and that no chunk file is missing. Every
chunk carries a checksum (zstd's frame checksum); a chunk whose bytes were damaged raises the
one-line `CorruptArtifactError` ("damaged artifact") when read, not a decoder's traceback.

The content hash covers the schema, its version, ``meta`` and every array (name, dtype, shape,
axis names, values), and nothing of the provenance (time, paths, config, git commit), so the same
content gives the same hash on every run and machine.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import logging
import os
import shutil
import subprocess
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import ZstdCodec

from stages import __version__
from stages.core.errors import (
    CorruptArtifactError,
    InputNotFoundError,
    NotAnArtifactError,
    OutputExistsError,
    SchemaMismatchError,
    SchemaVersionError,
)
from stages.core.jsonable import canonical_json, to_jsonable

log = logging.getLogger(__name__)

HEADER_KEY = "dex"
META_KEY = "meta"
PARTIAL_MARK = ".partial-"
OLD_MARK = ".old-"


@dataclass(frozen=True)
class ArraySpec:
    """A required array of a schema: its axis names and, optionally, its dtype kind."""

    dims: tuple[str, ...]
    dtype: str | None = None  # numpy dtype string, e.g. "float32"; None accepts any


@dataclass(frozen=True)
class Schema:
    """A named, versioned artifact layout."""

    name: str  # "dex.scenes"
    version: int
    producer: str  # the command that writes it, named in version-mismatch errors
    arrays: dict[str, ArraySpec] = field(default_factory=dict)
    description: str = ""


SCHEMAS: dict[str, Schema] = {}


def register_schema(schema: Schema) -> Schema:
    """Register ``schema`` by name (re-registering the same definition is a no-op)."""
    known = SCHEMAS.get(schema.name)
    if known is not None and known != schema:
        raise ValueError(f"schema {schema.name!r} registered twice with different definitions")
    SCHEMAS[schema.name] = schema
    return schema


def get_schema(name: str) -> Schema:
    """Return the registered schema ``name``."""
    import stages.core.schemas  # noqa: F401  (registers every built-in schema)

    if name not in SCHEMAS:
        raise SchemaMismatchError(
            f"unknown schema {name!r}; known schemas: {', '.join(sorted(SCHEMAS)) or 'none'}"
        )
    return SCHEMAS[name]


@cache
def git_commit() -> str | None:
    """The commit of the dex checkout (with ``-dirty`` when modified), or None if unknown."""
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=40"],
            capture_output=True, text=True, timeout=5, check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _compressors() -> tuple[ZstdCodec, ...]:
    # The checksum makes a damaged chunk fail loudly on read instead of decoding garbage.
    return (ZstdCodec(level=3, checksum=True),)


def _walk_arrays(group: zarr.Group, prefix: str = "") -> Iterator[tuple[str, zarr.Array]]:
    """Yield (path, array) for every array under ``group``, sorted by path."""
    for name, member in sorted(group.members(), key=lambda kv: kv[0]):
        path = f"{prefix}{name}"
        if isinstance(member, zarr.Group):
            yield from _walk_arrays(member, prefix=f"{path}/")
        else:
            yield path, member


def hash_group(group: zarr.Group, schema: str, version: int, meta: Any) -> str:
    h = hashlib.sha256()
    h.update(canonical_json({"schema": schema, "schema_version": version, "meta": meta}).encode())
    for path, arr in _walk_arrays(group):
        dims = list(arr.metadata.dimension_names or [])
        h.update(canonical_json([path, str(arr.dtype), list(arr.shape), dims]).encode())
        for block in chunk_blocks(arr):
            h.update(np.ascontiguousarray(block).tobytes())
    return "sha256:" + h.hexdigest()


def chunk_blocks(arr: Any) -> Iterator[np.ndarray]:
    """An array's values, one row of chunks along the first axis at a time (all of a 0-d one)."""
    if arr.size == 0:
        return
    if arr.ndim == 0:
        yield arr[()]
        return
    step = max(1, arr.chunks[0])
    for start in range(0, arr.shape[0], step):
        yield arr[start : start + step]


def _default_chunks(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...]:
    """Chunk along the sample axis only, about 4 MiB a chunk."""
    if not shape:
        return ()
    row = max(1, int(np.prod(shape[1:], dtype=np.int64)) * itemsize)
    return (max(1, min(shape[0], (4 << 20) // row)), *shape[1:])


class ArtifactWriter:
    """Write one artifact atomically.

    Example::

        with ArtifactWriter(out, schema="dex.scenes", stage="capture-scene", config=cfg) as w:
            w.array("points", pts, dims=("scene", "point", "xyz"))
            w.meta["task"] = "laptop"
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        schema: str,
        stage: str,
        config: Any = None,
        inputs: Sequence[Artifact] = (),
        overwrite: bool = False,
    ) -> None:
        self.path = Path(path)
        self.schema = get_schema(schema)
        self.stage = stage
        self.config = to_jsonable(config) if config is not None else {}
        self.inputs = [
            {"path": str(a.path), "schema": a.schema, "content_hash": a.header["content_hash"]}
            for a in inputs
        ]
        self.overwrite = overwrite
        self.meta: dict[str, Any] = {}
        # Timings, hosts and other facts of how the artifact was made: in the header, unhashed.
        self.provenance: dict[str, Any] = {}
        self._tmp: Path | None = None
        self._group: zarr.Group | None = None
        self.content_hash: str | None = None
        recover(self.path)
        if self.path.exists() and not overwrite:
            raise OutputExistsError(f"{self.path} exists; pass --overwrite to replace it")

    def __enter__(self) -> ArtifactWriter:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # The writer's pid in the name: `recover` deletes partials only of processes that are gone.
        self._tmp = (self.path.parent
                     / f".{self.path.name}{PARTIAL_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
        self._group = zarr.open_group(str(self._tmp), mode="w-", zarr_format=3)
        return self

    @property
    def group(self) -> zarr.Group:
        if self._group is None:
            raise RuntimeError("ArtifactWriter used outside its `with` block")
        return self._group

    def array(
        self,
        name: str,
        data: np.ndarray,
        dims: Sequence[str],
        chunks: tuple[int, ...] | None = None,
    ) -> zarr.Array:
        """Store ``data`` as array ``name`` (``a/b`` nests groups) with axis names ``dims``."""
        data = np.asarray(data)
        if len(dims) != data.ndim:
            raise ValueError(f"array {name!r} has {data.ndim} axes but {len(dims)} names {dims}")
        parent = self.group
        *groups, leaf = name.split("/")
        for g in groups:
            parent = parent.require_group(g)
        arr = parent.create_array(
            leaf,
            shape=data.shape,
            dtype=data.dtype,
            chunks=chunks or _default_chunks(data.shape, data.dtype.itemsize),
            dimension_names=tuple(dims),
            compressors=_compressors(),
            # Every chunk is stored, so a missing chunk file means damage, not "all fill value".
            config={"write_empty_chunks": True},
        )
        if data.size:
            arr[...] = data
        return arr

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        assert self._tmp is not None
        if exc_type is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            return
        try:
            self._finish()
        except BaseException:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise

    def _finish(self) -> None:
        assert self._tmp is not None
        group = self.group
        names = {p for p, _ in _walk_arrays(group)}
        missing = [a for a in self.schema.arrays if a not in names]
        if missing:
            raise CorruptArtifactError(
                f"{self.stage} did not write required arrays {missing} of {self.schema.name}"
            )
        meta = to_jsonable(self.meta)
        self.content_hash = hash_group(group, self.schema.name, self.schema.version, meta)
        group.attrs.update(
            {
                HEADER_KEY: {
                    "schema": self.schema.name,
                    "schema_version": self.schema.version,
                    "dex_version": __version__,
                    "stage": self.stage,
                    "created_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                    "config": self.config,
                    "inputs": self.inputs,
                    "git_commit": git_commit(),
                    "provenance": to_jsonable(self.provenance),
                    "content_hash": self.content_hash,
                },
                META_KEY: meta,
            }
        )
        _atomic_replace(self._tmp, self.path)
        log.info("wrote %s (%s)", self.path, self.schema.name)


def _atomic_replace(tmp: Path, final: Path) -> None:
    """Move the finished ``tmp`` onto ``final``; an old ``final`` survives until the move."""
    if not final.exists():
        os.replace(tmp, final)  # raises if another writer created `final` meanwhile as a dir
        return
    old = final.parent / f".{final.name}{OLD_MARK}{uuid.uuid4().hex[:8]}"
    os.replace(final, old)
    try:
        os.replace(tmp, final)
    except BaseException:
        os.replace(old, final)
        raise
    if old.is_dir():
        shutil.rmtree(old, ignore_errors=True)
    else:
        old.unlink(missing_ok=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def recover(final: str | os.PathLike[str]) -> None:
    """Undo what a crash during a write of ``final`` left behind.

    An old artifact moved aside (``.NAME.old-*``) goes back to ``final`` if nothing is there, and
    is deleted if the new one landed; ``.NAME.partial-PID-*`` of a process no longer running is
    deleted.
    """
    final = Path(final)
    parent = final.parent
    if not parent.is_dir():
        return
    olds = sorted(parent.glob(f".{final.name}{OLD_MARK}*"), key=lambda q: q.stat().st_mtime)
    if olds and not final.exists():
        newest = olds.pop()
        os.replace(newest, final)
        log.warning("restored %s from %s, left by an interrupted write", final, newest.name)
    for old in olds + [q for q in parent.glob(f".{final.name}{OLD_MARK}*") if final.exists()]:
        shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)
    for partial in parent.glob(f".{final.name}{PARTIAL_MARK}*"):
        pid = partial.name.rsplit(PARTIAL_MARK, 1)[1].split("-", 1)[0]
        if pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(partial, ignore_errors=True)


def _is_damaged_chunk(e: BaseException) -> bool:
    """A chunk decoder's error on bytes that fail their checksum or do not decode."""
    text = str(e).lower()
    return isinstance(e, (RuntimeError, ValueError)) and any(
        w in text for w in ("decompression", "checksum", "corrupt", "unknown frame descriptor"))


def damaged(path: Path, name: str, stage: str, e: BaseException) -> CorruptArtifactError:
    return CorruptArtifactError(
        f"damaged artifact {path}: a chunk of array {name!r} fails its checksum ({e}); "
        f"re-create it with `dex {stage or '<stage>'}`")


class CheckedArray:
    """A stored array whose reads turn a damaged chunk into a one-line `CorruptArtifactError`.

    Everything else (shape, dtype, metadata, ...) is the zarr array's."""

    def __init__(self, array: zarr.Array, path: Path, name: str, stage: str = "") -> None:
        self._array, self._path, self._name, self._stage = array, path, name, stage

    def __getitem__(self, key: Any) -> Any:
        try:
            return self._array[key]
        except (RuntimeError, ValueError) as e:
            if _is_damaged_chunk(e):
                raise damaged(self._path, self._name, self._stage, e) from None
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._array, name)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self[...]
        return np.asarray(out, dtype=dtype)

    def __len__(self) -> int:
        return len(self._array)


class Artifact:
    """A dex artifact opened for reading."""

    def __init__(self, path: Path, group: zarr.Group) -> None:
        self.path = path
        self.group = group
        self.header: dict[str, Any] = dict(group.attrs[HEADER_KEY])
        self.meta: dict[str, Any] = dict(group.attrs.get(META_KEY, {}))

    @property
    def schema(self) -> str:
        return self.header["schema"]

    @property
    def schema_version(self) -> int:
        return int(self.header["schema_version"])

    def __getitem__(self, name: str) -> CheckedArray:
        return CheckedArray(self.group[name], self.path, name, self.header.get("stage", ""))

    def __contains__(self, name: str) -> bool:
        return name in self.array_names()

    def load(self, name: str) -> np.ndarray:
        """Read array ``name`` fully into memory."""
        return np.asarray(self[name][...])

    def array_names(self) -> list[str]:
        return [p for p, _ in _walk_arrays(self.group)]

    def arrays(self) -> list[tuple[str, CheckedArray]]:
        stage = self.header.get("stage", "")
        return [(name, CheckedArray(a, self.path, name, stage)) for name, a in _walk_arrays(self.group)]

    def compute_content_hash(self) -> str:
        """Hash the stored content now (the header records the hash at write time)."""
        try:
            return hash_group(self.group, self.schema, self.schema_version, self.meta)
        except (RuntimeError, ValueError) as e:
            if not _is_damaged_chunk(e):
                raise
            self.check_chunks()  # raises the one-line error naming the damaged array
            raise

    def check_chunks(self) -> None:
        """Decode every chunk, so a damaged one (checksum) raises `CorruptArtifactError`."""
        for _, arr in self.arrays():
            for _ in chunk_blocks(arr):
                pass

    def verify(self) -> None:
        """Recompute the content hash and compare it with the header's."""
        found = self.compute_content_hash()
        if found != self.header.get("content_hash"):
            raise CorruptArtifactError(
                f"{self.path}: content hash {found[:19]} differs from the recorded "
                f"{str(self.header.get('content_hash'))[:19]}; the artifact was modified or "
                f"damaged; re-create it with `dex {self.header.get('stage', '<stage>')}`"
            )


def open_artifact_group(path: str | os.PathLike[str]) -> zarr.Group:
    """Open ``path`` as a Zarr group with a dex header, or raise a one-line error."""
    p = Path(path)
    if PARTIAL_MARK not in p.name:
        recover(p)
    if not p.exists():
        raise InputNotFoundError(f"{p} does not exist; check the path or create it first")
    if p.is_file():
        raise NotAnArtifactError(f"{p} is a file, not a Zarr artifact directory")
    if PARTIAL_MARK in p.name:
        raise NotAnArtifactError(f"{p} is an unfinished write left by a crash; delete it")
    try:
        group = zarr.open_group(str(p), mode="r", zarr_format=3)
    except (FileNotFoundError, zarr.errors.GroupNotFoundError, ValueError, KeyError) as e:
        raise NotAnArtifactError(
            f"{p} is not a Zarr group (no valid zarr.json); pass an artifact written by dex"
        ) from e
    if HEADER_KEY not in group.attrs:
        raise NotAnArtifactError(f"{p} is a Zarr group but not a dex artifact (no 'dex' header)")
    return group


def read_artifact(
    path: str | os.PathLike[str], schema: str | Sequence[str] | None = None, check_chunks: bool = True
) -> Artifact:
    """Open and validate an artifact.

    Args:
        path: the artifact directory.
        schema: the expected schema name (or several accepted ones); None accepts any registered.
        check_chunks: also check that no chunk file of any array is missing.
    """
    p = Path(path)
    art = Artifact(p, open_artifact_group(p))
    found = art.header.get("schema")
    expected = [schema] if isinstance(schema, str) else list(schema or [])
    if expected and found not in expected:
        raise SchemaMismatchError(
            f"{p} is a {found!r} artifact, expected {' or '.join(map(repr, expected))}"
        )
    spec = get_schema(found)
    if art.schema_version != spec.version:
        newer = art.schema_version > spec.version
        raise SchemaVersionError(
            f"{p} has {found} schema v{art.schema_version}, this dex reads v{spec.version}; "
            + ("upgrade dex to read it" if newer else f"re-create it with `{spec.producer}`")
        )
    names = set(art.array_names())
    missing = [a for a in spec.arrays if a not in names]
    if missing:
        raise CorruptArtifactError(
            f"{p} lacks required arrays {missing} of {found}; re-create it with `{spec.producer}`"
        )
    for name, req in spec.arrays.items():
        arr = art[name]
        dims = tuple(arr.metadata.dimension_names or ())
        if dims != req.dims or (req.dtype and str(arr.dtype) != req.dtype):
            raise CorruptArtifactError(
                f"{p}: array {name!r} is {arr.dtype} {dims}, expected {req.dtype or 'any'} {req.dims}"
            )
    if check_chunks:
        for name, arr in art.arrays():
            if arr.nchunks_initialized < arr.nchunks:
                raise CorruptArtifactError(
                    f"{p}: array {name!r} has {arr.nchunks - arr.nchunks_initialized} of "
                    f"{arr.nchunks} chunk files missing; re-create it with `{spec.producer}`"
                )
    return art
