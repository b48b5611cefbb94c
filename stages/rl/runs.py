"""Run artifacts (``dex.run``): a PPO run's weights, optimizer state, config and learning curve.

Layout::

    policy/<state-dict name>       the policy's weights (float32), one array each
    optimizer/<param>/<key>        Adam's moments and step, one array each (for --resume)
    curve/step                     (point,) env steps at each evaluation
    curve/success ... curve/length (point,) test success rate, mean final progress, return, length
    curve/max_progress, curve/grasped           (point,) mean best progress, share ever grasped
    curve/train_success, curve/train_progress   (point,) the training episodes finished since
    curve/train_episodes                        the previous point (stochastic policy)
    meta: task, init_mode, seed, steps, target_steps, complete, settings (RLSettings), eval
          (split, episodes per object, seed, instances), return_rms (reward normaliser),
          optimizer scalars, observation/action shapes
    header provenance (unhashed): wall seconds, evaluation seconds and env steps/s per point

Nothing in it is pickled: `read_run` builds the policy from the stored settings and loads
the arrays, so opening a run never runs code from the file. A checkpoint is the same artifact,
``complete`` False, at a hidden sibling of the output (`checkpoint_path`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.artifacts import Artifact, ArtifactWriter, read_artifact
from stages.core.schemas import RUN

CURVE_KEYS: tuple[str, ...] = ("success", "progress", "max_progress", "return", "length",
                               "grasped", "train_success", "train_progress", "train_episodes")
TIMING_KEYS: tuple[str, ...] = ("wall_s", "eval_s", "steps_per_s")


def checkpoint_path(out: str | os.PathLike[str]) -> Path:
    out = Path(out)
    return out.parent / f".{out.name}.ckpt"


def _dims(a: np.ndarray) -> tuple[str, ...]:
    return {0: (), 1: ("out",), 2: ("out", "in")}.get(a.ndim, tuple(f"d{k}" for k in range(a.ndim)))


@dataclass
class RunState:
    """Everything a run artifact holds, in memory."""

    meta: dict[str, Any]
    policy: dict[str, np.ndarray]
    optimizer: dict[str, np.ndarray] = field(default_factory=dict)
    curve: list[dict[str, float]] = field(default_factory=list)  # CURVE_KEYS + step
    timing: list[dict[str, float]] = field(default_factory=list)  # TIMING_KEYS per point
    provenance: dict[str, Any] = field(default_factory=dict)  # the header's, as read

    @property
    def steps(self) -> int:
        return int(self.meta.get("steps", 0))

    def curve_array(self, key: str) -> np.ndarray:
        return np.array([p[key] for p in self.curve], dtype=np.float64)


def write_run(out: str | os.PathLike[str], state: RunState, *, config: Any,
              inputs: list[Artifact], provenance: dict[str, Any], overwrite: bool) -> Artifact:
    """Write ``state`` as a ``dex.run`` artifact (atomically) and return it read back."""
    with ArtifactWriter(out, schema=RUN.name, stage="train", config=config, inputs=inputs,
                        overwrite=overwrite) as w:
        for name, value in state.policy.items():
            w.array(f"policy/{name}", np.asarray(value), dims=_dims(np.asarray(value)))
        for name, value in state.optimizer.items():
            w.array(f"optimizer/{name}", np.asarray(value), dims=_dims(np.asarray(value)))
        w.array("curve/step", np.array([int(p["step"]) for p in state.curve], dtype=np.int64),
                dims=("point",))
        for key in CURVE_KEYS:
            w.array(f"curve/{key}", state.curve_array(key), dims=("point",))
        w.meta.update(state.meta, policy_arrays=sorted(state.policy),
                      optimizer_arrays=sorted(state.optimizer))
        w.provenance.update(provenance, curve={k: [t[k] for t in state.timing] for k in TIMING_KEYS})
    return read_artifact(out, RUN.name)


def read_run(path: str | os.PathLike[str]) -> tuple[RunState, Artifact]:
    """A run artifact's contents (no code is run: arrays and JSON only)."""
    art = read_artifact(path, RUN.name)
    meta = dict(art.meta)
    policy = {n: art.load(f"policy/{n}") for n in meta.pop("policy_arrays", [])}
    optimizer = {n: art.load(f"optimizer/{n}") for n in meta.pop("optimizer_arrays", [])}
    steps = art.load("curve/step")
    values = {k: art.load(f"curve/{k}") for k in CURVE_KEYS}
    curve = [{"step": int(s), **{k: float(values[k][i]) for k in CURVE_KEYS}}
             for i, s in enumerate(steps)]
    timing_cols = (art.header.get("provenance") or {}).get("curve", {})
    timing = [{k: _float(timing_cols.get(k, [None] * len(curve))[i]) for k in TIMING_KEYS}
              for i in range(len(curve))]
    return RunState(meta, policy, optimizer, curve, timing,
                    dict(art.header.get("provenance") or {})), art


def _float(value: Any) -> float:
    return float("nan") if value is None else float(value)


def recorded_inits_hash(art: Artifact, key: str) -> str | None:
    """The content hash of the dex.inits a run read through its config option ``key``
    ("inits", "test_inits"), as its header's inputs recorded it; None if it read none."""
    path = art.header.get("config", {}).get(key)
    return None if not path else next(
        (i.get("content_hash") for i in art.header.get("inputs", [])
         if i.get("path") == str(path) and i.get("schema") == "dex.inits"), None)


def run_test_inits(art: Artifact) -> Path | None:
    """The ``--test-inits`` a run was trained with, found by their content hash.

    At the path the run recorded if what lies there now has the recorded hash; else the
    dex.inits with that hash beside the run, in the folder above it or the one above that, or
    one level below those (runs and their inits get moved together: ``results/TASK/runs/`` to
    ``results/choices/``); None if none has it, the caller then asks for ``--test-inits``.
    Inits planned again at the old path with other settings are not taken for the run's.
    """
    path = art.header.get("config", {}).get("test_inits")
    if not path:
        return None
    want = recorded_inits_hash(art, "test_inits")
    if want is None:  # no inputs entry for that path (a hand-edited header): the path alone
        return Path(path) if Path(path).exists() else None
    if _content_hash(Path(path), "dex.inits") == want:
        return Path(path)
    # The run's folder and the two above it, absolute (a relative run path's parents stop at
    # "."), never the filesystem root.
    roots = [r for r in art.path.absolute().parents[:3] if r != r.parent]
    seen: set[Path] = set()
    for root in roots:
        for pattern in ("*.zarr", "*/*.zarr"):
            for candidate in sorted(root.glob(pattern)):
                if candidate not in seen and _content_hash(candidate, "dex.inits") == want:
                    return candidate
                seen.add(candidate)
    return None


def _content_hash(path: Path, schema: str) -> str | None:
    """The content hash in the header of ``path`` if it is a ``schema`` artifact, read from its
    ``zarr.json`` alone (no recovery of leftovers, no array access: the inits found are read
    and checked in full where they are used)."""
    import json

    try:
        header = json.loads((path / "zarr.json").read_text())["attributes"]["dex"]
        return header["content_hash"] if header.get("schema") == schema else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
