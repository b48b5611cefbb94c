"""The scripted controllers solve every task on test instances (the benchmark's success rule).

The default run plays 6 test instances per task (placement seed 0) and stops each episode at
success; the slow run plays all 12 test instances with two placement seeds to the horizon.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import pytest
import torch

import stages.sim.tasks  # noqa: F401  (registers the ids)
from stages.sim.layout import TASKS
from stages.sim.objects import N_INSTANCES
from stages.sim.tasks import ENV_IDS
from stages.sim.tasks.scripted import run_scripted, write_scripted_inits

torch.set_num_threads(1)


def _success_rate(task: str, instances: list[int], seeds: list[int], tmp_path: Path,
                  stop_at_success: bool) -> tuple[float, list[dict]]:
    inits = write_scripted_inits(task, "test", instances, seeds, tmp_path / f"{task}.zarr")
    env = gymnasium.make(ENV_IDS[task], split="test", instances=tuple(instances),
                         init_mode="grasp", inits_path=inits)
    try:
        results = run_scripted(env, [(i, s) for i in instances for s in seeds],
                               stop_at_success=stop_at_success)
    finally:
        env.close()
    return sum(r["success_ever"] for r in results) / len(results), results


@pytest.mark.parametrize("task", TASKS)
def test_scripted_controller_succeeds_on_most_test_instances(task, tmp_path):
    rate, results = _success_rate(task, list(range(6)), [0], tmp_path, stop_at_success=True)
    failed = [(r["instance"], r["seed"], r["planned"], round(r["progress"], 2))
              for r in results if not r["success_ever"]]
    assert rate >= 0.5, f"{task}: {rate:.0%} success; failed (instance, seed, planned, progress): {failed}"


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_scripted_controller_on_every_test_instance(task, tmp_path):
    rate, results = _success_rate(task, list(range(N_INSTANCES["test"])), [0, 1], tmp_path,
                                  stop_at_success=False)
    failed = [(r["instance"], r["seed"], r["planned"], round(r["progress"], 2))
              for r in results if not r["success_ever"]]
    assert rate >= 0.5, f"{task}: {rate:.0%} success; failed: {failed}"
