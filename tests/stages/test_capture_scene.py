"""`dex capture-scene`: the dex.scenes schema, frames, placement, padding, errors; real depth frames."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial import cKDTree
from typer.testing import CliRunner

from stages.capture_scene import CaptureSceneConfig, run
from stages.cli import app
from stages.core.errors import ConfigError, InputNotFoundError, OutputExistsError, UnknownNameError
from stages.datasets.scenes import SceneCapture, capture_sim_scene, read_scenes, write_scenes
from stages.datasets.views import SEG_CLASSES, SceneView
from stages.nets.artifact import write_model
from stages.nets.pointnet import PointNetSeg, preset
from stages.segment import SegmentConfig
from stages.segment import run as segment
from stages.sim.cameras import initial_camera, object_crop_box, table_top_z
from stages.sim.layout import PointLabel
from stages.sim.objects import get_instance
from stages.sim.scene import placement_rng

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("capture") / "scene.zarr"
    run(CaptureSceneConfig("laptop", out, split="test", instances=[3, 5], seed=7, n=2))
    return read_scenes(out)


def test_scene_artifact(scenes):
    assert scenes.meta["task"] == "laptop" and scenes.meta["split"] == "test"
    assert scenes.load("instance").tolist() == [3, 3, 5, 5]
    assert scenes.load("seed").tolist() == [7, 8, 7, 8]
    valid = scenes.load("valid")
    points, labels = scenes.load("points"), scenes.load("labels_gt")
    assert points.shape[:2] == valid.shape == labels.shape
    assert valid.sum(1).max() == valid.shape[1]  # padded to the largest cloud
    assert np.all(points[~valid] == 0) and np.all(labels[~valid] == -1)
    for k in range(4):
        kept = set(np.unique(labels[k][valid[k]]))
        assert {PointLabel.BACKGROUND, PointLabel.OBJECT_BODY, PointLabel.FUNCTIONAL_PART} <= kept
        assert PointLabel.HAND not in kept  # the robot is retracted
    assert scenes.load("image_size").tolist() == [[320, 240]] * 4


def test_placement_and_frames(scenes):
    xyz, yaw = scenes.load("object_xyz"), scenes.load("object_yaw")
    inst = get_instance("laptop", "test", 5)
    want_xyz, want_yaw = inst.sample_placement(placement_rng("laptop", "test", 5, 8))
    np.testing.assert_allclose(xyz[3], want_xyz)
    assert yaw[3] == pytest.approx(want_yaw)
    T, K = scenes.load("camera_pose"), scenes.load("camera_K")
    pts, cam, valid = scenes.load("points"), scenes.load("points_cam"), scenes.load("valid")
    for k in range(4):
        p, c = pts[k][valid[k]], cam[k][valid[k]]
        np.testing.assert_allclose(c @ T[k][:3, :3].T + T[k][:3, 3], p, atol=1e-4)
        assert np.all(c[:, 2] > 0)
        uv = (c[:, :2] / c[:, 2:]) @ K[k][:2, :2].T + K[k][:2, 2]
        assert np.all((uv > -1) & (uv < [321, 241]))
        assert np.all(object_crop_box("laptop", xyz[k]).contains(p))


def test_same_seed_same_scene(tmp_path, scenes):
    out = run(CaptureSceneConfig("laptop", tmp_path / "again.zarr", split="test", instances=[5], seed=8))
    again = read_scenes(out)
    n = int(again.load("valid")[0].sum())
    np.testing.assert_array_equal(again.load("points")[0, :n], scenes.load("points")[3, :n])


def test_writer_takes_any_cloud_and_camera(tmp_path, scenes):
    from stages.sim.cameras import initial_camera

    cam = initial_camera("laptop")
    real = SceneCapture(np.random.default_rng(0).normal(0.5, 0.05, (10, 3)).astype(np.float32), None,
                        cam, 0, 0, np.array([0.5, 0.0, 0.0]), 0.0)
    art = write_scenes(tmp_path / "real.zarr", [real], task="laptop", split="test", stage="test",
                       config={}, source="depth")
    assert art.meta["source"] == "depth"
    assert np.all(art.load("labels_gt") == -1)
    np.testing.assert_allclose(art.load("camera_pose")[0], cam.T_robot_cam)


def test_errors(tmp_path):
    with pytest.raises(ConfigError, match="expected 0 to 11"):
        CaptureSceneConfig("laptop", tmp_path / "x.zarr", split="test", instances=[12])
    with pytest.raises(UnknownNameError, match="unknown task"):
        CaptureSceneConfig("lapt0p", tmp_path / "x.zarr")
    with pytest.raises(ConfigError, match="--n"):
        CaptureSceneConfig("laptop", tmp_path / "x.zarr", n=0)
    (tmp_path / "x.zarr").mkdir()
    with pytest.raises(OutputExistsError):
        CaptureSceneConfig("laptop", tmp_path / "x.zarr")


# --- The real-camera path: `--depth` frames rendered in simulation, read back as real ones. ---

runner = CliRunner(env={"COLUMNS": "250"})


def invoke(*args):
    return runner.invoke(app, ["capture-scene", *(str(a) for a in args)])


def one_line_error(result, cls, *fragments: str) -> str:
    """The CLI failed with ``cls``'s exit code and one `error:` line holding ``fragments``."""
    assert result.exit_code == cls.exit_code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def write_json(path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


def save_png16(path, raw) -> Path:
    Image.fromarray(np.asarray(raw, dtype=np.uint16)).save(path)
    return path


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    """A simulated capture and its initial camera's depth frame, as a real camera would give it:
    a 16-bit millimetre PNG, a float-metre .npy, K.json (both forms) and T.json."""
    root = tmp_path_factory.mktemp("depth")
    view = SceneView("laptop", "test", 3)
    try:
        sim = capture_sim_scene(view, seed=7)
        # Every pixel TinyRenderer sees (table included), not only the crop the capture keeps.
        seen, _ = view.render_reference(sim.camera)
    finally:
        view.close()
    cam = sim.camera
    uv, z = cam.project(seen)
    px = np.rint(uv).astype(int)
    np.testing.assert_allclose(uv, px, atol=1e-3)  # one point per pixel centre
    depth = np.zeros((cam.height, cam.width))
    depth[px[:, 1], px[:, 0]] = z
    K = cam.K
    np.save(root / "frame.npy", depth.astype(np.float32))
    return SimpleNamespace(
        root=root, sim=sim, camera=cam, depth=depth,
        png=save_png16(root / "frame.png", np.rint(depth * 1000)),
        npy=root / "frame.npy",
        K_matrix=write_json(root / "K.json", {"K": K.tolist(), "width": 320, "height": 240}),
        K_fields=write_json(root / "K_fields.json", {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2],
                                                     "cy": K[1, 2]}),
        pose=write_json(root / "T.json", {"T_robot_cam": cam.T_robot_cam.tolist()}),
    )


