"""Dataset samples: shapes, label sets and meanings, per-sample determinism, spec checks."""

from __future__ import annotations

import numpy as np
import pytest

from stages.core.errors import ConfigError, UnknownNameError
from stages.datasets.samples import DataSpec, make_sample
from stages.datasets.views import (
    IGNORE_LABEL,
    SceneView,
    pretrain_labels,
    seg_input_mask,
    seg_labels,
)
from stages.sim.cameras import crop_box, table_top_z
from stages.sim.layout import PointLabel


@pytest.fixture(scope="module")
def view():
    v = SceneView("faucet", "train", 1)
    yield v
    v.close()


def test_label_maps():
    gt = np.array([p.value for p in PointLabel])
    assert seg_labels(gt).tolist() == [0, 0, 1, 0, 0]
    assert pretrain_labels(gt).tolist() == [IGNORE_LABEL, 1, 0, 2, 3]


def test_seg_sample(view):
    spec = DataSpec("faucet", "seg", "train", n=40, points=512)
    s = make_sample(view, spec, 21)  # 21 mod 20 = instance 1
    assert s["points"].shape == (512, 3) and s["points"].dtype == np.float32
    assert set(np.unique(s["labels"])) <= {0, 1}
    # The labels are the ground truth's functional part, and the net sees no table.
    np.testing.assert_array_equal(s["labels"] == 1, s["labels_gt"] == PointLabel.FUNCTIONAL_PART)
    assert np.all(seg_input_mask("faucet", s["points"]))
    assert 0 < s["labels"].mean() < 1  # both classes present
    assert s["visible_points"] >= 512  # no repeats needed
    assert len(np.unique(s["points"], axis=0)) == 512
    assert s["instance"] == 1
    lo, hi = view.instance.joint_range
    assert lo <= s["functional_q"] <= hi


def test_pretrain_sample(view):
    spec = DataSpec("faucet", "pretrain", "train", n=40)
    s = make_sample(view, spec, 1)
    assert s["points"].shape == (512, 3)
    assert set(np.unique(s["labels"])) <= {IGNORE_LABEL, 0, 1, 2, 3}
    np.testing.assert_array_equal(s["labels"], pretrain_labels(s["labels_gt"]))
    box = crop_box("faucet")
    # DexArt's noise scales points by about 1 +- 0.005: they stay near the crop box.
    assert np.all(s["points"] > np.asarray(box.lo) - 0.02) and np.all(s["points"] < np.asarray(box.hi) + 0.02)
    assert s["robot_qpos"].shape == (22,)


def test_pretrain_poses_put_the_hand_near_the_object(view):
    spec = DataSpec("faucet", "pretrain", "train", n=400)
    samples = [make_sample(view, spec, i) for i in range(1, 400, 20)][:12]
    # Most samples see the hand, and the clouds hold all four classes between them.
    assert np.mean([np.any(s["labels"] == 3) for s in samples]) > 0.5
    assert set(np.concatenate([s["labels"] for s in samples]).tolist()) >= {0, 1, 2, 3}


def test_a_sample_depends_on_its_index_only(view):
    spec = DataSpec("faucet", "seg", "train", n=40, points=256)
    first = make_sample(view, spec, 1)
    make_sample(view, spec, 21)  # change the world's state in between
    again = make_sample(view, spec, 1)
    for name in first:
        np.testing.assert_array_equal(first[name], again[name])
    other = make_sample(view, DataSpec("faucet", "seg", "train", n=40, points=256, seed=1), 1)
    assert not np.array_equal(first["points"], other["points"])


def test_a_view_of_another_instance_is_refused(view):
    with pytest.raises(ValueError, match="needs instance"):
        make_sample(view, DataSpec("faucet", "seg", "train", n=40), 2)


def test_seg_input_is_above_the_table():
    z0 = table_top_z("bucket")
    pts = np.array([[0.5, 0, z0], [0.5, 0, z0 + 0.005], [0.5, 0, z0 + 0.02]])
    assert seg_input_mask("bucket", pts).tolist() == [False, False, True]


def test_spec_errors():
    with pytest.raises(UnknownNameError, match="expected one of seg, pretrain"):
        DataSpec("faucet", "segmentation", "train", n=4)
    with pytest.raises(UnknownNameError, match="unknown task"):
        DataSpec("fuacet", "seg", "train", n=4)
    with pytest.raises(UnknownNameError, match="unknown split"):
        DataSpec("faucet", "seg", "val", n=4)
    with pytest.raises(ConfigError, match="--n"):
        DataSpec("faucet", "seg", "train", n=0)
    with pytest.raises(ConfigError, match="--big-fraction"):
        DataSpec("faucet", "seg", "train", n=4, big_fraction=1.5)
    assert DataSpec("faucet", "pretrain", "train", n=4).points == 512
    assert DataSpec("faucet", "seg", "train", n=4).points == 2048
    assert DataSpec("faucet", "pretrain", "train", n=4).big_fraction == 0.0
