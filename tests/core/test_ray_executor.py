"""`dex run --executor ray`: the same runner on a local Ray with 2 CPUs.

Without the 'ray' extra, the option is a one-line error naming it (tested always); the Ray runs
skip with that reason.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest

from stages.core.errors import ConfigError, StageFailedError
from stages.core.pipeline import load_pipeline, read_lock, run_pipeline

HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="the 'ray' extra is not installed (pip install -e '.[ray]')")

# Stage tool: writes its inputs' text plus its own tag; "sleep" tags wait, "fail" exits 3.
STEP = """
import sys, pathlib, time
tag, *ins, out = sys.argv[1:]
if tag.startswith("sleep"):
    time.sleep(1.5)
    pathlib.Path(out + ".times").write_text(f"{time.time() - 1.5} {time.time()}")
if tag == "fail":
    sys.exit(3)
pathlib.Path(out).parent.mkdir(parents=True, exist_ok=True)
pathlib.Path(out).write_text("".join(pathlib.Path(i).read_text() for i in ins) + tag)
"""

PIPE = """
[params]
items = ["p", "q"]

[stages.a]
foreach = "${params.items}"
cmd = "PY step.py sleep-${item} src.txt out/${item}/a.txt"
deps = ["src.txt"]
outs = ["out/${item}/a.txt"]

[stages.b]
foreach = "${params.items}"
cmd = "PY step.py b-${item} out/${item}/a.txt out/${item}/b.txt"
deps = ["out/${item}/a.txt"]
outs = ["out/${item}/b.txt"]
resources = {num_cpus = 2}

[stages.c]
cmd = "PY step.py c out/p/b.txt out/q/b.txt out/c.txt"
deps = ["out/p/b.txt", "out/q/b.txt"]
outs = ["out/c.txt"]
"""


def _project(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "step.py").write_text(STEP)
    (root / "src.txt").write_text("src;")
    (root / "pipeline.toml").write_text(PIPE.replace("PY", sys.executable))
    return root


@pytest.fixture(scope="module")
def ray_executor():
    from stages.core.ray_executor import RayExecutor

    executor = RayExecutor(num_cpus=2)
    yield executor
    executor.close()


def test_without_ray_the_option_names_the_extra(monkeypatch):
    from stages.run import RunConfig, run

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails
    with pytest.raises(ConfigError, match=r"^--executor ray needs the 'ray' extra: pip install -e '\.\[ray\]'$"):
        run(RunConfig(executor="ray"))


def test_bad_executor_options():
    from stages.run import RunConfig

    with pytest.raises(ConfigError, match="unknown executor 'dask'; expected one of local, ray"):
        RunConfig(executor="dask")
    with pytest.raises(ConfigError, match="--ray-cpus goes with --executor ray"):
        RunConfig(ray_cpus=2)


@needs_ray
def test_ray_gives_the_local_content_runs_fan_outs_in_parallel_and_keeps_the_lock(tmp_path, ray_executor):
    local, remote = _project(tmp_path / "local"), _project(tmp_path / "ray")
    report_local = run_pipeline(load_pipeline(local / "pipeline.toml"), echo=lambda _: None)
    report_ray = run_pipeline(load_pipeline(remote / "pipeline.toml"), echo=lambda _: None,
                              executor=ray_executor)
    assert sorted(report_ray.ran) == sorted(report_local.ran) == ["a@p", "a@q", "b@p", "b@q", "c"]
    assert report_ray.ran[-1] == "c"  # after both of its upstream stages
    lock_local, lock_ray = read_lock(local / "pipeline.lock"), read_lock(remote / "pipeline.lock")
    assert {k: v["outs"] for k, v in lock_ray.items()} == {k: v["outs"] for k, v in lock_local.items()}
    assert (remote / "out/c.txt").read_text() == "src;sleep-pb-psrc;sleep-qb-qc"
    # The two a@ stages (one CPU each) overlapped on the 2 CPUs; locally they ran one after the other.
    (s1, e1), (s2, e2) = ([float(v) for v in (remote / f"out/{i}/a.txt.times").read_text().split()]
                          for i in "pq")
    assert max(s1, s2) < min(e1, e2), "the Ray executor ran the ready fan-outs one at a time"
    (s1, e1), (s2, e2) = ([float(v) for v in (local / f"out/{i}/a.txt.times").read_text().split()]
                          for i in "pq")
    assert max(s1, s2) >= min(e1, e2) - 0.05
    # Up to date under Ray as locally: nothing runs again.
    assert run_pipeline(load_pipeline(remote / "pipeline.toml"), echo=lambda _: None,
                        executor=ray_executor).ran == []


@needs_ray
def test_a_failing_stage_under_ray_stops_the_run_and_restores_its_outputs(tmp_path, ray_executor):
    root = _project(tmp_path)
    run_pipeline(load_pipeline(root / "pipeline.toml"), echo=lambda _: None, executor=ray_executor)
    before = {p: (root / p).read_text() for p in ("out/p/b.txt", "out/q/b.txt", "out/c.txt")}
    lock_before = read_lock(root / "pipeline.lock")
    text = (root / "pipeline.toml").read_text().replace("step.py b-${item}", "step.py fail")
    (root / "pipeline.toml").write_text(text)
    time.sleep(0.01)
    with pytest.raises(StageFailedError, match=r"stage b@[pq] failed: `.*step.py fail.*` exited with status 3"):
        run_pipeline(load_pipeline(root / "pipeline.toml"), echo=lambda _: None, executor=ray_executor)
    assert {p: (root / p).read_text() for p in before} == before  # the old outputs came back
    assert not [p for p in (root / "out/p").iterdir() if p.name.startswith(".")]
    lock = read_lock(root / "pipeline.lock")
    assert lock["c"] == lock_before["c"]  # c, downstream of the failure, did not run
    assert lock["b@p"] == lock_before["b@p"] and lock["b@q"] == lock_before["b@q"]
