"""Fast clouds against TinyRenderer and against the true surfaces of small URDF scenes."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from stages.core.errors import ConfigError, SimulationError
from stages.sim import pointcloud
from stages.sim.bullet import p
from stages.sim.cameras import Camera, CropBox
from stages.sim.layout import ROBOT_BASE_POS, PointLabel
from stages.sim.pointcloud import CloudSensor, render_cloud, sample_cloud

BASE_POS = np.array(ROBOT_BASE_POS["laptop"])  # the world is shifted from the robot frame
LID_JOINT = 0

# Each link's shapes as written into its URDF: (geometry, parameters, origin xyz, origin rpy).
# The true surfaces are rebuilt from these and pybullet's URDF link frames, independently of how
# the module reads shape and inertial frames.
Shape = tuple[str, dict[str, tuple[float, ...] | str], tuple[float, ...], tuple[float, ...]]
TABLE: dict[int, list[Shape]] = {
    -1: [("box", {"size": (0.5, 0.5, 0.04)}, (0, 0, -0.02), (0, 0, 0))]
}
CABINET: dict[int, list[Shape]] = {
    -1: [("box", {"size": (0.2, 0.16, 0.1)}, (0, 0, 0.05), (0, 0, 0))],
    0: [("box", {"size": (0.2, 0.16, 0.012)}, (0.1, 0, 0.006), (0, 0, 0))],
}
CAPSULE: dict[int, list[Shape]] = {
    -1: [("capsule", {"radius": (0.02,), "length": (0.1,)}, (0, 0, 0), (0, np.pi / 2, 0))]
}
MESH_SCALE = (1.0, 1.5, 1.0)
OFFSETS: dict[int, list[Shape]] = {
    -1: [("box", {"size": (0.06, 0.05, 0.04)}, (0.01, 0.02, 0.03), (0.2, 0.1, -0.3))],
    0: [
        ("cylinder", {"radius": (0.02,), "length": (0.06,)}, (0.02, 0, 0.02), (np.pi / 2, 0, 0)),
        ("sphere", {"radius": (0.025,)}, (-0.03, 0, 0.03), (0, 0, 0)),
    ],
}
# Collision shapes of OFFSETS differ from its visuals, so the collision path is told apart.
OFFSETS_COLLISION: dict[int, list[Shape]] = {
    -1: [("box", {"size": (0.05, 0.04, 0.03)}, (-0.01, 0.0, 0.02), (0.0, 0.3, 0.0))],
    0: [("box", {"size": (0.04, 0.03, 0.05)}, (0.0, 0.01, 0.03), (0.3, 0.0, 0.2))],
}
# Non-zero inertial frames: URDF visual frames are relative to the link frame, while pybullet
# reports collision frames relative to these.
INERTIAL = {
    "cabinet": {-1: ((0.0, 0.01, 0.04), (0.0, 0.0, 0.0)), 0: ((0.1, 0, 0.006), (0.1, 0.2, 0.3))},
    "offsets": {
        -1: ((0.02, -0.01, 0.03), (0.3, -0.2, 0.5)),
        0: ((0.01, 0.02, -0.01), (0.4, 0.1, 0)),
    },
}


def _vec(values) -> str:
    return " ".join(str(float(v)) for v in values)


def _origin(xyz, rpy) -> str:
    return f'<origin xyz="{_vec(xyz)}" rpy="{_vec(rpy)}"/>'


def _geometry(kind: str, params: dict) -> str:
    attrs = " ".join(f'{k}="{v if isinstance(v, str) else _vec(v)}"' for k, v in params.items())
    return f"<geometry><{kind} {attrs}/></geometry>"


def _link_xml(name: str, visuals, collisions=(), inertial=((0, 0, 0), (0, 0, 0))) -> str:
    parts = [
        f'<link name="{name}"><inertial>{_origin(*inertial)}<mass value="0.5"/>'
        '<inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>'
    ]
    parts += [f"<visual>{_origin(x, r)}{_geometry(k, a)}</visual>" for k, a, x, r in visuals]
    parts += [
        f"<collision>{_origin(x, r)}{_geometry(k, a)}</collision>" for k, a, x, r in collisions
    ]
    return "".join(parts) + "</link>"


def _joint_xml(child: str, xyz, rpy, axis) -> str:
    return (
        f'<joint name="{child}_joint" type="revolute"><parent link="base"/>'
        f'<child link="{child}"/>{_origin(xyz, rpy)}<axis xyz="{_vec(axis)}"/>'
        '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
    )


def _surface(kind: str, params: dict) -> trimesh.Trimesh:
    """A fine mesh of one URDF geometry, in its own frame."""
    if kind == "box":
        return trimesh.creation.box(extents=params["size"])
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=5, radius=params["radius"][0])
    if kind == "cylinder":
        return trimesh.creation.cylinder(params["radius"][0], params["length"][0], sections=256)
    if kind == "capsule":
        return trimesh.creation.capsule(params["length"][0], params["radius"][0], count=[128, 128])
    mesh = trimesh.load(params["filename"], force="mesh")
    return trimesh.Trimesh(mesh.vertices * np.asarray(params["scale"]), mesh.faces)


def _pose(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: fixed axes x, y, z
    T[:3, 3] = xyz
    return T


@dataclass
class Scene:
    client: int
    dir: Path
    table: int
    cabinet: int
    capsule: int
    mesh: int
    offsets: int
    base_poses: dict[int, np.ndarray]  # URDF base frame in the world, as loaded
    shapes: dict[int, dict[int, list]]  # body -> link -> visual shapes

    def bodies(self) -> list[tuple[int, int | dict[int, int]]]:
        return [
            (self.table, int(PointLabel.BACKGROUND)),
            (self.cabinet, {-1: int(PointLabel.OBJECT_BODY), 0: int(PointLabel.FUNCTIONAL_PART)}),
            (self.capsule, int(PointLabel.HAND)),
            (self.mesh, int(PointLabel.ARM)),
            (self.offsets, {-1: int(PointLabel.OBJECT_BODY), 0: int(PointLabel.HAND)}),
        ]

    def link_frame(self, body: int, link: int) -> np.ndarray:
        """World pose of a URDF link frame, from pybullet's kinematics only."""
        if link < 0:
            return self.base_poses[body]
        state = p.getLinkState(body, link, computeForwardKinematics=1, physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(state[5]).as_matrix()
        T[:3, 3] = state[4]
        return T

    def distance_to(
        self, points_robot: np.ndarray, links: list[tuple[int, int]], shapes=None
    ) -> np.ndarray:
        """Distance of robot-frame points to the union of the true surfaces of ``links``."""
        rc = o3d.t.geometry.RaycastingScene()
        for body, link in links:
            for kind, params, xyz, rpy in (shapes or self.shapes)[body][link]:
                mesh = _surface(kind, params)
                T = self.link_frame(body, link) @ _pose(xyz, rpy)
                v = mesh.vertices @ T[:3, :3].T + T[:3, 3]
                rc.add_triangles(
                    o3d.core.Tensor(v.astype(np.float32)),
                    o3d.core.Tensor(mesh.faces.astype(np.uint32)),
                )
        query = o3d.core.Tensor((points_robot + BASE_POS).astype(np.float32))
        return rc.compute_distance(query).numpy()

    def links_of(self, label: int) -> list[tuple[int, int]]:
        out = []
        for body, labels in self.bodies():
            for link in self.shapes[body]:
                lab = labels if isinstance(labels, int) else labels[link]
                if lab == label:
                    out.append((body, link))
        return out


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    root = tmp_path_factory.mktemp("scene")
    mesh_path = root / "wedge.obj"
    # A lopsided cone, so that a wrong rotation or scale axis shows.
    cone = trimesh.creation.cone(radius=0.03, height=0.08, sections=24)
    cone.vertices[:, 0] += 0.3 * cone.vertices[:, 2]
    cone.export(mesh_path)
    mesh_shapes: dict[int, list[Shape]] = {
        -1: [
            ("mesh", {"filename": str(mesh_path), "scale": MESH_SCALE}, (0, 0, 0.01), (0.2, 0, 0.4))
        ]
    }
    urdfs = {
        "table": f'<robot name="table">{_link_xml("base", TABLE[-1])}</robot>',
        "cabinet": '<robot name="cabinet">'
        + _link_xml("base", CABINET[-1], inertial=INERTIAL["cabinet"][-1])
        + _link_xml("lid", CABINET[0], inertial=INERTIAL["cabinet"][0])
        + _joint_xml("lid", (-0.1, 0, 0.1), (0, 0, 0), (0, -1, 0))
        + "</robot>",
        "capsule": f'<robot name="capsule">{_link_xml("base", CAPSULE[-1])}</robot>',
        "mesh": f'<robot name="mesh">{_link_xml("base", mesh_shapes[-1])}</robot>',
        "relative_mesh": '<robot name="relative_mesh">'
        + _link_xml(
            "base", [("mesh", {"filename": "wedge.obj", "scale": MESH_SCALE}, (0, 0, 0), (0, 0, 0))]
        )
        + "</robot>",
        "offsets": '<robot name="offsets">'
        + _link_xml("base", OFFSETS[-1], OFFSETS_COLLISION[-1], INERTIAL["offsets"][-1])
        + _link_xml("arm", OFFSETS[0], OFFSETS_COLLISION[0], INERTIAL["offsets"][0])
        + _joint_xml("arm", (0, 0, 0.06), (0, 0, 0.4), (1, 0, 0))
        + "</robot>",
    }
    poses = {
        "table": ((0.0, 0.0, 0.0), (0, 0, 0)),
        "cabinet": ((0.0, 0.0, 0.0), (0, 0, 0.3)),
        "capsule": ((0.05, 0.17, 0.03), (0, 0, 0.5)),
        "mesh": ((0.12, -0.15, 0.0), (0, 0, 0.8)),
        "offsets": ((-0.1, -0.16, 0.03), (0.1, -0.1, 0.6)),
    }
    client = p.connect(p.DIRECT)
    ids, base_poses = {}, {}
    for name, xml in urdfs.items():
        path = root / f"{name}.urdf"
        path.write_text(xml)
        if name not in poses:
            continue
        xyz, rpy = poses[name]
        ids[name] = p.loadURDF(
            str(path),
            basePosition=xyz,
            baseOrientation=Rotation.from_euler("xyz", rpy).as_quat(),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
        base_poses[ids[name]] = _pose(xyz, rpy)
    p.resetJointState(ids["offsets"], 0, 0.7, physicsClientId=client)
    shapes = {
        ids["table"]: TABLE,
        ids["cabinet"]: CABINET,
        ids["capsule"]: CAPSULE,
        ids["mesh"]: mesh_shapes,
        ids["offsets"]: OFFSETS,
    }
    yield Scene(client, root, *ids.values(), base_poses, shapes)
    p.disconnect(client)


@pytest.fixture(scope="module")
def sensor(scene: Scene) -> CloudSensor:
    return CloudSensor(scene.bodies(), client=scene.client, robot_base_pos=BASE_POS)


def _camera(kind: str) -> Camera:
    """Cameras on the scene, in the robot frame (the scene centre is at robot (0.5, 0, 0.05))."""
    target = np.array([0.5, 0.0, 0.05])
    if kind == "rl":
        return Camera.look_at(target + (0.1, 0.45, 0.3), target, width=64, height=64, fovy_deg=69.4)
    return Camera.look_at(target + (0.4, -0.1, 0.35), target, width=160, height=120, fovy_deg=50)


def _nn(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return cKDTree(b).query(a)


@pytest.mark.parametrize("kind", ["rl", "initial"])
def test_rendered_cloud_lies_on_the_surfaces(scene: Scene, kind: str) -> None:
    """The reference back-projection is exact where TinyRenderer draws true shapes (boxes, meshes)."""
    cloud = render_cloud(
        _camera(kind), lambda b, link: 0, client=scene.client, robot_base_pos=BASE_POS
    )
    assert len(cloud.points) > 0.3 * _camera(kind).width * _camera(kind).height
    flat = [(scene.table, -1), (scene.cabinet, -1), (scene.cabinet, 0), (scene.mesh, -1)]
    for body, link in flat:
        pts = cloud.points[(cloud.body == body) & (cloud.link == link)]
        assert len(pts) >= 5, (body, link)
        assert np.percentile(scene.distance_to(pts, [(body, link)]), 99) < 1e-3, (body, link)


@pytest.mark.parametrize("kind", ["rl", "initial"])
def test_fast_cloud_matches_rendered(scene: Scene, sensor: CloudSensor, kind: str) -> None:
    cam = _camera(kind)
    fast, fast_labels = sensor.render(cam)
    ref, ref_labels = sensor.render_reference(cam)
    assert fast.dtype == np.float32 and fast_labels.dtype == np.int8
    assert abs(len(fast) - len(ref)) < 0.05 * len(ref)
    d_fast, match = _nn(fast, ref)
    d_ref, _ = _nn(ref, fast)
    assert np.median(d_fast) < 3e-3 and np.median(d_ref) < 3e-3
    assert np.mean(fast_labels == ref_labels[match]) > 0.95
    # Every label is seen in about the same amount by both.
    for label in np.unique(ref_labels):
        n_ref, n_fast = np.sum(ref_labels == label), np.sum(fast_labels == label)
        assert abs(n_fast - n_ref) <= max(3, 0.2 * n_ref), (label, n_fast, n_ref)


@pytest.mark.parametrize("kind", ["rl", "initial"])
def test_fast_points_lie_on_their_links(scene: Scene, sensor: CloudSensor, kind: str) -> None:
    """Points labelled as a link lie on its true surface (within TinyRenderer-free geometry).

    Silhouette pixels are where a few are off: the point is put where the pixel's centre ray
    meets the tangent plane of a sample, which a coarse facet or a box edge bends away from.
    """
    points, labels = sensor.render(_camera(kind))
    for label in np.unique(labels):
        d = scene.distance_to(points[labels == label], scene.links_of(int(label)))
        assert np.median(d) < 0.5e-3, label
        assert np.percentile(d, 90) < 2e-3, label


def test_moving_a_joint_moves_the_cloud(scene: Scene, sensor: CloudSensor) -> None:
    cam = _camera("initial")
    lid = int(PointLabel.FUNCTIONAL_PART)
    closed, closed_labels = sensor.render(cam)
    try:
        p.resetJointState(scene.cabinet, LID_JOINT, 1.0, physicsClientId=scene.client)
        opened, opened_labels = sensor.render(cam)
        ref, ref_labels = sensor.render_reference(cam)
        lid_now = opened[opened_labels == lid]
        d = scene.distance_to(lid_now, [(scene.cabinet, 0)])
    finally:
        p.resetJointState(scene.cabinet, LID_JOINT, 0.0, physicsClientId=scene.client)
    assert np.percentile(d, 95) < 2e-3
    assert lid_now[:, 2].mean() > closed[closed_labels == lid][:, 2].mean() + 0.03
    assert np.median(_nn(lid_now, ref[ref_labels == lid])[0]) < 3e-3


def test_collision_geometry_uses_the_inertial_frame(scene: Scene) -> None:
    sensor = CloudSensor(
        [(scene.offsets, 1)], client=scene.client, robot_base_pos=BASE_POS, geometry="collision"
    )
    cam = Camera.look_at((0.55, -0.0, 0.25), (0.4, -0.16, 0.07), width=96, height=96, fovy_deg=50)
    points, _ = sensor.render(cam)
    assert len(points) > 200
    links = [(scene.offsets, -1), (scene.offsets, 0)]
    d = scene.distance_to(points, links, {scene.offsets: OFFSETS_COLLISION})
    assert np.percentile(d, 95) < 2e-3


def test_samples_grow_for_a_finer_camera_and_stay_deterministic(scene: Scene) -> None:
    kwargs = dict(client=scene.client, robot_base_pos=BASE_POS, points_per_m2=2000.0, seed=3)
    sparse = CloudSensor(scene.bodies(), **kwargs)
    before = sparse.num_samples
    points, labels = sparse.render(_camera("initial"))
    grown = sparse.num_samples
    assert grown > 10 * before
    again, again_labels = sparse.render(_camera("initial"))
    assert sparse.num_samples == grown
    np.testing.assert_array_equal(points, again)
    twin = CloudSensor(scene.bodies(), **kwargs)
    twin_points, twin_labels = twin.render(_camera("initial"))
    np.testing.assert_array_equal(points, twin_points)
    np.testing.assert_array_equal(labels, twin_labels)
    # The twin's shapes came from the process's cache; built afresh they are the same.
    pointcloud._SHAPES.clear()
    fresh_points, _ = CloudSensor(scene.bodies(), **kwargs).render(_camera("initial"))
    np.testing.assert_array_equal(points, fresh_points)
    ref, _ = sparse.render_reference(_camera("initial"))
    assert np.median(_nn(points, ref)[0]) < 3e-3


def test_a_sensor_grown_by_earlier_cameras_renders_what_a_fresh_one_does(scene: Scene) -> None:
    """The samples a frame uses do not depend on the cameras seen before (an env keeps its
    sensor across episodes, so its clouds must not depend on the episodes before)."""
    kwargs = dict(client=scene.client, robot_base_pos=BASE_POS, points_per_m2=2000.0, seed=3)
    seasoned = CloudSensor(scene.bodies(), **kwargs)
    seasoned.render(_camera("rl"))  # grows the links it sees, partly
    partly = seasoned.num_samples
    points, labels = seasoned.render(_camera("initial"))
    assert seasoned.num_samples > partly > CloudSensor(scene.bodies(), **kwargs).num_samples
    fresh_points, fresh_labels = CloudSensor(scene.bodies(), **kwargs).render(_camera("initial"))
    np.testing.assert_array_equal(points, fresh_points)
    np.testing.assert_array_equal(labels, fresh_labels)


def test_shape_cache_reloads_an_edited_mesh_file(tmp_path: Path) -> None:
    mesh = tmp_path / "part.obj"
    tetra = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    mesh.write_text(tetra)
    name = str(mesh).encode()
    first, _ = pointcloud._shape_surface(p.GEOM_MESH, (1.0, 1.0, 1.0), name, "test")
    assert pointcloud._shape_surface(p.GEOM_MESH, (1.0, 1.0, 1.0), name, "test")[0] is first
    assert not first.flags.writeable
    mesh.write_text(tetra.replace("v 1 0 0", "v 2.5 0 0"))
    edited, _ = pointcloud._shape_surface(p.GEOM_MESH, (1.0, 1.0, 1.0), name, "test")
    assert edited[:, 0].max() == pytest.approx(2.5) and first[:, 0].max() == pytest.approx(1.0)
    # scaled by the shape's dims, as pybullet reports a scaled mesh
    scaled, _ = pointcloud._shape_surface(p.GEOM_MESH, (2.0, 1.0, 1.0), name, "test")
    assert scaled[:, 0].max() == pytest.approx(5.0)


def test_camera_looking_away_sees_nothing(scene: Scene, sensor: CloudSensor) -> None:
    away = Camera.look_at((0.5, 0.0, 0.5), (0.5, 0.0, 1.5), width=64, height=64, fovy_deg=60,
                          up=(1, 0, 0))  # fmt: skip
    points, labels = sensor.render(away)
    assert points.shape == (0, 3) and labels.shape == (0,)


def test_labels(scene: Scene, sensor: CloudSensor) -> None:
    with pytest.raises(ConfigError, match="lid"):
        CloudSensor([(scene.cabinet, {-1: 1})], client=scene.client)
    assert sensor.labeler[(scene.cabinet, 0)] == PointLabel.FUNCTIONAL_PART
    assert sensor.labeler[(scene.capsule, -1)] == PointLabel.HAND
    cam = _camera("rl")
    by_dict = render_cloud(cam, sensor.labeler, client=scene.client, robot_base_pos=BASE_POS)
    by_call = render_cloud(
        cam,
        lambda body, link: sensor.labeler.get((body, link), 0),
        client=scene.client,
        robot_base_pos=BASE_POS,
    )
    np.testing.assert_array_equal(by_dict.labels, by_call.labels)
    assert set(np.unique(by_dict.labels)) == {0, 1, 2, 3, 4}


def test_mesh_loaded_by_relative_path_elsewhere_is_an_error(
    scene: Scene, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # pybullet reports a mesh path relative to the working directory the URDF was loaded from.
    monkeypatch.chdir(scene.dir)
    body = p.loadURDF("relative_mesh.urdf", physicsClientId=scene.client)
    try:
        monkeypatch.chdir(tmp_path)
        with pytest.raises(SimulationError, match="absolute path"):
            CloudSensor([(body, 1)], client=scene.client)
    finally:
        p.removeBody(body, physicsClientId=scene.client)


def test_sample_cloud_crops_resamples_and_is_deterministic() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.0, 1.0, (5000, 3)).astype(np.float32)
    labels = rng.integers(0, 5, 5000).astype(np.int8)
    box = CropBox((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    out, out_labels = sample_cloud(points, labels, np.random.default_rng(1), box=box)
    assert out.shape == (512, 3) and out.dtype == np.float32
    assert out_labels.shape == (512,) and out_labels.dtype == np.int8
    assert np.all(np.abs(out) <= 0.5 * 1.05)
    again, again_labels = sample_cloud(points, labels, np.random.default_rng(1), box=box)
    np.testing.assert_array_equal(out, again)
    np.testing.assert_array_equal(out_labels, again_labels)
    other, _ = sample_cloud(points, labels, np.random.default_rng(2), box=box)
    assert not np.array_equal(out, other)
    # Without replacement: 512 distinct source points.
    clean, _ = sample_cloud(points, labels, np.random.default_rng(1), box=box, noise_std=0.0)
    assert len(np.unique(clean, axis=0)) == 512


def test_sample_cloud_with_few_or_no_points() -> None:
    points = np.arange(30, dtype=np.float32).reshape(10, 3) + 1.0
    labels = np.arange(10, dtype=np.int8) % 5
    out, out_labels = sample_cloud(points, labels, np.random.default_rng(0), n=64, noise_std=0.0)
    assert out.shape == (64, 3)
    # Every point is kept, the rest are repeats, labels travel with their points.
    assert {tuple(q) for q in out} == {tuple(q) for q in points}
    np.testing.assert_array_equal(out_labels, labels[(out[:, 0] - 1).astype(int) // 3])
    empty_box = CropBox((100.0, 100.0, 100.0), (101.0, 101.0, 101.0))
    out, out_labels = sample_cloud(points, labels, np.random.default_rng(0), box=empty_box)
    assert out.shape == (512, 3) and not out.any()
    assert np.all(out_labels == PointLabel.BACKGROUND)
    with pytest.raises(ConfigError):
        sample_cloud(points, labels[:5], np.random.default_rng(0))


def test_sample_cloud_noise_is_one_scale_per_point() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(0.2, 1.0, (4000, 3)).astype(np.float32)
    labels = np.zeros(4000, np.int8)
    out, _ = sample_cloud(points, labels, np.random.default_rng(5), n=4000, noise_std=0.005)
    # Match each output point to its source: the scale is the same on all three axes.
    clean, _ = sample_cloud(points, labels, np.random.default_rng(5), n=4000, noise_std=0.0)
    scale = out / clean
    np.testing.assert_allclose(scale[:, 0], scale[:, 1], rtol=1e-5)
    np.testing.assert_allclose(scale[:, 0], scale[:, 2], rtol=1e-5)
    assert abs(scale[:, 0].mean() - 1.0) < 5e-4
    assert 0.0045 < scale[:, 0].std() < 0.0055


def test_sensor_rejects_bad_arguments(scene: Scene) -> None:
    with pytest.raises(ConfigError, match="geometry"):
        CloudSensor([(scene.table, 0)], client=scene.client, geometry="mesh")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="points_per_m2"):
        CloudSensor([(scene.table, 0)], client=scene.client, points_per_m2=0.0)
    with pytest.raises(ConfigError, match="no body"):
        CloudSensor([], client=scene.client)


def test_sensor_warns_when_it_cannot_be_dense(
    scene: Scene, caplog: pytest.LogCaptureFixture
) -> None:
    capped = CloudSensor(
        [(scene.table, 0)],
        client=scene.client,
        robot_base_pos=BASE_POS,
        points_per_m2=100.0,
        max_points_per_m2=200.0,
    )
    with caplog.at_level(logging.WARNING, logger="stages.sim.pointcloud"):
        capped.render(_camera("initial"))
    assert "holes" in caplog.text
