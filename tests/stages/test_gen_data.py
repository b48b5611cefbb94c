"""`dex gen-data`: round trip, shards and merge through the stage, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import typer
from typer.testing import CliRunner

from stages import gen_data
from stages.core.errors import ConfigError, OutputExistsError, UnknownNameError
from stages.datasets.store import read_dataset, spec_of
from stages.gen_data import GenDataConfig, run

torch.set_num_threads(1)


def test_seg_round_trip(tmp_path):
    out = run(GenDataConfig(out=tmp_path / "seg.zarr", task="toilet", kind="seg", split="test", n=3,
                            points=300))
    art = read_dataset(out, kind="seg")
    spec = spec_of(art)
    assert (spec.task, spec.kind, spec.split, spec.n, spec.points) == ("toilet", "seg", "test", 3, 300)
    points, labels = art.load("points"), art.load("labels")
    assert points.shape == (3, 300, 3) and labels.shape == (3, 300)
    assert set(np.unique(labels)) == {0, 1}
    assert art.load("instance").tolist() == [0, 1, 2]
    share = art.meta["class_counts"][1] / sum(art.meta["class_counts"])
    assert 0.02 < share < 0.9
    assert art.header["stage"] == "gen-data" and art.header["config"]["workers"] == 1


def test_pretrain_round_trip(tmp_path):
    out = run(GenDataConfig(out=tmp_path / "pre.zarr", task="bucket", kind="pretrain", n=2))
    art = read_dataset(out, kind="pretrain")
    assert art.load("points").shape == (2, 512, 3)
    assert art.meta["classes"] == ["functional_part", "object_body", "arm", "hand"]
    assert len(art.meta["class_counts"]) == 4 and sum(art.meta["class_counts"]) > 0


def test_shards_and_merge_through_the_cli(tmp_path):
    app = typer.Typer()
    app.command()(gen_data.cli)
    runner = CliRunner()
    common = ["--task", "laptop", "--n", "3", "--points", "128"]
    whole = runner.invoke(app, [*common, "--out", str(tmp_path / "whole.zarr")])
    assert whole.exit_code == 0, whole.output
    assert "class balance" in whole.output
    for i in range(2):
        r = runner.invoke(app, [*common, "--shard", f"{i}/2", "--out", str(tmp_path / f"s{i}.zarr")])
        assert r.exit_code == 0, r.output
    merged = runner.invoke(app, ["--merge", str(tmp_path / "s1.zarr"), str(tmp_path / "s0.zarr"),
                                 "--out", str(tmp_path / "all.zarr")])
    assert merged.exit_code == 0, merged.output
    assert (read_dataset(tmp_path / "all.zarr").header["content_hash"]
            == read_dataset(tmp_path / "whole.zarr").header["content_hash"])
    assert read_dataset(tmp_path / "s1.zarr").meta["sample_range"] == [1, 3]


def test_errors(tmp_path):
    with pytest.raises(UnknownNameError, match="expected one of seg, pretrain"):
        GenDataConfig(out=tmp_path / "x.zarr", task="faucet", kind="segmentation")
    with pytest.raises(ConfigError, match="--task"):
        GenDataConfig(out=tmp_path / "x.zarr")
    with pytest.raises(ConfigError, match="--merge takes"):
        GenDataConfig(out=tmp_path / "x.zarr", task="faucet", merge=[tmp_path / "a.zarr"])
    with pytest.raises(ConfigError, match="--shard"):
        run(GenDataConfig(out=tmp_path / "x.zarr", task="faucet", n=2, shard="2/2"))
    with pytest.raises(ConfigError, match="at most 2 shards"):
        run(GenDataConfig(out=tmp_path / "x.zarr", task="faucet", n=2, shard="0/3"))
    (tmp_path / "x.zarr").mkdir()
    with pytest.raises(OutputExistsError, match="--overwrite"):
        GenDataConfig(out=tmp_path / "x.zarr", task="faucet")
    assert not list(tmp_path.glob(".*partial*"))
