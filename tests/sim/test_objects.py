"""The procedural object families, the registry, the PartNet-Mobility loader and spawning."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from stages.core.errors import ConfigError, InputNotFoundError, UnknownNameError
from stages.sim.bullet import p
from stages.sim.layout import BIG_WORKSPACE_SCALE, PLACEMENT_NOISE, ROBOT_BASE_POS, TASKS
from stages.sim.objects import (
    N_INSTANCES,
    SPLITS,
    ObjectInstance,
    base_link_position,
    get_instance,
    list_instances,
    list_partnet_instances,
    spawn,
)
from stages.sim.objects.base import FAUCET_SUCCESS_RAD
from stages.sim.objects.builder import write_atomically
from stages.sim.objects.registry import generated_folder
from stages.sim.objects.urdf import parse_urdf

DT = 0.004


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], list[ObjectInstance]]:
    """Every instance of every task and split, generated once into the session's cache."""
    with pytest.MonkeyPatch.context() as mp:
        # The same folder as conftest's per-test cache, which is not active at module scope.
        mp.setenv("DEX_CACHE", str(tmp_path_factory.getbasetemp() / "dex-cache"))
        return {(t, s): list_instances(t, s) for t in TASKS for s in SPLITS}


@pytest.fixture
def world():
    """A pybullet DIRECT client with gravity and a ground plane at the table top (z = 0)."""
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setTimeStep(DT, physicsClientId=client)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    p.createMultiBody(0, plane, physicsClientId=client)
    yield client
    p.disconnect(client)


def _world_position(inst: ObjectInstance) -> np.ndarray:
    return np.asarray(inst.placement.nominal_xyz_robot) + np.asarray(ROBOT_BASE_POS[inst.task])


def _tree_bytes(folder: Path) -> dict[str, bytes]:
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*")) if f.is_file()}


def test_registry_counts_and_errors(catalogue) -> None:
    for (task, split), insts in catalogue.items():
        assert len(insts) == N_INSTANCES[split]
        assert [i.index for i in insts] == list(range(N_INSTANCES[split]))
        assert {i.task for i in insts} == {task} and {i.split for i in insts} == {split}
        assert all(i.urdf_path.is_file() for i in insts)
    with pytest.raises(UnknownNameError, match="expected one of laptop, faucet, bucket, toilet"):
        get_instance("fuacet", "train", 0)
    with pytest.raises(UnknownNameError, match="expected one of train, test"):
        get_instance("faucet", "val", 0)
    with pytest.raises(ConfigError, match="expected 0 to 11"):
        get_instance("faucet", "test", 12)
    with pytest.raises(ConfigError, match="expected 0 to 19"):
        get_instance("faucet", "train", -1)


@pytest.mark.parametrize("task", TASKS)
def test_every_instance_loads_holds_and_moves(catalogue, world, task: str) -> None:
    for split in SPLITS:
        for inst in catalogue[task, split]:
            obj = spawn(inst, world, _world_position(inst), inst.placement.base_yaw_rad)
            info = p.getJointInfo(obj.body_id, obj.joint_index, physicsClientId=world)
            assert info[1].decode() == inst.functional_joint
            assert info[12].decode() == inst.functional_link
            assert (info[8], info[9]) == pytest.approx(inst.joint_range)
            lower, upper = inst.joint_range
            assert lower <= min(inst.start_q, inst.done_q) and max(inst.start_q, inst.done_q) <= upper
            for q in (lower, upper, inst.start_q):
                p.resetJointState(obj.body_id, obj.joint_index, q, physicsClientId=world)
                assert obj.joint_position() == pytest.approx(q)
            # The start state holds for 1 s: joint friction holds lids, the bail lies on its stop.
            for _ in range(250):
                p.stepSimulation(physicsClientId=world)
            assert obj.joint_position() == pytest.approx(inst.start_q, abs=0.02), inst.name
            if not inst.fixed_base:  # a free bucket stands where it was put
                np.testing.assert_allclose(base_link_position(obj), _world_position(inst), atol=0.005)
            # A motor drives the part from the start towards done.
            direction = np.sign(inst.done_q - inst.start_q)
            p.setJointMotorControl2(obj.body_id, obj.joint_index, p.VELOCITY_CONTROL,
                                    targetVelocity=2.0 * direction, force=20.0, physicsClientId=world)
            for _ in range(100):
                p.stepSimulation(physicsClientId=world)
            moved = (obj.joint_position() - inst.start_q) * direction
            assert moved > 0.3, f"{inst.name} moved {moved:.3f} rad"
            assert inst.progress(obj.joint_position()) > 0.2
            p.removeBody(obj.body_id, physicsClientId=world)


