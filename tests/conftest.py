"""Shared fixtures: factories that build tiny valid artifacts and small grasping scenes; torch
on one thread."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
import torch

from stages.core.artifacts import ArraySpec, ArtifactWriter, Schema, read_artifact, register_schema
from stages.sim.cameras import Camera
from stages.sim.layout import PointLabel

TEST_SCHEMA = register_schema(
    Schema(
        name="dex.test",
        version=2,
        producer="dex test-stage",
        arrays={"points": ArraySpec(("sample", "point", "xyz"), "float32")},
    )
)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Generated assets go to a per-session cache, never the user's ~/.cache."""
    monkeypatch.setenv("DEX_CACHE", str(tmp_path_factory.getbasetemp() / "dex-cache"))


@pytest.fixture
def make_test_artifact(tmp_path: Path) -> Callable[..., Path]:
    """Factory: ``make_test_artifact(name, n=4, seed=0, chunk=2)`` writes a dex.test artifact."""

    def make(name: str = "a.zarr", n: int = 4, seed: int = 0, chunk: int = 2, overwrite: bool = False,
             inputs=(), root: Path | None = None) -> Path:
        rng = np.random.default_rng(seed)
        out = (root or tmp_path) / name
        with ArtifactWriter(out, schema="dex.test", stage="test-stage", config={"n": n, "seed": seed},
                            inputs=[read_artifact(i) for i in inputs], overwrite=overwrite) as w:
            w.array("points", rng.normal(size=(n, 8, 3)).astype(np.float32),
                    dims=("sample", "point", "xyz"), chunks=(chunk, 8, 3))
            w.array("labels", rng.integers(0, 5, size=(n, 8)).astype(np.int8), dims=("sample", "point"))
            w.meta["task"] = "faucet"
        return out

    return make


# ---- scenes for the grasping tests -------------------------------------------------------
# ``make_scenes`` captures real placed scenes with ``capture_demo_scene`` (the functional mask is
# the ground truth, as ``dex segment --oracle-seg`` gives); ``make_box_handle_scene`` writes a
# synthetic box with a bar handle whose every side is sampled, so antipodal pairs are observed.

# The synthetic scene: a 20 x 20 x 15 cm box on a table at z = 0, with a 1 x 1 cm bar handle
# along y, 3 cm in front of the box's +x face, on two posts, at half the box's height.
BOX_HALF = np.array([0.1, 0.1, 0.075])
BOX_CENTRE = np.array([0.5, 0.0, 0.075])
BAR_HALF = np.array([0.005, 0.05, 0.005])
BAR_CENTRE = BOX_CENTRE + [BOX_HALF[0] + 0.03 + BAR_HALF[0], 0.0, 0.0]


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


@functools.cache
def _snapshot(task: str, split: str, instance: int, seed: int):
    from stages.sim.scene import capture_demo_scene

    return capture_demo_scene(task, split, instance, seed)


