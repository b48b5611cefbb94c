"""`--objects DIR` through the stages, on hand-made objects in PartNet-Mobility's raw layout.

Each task's folder is written here by `stages.sim.objects.examples` (shapes drawn by hand, no
generator's): y-up meshes under ``textured_objs/``, several labelled parts in
``semantics.txt``, a moving part whose collision is one concave mesh, and a folder-wide
``dex.json`` naming the up axis, the front and ``"scale": "auto"``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from stages.cli import app
from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError, InputNotFoundError
from stages.sim.bullet import p
from stages.sim.layout import TASKS, PointLabel
from stages.sim.objects import get_instance, instance_count, objects_identity
from stages.sim.objects.examples import write_object, write_object_set
from stages.sim.objects.partnet import list_partnet_instances

runner = CliRunner()


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("handmade")
    return {task: write_object_set(root / task, task, n_train=2, n_test=1) for task in TASKS}


def _ok(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return result.output


def test_the_folders_are_in_partnet_s_raw_layout(folders) -> None:
    folder = folders["bucket"] / "train" / "9000"
    assert (folder / "textured_objs").is_dir() and len(list((folder / "textured_objs").glob("*.obj"))) >= 3
    assert (folder / "semantics.txt").read_text().split("\n")[:2] == ["link_1 static bucket_body",
                                                                      "link_0 hinge handle"]
    column = folders["faucet"] / "train" / "9000" / "textured_objs" / "original-0.obj"
    verts = np.array([[float(v) for v in line.split()[1:]] for line in column.read_text().splitlines()
                      if line.startswith("v ")])
    assert np.ptp(verts[:, 1]) > 2 * np.ptp(verts[:, [0, 2]], axis=0).max()  # the column stands along y
    assert "<inertial>" not in (folder / "mobility.urdf").read_text().split("<link")[1]  # empty root


@pytest.mark.parametrize("task", TASKS)
def test_a_raw_object_is_turned_upright_scaled_and_its_concave_part_decomposed(folders, task) -> None:
    """After dex.json's up / front / scale: the object stands on z, its front faces the robot
    like the generated instances', and the moving part collides as convex pieces."""
    inst = get_instance(task, "train", 0, objects_dir=folders[task])
    made = get_instance(task, "train", 0)
    assert inst.source == "partnet" and inst.functional_link == "link_0"
    assert inst.params["prepared"] and inst.params["up"] == "+y"
    client = p.connect(p.DIRECT)
    try:
        from stages.sim.objects import spawn

        extents, centres = [], []
        for i in (inst, made):
            obj = spawn(i, client, (0.0, 0.0, 1.0 - i.rest_z), 0.0)
            lo, hi = np.array(p.getAABB(obj.body_id, -1, physicsClientId=client))
            links = [np.array(p.getAABB(obj.body_id, j, physicsClientId=client))
                     for j in range(p.getNumJoints(obj.body_id, physicsClientId=client))]
            lo = np.min([lo, *[b[0] for b in links]], axis=0)
            hi = np.max([hi, *[b[1] for b in links]], axis=0)
            extents.append(hi - lo)
            f_lo, f_hi = np.array(p.getAABB(obj.body_id, obj.link_index, physicsClientId=client))
            centres.append((f_lo + f_hi) / 2 - (lo + hi) / 2)
            shapes = p.getCollisionShapeData(obj.body_id, obj.link_index, physicsClientId=client)
            if i is inst and task in ("bucket", "faucet"):  # an arc, a T: decomposed
                assert len(shapes) >= 2 and inst.params["convex_pieces"] == len(shapes)
            p.removeBody(obj.body_id, physicsClientId=client)
        # Upright and at the task's size: the largest extent is the task's usual one, and the
        # height is a real share of it (a y-up object left lying would be flat in z).
        assert extents[0].max() == pytest.approx({"laptop": 0.33, "faucet": 0.25, "bucket": 0.3,
                                                  "toilet": 0.55}[task], rel=0.08)
        assert extents[0][2] > 0.25 * extents[0].max()
        # The functional part sits on the same side of the body as the generated instance's.
        side = np.argmax(np.abs(centres[1][:2]))
        if abs(centres[1][side]) > 0.02:
            assert np.sign(centres[0][side]) == np.sign(centres[1][side]), (centres, side)
    finally:
        p.disconnect(client)


