"""`dex run --executor ray`: the pipeline's ready stages as Ray tasks, on one machine or a cluster.

Every stage instance whose upstream stages have finished and that is stale (a ``foreach`` /
``matrix`` fan-out item, a ``gen-data --shard`` piece written as one) becomes one Ray task that
runs the stage's shell command in the pipeline's folder; Ray starts as many at once as the
cluster's CPUs hold, each taking its stage's ``resources`` (pipeline.toml, default one CPU). The
driver (`stages.core.pipeline.run_pipeline`) keeps everything else as the local executor has
it: staleness, ``pipeline.lock``, outputs set aside and restored on failure.

Without ``RAY_ADDRESS`` a local Ray is started for the run (``num_cpus`` of them, default all)
and stopped after it; with ``RAY_ADDRESS`` set (``ray start --head`` on one machine,
``ray start --address HEAD:6379`` on the others) the tasks go to that cluster, and the
pipeline's folder (inputs, outputs, the venv the stages' ``dex`` comes from) must be at the same
path on every machine (NFS or the like).

``ray`` is an optional extra: ``pip install -e '.[ray]'``.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

from stages.core.errors import ConfigError


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise ConfigError("--executor ray needs the 'ray' extra: pip install -e '.[ray]'") from e
    return ray


def run_command(cmd: str, cwd: str, path: str) -> int:
    """A stage's command in ``cwd`` with ``PATH`` ``path`` (the Ray task's body): its exit status."""
    return subprocess.run(cmd, shell=True, cwd=cwd, env=dict(os.environ, PATH=path)).returncode


class RayExecutor:
    """Submits stages to Ray (see the module docstring).

    Args:
        num_cpus: CPUs of the local Ray started for the run (default: all of this machine's);
            not allowed with ``RAY_ADDRESS``, where the cluster has its own.
    """

    def __init__(self, num_cpus: int | None = None) -> None:
        self._ray = ray = _import_ray()
        address = os.environ.get("RAY_ADDRESS") or None
        if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int)
                                     or num_cpus < 1):
            raise ConfigError(f"--ray-cpus must be a positive integer, got {num_cpus!r}")
        if address and num_cpus is not None:
            raise ConfigError(f"--ray-cpus is for a local Ray; RAY_ADDRESS={address} names a "
                              "cluster, whose machines set their CPUs in `ray start --num-cpus`")
        self._started = not ray.is_initialized()
        if self._started:
            ray.init(address=address, num_cpus=None if address else num_cpus,
                     include_dashboard=False, configure_logging=False, log_to_driver=True)
        self._task = ray.remote(run_command)

    @staticmethod
    def can_submit(n_running: int) -> bool:
        return True  # Ray queues what the cluster cannot start yet

    def submit(self, stage: Any, root: Path) -> Any:
        from stages.core.pipeline import stage_path

        options = {"num_cpus": stage.resources.get("num_cpus", 1.0),
                   "num_gpus": stage.resources.get("num_gpus", 0.0), "max_retries": 0}
        return self._task.options(name=stage.name, **options).remote(
            stage.cmd, str(Path(root).resolve()), stage_path())

    def wait_one(self, handles: list[Any]) -> tuple[Any, int]:
        ready, _ = self._ray.wait(handles, num_returns=1)
        try:
            return ready[0], int(self._ray.get(ready[0]))
        except self._ray.exceptions.RayError:  # the task's worker died (node lost, killed)
            return ready[0], -1

    def cancel(self, handle: Any) -> None:
        self._ray.cancel(handle, force=True)

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
