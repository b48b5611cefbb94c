"""Shared fixtures: factories that build tiny valid artifacts."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from stages.core.artifacts import ArraySpec, ArtifactWriter, Schema, read_artifact, register_schema

TEST_SCHEMA = register_schema(
    Schema(
        name="dex.test",
        version=2,
        producer="dex test-stage",
        arrays={"points": ArraySpec(("sample", "point", "xyz"), "float32")},
    )
)


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Generated assets go to a per-session cache, never the user's ~/.cache."""
    monkeypatch.setenv("DEX_CACHE", str(tmp_path_factory.getbasetemp() / "dex-cache"))


@pytest.fixture
def make_test_artifact(tmp_path: Path) -> Callable[..., Path]:
    """Factory: ``make_test_artifact(name, n=4, seed=0, chunk=2)`` writes a dex.test artifact."""

    def make(name: str = "a.zarr", n: int = 4, seed: int = 0, chunk: int = 2, overwrite: bool = False,
             inputs=(), root: Path | None = None) -> Path:
        rng = np.random.default_rng(seed)
        out = (root or tmp_path) / name
        with ArtifactWriter(out, schema="dex.test", stage="test-stage", config={"n": n, "seed": seed},
                            inputs=[read_artifact(i) for i in inputs], overwrite=overwrite) as w:
            w.array("points", rng.normal(size=(n, 8, 3)).astype(np.float32),
                    dims=("sample", "point", "xyz"), chunks=(chunk, 8, 3))
            w.array("labels", rng.integers(0, 5, size=(n, 8)).astype(np.int8), dims=("sample", "point"))
            w.meta["task"] = "faucet"
        return out

    return make
