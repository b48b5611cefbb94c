"""pipeline.toml parsing and the `dex run` runner: staleness, lock, fan-out, errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from stages.core.errors import InputNotFoundError, PipelineError, StageFailedError, UnknownNameError
from stages.core.pipeline import load_pipeline, run_pipeline

# A stage tool: concatenates its inputs into its output and logs that it ran.
STEP = """
import sys, pathlib
*ins, out = sys.argv[2:]
pathlib.Path("ran.log").open("a").write(sys.argv[1] + "\\n")
if sys.argv[1] == "fail":
    sys.exit(3)
if sys.argv[1] == "nothing":  # exits 0 and writes no output
    sys.exit(0)
pathlib.Path(out).parent.mkdir(parents=True, exist_ok=True)
pathlib.Path(out).write_text("".join(pathlib.Path(i).read_text() for i in ins) + sys.argv[1])
"""

PIPE = """
[pipeline]
default_profile = "quick"

[params]
tasks = ["laptop", "faucet", "bucket"]
suffix = "x"

[profiles.quick]
tasks = ["laptop", "faucet"]

[stages.a]
desc = "first"
foreach = "${params.tasks}"
cmd = "PY step.py a-${item}-${params.suffix} src.txt out/${item}/a.txt"
deps = ["src.txt"]
params = ["suffix"]
outs = ["out/${item}/a.txt"]

[stages.b]
foreach = "${params.tasks}"
cmd = "PY step.py b-${item} out/${item}/a.txt out/${item}/b.txt"
deps = ["out/${item}/a.txt"]
outs = ["out/${item}/b.txt"]

