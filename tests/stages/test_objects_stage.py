"""The `objects` and `show-object` stages: run on tiny cases, read the outputs back."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rich.console import Console

from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError, OutputExistsError, UnknownNameError
from stages.objects import ObjectsConfig
from stages.objects import run as run_objects
from stages.show_object import ShowObjectConfig
from stages.show_object import run as run_show
from stages.sim.objects import get_instance


def _quiet() -> Console:
    return Console(file=io.StringIO(), width=200)


def test_objects_writes_a_catalogue_that_reads_back(tmp_path: Path) -> None:
    out = tmp_path / "objects.zarr"
    console = _quiet()
    assert run_objects(ObjectsConfig(task="faucet", split="test", out=out), console=console) == out
    text = console.file.getvalue()
    assert "faucet test: 12 instances" in text and "handle_style=knob" in text

    art = read_artifact(out, "dex.objects")
    np.testing.assert_array_equal(art.load("index"), np.arange(12, dtype=np.int32))
    assert art.meta["task"] == "faucet" and art.meta["split"] == "test"
    assert art.meta["names"][3] == "faucet-test-003"
    for k in (0, 7):
        inst = get_instance("faucet", "test", k)
        np.testing.assert_allclose(art.load("goal_point_local")[k], inst.goal_point_local)
        np.testing.assert_allclose(art.load("nominal_xyz_robot")[k], inst.placement.nominal_xyz_robot)
        np.testing.assert_allclose(art.load("joint_range")[k], inst.joint_range)
        assert art.load("done_q")[k] == pytest.approx(np.pi / 2)
        assert art.meta["params"][k] == inst.params
    assert art.load("fixed_base").all() and art["joint_range"].metadata.dimension_names == ("instance", "bound")

    with pytest.raises(OutputExistsError, match="--overwrite"):
        ObjectsConfig(task="faucet", split="test", out=out)
    run_objects(ObjectsConfig(task="bucket", split="test", out=out, overwrite=True), console=_quiet())
    again = read_artifact(out, "dex.objects")
    assert again.meta["task"] == "bucket" and not again.load("fixed_base").any()


def test_objects_without_out_lists_the_cache(tmp_path: Path) -> None:
    where = run_objects(ObjectsConfig(task="laptop", split="test"), console=_quiet())
    assert sorted(p.name for p in where.iterdir()) == [f"{i:03d}" for i in range(12)]
    with pytest.raises(UnknownNameError, match="expected one of train, test"):
        ObjectsConfig(task="laptop", split="validation")


def test_show_object_draws_two_views_with_the_goal(tmp_path: Path) -> None:
    out = tmp_path / "laptop3.png"
    assert run_show(ShowObjectConfig(task="laptop", instance=3, out=out, dpi=40)) == out
    image = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert image.shape == (200, 400, 3)  # 10 x 5 inches at 40 dpi
    assert image.std() > 10
    red = (image[..., 0] > 180) & (image[..., 1] < 80) & (image[..., 2] < 80)
    orange = (image[..., 0] > 150) & (image[..., 1] > 60) & (image[..., 1] < 150) & (image[..., 2] < 60)
    assert red.sum() > 5 and orange.sum() > 100  # the goal ball and the lid
    assert red[:, :200].any() and red[:, 200:].any()  # in both views

    with pytest.raises(OutputExistsError, match="--overwrite"):
        ShowObjectConfig(task="laptop", instance=3, out=out)
    before = out.stat().st_mtime_ns
    run_show(ShowObjectConfig(task="toilet", split="test", instance=1, out=out, dpi=40, overwrite=True))
    assert out.stat().st_mtime_ns != before
    assert not list(tmp_path.glob(".*partial*"))
    with pytest.raises(ConfigError, match="must end in .png"):
        ShowObjectConfig(task="laptop", out=tmp_path / "x.jpg")
    with pytest.raises(ConfigError, match="expected 0 to 19"):
        run_show(ShowObjectConfig(task="laptop", instance=25, out=tmp_path / "y.png"))


def test_both_stages_read_a_partnet_folder(tmp_path: Path) -> None:
    # A generated instance folder is itself in PartNet-Mobility's layout.
    shutil.copytree(get_instance("bucket", "train", 1).folder, tmp_path / "objs" / "5")
    out = run_objects(ObjectsConfig(task="bucket", objects=tmp_path / "objs", out=tmp_path / "c.zarr"),
                      console=_quiet())
    art = read_artifact(out, "dex.objects")
    assert art.meta["source"] == "partnet" and art.meta["names"] == ["5"]
    assert art.meta["functional_link"] == ["handle"] and not art.load("fixed_base")[0]
    png = run_show(ShowObjectConfig(task="bucket", objects=tmp_path / "objs", out=tmp_path / "b.png", dpi=30))
    assert Image.open(png).size == (300, 150)
