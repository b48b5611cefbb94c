"""The project's own pipeline.toml, every stage run twice (two project folders at once): the
same content hashes, and a stage rerun with unchanged output leaves everything downstream of it
up to date.

A tiny profile (one task, a few samples, one epoch, a 200-step PPO run with 20-step episodes) is
appended to a copy of pipeline.toml, so the stages and commands are exactly the shipped ones.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

from stages.core.pipeline import load_pipeline, read_lock, run_pipeline

ROOT = Path(__file__).parents[2]

TINY = """

[profiles.tiny]
tasks = ["laptop"]
seg_train_n = 4
seg_test_n = 2
seg_epochs = 1
pretrain_train_n = 4
pretrain_test_n = 2
pretrain_epochs = 1
segment_flags = "--oracle-seg"
inits_n = 4
test_inits_n = 12
workers = 1
rl_tasks = ["laptop"]
rl_cells = [{task = "laptop", init = "grasp"}]
train_steps = {laptop = 200}
train_flags = "--backbone out/${item.cell.task}/backbone.zarr --n-envs 2 --n-steps 100 --batch-size 100 --n-epochs 2 --horizon 20 --eval-workers 1"
eval_every = 200
eval_episodes = 1
eval_per_object = 1
"""

# Plain-file outputs that are not content: the report states each run's wall time.
TIMED_OUTS = {"out/laptop/report"}


def _make_project(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "pipeline.toml").write_text((ROOT / "pipeline.toml").read_text() + TINY)
    shutil.copytree(ROOT / "data" / "hand_table.zarr", root / "data" / "hand_table.zarr")
    return root


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _make_project(tmp_path_factory.mktemp("pipeline"))


def go(root: Path, **kw):
    return run_pipeline(load_pipeline(root / "pipeline.toml", "tiny"), echo=lambda _: None, **kw)


def _outs(root: Path) -> dict[str, str]:
    return {o: h for entry in read_lock(root / "pipeline.lock").values() for o, h in entry["outs"].items()}


def test_every_stage_twice_gives_the_same_content(project: Path, tmp_path: Path) -> None:
    """Two runs of the whole pipeline, in two project folders at once (each stage is its own
    process, so the two share the cores): the same content hashes, whatever the folder."""
    from concurrent.futures import ThreadPoolExecutor

    other = _make_project(tmp_path / "again")
    with ThreadPoolExecutor(2) as pool:
        first, second = pool.map(go, (project, other))
    assert first.ran, "the tiny profile ran no stage"
    assert sorted(second.ran) == sorted(first.ran)
    outs_first, outs_second = _outs(project), _outs(other)
    assert outs_first.keys() == outs_second.keys()
    differ = sorted(o for o in outs_first if outs_first[o] != outs_second[o] and o not in TIMED_OUTS)
    assert differ == [], f"outputs whose content changed between two identical runs: {differ}"
    # Rerun one early stage whose output does not change: nothing downstream of it is stale.
    again = go(project, only="capture-scene", force=True)
    assert again.ran == ["capture-scene@laptop"]
    assert go(project).ran == []


@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="the 'ray' extra is not installed (pip install -e '.[ray]')")
def test_the_ray_executor_gives_the_same_content(project: Path) -> None:
    """The shipped pipeline end to end as Ray tasks on a local Ray of 2 CPUs: the same outputs."""
    from stages.core.ray_executor import RayExecutor

    if not (project / "pipeline.lock").exists():
        go(project)
    local = _outs(project)
    executor = RayExecutor(num_cpus=2)
    try:
        report = go(project, force=True, executor=executor)
    finally:
        executor.close()
    assert sorted(report.ran) == sorted(read_lock(project / "pipeline.lock"))  # every stage, forced
    remote = _outs(project)
    differ = sorted(o for o in local if local[o] != remote[o] and o not in TIMED_OUTS)
    assert differ == [], f"outputs that differ between the local and the Ray executor: {differ}"
