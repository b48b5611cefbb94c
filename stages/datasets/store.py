"""Dataset artifacts (``dex.seg_data``, ``dex.pretrain_data``): write, read, merge, summarise.

A dataset artifact holds the samples ``[start, stop)`` of an ``n``-sample dataset
(``meta.sample_range``); a whole dataset has ``[0, n)``. Its meta is the :class:`DataSpec`, the
class names and the per-class point counts, all computed from the content, so shards merged by
:func:`merge_datasets` have the same content hash as one run that drew every sample.

Example::

    write_dataset(out, spec, arrays, stage="gen-data", config=cfg)
    art = read_dataset(out, kind="seg")
    merge_datasets([shard0, shard1], merged)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.artifacts import Artifact, ArtifactWriter, read_artifact
from stages.core.errors import ConfigError, SchemaMismatchError
from stages.datasets.parallel import check_coverage
from stages.datasets.samples import CLASSES_OF_KIND, KINDS, SCHEMA_OF_KIND, DataSpec
from stages.datasets.views import IGNORE_LABEL
from stages.sim.objects import GENERATOR_VERSION, objects_identity

SPEC_KEYS = ("task", "kind", "split", "n", "seed", "points", "big_fraction")


def class_counts(labels: np.ndarray, n_classes: int) -> list[int]:
    """Points per class; ``IGNORE_LABEL`` points are not counted."""
    flat = labels.reshape(-1).astype(np.int64)
    return np.bincount(flat[flat != IGNORE_LABEL], minlength=n_classes)[:n_classes].tolist()


def dataset_meta(spec: DataSpec, arrays: dict[str, np.ndarray], objects: dict[str, Any] | None = None,
                 n_instances: int | None = None) -> dict[str, Any]:
    """The meta of a dataset artifact holding ``arrays`` (a contiguous index range of ``spec``);
    ``objects`` and ``n_instances`` say where its objects came from (default: ``spec.objects``)."""
    sample = arrays["sample"]
    start, stop = (int(sample[0]), int(sample[-1]) + 1) if len(sample) else (0, 0)
    if not np.array_equal(sample, np.arange(start, stop)):
        raise ValueError("a dataset artifact holds a contiguous range of sample indices")
    classes = CLASSES_OF_KIND[spec.kind]
    return {
        **{k: getattr(spec, k) for k in SPEC_KEYS},
        "sample_range": [start, stop],
        "classes": list(classes),
        "class_counts": class_counts(arrays["labels"], len(classes)),
        "ignored_points": int((arrays["labels"] == IGNORE_LABEL).sum()),
        "n_instances": spec.n_instances if n_instances is None else n_instances,
        "object_generator_version": GENERATOR_VERSION,
        "objects": objects or objects_identity(None if spec.objects is None else Path(spec.objects)),
        "frames": {"points": "robot base", "object_xyz": "robot base", "camera_pose": "T_robot_cam"},
        "resampling": "uniform random subset of the cropped cloud, repeats only when it has "
        "fewer points",
    }


def write_dataset(
    out: str | os.PathLike[str],
    spec: DataSpec,
    arrays: dict[str, np.ndarray],
    *,
    stage: str,
    config: Any,
    inputs: Sequence[Artifact] = (),
    overwrite: bool = False,
    objects: dict[str, Any] | None = None,
    n_instances: int | None = None,
) -> Artifact:
    """Write ``arrays`` (from :func:`parallel.generate`) as a dataset artifact and read it back.
    ``objects``, ``n_instances``: as :func:`dataset_meta` takes them (merged shards pass theirs)."""
    fields = spec.fields()
    meta = dataset_meta(spec, arrays, objects, n_instances)
    with ArtifactWriter(out, schema=SCHEMA_OF_KIND[spec.kind], stage=stage, config=config,
                        inputs=inputs, overwrite=overwrite) as w:
        w.array("sample", arrays["sample"], dims=("sample",))
        for name, field in fields.items():
            w.array(name, arrays[name], dims=("sample", *field.dims))
        w.meta.update(meta)
    return read_dataset(out)


def read_dataset(path: str | os.PathLike[str], kind: str | None = None) -> Artifact:
    """Open a dataset artifact; with ``kind``, refuse the other kind with a one-line error."""
    if kind is not None and kind not in KINDS:
        raise ConfigError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    expected = [SCHEMA_OF_KIND[kind]] if kind else list(SCHEMA_OF_KIND.values())
    try:
        return read_artifact(path, expected)
    except SchemaMismatchError as e:
        hint = f"; create one with `dex gen-data --kind {kind}`" if kind else ""
        raise SchemaMismatchError(f"{e}{hint}") from None


def spec_of(art: Artifact) -> DataSpec:
    """The :class:`DataSpec` a dataset artifact was drawn from."""
    return DataSpec(**{k: art.meta[k] for k in SPEC_KEYS})


def load_arrays(art: Artifact) -> dict[str, np.ndarray]:
    """Every array of a dataset artifact, in memory."""
    return {name: art.load(name) for name in art.array_names()}


def merge_datasets(
    shards: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    config: Any = None,
    overwrite: bool = False,
) -> Artifact:
    """Concatenate shards of one dataset, in index order, into the whole dataset.

    Raises:
        ConfigError: the shards are of different datasets, overlap, or leave samples out.
    """
    if not shards:
        raise ConfigError("--merge needs the shard artifacts to merge, e.g. shard*.zarr")
    arts = [read_dataset(s) for s in shards]
    specs = [spec_of(a) for a in arts]
    for art, spec in zip(arts[1:], specs[1:], strict=True):
        if spec != specs[0] or art.meta.get("objects") != arts[0].meta.get("objects"):
            raise ConfigError(f"{art.path} is a shard of another dataset ({spec}) than "
                              f"{arts[0].path} ({specs[0]}); merge shards of one dataset")
    spec = specs[0]
    order = check_coverage([(a.path, *a.meta["sample_range"]) for a in arts], spec.n, "samples")
    ordered = [arts[i] for i in order]
    loaded = [load_arrays(a) for a in ordered]
    arrays = {name: np.concatenate([d[name] for d in loaded]) for name in loaded[0]}
    # The shards record their objects; the folder itself need not be here to merge them.
    return write_dataset(out, spec, arrays, stage="gen-data", objects=arts[0].meta.get("objects"),
                         n_instances=arts[0].meta["n_instances"],
                         config=config if config is not None else {"merge": [str(s) for s in shards]},
                         inputs=ordered, overwrite=overwrite)


def summary(art: Artifact) -> dict[str, Any]:
    """Counts and class balance of a dataset artifact, for the stage's closing report."""
    meta = art.meta
    counts = np.asarray(meta["class_counts"], dtype=float)
    share = counts / max(counts.sum(), 1.0)
    start, stop = meta["sample_range"]
    instances = np.unique(art.load("instance"))
    visible = art.load("visible_points")
    return {
        "samples": stop - start,
        "sample_range": (start, stop),
        "instances": len(instances),
        "points": meta["points"],
        "class_share": dict(zip(meta["classes"], share.round(4).tolist(), strict=True)),
        "visible_points_min": int(visible.min()) if len(visible) else 0,
        "visible_points_median": float(np.median(visible)) if len(visible) else 0.0,
        "short_clouds": int((visible < meta["points"]).sum()),
        "empty_clouds": int((visible == 0).sum()),
    }