def nn_distances(a, b):
    """Distance from each point of ``a`` to its nearest in ``b``."""
    return cKDTree(b).query(a)[0]


def depth_config(frame, out, **kw) -> CaptureSceneConfig:
    kw.setdefault("depth", frame.npy)
    return CaptureSceneConfig("laptop", out, intrinsics=kw.pop("intrinsics", frame.K_matrix),
                              camera_pose=kw.pop("camera_pose", frame.pose), **kw)


def test_depth_frame_gives_the_sim_scene(frame, tmp_path):
    sim = frame.sim
    out = run(depth_config(frame, tmp_path / "real.zarr", object_xyz=tuple(sim.object_xyz)))
    art = read_scenes(out)
    assert art.meta["source"] == "depth" and art.meta["task"] == "laptop"
    assert art.meta["split"] == "real"
    assert art.meta["depth"]["stride"] == 1 and art.meta["depth"]["object_xyz"] == "given"
    assert art.header["stage"] == "capture-scene" and "instances" not in art.header["config"]
    np.testing.assert_allclose(art.load("camera_K")[0], frame.camera.K, rtol=1e-12)
    np.testing.assert_allclose(art.load("camera_pose")[0], frame.camera.T_robot_cam, atol=1e-12)
    assert art.load("image_size").tolist() == [[320, 240]]
    assert art.load("instance").tolist() == [-1] and art.load("seed").tolist() == [-1]
    np.testing.assert_allclose(art.load("object_xyz")[0], sim.object_xyz)
    assert np.isnan(art.load("object_yaw")[0])
    valid = art.load("valid")[0]
    assert valid.all()
    assert np.all(art.load("labels_gt") == -1)
    points = art.load("points")[0]
    # float32 metres: the very points of the simulated capture, cut by the same box.
    assert abs(len(points) - len(sim.points)) <= 0.001 * len(sim.points)
    assert np.median(nn_distances(points, sim.points)) < 1e-4
    assert np.median(nn_distances(sim.points, points)) < 1e-4
    # points_cam is the same cloud in the camera frame.
    T = art.load("camera_pose")[0]
    np.testing.assert_allclose(art.load("points_cam")[0] @ T[:3, :3].T + T[:3, 3], points, atol=1e-4)


