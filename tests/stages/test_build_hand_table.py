"""`dex build-hand-table`: the dex.hand_table artifact it writes, read back, and its errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.build_hand_table import BuildHandTableConfig, run
from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError, OutputExistsError
from stages.grasping.hand_map import (
    FIT_TOLERANCE_M,
    PAPER_HAND_TYPES,
    HandTable,
    HandType,
    default_widths,
)
from stages.sim.robots.kinematics import HAND_LOWER, HAND_UPPER

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("table") / "hand_table.zarr"
    run(BuildHandTableConfig(out=out, bins=2, max_width_m=0.06, iterations=100))
    return out


def test_round_trip(built):
    art = read_artifact(built, "dex.hand_table")
    assert art.header["stage"] == "build-hand-table"
    assert art.header["config"]["bins"] == 2
    assert art.meta["hand_types"] == ["power_wrap", "pinch", "tripod", "hook", "front_pinch",
                                       "back_hook"]
    assert art.meta["palm_frame"] == "palm_center"
    assert tuple(art["fit_error_m"].metadata.dimension_names) == ("bin", "hand_type")
    table = HandTable.read(built)
    np.testing.assert_allclose(table.width_m, default_widths(2, 0.06))  # 0.015 and 0.045
    assert table.hand_qpos.shape == (2, len(HandType), 16)
    assert np.all((table.hand_qpos >= HAND_LOWER) & (table.hand_qpos <= HAND_UPPER))
    rot = table.palm_in_gripper[..., :3, :3]
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)
    # 100 iterations a stage put the paper's four types' contacts on the jaws at these bins (the
    # front pinch needs the committed table's 300 and its narrowest bin, 6 mm, to start from).
    assert np.all(table.fit_error_m[:, list(PAPER_HAND_TYPES)] < FIT_TOLERANCE_M)
    art.verify()


def test_refuses_to_overwrite_and_bad_options(built):
    with pytest.raises(OutputExistsError, match="--overwrite"):
        BuildHandTableConfig(out=built)
    with pytest.raises(ConfigError, match="--bins"):
        BuildHandTableConfig(out=built.parent / "x.zarr", bins=0)
    with pytest.raises(ConfigError, match="--max-width"):
        BuildHandTableConfig(out=built.parent / "x.zarr", max_width_m=0.0)


def test_cli(tmp_path):
    import typer
    from typer.testing import CliRunner

    from stages import build_hand_table

    app = typer.Typer()
    app.command("build-hand-table")(build_hand_table.cli)
    out = tmp_path / "cli.zarr"
    result = CliRunner().invoke(app, ["--out", str(out), "--bins", "1", "--max-width", "0.04",
                                      "--iterations", "5"])
    assert result.exit_code == 0, result.output
    assert "1 width bins x 6 hand types" in result.output
    assert HandTable.read(out).width_m.tolist() == [pytest.approx(0.02)]


@pytest.mark.slow
def test_committed_table_is_this_stage_output(tmp_path):
    """data/hand_table.zarr is what the stage writes with its defaults (about 80 s)."""
    from stages.grasping.hand_map import DEFAULT_TABLE_PATH

    out = tmp_path / "hand_table.zarr"
    run(BuildHandTableConfig(out=out))
    want = read_artifact(DEFAULT_TABLE_PATH).header["content_hash"]
    assert read_artifact(out).header["content_hash"] == want