def test_the_decomposed_bail_lets_a_bar_pass_under_it(folders) -> None:
    """A bail collided as its hull would be a solid half disc: a thin bar through the middle of
    the arc would touch it. With convex pieces it passes free."""
    inst = get_instance("bucket", "train", 0, objects_dir=folders["bucket"])
    client = p.connect(p.DIRECT)
    try:
        from stages.sim.objects import spawn

        obj = spawn(inst, client, (0.0, 0.0, 0.0), 0.0, q=0.0)  # bail upright
        lo, hi = np.array(p.getAABB(obj.body_id, obj.link_index, physicsClientId=client))
        mid = (lo + hi) / 2
        bar = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.2, 0.004, 0.004],
                                                          physicsClientId=client),
                                basePosition=[mid[0], mid[1], lo[2] + 0.55 * (hi[2] - lo[2])],
                                physicsClientId=client)
        p.performCollisionDetection(physicsClientId=client)
        touching = p.getClosestPoints(obj.body_id, bar, 0.0, linkIndexA=obj.link_index,
                                      physicsClientId=client)
        assert touching == ()
    finally:
        p.disconnect(client)


def test_splits_identity_and_bad_folders(folders, tmp_path: Path) -> None:
    root = folders["laptop"]
    assert instance_count("train", root) == 2 and instance_count("test", root) == 1
    ident = objects_identity(root)
    assert ident["source"] == "partnet" and ident["content_hash"].startswith("sha256:")
    # The identity is content: a copy elsewhere has the same; one changed byte another.
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    assert objects_identity(copy) == ident
    mesh = copy / "train" / "9000" / "textured_objs" / "original-0.obj"
    mesh.write_text(mesh.read_text() + "\n")
    assert objects_identity(copy) != ident

    # A flat folder splits by the root dex.json's lists or test fraction.
    flat = tmp_path / "flat"
    for v in range(4):
        write_object("laptop", v, flat / f"obj{v}")
    (flat / "dex.json").write_text(json.dumps({"up": "+y", "front": "+z", "scale": "auto",
                                               "splits": {"train": ["obj0", "obj2"], "test": ["obj3"]}}))
    assert [i.name for i in list_partnet_instances(flat, "laptop", "train")] == ["obj0", "obj2"]
    assert [i.name for i in list_partnet_instances(flat, "laptop", "test")] == ["obj3"]
    (flat / "dex.json").write_text(json.dumps({"up": "+y", "front": "+z", "test_fraction": 0.25}))
    train = {i.name for i in list_partnet_instances(flat, "laptop", "train")}
    test = {i.name for i in list_partnet_instances(flat, "laptop", "test")}
    assert len(test) == 1 and len(train) == 3 and not train & test
    (flat / "dex.json").write_text(json.dumps({"up": "+y", "front": "+z", "splits": {"test": ["obj9"]}}))
    with pytest.raises(ConfigError, match="names obj9, which"):
        list_partnet_instances(flat, "laptop", "test")

    # Bad folders: one line naming the file and the fix.
    (flat / "dex.json").write_text(json.dumps({"up": "+y"}))
    with pytest.raises(ConfigError, match='needs the object\'s front too, as "front"'):
        list_partnet_instances(flat, "laptop", "train")
    (flat / "dex.json").write_text(json.dumps({"up": "+y", "front": "+y"}))
    with pytest.raises(ConfigError, match="must be perpendicular"):
        list_partnet_instances(flat, "laptop", "train")
    (flat / "dex.json").write_text(json.dumps({"up": "y", "front": "+z"}))
    with pytest.raises(ConfigError, match=r"up must be one of \+x"):
        list_partnet_instances(flat, "laptop", "train")
    (flat / "dex.json").write_text(json.dumps({"up": "+y", "front": "+z"}))
    (flat / "obj1" / "textured_objs" / "original-0.obj").unlink()
    with pytest.raises(InputNotFoundError, match="original-0.obj named by"):
        list_partnet_instances(flat, "laptop", "train")
    shutil.rmtree(flat / "obj1")
    urdf = flat / "obj2" / "mobility.urdf"
    urdf.write_text(urdf.read_text().replace('type="revolute"', 'type="fixed"'))
    with pytest.raises(ConfigError, match=r"obj2: no moving link labelled screen.*dex\.json"):
        list_partnet_instances(flat, "laptop", "train")