def test_depth_png_through_the_cli(frame, tmp_path):
    """A millimetre PNG, K as fx/fy/cx/cy, the crop centre estimated: the same scene to a few mm."""
    out = tmp_path / "png.zarr"
    result = invoke("--depth", frame.png, "--intrinsics", frame.K_fields, "--camera-pose", frame.pose,
                    "--task", "laptop", "--out", out)
    assert result.exit_code == 0, result.output
    assert "estimated" in result.output
    art = read_scenes(out)
    assert art.meta["source"] == "depth"
    assert art.meta["depth"]["object_xyz"].startswith("estimated")
    np.testing.assert_allclose(art.load("camera_K")[0], frame.camera.K, rtol=1e-12)
    np.testing.assert_allclose(art.load("camera_pose")[0], frame.camera.T_robot_cam, atol=1e-12)
    assert np.all(art.load("labels_gt") == -1)
    points, sim = art.load("points")[0], frame.sim
    centre = art.load("object_xyz")[0]
    assert np.linalg.norm(centre[:2] - sim.object_xyz[:2]) < 0.05 and centre[2] == 0.0
    # 1 mm depth steps: points move a fraction of a millimetre along their rays.
    assert np.median(nn_distances(points, sim.points)) < 0.002
    # The estimated box is a little off the placement's: only the table rim differs.
    above = sim.points[:, 2] > table_top_z("laptop") + 0.01
    assert np.percentile(nn_distances(sim.points[above], points), 99) < 0.002
    assert 0.9 < len(points) / len(sim.points) < 1.1
    # Existing outputs stay unless --overwrite.
    again = ["--depth", frame.png, "--intrinsics", frame.K_fields, "--camera-pose", frame.pose,
             "--task", "laptop", "--out", out]
    one_line_error(invoke(*again), OutputExistsError, "--overwrite")
    assert invoke(*again, "--overwrite").exit_code == 0


def flat_frame(K, T, surfaces) -> np.ndarray:
    """A 640x480 depth frame (m, NaN where nothing) of horizontal rectangles, robot frame:
    ``surfaces`` holds (height z, centre xy, half size or None for unbounded)."""
    v, u = np.mgrid[0:480, 0:640]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)
    rays_robot = rays @ T[:3, :3].T  # robot-frame offset per metre of depth
    depth = np.full((480, 640), np.nan)
    for z, xy, half in surfaces:
        t = (z - T[2, 3]) / rays_robot[..., 2]  # the depth at which each ray reaches height z
        ok = t > 0
        if half is not None:
            hit = T[:2, 3] + t[..., None] * rays_robot[..., :2]
            ok &= np.all(np.abs(hit - xy) <= half, axis=-1)
        depth = np.where(ok & ~(depth < t), t, depth)  # the nearer surface wins
    return depth


