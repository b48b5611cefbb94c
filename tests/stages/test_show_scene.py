"""dex show-scene: writes a picture of a placed scene, refuses to overwrite it."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest

from stages.core.errors import OutputExistsError
from stages.show_scene import ShowSceneConfig, run


def test_show_scene_writes_a_picture_and_keeps_it(tmp_path):
    out = tmp_path / "scene.png"
    run(ShowSceneConfig(task="faucet", out=out, instance=1, split="test", seed=3))
    img = mpimg.imread(out)
    assert img.shape[0] > 400 and img.shape[1] > 1200
    assert np.unique(img.reshape(-1, img.shape[-1]), axis=0).shape[0] > 50  # a real picture
    before = out.read_bytes()
    with pytest.raises(OutputExistsError, match="--overwrite"):
        ShowSceneConfig(task="faucet", out=out)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["scene.png"]
