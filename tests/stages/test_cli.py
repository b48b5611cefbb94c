"""The CLI layer: help for every stage, and one-line errors with distinct exit codes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from stages.cli import app
from stages.core import errors

runner = CliRunner(env={"COLUMNS": "250"})  # rich wraps long paths at 80


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def test_every_stage_has_help_with_an_example():
    result = invoke("--help")
    assert result.exit_code == 0
    names = [c.name for c in app.registered_commands]
    assert "run" in names and "inspect" in names
    for name in names:
        assert name in result.output
        sub = invoke(name, "--help")
        assert sub.exit_code == 0, sub.output
        assert "Example" in sub.output and f"dex {name}" in sub.output


def test_error_exit_codes_are_distinct():
    codes = [c.exit_code for c in vars(errors).values()
             if isinstance(c, type) and issubclass(c, errors.DexError)]
    assert len(codes) == len(set(codes))
    assert 2 not in codes  # typer's usage error


def one_line_error(result, cls: type[errors.DexError], *fragments: str) -> None:
    assert result.exit_code == cls.exit_code, result.output
    lines = result.stderr.strip().splitlines()
    errors_printed = [line for line in lines if line.startswith("error: ")]
    assert len(errors_printed) == 1 and lines[-1] == errors_printed[0], result.stderr
    assert "Traceback" not in result.output
    for f in fragments:
        assert f in lines[-1]


def test_inspect_errors(tmp_path, make_test_artifact):
    one_line_error(invoke("inspect", tmp_path / "missing.zarr"), errors.InputNotFoundError, "does not exist")
    (tmp_path / "plain").mkdir()
    one_line_error(invoke("inspect", tmp_path / "plain"), errors.NotAnArtifactError, "not a Zarr group")
    art = make_test_artifact(n=4, chunk=2)
    doc = json.loads((art / "zarr.json").read_text())
    doc["attributes"]["dex"]["schema_version"] = 9
    (art / "zarr.json").write_text(json.dumps(doc))
    one_line_error(invoke("inspect", art), errors.SchemaVersionError, "v9", "upgrade dex")
    doc["attributes"]["dex"]["schema_version"] = 2
    (art / "zarr.json").write_text(json.dumps(doc))
    chunk = next(p for p in sorted((art / "labels" / "c").rglob("*")) if p.is_file())
    os.remove(chunk)
    one_line_error(invoke("inspect", art), errors.CorruptArtifactError, "chunk files missing")


def test_inspect_shows_header_arrays_and_input_tree(make_test_artifact):
    a = make_test_artifact("a.zarr", seed=1)
    b = make_test_artifact("b.zarr", seed=2, inputs=[a])
    c = make_test_artifact("c.zarr", seed=3, inputs=[b])
    result = invoke("inspect", c, "--verify")
    assert result.exit_code == 0, result.output
    out = result.output
    assert "dex.test v2" in out and "content hash verified" in out
    assert "points" in out and "(4, 8, 3)" in out and "sample, point, xyz" in out
    assert str(b) in out and str(a) in out  # two levels of inputs
    js = invoke("inspect", c, "--json")
    info = json.loads(js.output)
    assert info["arrays"]["labels"]["dims"] == ["sample", "point"]
    assert info["header"]["inputs"][0]["path"] == str(b)


def test_pipeline_errors_via_cli(tmp_path):
    bad = tmp_path / "pipeline.toml"
    bad.write_text("[stages.a]\ncmd = 'true'\nouts = 3\nfoo = 1\n")
    one_line_error(invoke("run", bad), errors.PipelineError, "unknown field 'foo'")
    bad.write_text("[stages.a\n")
    one_line_error(invoke("run", bad), errors.PipelineError, "TOML syntax error")
    bad.write_text("[stages.a]\ncmd='true'\ndeps=['b']\nouts=['a']\n[stages.b]\ncmd='true'\ndeps=['a']\nouts=['b']\n")
    one_line_error(invoke("run", bad), errors.PipelineError, "dependency cycle")
    bad.write_text("[stages.a]\ncmd='exit 4'\nouts=['a']\n")
    one_line_error(invoke("run", bad), errors.StageFailedError, "stage a failed: `exit 4` exited with status 4")


def test_real_entry_point_prints_one_line(tmp_path):
    dex = Path(sys.executable).parent / "dex"
    if not dex.exists():
        pytest.fail(f"console script {dex} not installed; run `make test` (it installs the project)")
    proc = subprocess.run([str(dex), "inspect", str(tmp_path / "x.zarr")], capture_output=True, text=True)
    assert proc.returncode == errors.InputNotFoundError.exit_code
    assert proc.stderr.strip() == f"error: {tmp_path / 'x.zarr'} does not exist; check the path or create it first"


def test_run_twice_in_a_row_via_cli(tmp_path):
    (tmp_path / "in.txt").write_text("1")
    (tmp_path / "pipeline.toml").write_text(
        "[stages.copy]\ncmd = 'cp in.txt out.txt'\ndeps = ['in.txt']\nouts = ['out.txt']\n"
    )
    first = invoke("run", tmp_path / "pipeline.toml")
    assert first.exit_code == 0 and "ran 1 stage(s)" in first.output
    second = invoke("run", tmp_path / "pipeline.toml")
    assert second.exit_code == 0 and "nothing to run: all 1 selected stage(s) up to date" in second.output


def test_unknown_task_lists_valid_ones():
    one_line_error(invoke("objects", "--task", "fuacet"), errors.UnknownNameError,
                   "unknown task 'fuacet'; expected one of laptop, faucet, bucket, toilet")
    one_line_error(invoke("show-scene", "--task", "fuacet", "--out", "x.png"), errors.UnknownNameError,
                   "expected one of laptop, faucet, bucket, toilet")


def test_a_damaged_chunk_exits_7_with_one_line(make_scenes, tmp_path):
    """A byte flipped in a chunk: `dex inspect` (with and without --verify) and a stage that
    reads the artifact give the one-line "damaged artifact" error, exit 7, and write nothing."""
    scenes = make_scenes("laptop")
    chunk = next(p for p in sorted((scenes / "points" / "c").rglob("*")) if p.is_file())
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x01
    chunk.write_bytes(bytes(data))
    for args in (("inspect", scenes), ("inspect", scenes, "--verify"),
                 ("propose-grasps", scenes, "--out", tmp_path / "g.zarr", "--proposer", "antipodal")):
        one_line_error(invoke(*args), errors.CorruptArtifactError, "damaged artifact", "points")
    assert not (tmp_path / "g.zarr").exists()


def test_plain_pytest_entry_point_imports_the_package():
    """`.venv/bin/pytest` (not only `python -m pytest`) must import `stages`, not tests/stages."""
    pytest_bin = Path(sys.executable).with_name("pytest")
    if not pytest_bin.exists():
        pytest.skip(f"no pytest script beside {sys.executable}")
    root = Path(__file__).parents[2]
    proc = subprocess.run([str(pytest_bin), "--collect-only", "-q", "tests/stages/test_cli.py"],
                          cwd=root, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "test_every_stage_has_help_with_an_example" in proc.stdout


def _numeric_options():
    """(command name, command, option, python type) for every int or float option, from the
    stage function's annotations."""
    import inspect
    import typing

    group = typer.main.get_command(app)
    for name, cmd in sorted(group.commands.items()):
        fn = inspect.unwrap(cmd.callback)
        hints = typing.get_type_hints(fn)
        for param in cmd.params:
            kind = hints.get(param.name)
            if param.param_type_name == "option" and kind in (int, float):
                yield name, cmd, param, kind


def _required_args(cmd) -> list[str]:
    import inspect
    import typing

    hints = typing.get_type_hints(inspect.unwrap(cmd.callback))
    args: list[str] = []
    for param in cmd.params:
        if not param.required:
            continue
        value = "1" if hints.get(param.name) in (int, float) else "placeholder.zarr"
        if param.param_type_name == "argument":
            args += [value] * (param.nargs if param.nargs > 0 else 1)
        else:
            args += [param.opts[0], value]
    return args


def test_every_numeric_option_refuses_nan_and_inf_with_one_line():
    """NaN and +-inf on every float option of every stage: exit 8, one line naming the option,
    nothing read or written. Integer options cannot hold them: the parser refuses (exit 2)."""
    options = list(_numeric_options())
    floats = [(n, p.opts[0]) for n, _, p, kind in options if kind is float]
    assert len(floats) >= 20, floats
    for name, cmd, param, kind in options:
        for bad in ("nan", "inf", "-inf"):
            result = invoke(name, *_required_args(cmd), param.opts[0], bad)
            if kind is float:
                one_line_error(result, errors.ConfigError, param.opts[0], "finite")
            else:
                assert result.exit_code == 2 and "Traceback" not in result.output, (name, result.output)
