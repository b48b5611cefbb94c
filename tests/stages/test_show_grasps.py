"""The `show-grasps` stage: pictures of proposals and of the chosen hand from its collision boxes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from stages.core.artifacts import ArtifactWriter
from stages.core.errors import ConfigError, OutputExistsError, SchemaMismatchError
from stages.grasping.grasp_array import read_grasps
from stages.propose_grasps import ProposeGraspsConfig
from stages.propose_grasps import run as propose
from stages.show_grasps import ShowGraspsConfig, _hand_collision_boxes, hand_boxes, run
from stages.sim.robots.kinematics import PALM_CENTER_LINK, PALM_LINK, HandArmKinematics


def _pixels(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _write_dexgrasps(path: Path, grasps_path: Path, n_scenes: int, chosen: int) -> Path:
    """A one-candidate `dex.dexgrasps` whose palm sits 8 cm back along each scene's best grasp."""
    palm = np.tile(np.eye(4), (n_scenes, 1, 1, 1))
    for i, g in enumerate(read_grasps(grasps_path)):
        palm[i, 0, :3, :3] = g.rotation[0]
        palm[i, 0, :3, 3] = g.translation[0] - 0.08 * g.rotation[0][:, 0]
    with ArtifactWriter(path, schema="dex.dexgrasps", stage="map-grasps") as w:
        w.array("palm_pose", palm, dims=("scene", "candidate", "row", "col"))
        w.array("hand_qpos", np.full((n_scenes, 1, 16), 0.3, np.float32), dims=("scene", "candidate", "joint"))
        w.array("hand_type", np.zeros((n_scenes, 1), np.int8), dims=("scene", "candidate"))
        w.array("source_grasp", np.zeros((n_scenes, 1), np.int32), dims=("scene", "candidate"))
        w.array("reject_reason", np.zeros((n_scenes, 1), np.int8), dims=("scene", "candidate"))
        w.array("camera_distance_m", np.ones((n_scenes, 1), np.float32), dims=("scene", "candidate"))
        w.array("pregrasp_palm_pose", palm, dims=("scene", "candidate", "row", "col"))
        w.array("pregrasp_hand_qpos", np.zeros((n_scenes, 1, 16), np.float32), dims=("scene", "candidate", "joint"))
        w.array("count", np.ones(n_scenes, np.int32), dims=("scene",))
        w.array("chosen", np.full(n_scenes, chosen, np.int32), dims=("scene",))
    return path


def test_hand_boxes_put_the_links_where_the_robot_has_them() -> None:
    q = torch.as_tensor(np.random.default_rng(0).uniform(-0.5, 0.5, (1, 22)))
    shapes = _hand_collision_boxes()
    assert len(shapes) == 21 and {name for name, _, _ in shapes} >= {PALM_LINK, "th_distal"}
    frames = HandArmKinematics().frames(q, [PALM_CENTER_LINK] + sorted({n for n, _, _ in shapes}))
    boxes = hand_boxes(frames[PALM_CENTER_LINK][0].numpy(), q[0, 6:].numpy())
    for (link, T_link_shape, half), corners in zip(shapes, boxes, strict=True):
        expected = frames[link][0].numpy() @ T_link_shape
        np.testing.assert_allclose(corners.mean(axis=0), expected[:3, 3], atol=1e-6)
        np.testing.assert_allclose(np.ptp(corners @ expected[:3, :3], axis=0), 2 * half, atol=1e-6)


def test_show_grasps_draws_candidates_and_the_chosen_hand(make_scenes, tmp_path: Path) -> None:
    scenes = make_scenes("faucet", instances=(0,), seeds=(0, 1))
    grasps = propose(ProposeGraspsConfig(scene=scenes, out=tmp_path / "grasps.zarr", max_grasps=20))
    plain = run(ShowGraspsConfig(scene=scenes, grasps=grasps, out=tmp_path / "plain.png", dpi=50))
    image = _pixels(plain)
    assert image.shape == (300, 600, 3)  # 12 x 6 inches at 50 dpi
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    orange = (r > 190) & (g > 100) & (g < 160) & (b < 110)
    greenish = (g > r + 40) & (g > b) & (g > 100)  # viridis at the scores here
    assert orange.sum() > 50 and greenish.sum() > 50
    assert not ((r > 200) & (g < 60) & (b < 60)).any()  # no red source grasp without dexgrasps

    dexgrasps = _write_dexgrasps(tmp_path / "dexgrasps.zarr", grasps, 2, chosen=0)
    with_hand = run(ShowGraspsConfig(scene=scenes, grasps=grasps, dexgrasps=dexgrasps,
                                     out=tmp_path / "hand.png", scene_index=1, dpi=50))
    hand = _pixels(with_hand)
    red = (hand[..., 0] > 200) & (hand[..., 1] < 60) & (hand[..., 2] < 60)
    purple = (hand[..., 2] > hand[..., 1] + 15) & (hand[..., 0] > hand[..., 1]) & (hand[..., 2] > 120)
    assert red.sum() > 5 and purple.sum() > 200
    assert purple.sum() > 5 * ((image[..., 2] > image[..., 1] + 15) & (image[..., 0] > image[..., 1])
                               & (image[..., 2] > 120)).sum()

    none_chosen = _write_dexgrasps(tmp_path / "none.zarr", grasps, 2, chosen=-1)
    run(ShowGraspsConfig(scene=scenes, grasps=grasps, dexgrasps=none_chosen, out=tmp_path / "none.png",
                         dpi=50))
    assert not list(tmp_path.glob(".*partial*"))


def test_show_grasps_errors(make_scenes, tmp_path: Path) -> None:
    scenes = make_scenes("laptop")
    grasps = propose(ProposeGraspsConfig(scene=scenes, out=tmp_path / "grasps.zarr", max_grasps=5))
    with pytest.raises(ConfigError, match="must end in .png"):
        ShowGraspsConfig(scene=scenes, grasps=grasps, out=tmp_path / "x.jpg")
    with pytest.raises(ConfigError, match="expected 0 to 0"):
        run(ShowGraspsConfig(scene=scenes, grasps=grasps, out=tmp_path / "a.png", scene_index=1))
    with pytest.raises(SchemaMismatchError, match="expected 'dex.grasps'"):
        run(ShowGraspsConfig(scene=scenes, grasps=scenes, out=tmp_path / "a.png"))
    two = make_scenes("laptop", seeds=(0, 1), name="two.zarr")
    with pytest.raises(ConfigError, match="has 1 scenes but .*two.zarr has 2"):
        run(ShowGraspsConfig(scene=two, grasps=grasps, out=tmp_path / "a.png"))
    out = run(ShowGraspsConfig(scene=scenes, grasps=grasps, out=tmp_path / "a.png", dpi=30))
    with pytest.raises(OutputExistsError, match="--overwrite"):
        ShowGraspsConfig(scene=scenes, grasps=grasps, out=out)