def test_large_frame_is_decimated(tmp_path):
    """A 640x480 frame of the table and a box on it: stride 2, the decimated image's K stored,
    one point per pixel of it, every point on a surface, the crop centred on the box."""
    z0 = table_top_z("laptop")
    K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
    T = initial_camera("laptop").T_robot_cam
    box_top, box_xy = z0 + 0.1, np.array([0.5, 0.05])
    table = (z0, None, None)
    np.save(tmp_path / "big.npy", flat_frame(K, T, [table, (box_top, box_xy, 0.04)]))
    k_path = write_json(tmp_path / "K.json", {"K": K.tolist(), "width": 640, "height": 480})
    t_path = write_json(tmp_path / "T.json", T.tolist())  # a bare 4x4
    out = run(CaptureSceneConfig("laptop", tmp_path / "big.zarr", depth=tmp_path / "big.npy",
                                 intrinsics=k_path, camera_pose=t_path))
    art = read_scenes(out)
    assert art.load("image_size").tolist() == [[320, 240]]
    K2 = art.load("camera_K")[0]
    np.testing.assert_allclose(K2, [[300.0, 0, 159.75], [0, 300.0, 119.75], [0, 0, 1]])
    assert art.meta["depth"]["stride"] == 2 and art.meta["depth"]["input_size"] == [640, 480]
    np.testing.assert_allclose(art.meta["depth"]["input_K"], K)
    points, cam = art.load("points")[0], art.load("points_cam")[0]
    assert 2000 < len(points) <= 320 * 240
    uv = cam[:, :2] / cam[:, 2:] @ K2[:2, :2].T + K2[:2, 2]
    np.testing.assert_allclose(uv, np.rint(uv), atol=1e-3)
    assert len(np.unique(np.rint(uv).astype(int), axis=0)) == len(points)
    on_table = np.isclose(points[:, 2], z0, atol=1e-5)
    on_box = np.isclose(points[:, 2], box_top, atol=1e-5)
    assert np.all(on_table | on_box) and on_box.sum() > 50
    np.testing.assert_allclose(art.load("object_xyz")[0], [*box_xy, z0], atol=0.005)
    assert np.all(object_crop_box("laptop", [*box_xy, z0]).contains(points))
    # --max-depth drops far readings; --stride overrides the automatic one.
    near = run(CaptureSceneConfig("laptop", tmp_path / "near.zarr", depth=tmp_path / "big.npy",
                                  intrinsics=k_path, camera_pose=t_path, max_depth=0.6, stride=4))
    near = read_scenes(near)
    assert near.load("image_size").tolist() == [[160, 120]]
    assert near.load("points_cam")[0][:, 2].max() <= 0.6
    # Only table, nothing above it: nowhere to centre the crop, and a crop of table alone.
    np.save(tmp_path / "table.npy", flat_frame(K, T, [table]))
    table_args = ["--depth", tmp_path / "table.npy", "--intrinsics", k_path, "--camera-pose", t_path,
                  "--task", "laptop", "--out", tmp_path / "t.zarr"]
    one_line_error(invoke(*table_args), ConfigError, "above the table", "--object-xyz")
    one_line_error(invoke(*table_args, "--object-xyz", 0.5, 0.05, 0.0), ConfigError, "only table")


def test_segment_a_depth_scene(frame, tmp_path):
    """No ground truth: --oracle-seg refuses the scene; a model segments it."""
    out = run(depth_config(frame, tmp_path / "real.zarr"))
    result = CliRunner(env={"COLUMNS": "250"}).invoke(app, ["segment", str(out), "--oracle-seg"])
    one_line_error(result, ConfigError, "without ground truth", "--model")
    net = PointNetSeg(preset("pointnet", len(SEG_CLASSES)))
    history = {"train_loss": [1.0], "val_iou": [[0.5, 0.5]], "epoch_seconds": [1.0]}
    model = tmp_path / "seg.zarr"
    write_model(model, net, kind="seg", task="laptop", classes=SEG_CLASSES, points_per_cloud=512,
                history=history, metrics={}, training={}, stage="train-seg", config={})
    segment(SegmentConfig(out, model=model))
    art = read_scenes(out)
    mask, valid = art.load("functional_mask"), art.load("valid")
    assert mask.shape == valid.shape and not np.any(mask & ~valid)
    assert art.meta["source"] == "depth" and art.meta["functional_mask"]["source"] == "model"


