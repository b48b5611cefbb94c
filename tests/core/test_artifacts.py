"""The artifact contract: round trip, hashes, atomic writes and every read error."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from stages.core.artifacts import ArtifactWriter, read_artifact
from stages.core.errors import (
    CorruptArtifactError,
    InputNotFoundError,
    NotAnArtifactError,
    OutputExistsError,
    SchemaMismatchError,
    SchemaVersionError,
)


def test_round_trip_header_and_values(make_test_artifact, tmp_path):
    path = make_test_artifact("a.zarr", n=5, seed=3)
    art = read_artifact(path, schema="dex.test")
    h = art.header
    assert h["schema"] == "dex.test" and h["schema_version"] == 2
    assert h["stage"] == "test-stage" and h["config"] == {"n": 5, "seed": 3}
    for key in ("dex_version", "created_at", "git_commit", "content_hash", "inputs"):
        assert key in h
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(art.load("points"), rng.normal(size=(5, 8, 3)).astype(np.float32))
    assert art["points"].metadata.dimension_names == ("sample", "point", "xyz")
    assert art.meta == {"task": "faucet"}
    assert art.compute_content_hash() == h["content_hash"]
    # no temporary sibling is left behind
    assert [p.name for p in tmp_path.iterdir()] == ["a.zarr"]


def test_content_hash_ignores_provenance_but_not_content(make_test_artifact):
    a = read_artifact(make_test_artifact("a.zarr", seed=1))
    time.sleep(1.1)  # a different created_at
    b = read_artifact(make_test_artifact("sub/b.zarr", seed=1))
    c = read_artifact(make_test_artifact("c.zarr", seed=2))
    assert a.header["created_at"] != b.header["created_at"]
    assert a.header["content_hash"] == b.header["content_hash"]
    assert a.header["content_hash"] != c.header["content_hash"]


def test_inputs_are_recorded_with_hashes(make_test_artifact):
    a = make_test_artifact("a.zarr", seed=1)
    b = read_artifact(make_test_artifact("b.zarr", seed=2, inputs=[a]))
    [inp] = b.header["inputs"]
    assert inp["path"] == str(a) and inp["schema"] == "dex.test"
    assert inp["content_hash"] == read_artifact(a).header["content_hash"]


def test_existing_output_refused_without_overwrite(make_test_artifact):
    path = make_test_artifact("a.zarr", seed=1)
    before = read_artifact(path).header["content_hash"]
    with pytest.raises(OutputExistsError, match="--overwrite"):
        make_test_artifact("a.zarr", seed=2)
    assert read_artifact(path).header["content_hash"] == before
    make_test_artifact("a.zarr", seed=2, overwrite=True)
    assert read_artifact(path).header["content_hash"] != before


def test_exception_inside_writer_leaves_nothing(tmp_path):
    out = tmp_path / "x.zarr"
    with pytest.raises(ZeroDivisionError):
        with ArtifactWriter(out, schema="dex.test", stage="t") as w:
            w.array("points", np.zeros((2, 8, 3), np.float32), dims=("sample", "point", "xyz"))
            raise ZeroDivisionError("simulated crash")
    assert list(tmp_path.iterdir()) == []


def test_missing_required_array_is_refused_at_write(tmp_path):
    with pytest.raises(CorruptArtifactError, match="points"):
        with ArtifactWriter(tmp_path / "x.zarr", schema="dex.test", stage="t") as w:
            w.array("labels", np.zeros((2,), np.int8), dims=("sample",))
    assert list(tmp_path.iterdir()) == []


WRITER = """
import sys, time, numpy as np
sys.path.insert(0, {tests!r})
import conftest  # registers dex.test
from stages.core.artifacts import ArtifactWriter
with ArtifactWriter(sys.argv[1], schema="dex.test", stage="t", overwrite=True) as w:
    w.array("points", np.ones((4, 8, 3), np.float32), dims=("sample", "point", "xyz"))
    print("writing", flush=True)
    for i in range(1000):
        w.array(f"slow/{{i}}", np.full((64,), i, np.int32), dims=("sample",), chunks=(8,))
        time.sleep(0.01)