def test_progress_runs_from_start_to_done(catalogue) -> None:
    for insts in catalogue.values():
        for inst in insts:
            assert inst.progress(inst.start_q) == 0.0
            assert inst.progress(inst.done_q) == 1.0
            path = np.linspace(inst.start_q, inst.done_q, 11)
            values = inst.progress(path)
            assert np.all(np.diff(values) > 0) and values.shape == (11,)
    faucet = catalogue["faucet", "train"][0]
    # The benchmark's faucet success (> 1.5 rad) is progress just over 0.95.
    assert 0.95 < faucet.progress(FAUCET_SUCCESS_RAD) < 0.96
    bucket = catalogue["bucket", "train"][0]
    # Raising the bail either way counts, and past upright does not count double.
    assert bucket.progress(-bucket.start_q) == 0.0
    assert bucket.progress(-0.5 * bucket.start_q) == pytest.approx(0.5)


def test_goal_point_is_on_the_functional_link(catalogue) -> None:
    for insts in catalogue.values():
        for inst in insts:
            model = parse_urdf(inst.urdf_path)
            for collision in (False, True):
                mesh = model.link_mesh(inst.functional_link, collision=collision)
                points, _ = trimesh.sample.sample_surface(mesh, 4000, seed=0)
                gap = np.linalg.norm(points - np.asarray(inst.goal_point_local), axis=1).min()
                # On the surface, or on the centreline of a bar at most 2 cm thick.
                assert gap < 0.012, f"{inst.name}: goal {gap * 1000:.1f} mm off ({collision=})"


def test_same_index_gives_byte_identical_files(monkeypatch, tmp_path: Path) -> None:
    trees = []
    for root in ("a", "b"):
        monkeypatch.setenv("DEX_CACHE", str(tmp_path / root))
        trees.append({(t, s, i): _tree_bytes(get_instance(t, s, i).folder)
                      for t in TASKS for s in SPLITS for i in range(N_INSTANCES[s])})
    assert trees[0] == trees[1]
    urdf = trees[0]["laptop", "train", 0]["mobility.urdf"].decode()
    assert not re.search(r'[" ]-0[ "]', urdf) and "nan" not in urdf and "e+" not in urdf
    # The cache holds only finished folders: no temporary ones are left behind.
    assert not list((tmp_path / "a").rglob("*.partial-*"))


def test_train_and_test_are_disjoint_and_shapes_differ(catalogue) -> None:
    for task in TASKS:
        train, test = catalogue[task, "train"], catalogue[task, "test"]
        every = [json.dumps(i.params, sort_keys=True) for i in train + test]
        assert len(set(every)) == len(every), f"{task}: two instances share their parameters"
        urdfs = {i.urdf_path.read_bytes() for i in train + test}
        assert len(urdfs) == len(train) + len(test)
        for insts in (train, test):
            numeric = [k for k, v in insts[0].params.items() if isinstance(v, float)]
            spread = {k: np.ptp([i.params[k] for i in insts if k in i.params]) for k in numeric}
            assert all(v > 0 for v in spread.values()), spread
    styles = {
        ("faucet", "handle_style"): {"lever", "cross", "knob"},
        ("bucket", "body_shape"): {"round", "square"},
        ("toilet", "bowl_shape"): {"round", "elongated"},
    }
    for (task, key), expected in styles.items():
        for split in SPLITS:
            assert {i.params[key] for i in catalogue[task, split]} == expected


def test_placement_is_reachable_and_noisy(catalogue) -> None:
    rng = np.random.default_rng(0)
    for (task, _), insts in catalogue.items():
        noise = PLACEMENT_NOISE[task]
        for inst in insts:
            xyz = np.asarray(inst.placement.nominal_xyz_robot)
            assert xyz[2] == pytest.approx(-ROBOT_BASE_POS[task][2])
            assert 0.3 < np.hypot(xyz[0], xyz[1]) < 0.7, inst.name
            for big in (False, True):
                scale = BIG_WORKSPACE_SCALE if big else 1.0
                samples = [inst.sample_placement(rng, big=big) for _ in range(20)]
                offsets = np.array([s[0] - xyz for s in samples])
                yaws = np.array([s[1] for s in samples])
                assert np.abs(offsets[:, :2]).max() <= noise.position_m * scale + 1e-12
                assert np.all(offsets[:, 2] == 0)
                assert np.abs(yaws - noise.base_yaw_rad).max() <= noise.yaw_rad + 1e-12
            assert np.abs(offsets[:, :2]).max() > noise.position_m  # big really is bigger
    first = catalogue["laptop", "train"][0]
    a = first.sample_placement(np.random.default_rng(5))
    b = first.sample_placement(np.random.default_rng(5))
    np.testing.assert_array_equal(a[0], b[0])


