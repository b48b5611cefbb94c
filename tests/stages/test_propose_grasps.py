"""The `propose-grasps` stage: a round trip on captured scenes, read back as `dex.grasps`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import typer
from scipy.spatial import cKDTree
from typer.testing import CliRunner

from stages.core.artifacts import read_artifact
from stages.core.errors import (
    ConfigError,
    NotSegmentedError,
    OutputExistsError,
    SchemaMismatchError,
    UnknownNameError,
)
from stages.grasping.grasp_array import GRASP_FIELDS, read_grasps
from stages.grasping.proposers import read_grasp_scenes
from stages.propose_grasps import ProposeGraspsConfig, run


def test_propose_grasps_writes_sorted_grasps_on_the_functional_part(make_scenes, tmp_path: Path) -> None:
    scenes = make_scenes("bucket", instances=(0, 1), seeds=(0,))
    out = tmp_path / "grasps.zarr"
    assert run(ProposeGraspsConfig(scene=scenes, out=out, max_grasps=20, seed=5)) == out

    art = read_artifact(out, "dex.grasps")
    grasps, count = art.load("grasps"), art.load("count")
    assert grasps.shape == (2, int(count.max()), GRASP_FIELDS) and grasps.dtype == np.float32
    assert np.all((count >= 5) & (count <= 20))
    assert art.meta["proposer"] == "antipodal" and art.meta["frame"] == "robot base"
    assert art.meta["fields"][:4] == ["score", "width", "height", "depth"]
    assert art.header["inputs"][0]["content_hash"] == read_artifact(scenes).header["content_hash"]
    _, grasp_scenes = read_grasp_scenes(scenes)
    for i, (g, scene) in enumerate(zip(read_grasps(out), grasp_scenes, strict=True)):
        assert len(g) == count[i] and np.isnan(grasps[i, count[i]:]).all()
        assert np.all(np.diff(g.score) <= 0)
        assert cKDTree(scene.functional_part).query(g.translation)[0].max() < 0.015

    again = run(ProposeGraspsConfig(scene=scenes, out=out, max_grasps=20, seed=5, overwrite=True))
    assert read_artifact(again).header["content_hash"] == art.header["content_hash"]
    other = run(ProposeGraspsConfig(scene=scenes, out=tmp_path / "other.zarr", max_grasps=20, seed=6))
    assert read_artifact(other).header["content_hash"] != art.header["content_hash"]


def test_propose_grasps_errors(make_scenes, tmp_path: Path) -> None:
    scenes = make_scenes("faucet")
    with pytest.raises(UnknownNameError, match="expected one of antipodal, anygrasp, contact-graspnet"):
        ProposeGraspsConfig(scene=scenes, out=tmp_path / "g.zarr", proposer="anygrasp2")
    with pytest.raises(ConfigError, match="--max-grasps"):
        ProposeGraspsConfig(scene=scenes, out=tmp_path / "g.zarr", max_grasps=0)
    with pytest.raises(ConfigError, match="differ"):
        ProposeGraspsConfig(scene=scenes, out=scenes, overwrite=True)

    unsegmented = make_scenes("faucet", with_mask=False, name="raw.zarr")
    with pytest.raises(NotSegmentedError, match=r"no functional_mask; segment it first with `dex segment .*raw.zarr --model") as info:
        run(ProposeGraspsConfig(scene=unsegmented, out=tmp_path / "g.zarr"))
    assert "--oracle-seg" in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "g.zarr").exists()

    out = run(ProposeGraspsConfig(scene=scenes, out=tmp_path / "g.zarr", max_grasps=5))
    with pytest.raises(OutputExistsError, match="--overwrite"):
        ProposeGraspsConfig(scene=scenes, out=out)
    with pytest.raises(SchemaMismatchError, match="'dex.grasps' artifact, expected 'dex.scenes'"):
        run(ProposeGraspsConfig(scene=out, out=tmp_path / "g2.zarr"))


def test_propose_grasps_command_line(make_scenes, tmp_path: Path) -> None:
    from stages import propose_grasps

    app = typer.Typer()
    app.command()(propose_grasps.cli)
    scenes, out = make_scenes("laptop"), tmp_path / "cli.zarr"
    result = CliRunner().invoke(app, [str(scenes), "--out", str(out), "--proposer", "antipodal",
                                      "--max-grasps", "7", "--seed", "2"])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output and "antipodal" in result.output
    art = read_artifact(out, "dex.grasps")
    assert art.load("count")[0] <= 7 and art.header["config"]["seed"] == 2