"""


def test_killed_writer_leaves_previous_artifact_intact(make_test_artifact, tmp_path):
    path = make_test_artifact("a.zarr", seed=7)
    before = read_artifact(path).header["content_hash"]
    script = WRITER.format(tests=str(Path(__file__).parents[1]))
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = [p for p in tmp_path.iterdir() if ".partial-" in p.name]
    assert partial, "the killed writer's temporary directory should be a hidden sibling"
    with pytest.raises(NotAnArtifactError, match="unfinished write"):
        read_artifact(partial[0])
    art = read_artifact(path)
    assert art.header["content_hash"] == before == art.compute_content_hash()
    # the dead writer's partial is cleaned up by the next read of the path
    assert [p.name for p in tmp_path.iterdir()] == ["a.zarr"]


def test_killed_first_write_leaves_no_artifact(tmp_path):
    path = tmp_path / "new.zarr"
    script = WRITER.format(tests=str(Path(__file__).parents[1]))
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not path.exists()
    with pytest.raises(InputNotFoundError):
        read_artifact(path)


def test_missing_path(tmp_path):
    with pytest.raises(InputNotFoundError, match="does not exist"):
        read_artifact(tmp_path / "nope.zarr")


def test_directory_that_is_not_a_zarr_group(tmp_path):
    (tmp_path / "plain").mkdir()
    with pytest.raises(NotAnArtifactError, match="not a Zarr group"):
        read_artifact(tmp_path / "plain")


def test_zarr_group_without_dex_header(tmp_path):
    zarr.open_group(str(tmp_path / "g.zarr"), mode="w", zarr_format=3)
    with pytest.raises(NotAnArtifactError, match="not a dex artifact"):
        read_artifact(tmp_path / "g.zarr")


def test_wrong_schema_names_expected_and_found(make_test_artifact):
    path = make_test_artifact()
    with pytest.raises(SchemaMismatchError, match=r"'dex\.test' artifact, expected 'dex\.objects'"):
        read_artifact(path, schema="dex.objects")


def _set_version(path: Path, version: int) -> None:
    meta_file = path / "zarr.json"
    doc = json.loads(meta_file.read_text())
    doc["attributes"]["dex"]["schema_version"] = version
    meta_file.write_text(json.dumps(doc))


@pytest.mark.parametrize("version,hint", [(1, "re-create it with `dex test-stage`"), (3, "upgrade dex")])
def test_other_schema_version(make_test_artifact, version, hint):
    path = make_test_artifact()
    _set_version(path, version)
    with pytest.raises(SchemaVersionError, match=f"v{version}, this dex reads v2") as e:
        read_artifact(path)
    assert hint in str(e.value)


def test_deleted_chunk_file(make_test_artifact):
    path = make_test_artifact(n=6, chunk=2)
    chunks = sorted((path / "points" / "c").rglob("*"))
    os.remove([c for c in chunks if c.is_file()][1])
    with pytest.raises(CorruptArtifactError, match="1 of 3 chunk files missing"):
        read_artifact(path)


def test_verify_detects_modified_values(make_test_artifact):
    path = make_test_artifact()
    g = zarr.open_group(str(path), mode="r+")
    g["points"][0, 0, 0] = 123.0
    with pytest.raises(CorruptArtifactError, match="content hash"):
        read_artifact(path).verify()


def test_crash_between_the_two_renames_restores_the_old_artifact(make_test_artifact, tmp_path):
    """A replace is `final -> .old-`, then `partial -> final`; a crash between the two left
    nothing at the path. The next read (or write) of the path puts the old artifact back."""
    path = make_test_artifact("a.zarr", seed=7)
    before = read_artifact(path).header["content_hash"]
    os.replace(path, tmp_path / ".a.zarr.old-deadbeef")  # the first rename, then the crash
    assert not path.exists()
    art = read_artifact(path)
    assert art.header["content_hash"] == before == art.compute_content_hash()
    assert [p.name for p in tmp_path.iterdir()] == ["a.zarr"]
    # the same crash, then a new write of the path: the old artifact is what it replaces
    os.replace(path, tmp_path / ".a.zarr.old-deadbeef")
    with pytest.raises(OutputExistsError):
        make_test_artifact("a.zarr", seed=8)
    make_test_artifact("a.zarr", seed=8, overwrite=True)
    assert read_artifact(path).header["content_hash"] != before
    assert [p.name for p in tmp_path.iterdir()] == ["a.zarr"]


def _flip_a_byte(path: Path, array: str) -> None:
    chunk = next(p for p in sorted((path / array / "c").rglob("*")) if p.is_file())
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x01
    chunk.write_bytes(bytes(data))


def test_a_damaged_chunk_is_a_one_line_error_on_read(make_test_artifact):
    path = make_test_artifact(n=6, chunk=2)
    _flip_a_byte(path, "points")
    art = read_artifact(path)  # opening reads no chunk
    for read in (lambda: art.load("points"), lambda: art["points"][0:2], art.check_chunks,
                 art.verify):
        with pytest.raises(CorruptArtifactError, match="damaged artifact") as e:
            read()
        assert "\n" not in str(e.value) and "checksum" in str(e.value)
    np.testing.assert_array_equal(art.load("labels").shape, (6, 8))  # the other arrays still read
