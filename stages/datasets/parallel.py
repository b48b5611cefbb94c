"""Draw many samples across worker processes and shards, with the same result for any split.

Work goes out in chunks of samples of one instance; each worker keeps the :class:`SceneView` of
the instance it drew last and builds a new one only when a chunk shows another instance. Samples
come back in any order and are put in place by index, and each sample depends on its index
alone (:mod:`stages.datasets.samples`), so the arrays are identical for every worker count.

A shard ``i/n`` is the contiguous index range ``[i*N//n, (i+1)*N//n)`` of an ``N``-sample
dataset; :func:`stages.datasets.store.merge_datasets` puts the shards back together.

Example::

    spec = DataSpec("faucet", "seg", "train", n=3000)
    arrays = generate(spec, Shard(0, 4).indices(spec.n), workers=2)
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from stages.core.errors import ConfigError
from stages.core.progress import progress
from stages.datasets.samples import DataSpec, make_sample
from stages.datasets.views import SceneView

J = TypeVar("J")
R = TypeVar("R")
T = TypeVar("T")

MAX_CHUNK = 64  # samples per job: small enough for a smooth progress bar

# Worker processes render with numpy alone; one BLAS thread each keeps them off each other's cores.
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` of ``count`` equal contiguous parts of a dataset."""

    index: int
    count: int

    @classmethod
    def parse(cls, text: str) -> Shard:
        """Parse ``"i/n"`` (0 <= i < n)."""
        try:
            i, n = (int(part) for part in text.split("/"))
        except ValueError:
            raise ConfigError(f"--shard takes i/n with integers 0 <= i < n, e.g. 0/4; got {text!r}") from None
        if n < 1 or not 0 <= i < n:
            raise ConfigError(f"--shard {text}: need n >= 1 and 0 <= i < n, e.g. 0/{max(n, 1)}")
        return cls(i, n)

    def indices(self, n: int) -> range:
        """The sample indices of this shard of an ``n``-sample dataset."""
        if self.count > n:
            raise ConfigError(f"--shard {self.index}/{self.count}: {n} samples cannot fill "
                              f"{self.count} shards; use at most {n} shards")
        return range(self.index * n // self.count, (self.index + 1) * n // self.count)


def merge_paths(shards: Sequence[T] | None, merge: bool, command: str) -> list[T]:
    """The shard paths a ``--merge`` command line names (empty without ``--merge``).

    Raises:
        ConfigError: paths without ``--merge``, or ``--merge`` without paths.
    """
    if shards and not merge:
        raise ConfigError("shard paths are taken with --merge only")
    if merge and not shards:
        raise ConfigError(f"--merge needs the shard artifacts, e.g. dex {command} --merge "
                          "shard*.zarr --out all.zarr")
    return list(shards or []) if merge else []


def check_coverage(shards: Sequence[tuple[object, int, int]], n: int, unit: str = "samples") -> list[int]:
    """The order in which shards ``(name, start, stop)`` cover ``[0, n)`` exactly once.

    Raises:
        ConfigError: a shard overlaps another, or some indices are left out (named).
    """
    order = sorted(range(len(shards)), key=lambda i: shards[i][1])
    expect = 0
    for i in order:
        name, start, stop = shards[i]
        if start != expect:
            what = "overlaps another shard" if start < expect else f"leaves {unit} {expect}..{start - 1} out"
            raise ConfigError(f"{name} ({unit} {start}..{stop - 1}) {what}; pass every shard once")
        expect = stop
    if expect != n:
        raise ConfigError(f"the shards hold {unit} 0..{expect - 1} of {n}; pass every shard")
    return order


_VIEW: SceneView | None = None  # this process's current view, kept between chunks


def _view_for(spec: DataSpec, instance: int) -> SceneView:
    global _VIEW
    key = (spec.task, spec.split, instance, None if spec.objects is None else Path(spec.objects))
    if _VIEW is None or _VIEW.key != key:
        close_view()
        _VIEW = SceneView(*key)
    return _VIEW


def close_view() -> None:
    """Close this process's cached view (workers' views go with their processes)."""
    global _VIEW
    if _VIEW is not None:
        _VIEW.close()
        _VIEW = None


def _draw_chunk(job: tuple[DataSpec, list[int]]) -> tuple[list[int], list[dict[str, np.ndarray]]]:
    spec, indices = job
    view = _view_for(spec, spec.instance_of(indices[0]))
    return indices, [make_sample(view, spec, i) for i in indices]


def _jobs(spec: DataSpec, indices: Sequence[int], workers: int) -> list[tuple[DataSpec, list[int]]]:
    """Chunks of samples of one instance, about one per worker per instance."""
    by_instance: dict[int, list[int]] = {}
    for i in indices:
        by_instance.setdefault(spec.instance_of(i), []).append(i)
    jobs = []
    for group in by_instance.values():
        size = max(1, min(MAX_CHUNK, math.ceil(len(group) / workers)))
        jobs += [(spec, group[k : k + size]) for k in range(0, len(group), size)]
    return jobs


@contextmanager
def worker_env() -> Iterator[None]:
    """Set the workers' environment while they are spawned (they inherit it), then restore."""
    saved = {k: os.environ.get(k) for k in _WORKER_ENV}
    os.environ.update(_WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_jobs(fn: Callable[[J], R], jobs: Sequence[J], workers: int,
             close: Callable[[], None] | None = None) -> Iterator[R]:
    """``fn(job)`` for every job, in this process (``workers`` 1) or in a pool of spawned
    worker processes with one BLAS thread each; results in completion order.

    ``fn`` must be a module-level function (it is pickled by name). ``close`` runs in this
    process when it did the work (workers keep their state until they exit).
    """
    if not jobs:
        return
    if workers == 1:
        try:
            for job in jobs:
                yield fn(job)
        finally:
            if close is not None:
                close()
        return
    # spawn, not fork: the parent may hold torch threads and pybullet clients.
    ctx = multiprocessing.get_context("spawn")
    with worker_env():
        pool = ctx.Pool(min(workers, len(jobs)))
    try:
        yield from pool.imap_unordered(fn, jobs)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


def _results(jobs: list[tuple[DataSpec, list[int]]], workers: int) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    for indices, samples in run_jobs(_draw_chunk, jobs, workers, close=close_view):
        yield from zip(indices, samples, strict=True)


def generate(spec: DataSpec, indices: Sequence[int], workers: int = 1, desc: str = "") -> dict[str, np.ndarray]:
    """Draw samples ``indices`` of ``spec`` with ``workers`` processes (1: in this process).

    Returns:
        One array per field of ``spec.fields()``, samples in the order of ``indices``, and
        ``sample`` (the indices, int64).
    """
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    indices = list(indices)
    fields = spec.fields()
    arrays = {name: np.zeros((len(indices), *f.shape), dtype=f.dtype) for name, f in fields.items()}
    where = {i: k for k, i in enumerate(indices)}
    results = _results(_jobs(spec, indices, workers), workers)
    for i, sample in progress(results, total=len(indices), desc=desc or f"{spec.task} {spec.kind}"):
        for name, value in sample.items():
            arrays[name][where[i]] = value
    arrays["sample"] = np.asarray(indices, dtype=np.int64)
    return arrays