def test_depth_bad_inputs(frame, tmp_path):
    root = tmp_path
    base = ["--task", "laptop", "--out", root / "x.zarr"]
    ok = {"--depth": frame.png, "--intrinsics": frame.K_matrix, "--camera-pose": frame.pose}

    def args(**change):
        given = {**ok, **{f"--{k.replace('_', '-')}": v for k, v in change.items()}}
        return [*base, *(x for k, v in given.items() if v is not None for x in (k, v))]

    # Missing files.
    one_line_error(invoke(*args(depth=root / "none.png")), InputNotFoundError, "none.png", "--depth")
    one_line_error(invoke(*args(intrinsics=root / "none.json")), InputNotFoundError, "--intrinsics")
    one_line_error(invoke(*args(camera_pose=root / "none.json")), InputNotFoundError, "--camera-pose")
    # Missing companions; options of the other path.
    one_line_error(invoke(*args(intrinsics=None)), ConfigError, "--depth needs --intrinsics K.json")
    one_line_error(invoke(*args(camera_pose=None)), ConfigError, "--camera-pose T.json")
    for extra in (["--instance", "3"], ["--n", "2"], ["--split", "test"], ["--big"], ["--seed", "1"]):
        one_line_error(invoke(*args(), *extra), ConfigError, f"simulated scenes only: {extra[0]};")
    one_line_error(invoke(*base, "--intrinsics", frame.K_matrix), ConfigError,
                   "real frame only: --intrinsics;", "pass --depth")
    one_line_error(invoke(*base, "--stride", "2"), ConfigError, "real frame only: --stride;")
    with pytest.raises(ConfigError, match="only: --depth-scale, --object-xyz;"):
        CaptureSceneConfig("laptop", root / "x.zarr", depth_scale=0.001, object_xyz=(0.5, 0, 0))
    # Unreadable, 8-bit, empty, wrongly typed depth frames.
    (root / "junk.png").write_bytes(b"not a png")
    one_line_error(invoke(*args(depth=root / "junk.png")), ConfigError, "cannot read", "16-bit")
    Image.fromarray(np.full((240, 320), 80, np.uint8)).save(root / "gray8.png")
    one_line_error(invoke(*args(depth=root / "gray8.png")), ConfigError, "8-bit", "mode L")
    Image.fromarray(np.zeros((240, 320, 3), np.uint8)).save(root / "rgb.png")
    one_line_error(invoke(*args(depth=root / "rgb.png")), ConfigError, "multi-channel", "mode RGB")
    save_png16(root / "zeros.png", np.zeros((240, 320)))
    one_line_error(invoke(*args(depth=root / "zeros.png")), ConfigError, "no depth reading")
    (root / "frame.jpg").write_bytes(b"")
    one_line_error(invoke(*args(depth=root / "frame.jpg")), ConfigError, "neither .png nor .npy")
    np.save(root / "mm.npy", np.rint(frame.depth * 1000).astype(np.uint16))
    one_line_error(invoke(*args(depth=root / "mm.npy")), ConfigError, "not float metres")
    np.save(root / "cube.npy", np.zeros((4, 240, 320)))
    one_line_error(invoke(*args(depth=root / "cube.npy")), ConfigError, "(height, width)")
    one_line_error(invoke(*args(depth=frame.npy, depth_scale=0.001)), ConfigError,
                   "--depth-scale applies to 16-bit PNG depth only")
    one_line_error(invoke(*args(depth_scale=-1)), ConfigError, "--depth-scale must be a positive number")
    one_line_error(invoke(*args(max_depth=0)), ConfigError, "--max-depth must be a positive number")
    # Bad intrinsics.
    K = frame.camera.K
    bad_k = write_json(root / "k2.json", {"K": K[:2].tolist()})
    one_line_error(invoke(*args(intrinsics=bad_k)), ConfigError, "3x3", "shape (2, 3)")
    bad_k = write_json(root / "k3.json", {"fx": 200.0, "fy": 200.0, "cx": 160.0})
    one_line_error(invoke(*args(intrinsics=bad_k)), ConfigError, "lacks cy")
    bad_k = write_json(root / "k4.json", {"K": (K * [[1], [1], [2]]).tolist()})
    one_line_error(invoke(*args(intrinsics=bad_k)), ConfigError, "[0, 0, 1]")
    (root / "k5.json").write_text("{fx: 1")
    one_line_error(invoke(*args(intrinsics=root / "k5.json")), ConfigError, "not valid JSON")
    big = write_json(root / "k6.json", {"K": K.tolist(), "width": 640, "height": 480})
    one_line_error(invoke(*args(intrinsics=big)), ConfigError, "is 320x240 but", "640x480")
    # Bad poses.
    T = frame.camera.T_robot_cam.copy()
    sheared = T.copy()
    sheared[:3, :3] *= [1.0, 1.0, 1.2]
    one_line_error(invoke(*args(camera_pose=write_json(root / "t1.json", {"T_robot_cam": sheared.tolist()}))),
                   ConfigError, "not a rigid transform", "det +1")
    mirrored = T.copy()
    mirrored[:3, 0] *= -1
    one_line_error(invoke(*args(camera_pose=write_json(root / "t2.json", mirrored.tolist()))),
                   ConfigError, "not a rigid transform")
    one_line_error(invoke(*args(camera_pose=write_json(root / "t3.json", {"T_robot_cam": T[:3].tolist()}))),
                   ConfigError, "4x4", "shape (3, 4)")
    one_line_error(invoke(*args(camera_pose=write_json(root / "t4.json", {"T": T.tolist()}))),
                   ConfigError, "lacks T_robot_cam")
    mm = T.copy()
    mm[:3, 3] *= 1000
    one_line_error(invoke(*args(camera_pose=write_json(root / "t5.json", mm.tolist()))),
                   ConfigError, "in metres")
    # A crop with nothing in it.
    one_line_error(invoke(*args(), "--object-xyz", 3.0, 3.0, 0.0), ConfigError,
                   "no point of", "crop box around (3.000, 3.000, 0.000)")
    assert not (root / "x.zarr").exists()