[stages.c]
cmd = "PY step.py c other.txt out/c.txt"
deps = ["other.txt"]
outs = ["out/c.txt"]
"""


@pytest.fixture
def project(tmp_path: Path) -> Path:
    (tmp_path / "step.py").write_text(STEP)
    (tmp_path / "src.txt").write_text("src;")
    (tmp_path / "other.txt").write_text("other;")
    (tmp_path / "pipeline.toml").write_text(PIPE.replace("PY", sys.executable))
    return tmp_path


def ran(root: Path) -> list[str]:
    log = root / "ran.log"
    lines = log.read_text().split() if log.exists() else []
    log.unlink(missing_ok=True)
    return lines


def go(root: Path, **kw):
    return run_pipeline(load_pipeline(root / "pipeline.toml", kw.pop("profile", None)), echo=lambda _: None, **kw)


def test_expansion_order_and_profile(project):
    pipe = load_pipeline(project / "pipeline.toml")
    assert pipe.profile == "quick"
    assert list(pipe.stages) == ["a@laptop", "a@faucet", "b@laptop", "b@faucet", "c"]
    assert pipe.stages["b@faucet"].upstream == {"a@faucet"}
    assert "a-faucet-x" in pipe.stages["a@faucet"].cmd
    assert pipe.params["tasks"] == ["laptop", "faucet"]
    assert len(load_pipeline(project / "pipeline.toml", "quick").stages) == 5
    with pytest.raises(UnknownNameError, match="unknown profile 'big'; expected one of quick"):
        load_pipeline(project / "pipeline.toml", "big")


def test_second_run_executes_nothing_and_change_reruns_downstream_only(project):
    report = go(project)
    assert sorted(report.ran) == ["a@faucet", "a@laptop", "b@faucet", "b@laptop", "c"]
    assert (project / "out/faucet/b.txt").read_text() == "src;a-faucet-xb-faucet"
    assert sorted(ran(project)) == ["a-faucet-x", "a-laptop-x", "b-faucet", "b-laptop", "c"]
    lock = json.loads((project / "pipeline.lock").read_text())
    assert set(lock["stages"]) == {"a@laptop", "a@faucet", "b@laptop", "b@faucet", "c"}
    assert lock["stages"]["a@laptop"]["params"] == {"suffix": "x"}
    assert lock["stages"]["a@laptop"]["deps"]["src.txt"].startswith("sha256:")

    report = go(project)
    assert report.ran == [] and len(report.up_to_date) == 5
    assert ran(project) == []

    (project / "other.txt").write_text("changed;")
    assert go(project).ran == ["c"]
    assert ran(project) == ["c"]

    (project / "src.txt").write_text("src2;")
    assert sorted(go(project).ran) == ["a@faucet", "a@laptop", "b@faucet", "b@laptop"]
    ran(project)

    # rewriting an output with the same bytes leaves its consumers up to date
    (project / "out/laptop/a.txt").write_text((project / "out/laptop/a.txt").read_text())
    assert go(project).ran == []


def test_param_change_and_output_change_rerun(project):
    go(project)
    ran(project)
    text = (project / "pipeline.toml").read_text().replace('suffix = "x"', 'suffix = "y"')
    (project / "pipeline.toml").write_text(text)
    report = go(project)
    assert sorted(report.ran) == ["a@faucet", "a@laptop", "b@faucet", "b@laptop"]
    ran(project)
    (project / "out/faucet/b.txt").unlink()
    assert go(project).ran == ["b@faucet"]


def test_only_from_force_dry_run(project):
    go(project)
    ran(project)
    assert sorted(go(project, only="a", force=True).ran) == ["a@faucet", "a@laptop"]
    assert sorted(ran(project)) == ["a-faucet-x", "a-laptop-x"]
    assert go(project, from_stage="a@faucet", force=True).ran == ["a@faucet", "b@faucet"]
    ran(project)
    (project / "src.txt").write_text("new;")
    report = go(project, dry_run=True)
    assert [s for s, _ in report.would_run] == ["a@laptop", "a@faucet", "b@laptop", "b@faucet"]
    assert dict(report.would_run)["b@laptop"] == "an upstream stage will run"
    assert ran(project) == []
    with pytest.raises(UnknownNameError, match="unknown stage 'zz'; expected one of a, b, c"):
        go(project, only="zz")


def test_failing_stage_stops_the_run_and_keeps_old_outputs(project):
    go(project)
    ran(project)
    text = (project / "pipeline.toml").read_text().replace("step.py b-${item}", "step.py fail")
    (project / "pipeline.toml").write_text(text)
    before = (project / "out/laptop/b.txt").read_text()
    with pytest.raises(StageFailedError, match=r"stage b@laptop failed: `.*step.py fail.*` exited with status 3"):
        go(project)
    assert ran(project) == ["fail"]  # the run stopped at the first failure
    assert (project / "out/laptop/b.txt").read_text() == before


def test_stage_that_exits_0_without_its_outs_failed_and_old_outputs_stay(project):
    go(project)
    ran(project)
    before = (project / "out/laptop/b.txt").read_text()
    text = (project / "pipeline.toml").read_text().replace("step.py b-${item}", "step.py nothing")
    (project / "pipeline.toml").write_text(text)
    with pytest.raises(StageFailedError, match=r"b@laptop: .* exited 0 but did not write out/laptop/b.txt"):
        go(project)
    assert (project / "out/laptop/b.txt").read_text() == before
    assert not [p for p in (project / "out/laptop").iterdir() if p.name.startswith(".")]


def test_missing_dependency(project):
    (project / "other.txt").unlink()
    with pytest.raises(InputNotFoundError, match="dependency other.txt does not exist"):
        go(project, only="c")


@pytest.mark.parametrize(
    "text,message",
    [
        ("[stages.a\ncmd = 'x'", "TOML syntax error"),
        ("[stages.a]\ncmd = 'x'\ncmnd = 'y'", "unknown field 'cmnd'; valid fields are cmd, deps"),
        ("[params]\n[stagez.a]\ncmd = 'x'", "unknown field 'stagez'"),
        ("[stages.a]\ndeps = []", "missing field 'cmd'"),
        ("[stages.a]\ncmd = 'x ${params.nope}'", r"unknown variable \$\{params.nope\}"),
        (
            "[stages.a]\ncmd='x'\ndeps=['c.txt']\nouts=['a.txt']\n"
            "[stages.b]\ncmd='x'\ndeps=['a.txt']\nouts=['b.txt']\n"
            "[stages.c]\ncmd='x'\ndeps=['b.txt']\nouts=['c.txt']\n",
            "dependency cycle: a -> c -> b -> a",
        ),
        ("[stages.a]\ncmd='x'\nouts=['o']\n[stages.b]\ncmd='y'\nouts=['o']", "written by both a and b"),
    ],
)
def test_bad_pipeline_files(tmp_path, text, message):
    (tmp_path / "pipeline.toml").write_text(text)
    with pytest.raises(PipelineError, match=message):
        load_pipeline(tmp_path / "pipeline.toml")


def test_matrix_fan_out(tmp_path):
    (tmp_path / "pipeline.toml").write_text(
        "[params]\ntasks=['laptop','faucet']\n"
        "[stages.t]\nmatrix = {task = '${params.tasks}', seed = [0, 1]}\n"
        "cmd = 'echo ${item.task} ${item.seed}'\nouts = ['o/${item.task}-${item.seed}']\n"
    )
    pipe = load_pipeline(tmp_path / "pipeline.toml")
    assert list(pipe.stages) == ["t@laptop-0", "t@laptop-1", "t@faucet-0", "t@faucet-1"]
    assert pipe.stages["t@faucet-1"].cmd == "echo faucet 1"


def test_table_items_nested_references_and_empty_fan_outs(tmp_path):
    """Run cells as table items (chosen combinations, not a product), a per-task step table
    read through the item, a param entry named through the item, and an empty fan-out."""
    (tmp_path / "pipeline.toml").write_text(
        "[params]\ncells = [{task = 'bucket', init = 'mgp'}, {task = 'laptop', init = 'grasp'}]\n"
        "seeds = [0, 1]\nsteps = {laptop = 100, bucket = 400}\nbig = []\n"
        "[profiles.more]\nsteps = {laptop = 200}\nbig = ['laptop']\n"
        "[stages.t]\nmatrix = {cell = '${params.cells}', seed = '${params.seeds}'}\n"
        "cmd = 'train ${item.cell.task} ${item.cell.init} --steps ${params.steps.${item.cell.task}}'\n"
        "params = ['steps.${item.cell.task}']\nouts = ['o/${item.cell.task}-${item.cell.init}-${item.seed}']\n"
        "[stages.b]\nforeach = '${params.big}'\ncmd = 'big ${item}'\nouts = ['b/${item}']\n")
    pipe = load_pipeline(tmp_path / "pipeline.toml")
    assert list(pipe.stages) == ["t@bucket-mgp-0", "t@bucket-mgp-1", "t@laptop-grasp-0", "t@laptop-grasp-1"]
    assert pipe.stages["t@bucket-mgp-1"].cmd == "train bucket mgp --steps 400"
    assert pipe.stages["t@laptop-grasp-0"].params == {"steps.laptop": 100}
    more = load_pipeline(tmp_path / "pipeline.toml", "more")  # a profile's table merges into the base's
    assert more.stages["t@laptop-grasp-0"].cmd == "train laptop grasp --steps 200"
    assert more.stages["t@bucket-mgp-0"].cmd == "train bucket mgp --steps 400"
    assert [s for s in more.stages if s.startswith("b@")] == ["b@laptop"]


def test_shipped_profiles_expand(tmp_path):
    """The shipped pipeline.toml: the experiment profile is the paper's grid (12 cells x 3
    seeds, the ablation on bucket and laptop only), longest cells first, each evaluation in 4
    shards joined by a merge that waits for all of them."""
    root = Path(__file__).parents[2]
    exp = load_pipeline(root / "pipeline.toml", "experiment")
    trains = [s for s in exp.stages if s.startswith("train@")]
    assert len(trains) == 36 and trains[0] == "train@bucket-grasp-0"
    assert {s.split("@")[1].rsplit("-", 1)[0] for s in trains if "-mgp" in s} == {
        "bucket-mgp", "bucket-mgpr", "laptop-mgp", "laptop-mgpr"}
    assert "--steps 400000" in exp.stages["train@faucet-fixed-2"].cmd
    assert "--steps 100000" in exp.stages["train@toilet-grasp-1"].cmd
    assert len([s for s in exp.stages if s.startswith("evaluate-big@")]) == 24 * 4
    assert len([s for s in exp.stages if s.startswith("evaluate-big-merge@")]) == 24
    assert len([s for s in exp.stages if s.startswith("evaluate@")]) == 36 * 4
    merge = exp.stages["evaluate-merge@laptop-mgp-1"]
    assert merge.upstream == {f"evaluate@laptop-mgp-1-{i}" for i in range(4)}
    assert "--shard 3/4" in exp.stages["evaluate@laptop-mgp-1-3"].cmd
    assert merge.outs == ["out/laptop/evals/mgp-1.zarr"]
    quick = load_pipeline(root / "pipeline.toml", "quick")
    assert [s for s in quick.stages if s.startswith(("train@", "evaluate"))] == [
        "train@laptop-grasp-0", "evaluate@laptop-grasp-0-0", "evaluate-merge@laptop-grasp-0"]


def test_params_may_refer_to_the_item_and_cycles_are_caught(tmp_path):
    (tmp_path / "pipeline.toml").write_text(
        "[params]\ntasks=['laptop']\nflags='--model out/${item}/seg.zarr'\n"
        "[profiles.quick]\nflags='--oracle-seg'\n"
        "[stages.s]\nforeach='${params.tasks}'\ncmd='dex segment x ${params.flags}'\nouts=['o/${item}']\n"
    )
    assert load_pipeline(tmp_path / "pipeline.toml").stages["s@laptop"].cmd == (
        "dex segment x --model out/laptop/seg.zarr")
    assert load_pipeline(tmp_path / "pipeline.toml", "quick").stages["s@laptop"].cmd == (
        "dex segment x --oracle-seg")
    (tmp_path / "pipeline.toml").write_text("[params]\na='${params.b}'\nb='x${params.a}'\n"
                                            "[stages.s]\ncmd='${params.a}'\n")
    with pytest.raises(PipelineError, match="nest more than"):
        load_pipeline(tmp_path / "pipeline.toml")


def test_resources_are_parsed_and_checked(tmp_path):
    (tmp_path / "pipeline.toml").write_text(
        "[params]\ncpus = 2\n[stages.a]\ncmd = 'x'\nresources = {num_cpus = '${params.cpus}'}\n"
        "[stages.b]\ncmd = 'y'\n")
    pipe = load_pipeline(tmp_path / "pipeline.toml")
    assert pipe.stages["a"].resources == {"num_cpus": 2.0}
    assert pipe.stages["b"].resources == {"num_cpus": 1.0}
    for bad, message in (("num_cpus = 0", "resources.num_cpus must be a finite number > 0"),
                         ("num_cpus = nan", "resources.num_cpus must be a finite number > 0"),
                         ("num_gpus = -1", "resources.num_gpus must be a finite number >= 0"),
                         ("cpus = 1", "unknown field 'cpus'; valid fields are num_cpus, num_gpus")):
        (tmp_path / "pipeline.toml").write_text(f"[stages.a]\ncmd = 'x'\nresources = {{{bad}}}\n")
        with pytest.raises(PipelineError, match=message):
            load_pipeline(tmp_path / "pipeline.toml")