def test_atomic_write_survives_a_race(tmp_path: Path) -> None:
    final = tmp_path / "objects" / "000"

    def racing_writer(tmp: Path) -> None:
        (tmp / "mine.txt").write_text("loser")
        final.mkdir(parents=True)  # another worker finishes first
        (final / "theirs.txt").write_text("winner")

    assert write_atomically(final, racing_writer) == final
    assert sorted(f.name for f in final.iterdir()) == ["theirs.txt"]
    assert [f.name for f in final.parent.iterdir()] == ["000"]


# --- PartNet-Mobility folders ------------------------------------------------------------------

LABELS = {"laptop": "shaft", "faucet": "switch", "bucket": "handle", "toilet": "lid"}


def _as_partnet(inst: ObjectInstance, folder: Path, label: str) -> Path:
    """Re-package a generated instance the way PartNet-Mobility names things."""
    shutil.copytree(inst.folder / "meshes", folder / "meshes")
    urdf = inst.urdf_path.read_text()
    urdf = urdf.replace('"base"', '"link_1"').replace(f'"{inst.functional_link}"', '"link_0"')
    urdf = urdf.replace(f'name="{inst.functional_joint}"', 'name="joint_0"')
    root = ('  <link name="base"/>\n  <joint name="joint_1" type="fixed"><parent link="base"/>'
            '<child link="link_1"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>\n</robot>')
    (folder / "mobility.urdf").write_text(urdf.replace("</robot>", root))
    (folder / "semantics.txt").write_text(f"link_0 hinge {label}\nlink_1 static base_body\n")
    return folder


