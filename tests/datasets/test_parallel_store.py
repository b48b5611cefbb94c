"""Generation across workers and shards, dataset artifacts, merging."""

from __future__ import annotations

import numpy as np
import pytest

from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError, SchemaMismatchError
from stages.datasets.parallel import Shard, generate
from stages.datasets.samples import DataSpec
from stages.datasets.store import (
    load_arrays,
    merge_datasets,
    read_dataset,
    spec_of,
    summary,
    write_dataset,
)

SEG = DataSpec("laptop", "seg", "train", n=6, points=256)
PRETRAIN = DataSpec("laptop", "pretrain", "train", n=6)


def _write(path, spec, indices, workers=1):
    return write_dataset(path, spec, generate(spec, indices, workers=workers), stage="gen-data", config={})


@pytest.mark.parametrize("spec", [SEG, PRETRAIN], ids=["seg", "pretrain"])
def test_same_content_for_one_or_two_workers(tmp_path, spec):
    one = _write(tmp_path / "one.zarr", spec, range(spec.n), workers=1)
    two = _write(tmp_path / "two.zarr", spec, range(spec.n), workers=2)
    assert one.header["content_hash"] == two.header["content_hash"]
    assert one.compute_content_hash() == two.compute_content_hash()


def test_shards_merge_to_the_single_run(tmp_path):
    whole = _write(tmp_path / "whole.zarr", SEG, range(SEG.n))
    shards = []
    for i in (2, 0, 1):  # any order
        shard = Shard(i, 3)
        shards.append(_write(tmp_path / f"s{i}.zarr", SEG, shard.indices(SEG.n)).path)
    merged = merge_datasets(shards, tmp_path / "merged.zarr")
    assert merged.header["content_hash"] == whole.header["content_hash"]
    assert [i["path"] for i in merged.header["inputs"]] == [str(tmp_path / f"s{i}.zarr") for i in range(3)]

    with pytest.raises(ConfigError, match="leaves samples 2..3 out"):
        merge_datasets([shards[1], shards[0]], tmp_path / "m1.zarr")  # shards 0 and 2 of 3
    with pytest.raises(ConfigError, match="overlaps"):
        merge_datasets([*shards, whole.path], tmp_path / "m2.zarr")
    with pytest.raises(ConfigError, match="pass every shard"):
        merge_datasets([shards[1], shards[2]], tmp_path / "m3.zarr")  # shards 0 and 1 of 3
    other = _write(tmp_path / "other.zarr", DataSpec("laptop", "seg", "train", n=6, points=256, seed=1), range(4, 6))
    with pytest.raises(ConfigError, match="another dataset"):
        merge_datasets([shards[1], shards[2], other.path], tmp_path / "m4.zarr")


def test_dataset_artifact_round_trip(tmp_path):
    art = _write(tmp_path / "seg.zarr", SEG, range(2, 4))
    assert read_artifact(art.path).schema == "dex.seg_data"
    assert spec_of(art) == SEG
    arrays = load_arrays(art)
    assert arrays["sample"].tolist() == [2, 3]
    assert arrays["instance"].tolist() == [2, 3]
    assert arrays["points"].shape == (2, 256, 3)
    counts = np.bincount(arrays["labels"].ravel(), minlength=2).tolist()
    assert art.meta["class_counts"] == counts
    s = summary(art)
    assert s["samples"] == 2 and s["sample_range"] == (2, 4)
    assert s["class_share"]["functional_part"] == pytest.approx(counts[1] / sum(counts), abs=1e-4)
    with pytest.raises(SchemaMismatchError, match="dex gen-data --kind pretrain"):
        read_dataset(art.path, kind="pretrain")


def test_shard_parsing():
    assert Shard.parse("1/4") == Shard(1, 4)
    assert list(Shard(1, 4).indices(10)) == [2, 3, 4]
    covered = [i for k in range(4) for i in Shard(k, 4).indices(10)]
    assert covered == list(range(10))
    for bad in ("4/4", "-1/2", "1", "a/b", "1/0"):
        with pytest.raises(ConfigError, match="--shard"):
            Shard.parse(bad)
    with pytest.raises(ConfigError, match="at most 3 shards"):
        Shard(0, 4).indices(3)


def test_bad_worker_count():
    with pytest.raises(ConfigError, match="--workers"):
        generate(SEG, range(2), workers=0)