def _box_surface(centre: np.ndarray, half: np.ndarray, spacing: float) -> np.ndarray:
    """Points on all six faces of a box, on a grid of about ``spacing``."""
    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        gu = np.linspace(-half[u], half[u], max(2, int(2 * half[u] / spacing) + 1))
        gv = np.linspace(-half[v], half[v], max(2, int(2 * half[v] / spacing) + 1))
        uu, vv = np.meshgrid(gu, gv, indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.zeros((uu.size, 3))
            face[:, axis], face[:, u], face[:, v] = sign * half[axis], uu.ravel(), vv.ravel()
            faces.append(face + centre)
    return np.concatenate(faces)


def box_handle_cloud(spacing: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """The synthetic scene's points (robot frame) and ground-truth labels."""
    table = _box_surface(np.array([0.55, 0.0, -0.0005]), np.array([0.2, 0.2, 0.0005]), 0.006)
    table = table[table[:, 2] > -0.0001]  # the top only
    body = _box_surface(BOX_CENTRE, BOX_HALF, spacing)
    posts = [
        _box_surface(np.array([BOX_HALF[0] + BOX_CENTRE[0] + 0.015, y, BAR_CENTRE[2]]),
                     np.array([0.015, 0.004, 0.004]), spacing)
        for y in (-BAR_HALF[1] + 0.004, BAR_HALF[1] - 0.004)
    ]
    bar = _box_surface(BAR_CENTRE, BAR_HALF, spacing / 2)
    parts = [(table, PointLabel.BACKGROUND), (body, PointLabel.OBJECT_BODY),
             *((p, PointLabel.OBJECT_BODY) for p in posts), (bar, PointLabel.FUNCTIONAL_PART)]
    points = np.concatenate([p for p, _ in parts])
    labels = np.concatenate([np.full(len(p), int(lab), np.int8) for p, lab in parts])
    # The posts end inside the box and the bar: keep the bar's points where they overlap.
    on_bar = np.all(np.abs(points - BAR_CENTRE) <= BAR_HALF + 1e-9, axis=1)
    labels[on_bar] = PointLabel.FUNCTIONAL_PART
    return points.astype(np.float32), labels


def write_scenes(path: Path, clouds: Sequence[tuple[np.ndarray, np.ndarray, Camera]],
                 task: str, with_mask: bool = True, meta: dict | None = None) -> Path:
    """Write ``(points, labels, camera)`` clouds as a `dex.scenes` artifact, padded."""
    n = max(len(p) for p, _, _ in clouds)
    s = len(clouds)
    points = np.zeros((s, n, 3), np.float32)
    points_cam = np.zeros((s, n, 3), np.float32)
    valid = np.zeros((s, n), bool)
    labels = np.zeros((s, n), np.int8)
    for i, (p, lab, cam) in enumerate(clouds):
        T = cam.T_cam_robot
        points[i, : len(p)], labels[i, : len(p)], valid[i, : len(p)] = p, lab, True
        points_cam[i, : len(p)] = p @ T[:3, :3].T + T[:3, 3]
    with ArtifactWriter(path, schema="dex.scenes", stage="capture-scene",
                        config={"task": task, "fixture": True}) as w:
        w.array("points", points, dims=("scene", "point", "xyz"))
        w.array("points_cam", points_cam, dims=("scene", "point", "xyz"))
        w.array("valid", valid, dims=("scene", "point"))
        w.array("labels_gt", labels, dims=("scene", "point"))
        w.array("camera_K", np.stack([c.K for _, _, c in clouds]), dims=("scene", "row", "col"))
        w.array("camera_pose", np.stack([c.T_robot_cam for _, _, c in clouds]),
                dims=("scene", "row", "col"))
        w.array("image_size", np.array([[c.width, c.height] for _, _, c in clouds], np.int32),
                dims=("scene", "wh"))
        w.array("instance", np.zeros(s, np.int32), dims=("scene",))
        w.array("seed", np.zeros(s, np.int32), dims=("scene",))
        w.array("object_xyz", np.zeros((s, 3)), dims=("scene", "xyz"))
        w.array("object_yaw", np.zeros(s), dims=("scene",))
        if with_mask:
            w.array("functional_mask", valid & (labels == PointLabel.FUNCTIONAL_PART),
                    dims=("scene", "point"))
        w.meta.update({"task": task, **(meta or {})})
    return path


@pytest.fixture(scope="session")
def scene_writer() -> Callable[..., Path]:
    """:func:`write_scenes` itself, for tests that build their own clouds."""
    return write_scenes


@pytest.fixture
def make_scenes(tmp_path: Path) -> Callable[..., Path]:
    """Factory: ``make_scenes("faucet", instances=(0,), seeds=(0,))`` captures real scenes."""

    def make(task: str, instances: Sequence[int] = (0,), seeds: Sequence[int] = (0,),
             split: str = "train", with_mask: bool = True, name: str | None = None) -> Path:
        clouds = []
        for instance in instances:
            for seed in seeds:
                snap = _snapshot(task, split, instance, seed)
                clouds.append((snap.initial_points, snap.initial_labels, snap.initial_camera))
        path = tmp_path / (name or f"{task}-scenes.zarr")
        return write_scenes(path, clouds, task, with_mask, meta={"split": split})

    return make


@pytest.fixture
def make_box_handle_scene(tmp_path: Path) -> Callable[..., Path]:
    """Factory: the synthetic box with a bar handle as a one-scene `dex.scenes` artifact."""

    def make(name: str = "box-handle.zarr", with_mask: bool = True) -> Path:
        points, labels = box_handle_cloud()
        camera = Camera.look_at(BAR_CENTRE + [0.45, 0.0, 0.45], BAR_CENTRE, width=320, height=240,
                                fovy_deg=58.0)
        return write_scenes(tmp_path / name, [(points, labels, camera)], "box-handle", with_mask)

    return make


@pytest.fixture
def bar_handle() -> tuple[np.ndarray, np.ndarray]:
    """(centre, half extents) of the synthetic scene's bar handle, robot base frame."""
    return BAR_CENTRE.copy(), BAR_HALF.copy()