@pytest.fixture(scope="module")
def partnet_dir(catalogue, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("partnet")
    for task in TASKS:
        for k, inst in enumerate(catalogue[task, "train"][:2]):
            _as_partnet(inst, root / task / "train" / str(100 + k), LABELS[task])
    return root


@pytest.mark.parametrize("task", TASKS)
def test_partnet_folder_defaults_match_the_generated_instance(catalogue, partnet_dir, world,
                                                              task: str) -> None:
    found = list_partnet_instances(partnet_dir / task, task, "train")
    assert [i.name for i in found] == ["100", "101"]
    for inst, made in zip(found, catalogue[task, "train"][:2], strict=True):
        assert (inst.functional_link, inst.functional_joint, inst.source) == ("link_0", "joint_0", "partnet")
        assert inst.joint_range == pytest.approx(made.joint_range)
        assert inst.start_q == pytest.approx(made.start_q) and inst.done_q == pytest.approx(made.done_q)
        assert inst.progress_kind == made.progress_kind and inst.fixed_base == made.fixed_base
        assert inst.joint_friction_nm == made.joint_friction_nm
        assert inst.rest_z == pytest.approx(0.0, abs=1e-6)
        assert inst.placement.nominal_xyz_robot[2] == pytest.approx(-ROBOT_BASE_POS[task][2], abs=1e-6)
        if task != "faucet":  # a lever's farthest point is its tip, not where a hand wraps
            np.testing.assert_allclose(inst.goal_point_local, made.goal_point_local, atol=0.015)
            np.testing.assert_allclose(inst.placement.nominal_xyz_robot,
                                       made.placement.nominal_xyz_robot, atol=0.02)
        obj = spawn(inst, world, _world_position(inst), inst.placement.base_yaw_rad)
        assert obj.joint_position() == pytest.approx(inst.start_q)


def test_pybullet_warnings_about_a_urdf_go_to_stderr_not_stdout(partnet_dir, world, capfd,
                                                                tmp_path: Path) -> None:
    """A link without <inertial> (common in downloads): pybullet's C code warns about it, and
    the warning must not land in a stage's stdout (its own ``wrote ...`` line)."""
    folder = tmp_path / "objs" / "0"
    shutil.copytree(partnet_dir / "laptop" / "train" / "100", folder)
    urdf = (folder / "mobility.urdf").read_text()
    start = urdf.index("<inertial>", urdf.index('<link name="link_0"'))
    end = urdf.index("</inertial>", start) + len("</inertial>")
    (folder / "mobility.urdf").write_text(urdf[:start] + urdf[end:])
    inst = list_partnet_instances(tmp_path / "objs", "laptop", "train")[0]
    capfd.readouterr()
    spawn(inst, world, _world_position(inst), inst.placement.base_yaw_rad)
    out, err = capfd.readouterr()
    assert out == ""
    assert "inertial" in err.lower()


def test_partnet_dex_json_overrides_and_errors(catalogue, partnet_dir, world, tmp_path: Path) -> None:
    made = catalogue["toilet", "train"][0]
    folder = _as_partnet(made, tmp_path / "objs" / "7", "seat")
    # A "toilet_lid" label is found too, and a folder-wide dex.json sets defaults.
    (folder / "semantics.txt").write_text("link_0 hinge toilet_lid\nlink_1 static toilet_body\n")
    (tmp_path / "objs" / "dex.json").write_text(json.dumps({"scale": 0.5}))
    (folder / "dex.json").write_text(json.dumps(
        {"goal_point_local": [0.0, -0.1, 0.005], "done_q": 1.2, "placement": {"xyz_robot": [0.5, 0.1, -0.4]}}))
    inst = list_partnet_instances(tmp_path / "objs", "toilet", "test")[0]
    assert inst.scale == 0.5 and inst.done_q == 1.2 and inst.split == "test"
    assert inst.goal_point_local == (0.0, -0.1, 0.005)
    assert inst.placement.nominal_xyz_robot == (0.5, 0.1, -0.4)
    assert inst.placement.base_yaw_rad == PLACEMENT_NOISE["toilet"].base_yaw_rad
    assert inst.progress(1.2) == 1.0
    tops = []
    for scaled in (inst, dataclasses.replace(inst, scale=1.0)):
        obj = spawn(scaled, world, (0, 0, 0), 0.0)
        tops.append(p.getAABB(obj.body_id, obj.link_index, physicsClientId=world)[1][2])
    assert tops[0] == pytest.approx(0.5 * tops[1], abs=0.006)  # globalScaling (AABBs add a margin)

    (folder / "dex.json").write_text(json.dumps({"functional_lnk": "link_0"}))
    with pytest.raises(ConfigError, match="unknown keys functional_lnk"):
        list_partnet_instances(tmp_path / "objs", "toilet", "train")
    (folder / "dex.json").unlink()
    (folder / "semantics.txt").write_text("link_0 hinge door\nlink_1 static toilet_body\n")
    with pytest.raises(ConfigError, match=r"no moving link labelled lid or cover or seat.*dex\.json"):
        list_partnet_instances(tmp_path / "objs", "toilet", "train")
    (folder / "dex.json").write_text(json.dumps({"functional_link": "link_1"}))
    with pytest.raises(ConfigError, match="moving links: link_0"):
        list_partnet_instances(tmp_path / "objs", "toilet", "train")
    (folder / "dex.json").write_text(json.dumps({"functional_link": "link_0"}))
    assert list_partnet_instances(tmp_path / "objs", "toilet", "train")[0].functional_link == "link_0"
    with pytest.raises(InputNotFoundError, match="does not exist"):
        list_partnet_instances(tmp_path / "nowhere", "toilet", "train")
    with pytest.raises(InputNotFoundError, match="no object folders"):
        list_partnet_instances(tmp_path, "toilet", "train")
    assert get_instance("toilet", "train", 0, objects_dir=tmp_path / "objs").name == "7"
    with pytest.raises(ConfigError, match="expected 0 to 0"):
        get_instance("toilet", "train", 1, objects_dir=tmp_path / "objs")
    assert generated_folder("toilet", "train", 0).name == "000"


@pytest.mark.parametrize("arms", [2, 3, 4])
def test_goal_point_of_a_symmetric_handle_is_at_an_arm_end_not_the_hub(arms: int) -> None:
    """A cross (or three-spoke) handle turning about z: its far band goes round the axis, whose
    mean is the hub; the goal point is one arm's end, and the same one every time."""
    import trimesh

    from stages.sim.objects.partnet import default_goal_point
    from stages.sim.objects.urdf import Joint

    length = 0.06
    spokes = []
    for k in range(arms):
        spoke = trimesh.creation.box(extents=(length, 0.012, 0.012))
        spoke.apply_translation((length / 2, 0.0, 0.0))
        spoke.apply_transform(trimesh.transformations.rotation_matrix(2 * np.pi * k / arms, (0, 0, 1)))
        spokes.append(spoke)
    mesh = trimesh.util.concatenate(spokes)
    joint = Joint("j", "revolute", "base", "handle", np.eye(4), np.array([0.0, 0.0, 1.0]), -3.0, 3.0)
    goal = default_goal_point(mesh, joint)
    assert np.linalg.norm(goal[:2]) > 0.9 * length
    np.testing.assert_array_equal(goal, default_goal_point(mesh, joint))