@pytest.mark.parametrize("task", TASKS)
def test_phase_one_stages_on_the_folder(folders, task: str, tmp_path: Path) -> None:
    """capture-scene, segment --oracle-seg, gen-data and plan-inits take --objects, record the
    folder's identity, and a stage reading another object set's inits refuses them."""
    objects = folders[task]
    ident = objects_identity(objects)
    scenes, seg = tmp_path / "scenes.zarr", tmp_path / "seg.zarr"
    _ok(["capture-scene", "--task", task, "--objects", str(objects), "--split", "train",
         "--out", str(scenes)])
    art = read_artifact(scenes, "dex.scenes")
    assert art.meta["objects"] == ident and art.load("instance").tolist() == [0, 1]
    functional = (art.load("labels_gt") == PointLabel.FUNCTIONAL_PART).sum(axis=1)
    assert functional.min() > 30, functional  # the part is in view
    _ok(["segment", str(scenes), "--oracle-seg", "--out", str(seg)])
    masked = read_artifact(seg, "dex.scenes")
    assert masked.meta["objects"] == ident
    np.testing.assert_array_equal(masked.load("functional_mask").sum(axis=1), functional)

    data = tmp_path / "data.zarr"
    out = _ok(["gen-data", "--task", task, "--objects", str(objects), "--kind", "seg", "--n", "2",
               "--points", "256", "--out", str(data)])
    assert "over 2 instances" in out
    d = read_artifact(data)
    assert d.meta["objects"] == ident and d.meta["n_instances"] == 2
    assert d.load("instance").tolist() == [0, 1] and d.load("labels").max() == 1

    inits = tmp_path / "inits.zarr"
    _ok(["plan-inits", "--task", task, "--objects", str(objects), "--split", "test", "--n", "2",
         "--oracle-seg", "--out", str(inits)])
    planned = read_artifact(inits, "dex.inits")
    assert planned.meta["objects"] == ident and planned.meta["valid_count"] >= 1
    assert planned.load("instance").tolist() == [0, 0]  # one test object, two placements

    from stages.sim.tasks.inits import InitialGrasps

    InitialGrasps.read(inits, task, "test", objects)
    with pytest.raises(ConfigError, match="was made from a folder of objects.*pass the --objects"):
        InitialGrasps.read(inits, task, "test", None)
    result = runner.invoke(app, ["capture-scene", "--task", task, "--objects", str(objects),
                                 "--instance", "5", "--out", str(tmp_path / "x.zarr")])
    assert result.exit_code != 0 and "expected 0 to 0" in result.output


# The bucket (a free body, a decomposed bail) runs in `make test`; the other three in
# `make test-all` (about a minute each).
@pytest.mark.parametrize("task", ["bucket", *[pytest.param(t, marks=pytest.mark.slow)
                                              for t in TASKS if t != "bucket"]])
def test_train_and_evaluate_on_the_folder(folders, task: str, tmp_path: Path) -> None:
    """A tiny dex train on the hand-made objects, dex evaluate and dex show-episode on their
    test split; the run and the evaluation record the objects."""
    bucket = folders[task]
    test_inits = tmp_path / "test.zarr"
    _ok(["plan-inits", "--task", task, "--objects", str(bucket), "--split", "test", "--n", "1",
         "--oracle-seg", "--out", str(test_inits)])
    run = tmp_path / "run.zarr"
    _ok(["train", "--task", task, "--objects", str(bucket), "--init", "fixed", "--test-inits",
         str(test_inits), "--steps", "100", "--n-envs", "1", "--n-steps", "100", "--batch-size", "50",
         "--n-epochs", "1", "--horizon", "20", "--eval-every", "100", "--eval-episodes", "1",
         "--eval-workers", "1", "--out", str(run)])
    from stages.rl.runs import read_run

    state, _ = read_run(run)
    assert state.meta["objects"] == objects_identity(bucket) and state.steps == 100
    assert state.meta["eval"]["episodes"] == 1  # one test object, one episode
    assert state.curve[-1]["step"] == 100 and 0.0 <= state.curve[-1]["progress"] <= 1.0
    ev = tmp_path / "eval.zarr"
    out = _ok(["evaluate", str(run), "--objects", str(bucket), "--episodes-per-object", "1",
               "--workers", "1", "--out", str(ev)])
    assert "on 1 test episodes" in out
    e = read_artifact(ev, "dex.eval")
    assert e.meta["objects"] == objects_identity(bucket) == e.meta["trained_on_objects"]
    assert e.load("instance").tolist() == [0] and np.isfinite(e.load("progress")).all()
    gif = tmp_path / "episode.gif"
    out = _ok(["show-episode", str(run), "--objects", str(bucket), "--every", "5", "--size", "64",
               "--out", str(gif)])
    assert "5 frames" in out and "20 steps" in out  # steps 0, 5, 10, 15, 20
    from PIL import Image

    with Image.open(gif) as im:  # (a GIF merges frames that look the same: the fixed start barely moves)
        assert im.size == (85, 64)
    # The run's test inits were planned on the folder: without --objects they are refused.
    result = runner.invoke(app, ["evaluate", str(run), "--test-inits", str(test_inits),
                                 "--episodes-per-object", "1", "--workers", "1",
                                 "--out", str(tmp_path / "e2.zarr")])
    assert result.exit_code != 0 and "pass the --objects it was made with" in result.output
