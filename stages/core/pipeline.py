"""pipeline.toml: DVC's stage model, a lock file, and a runner that reruns only stale stages.

A pipeline file::

    [pipeline]
    default_profile = "quick"          # profile used when none is named

    [params]                           # values stages refer to as ${params.name}
    tasks = ["laptop", "faucet"]
    seed = 0

    [profiles.quick]                   # overrides of [params]
    tasks = ["faucet"]

    [stages.objects]
    desc = "catalogue the object instances"
    foreach = "${params.tasks}"        # fan-out: one stage per item, named objects@faucet
    cmd = "dex objects --task ${item} --out out/${item}/objects.zarr"
    deps = []
    params = ["seed"]                  # values recorded in the lock; a change reruns the stage
    outs = ["out/${item}/objects.zarr"]

``matrix = {task = "${params.tasks}", seed = [0, 1]}`` fans out over every combination, with
``${item.task}`` and ``${item.seed}``. An item may be a table (``cells = [{task = "laptop", init =
"grasp"}, ...]``, used as ``${item.cell.task}``; its values name the stage, ``train@laptop-grasp-0``),
so a fan-out covers chosen combinations rather than a full product; an empty list gives no stage.
References nest, innermost first: ``${params.train_steps.${item.cell.task}}`` reads a per-task
table, and so may a ``params`` entry (``params = ["train_steps.${item.cell.task}"]``). A stage
depends on another when one of its deps is (or lies under) one of the other's outs.

``resources = {num_cpus = 2}`` is what one instance of the stage needs (default one CPU): the
Ray executor (`stages.core.ray_executor`) runs as many ready stages at once as the cluster's
CPUs hold; the local executor runs one stage at a time.

``pipeline.lock`` (JSON, beside the pipeline file) records for each stage that ran its command,
param values and the content hashes of its deps and outs. A stage runs again only when one of
those changed, an out is missing, or ``--force`` is given. Before a stage runs its old outs are
moved aside; they are restored if it fails, and deleted once it succeeds.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import os
import re
import shutil
import subprocess
import sys
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stages.core.errors import InputNotFoundError, PipelineError, StageFailedError, UnknownNameError
from stages.core.hashing import path_hash

log = logging.getLogger(__name__)

LOCK_VERSION = 1
TOP_LEVEL_FIELDS = ("pipeline", "params", "profiles", "stages")
PIPELINE_FIELDS = ("default_profile", "lock")
STAGE_FIELDS = ("cmd", "deps", "params", "outs", "desc", "foreach", "matrix", "resources")
RESOURCE_FIELDS = ("num_cpus", "num_gpus")
EXECUTORS = ("local", "ray")
# The innermost reference first, so ``${params.steps.${item.task}}`` looks up a table by an item.
_VAR = re.compile(r"\$\{([^${}]*)\}")
_MAX_NESTING = 8


@dataclass
class Stage:
    """One concrete (fanned-out) stage."""

    name: str  # "objects@faucet"
    group: str  # "objects"
    cmd: str
    deps: list[str]
    outs: list[str]
    params: dict[str, Any]  # recorded param values
    desc: str = ""
    upstream: set[str] = field(default_factory=set)
    resources: dict[str, float] = field(default_factory=lambda: {"num_cpus": 1.0})  # a Ray task's


@dataclass
class Pipeline:
    path: Path
    profile: str | None
    params: dict[str, Any]
    stages: dict[str, Stage]  # in topological order

    @property
    def root(self) -> Path:
        return self.path.parent

    @property
    def lock_path(self) -> Path:
        return self.root / "pipeline.lock"

    def downstream(self, names: set[str]) -> set[str]:
        """``names`` and every stage that depends on them, transitively."""
        out = set(names)
        for s in self.stages.values():  # topological order: upstream seen first
            if s.upstream & out:
                out.add(s.name)
        return out

    def select(self, name: str) -> set[str]:
        """Stages named ``name``, or all fan-outs of group ``name``."""
        found = {s.name for s in self.stages.values() if name in (s.name, s.group)}
        if not found:
            groups = sorted({s.group for s in self.stages.values()})
            raise UnknownNameError(f"unknown stage {name!r}; expected one of {', '.join(groups)}")
        return found


def _lookup(ctx: dict[str, Any], dotted: str, where: str) -> Any:
    value: Any = ctx
    for part in dotted.split("."):
        if not isinstance(value, dict) or part not in value:
            raise PipelineError(f"{where}: unknown variable ${{{dotted}}}")
        value = value[part]
    return value


def _fmt(value: Any) -> str:
    if isinstance(value, list | tuple):
        return " ".join(_fmt(v) for v in value)
    if isinstance(value, dict):  # a table item (a run cell): its values, as a stage-name suffix
        return "-".join(_fmt(v) for v in value.values())
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


def interpolate(value: Any, ctx: dict[str, Any], where: str) -> Any:
    """Replace ``${a.b}`` in strings (recursively in lists); a whole-string ref keeps its type."""
    if isinstance(value, list):
        return [interpolate(v, ctx, where) for v in value]
    if not isinstance(value, str):
        return value
    for _ in range(_MAX_NESTING):  # a param's value may itself refer to ${item} or other params
        whole = _VAR.fullmatch(value.strip())
        if whole:
            value = _lookup(ctx, whole.group(1).strip(), where)
        else:
            value = _VAR.sub(lambda m: _fmt(_lookup(ctx, m.group(1).strip(), where)), value)
        if not isinstance(value, str) or not _VAR.search(value):
            return value
    raise PipelineError(f"{where}: variables nest more than {_MAX_NESTING} deep (a cycle?)")


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _check_fields(table: Any, allowed: tuple[str, ...], where: str) -> None:
    if not isinstance(table, dict):
        raise PipelineError(f"{where} must be a table")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise PipelineError(
            f"{where}: unknown field {unknown[0]!r}; valid fields are {', '.join(allowed)}"
        )


def _norm(path: str) -> str:
    return os.path.normpath(path)


def _under(a: str, b: str) -> bool:
    """True if path ``a`` is ``b`` or lies inside it."""
    return a == b or a.startswith(b.rstrip(os.sep) + os.sep)


def load_pipeline(path: str | os.PathLike[str], profile: str | None = None) -> Pipeline:
    """Parse, expand and order a pipeline file; every problem is a one-line ``PipelineError``."""
    p = Path(path)
    if not p.is_file():
        raise InputNotFoundError(f"pipeline file {p} does not exist; pass the path to pipeline.toml")
    try:
        doc = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise PipelineError(f"{p}: TOML syntax error: {e}") from e
    _check_fields(doc, TOP_LEVEL_FIELDS, str(p))
    meta = doc.get("pipeline", {})
    _check_fields(meta, PIPELINE_FIELDS, f"{p} [pipeline]")
    profiles = doc.get("profiles", {})
    _check_fields(profiles, tuple(profiles), f"{p} [profiles]")
    profile = profile or meta.get("default_profile")
    params = doc.get("params", {})
    if profile is not None:
        if profile not in profiles:
            raise UnknownNameError(
                f"unknown profile {profile!r}; expected one of {', '.join(profiles) or '(none defined)'}"
            )
        params = _deep_merge(params, profiles[profile])
    raw_stages = doc.get("stages", {})
    if not raw_stages:
        raise PipelineError(f"{p}: no [stages.*] tables")

    stages: dict[str, Stage] = {}
    for group, spec in raw_stages.items():
        where = f"{p} [stages.{group}]"
        _check_fields(spec, STAGE_FIELDS, where)
        if "cmd" not in spec:
            raise PipelineError(f"{where}: missing field 'cmd'")
        if "foreach" in spec and "matrix" in spec:
            raise PipelineError(f"{where}: use either 'foreach' or 'matrix', not both")
        ctx: dict[str, Any] = {"params": params}
        items: list[tuple[str, Any]] = [("", None)]
        if "foreach" in spec:
            values = interpolate(spec["foreach"], ctx, where)
            if not isinstance(values, list):
                raise PipelineError(f"{where}: 'foreach' must give a list")
            items = [(_fmt(v), v) for v in values]
        elif "matrix" in spec:
            axes = {k: interpolate(v, ctx, where) for k, v in dict(spec["matrix"]).items()}
            for k, v in axes.items():
                if not isinstance(v, list):
                    raise PipelineError(f"{where}: matrix axis {k!r} must give a list")
            keys = list(axes)
            items = [
                ("-".join(_fmt(c) for c in combo), dict(zip(keys, combo, strict=True)))
                for combo in itertools.product(*(axes[k] for k in keys))
            ]
        for suffix, item in items:
            name = f"{group}@{suffix}" if suffix else group
            sctx = {"params": params, "item": item} if item is not None else ctx
            cmd = spec["cmd"]
            cmd = " && ".join(cmd) if isinstance(cmd, list) else cmd
            param_names = [str(interpolate(k, sctx, where)) for k in spec.get("params", [])]
            stages[name] = Stage(
                name=name,
                group=group,
                cmd=str(interpolate(cmd, sctx, where)),
                deps=[_norm(str(d)) for d in interpolate(list(spec.get("deps", [])), sctx, where)],
                outs=[_norm(str(o)) for o in interpolate(list(spec.get("outs", [])), sctx, where)],
                params={k: _lookup(params, k, where) for k in param_names},
                desc=str(interpolate(spec.get("desc", ""), sctx, where)),
                resources=_resources(spec.get("resources", {}), sctx, where),
            )

    producers: dict[str, str] = {}
    for s in stages.values():
        for o in s.outs:
            if o in producers:
                raise PipelineError(f"output {o} is written by both {producers[o]} and {s.name}")
            producers[o] = s.name
    for s in stages.values():
        for d in s.deps:
            s.upstream |= {
                prod for o, prod in producers.items() if prod != s.name and (_under(d, o) or _under(o, d))
            }
    return Pipeline(p, profile, params, _toposort(stages))


def _resources(table: Any, ctx: dict[str, Any], where: str) -> dict[str, float]:
    _check_fields(table, RESOURCE_FIELDS, f"{where} resources")
    out = {"num_cpus": 1.0}
    for key, raw in table.items():
        value = interpolate(raw, ctx, where)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                or value < 0 or (key == "num_cpus" and value == 0):
            raise PipelineError(f"{where}: resources.{key} must be a finite number "
                                f"{'> 0' if key == 'num_cpus' else '>= 0'}, got {value!r}")
        out[key] = float(value)
    return out


def _toposort(stages: dict[str, Stage]) -> dict[str, Stage]:
    order: dict[str, Stage] = {}
    state: dict[str, int] = {}  # 1 visiting, 2 done

    def visit(name: str, trail: list[str]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            cycle = trail[trail.index(name) :] + [name]
            raise PipelineError(f"dependency cycle: {' -> '.join(cycle)}")
        state[name] = 1
        for up in sorted(stages[name].upstream, key=list(stages).index):
            visit(up, trail + [name])
        state[name] = 2
        order[name] = stages[name]

    for name in stages:
        visit(name, [])
    return order


def read_lock(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise PipelineError(f"{path} is damaged ({e}); delete it to rerun every stage") from e
    if doc.get("version") != LOCK_VERSION:
        raise PipelineError(f"{path} has lock version {doc.get('version')}; delete it to rerun")
    return dict(doc.get("stages", {}))


def write_lock(path: Path, entries: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}")
    tmp.write_text(json.dumps({"version": LOCK_VERSION, "stages": entries}, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def why_stale(stage: Stage, entry: dict[str, Any] | None, root: Path) -> str | None:
    """The reason ``stage`` must run, or None when it is up to date."""
    if entry is None:
        return "never ran"
    if entry.get("cmd") != stage.cmd:
        return "command changed"
    if entry.get("params") != stage.params:
        changed = sorted(k for k in set(stage.params) | set(entry.get("params", {}))
                         if stage.params.get(k) != entry.get("params", {}).get(k))
        return f"params changed: {', '.join(changed)}"
    if sorted(entry.get("deps", {})) != sorted(stage.deps) or sorted(entry.get("outs", {})) != sorted(stage.outs):
        return "deps or outs changed"
    for d in stage.deps:
        if path_hash(root / d) != entry["deps"][d]:
            return f"dependency changed: {d}"
    for o in stage.outs:
        found = path_hash(root / o)
        if found is None:
            return f"output missing: {o}"
        if found != entry["outs"][o]:
            return f"output changed: {o}"
    return None


@dataclass
class RunReport:
    ran: list[str] = field(default_factory=list)
    up_to_date: list[str] = field(default_factory=list)
    would_run: list[tuple[str, str]] = field(default_factory=list)  # dry run: (stage, reason)


def stage_path() -> str:
    """PATH for stage commands, which call `dex`: this interpreter's bin dir (the venv) first."""
    return os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])


@dataclass(eq=False)
class _Done:
    returncode: int


class LocalExecutor:
    """Runs a submitted stage's command there and then, on this machine: one stage at a time."""

    def can_submit(self, n_running: int) -> bool:
        return n_running == 0

    def submit(self, stage: Stage, root: Path) -> _Done:
        env = dict(os.environ, PATH=stage_path())
        return _Done(subprocess.run(stage.cmd, shell=True, cwd=root, env=env).returncode)

    def wait_one(self, handles: list[Any]) -> tuple[Any, int]:
        return handles[0], handles[0].returncode

    def cancel(self, handle: Any) -> None:
        pass

    def close(self) -> None:
        pass


def make_executor(name: str, **options: Any) -> Any:
    """The executor called ``name`` (`EXECUTORS`); ``options`` go to the Ray executor."""
    if name == "local":
        return LocalExecutor()
    if name == "ray":
        from stages.core.ray_executor import RayExecutor

        return RayExecutor(**options)
    raise UnknownNameError(f"unknown executor {name!r}; expected one of {', '.join(EXECUTORS)}")


def run_pipeline(
    pipeline: Pipeline,
    only: str | None = None,
    from_stage: str | None = None,
    force: bool = False,
    dry_run: bool = False,
    echo: Any = print,
    executor: Any = None,
) -> RunReport:
    """Run the stale stages of ``pipeline`` in dependency order.

    A stage is submitted to ``executor`` once every selected stage upstream of it has finished
    (ran or was up to date) and it is stale. The local executor (the default) runs it there and
    then, so stages run one at a time in the file's dependency order; the Ray executor runs
    every ready stage at once, as far as the cluster's resources go. After a failure nothing
    more is submitted, the stages in flight finish (their results recorded), the failed stage's
    previous outputs come back, and its error is raised.

    Args:
        only: run only this stage (or fan-out group).
        from_stage: run this stage and everything downstream of it.
        force: run the selected stages even if up to date.
        dry_run: report what would run and why; run nothing.
        echo: where progress lines go.
        executor: a `LocalExecutor` (default) or `stages.core.ray_executor.RayExecutor`.
    """
    selected = set(pipeline.stages)
    if only:
        selected = pipeline.select(only)
    if from_stage:
        selected &= pipeline.downstream(pipeline.select(from_stage))
    root = pipeline.root
    lock = read_lock(pipeline.lock_path)
    report = RunReport()
    if dry_run:
        pending: set[str] = set()  # stages that would run (their outs would change)
        for stage in pipeline.stages.values():
            if stage.name not in selected:
                continue
            reason = "forced" if force else why_stale(stage, lock.get(stage.name), root)
            if reason is None and stage.upstream & pending:
                reason = "an upstream stage will run"
            if reason is None:
                report.up_to_date.append(stage.name)
                continue
            pending.add(stage.name)
            report.would_run.append((stage.name, reason))
            echo(f"would run {stage.name} ({reason}): {stage.cmd}")
        return report

    executor = executor or LocalExecutor()
    finished: set[str] = set()
    running: dict[Any, tuple[Stage, list[tuple[Path, Path]]]] = {}
    failure: Exception | None = None
    todo = [s for s in pipeline.stages.values() if s.name in selected]  # topological order
    try:
        while todo or running:
            progressed = True
            while failure is None and progressed:  # submit what is ready; up-to-date ones unblock more
                progressed = False
                for stage in list(todo):
                    if not executor.can_submit(len(running)):
                        break
                    if (stage.upstream & selected) - finished:
                        continue
                    todo.remove(stage)
                    progressed = True
                    reason = "forced" if force else why_stale(stage, lock.get(stage.name), root)
                    if reason is None:
                        report.up_to_date.append(stage.name)
                        finished.add(stage.name)
                        continue
                    missing = [d for d in stage.deps if not (root / d).exists()]
                    if missing:
                        failure = InputNotFoundError(f"stage {stage.name}: dependency {missing[0]} "
                                                     "does not exist and no stage writes it")
                        break
                    echo(f"running {stage.name} ({reason}): {stage.cmd}")
                    backups = _set_aside(stage, root)
                    try:
                        handle = executor.submit(stage, root)
                    except BaseException:
                        _restore(backups)
                        raise
                    running[handle] = (stage, backups)
            if not running:
                break
            handle, returncode = executor.wait_one(list(running))
            stage, backups = running.pop(handle)
            try:
                _check_outputs(stage, root, returncode, backups)
            except StageFailedError as e:
                failure = failure or e
                continue
            lock[stage.name] = {
                "cmd": stage.cmd,
                "params": stage.params,
                "deps": {d: path_hash(root / d) for d in stage.deps},
                "outs": {o: path_hash(root / o) for o in stage.outs},
            }
            write_lock(pipeline.lock_path, lock)
            report.ran.append(stage.name)
            finished.add(stage.name)
    except BaseException:  # interrupted (Ctrl-C): every stage in flight gets its previous outputs
        for handle, (_, backups) in running.items():
            executor.cancel(handle)
            _restore(backups)
        raise
    if failure is not None:
        raise failure
    return report


def _set_aside(stage: Stage, root: Path) -> list[tuple[Path, Path]]:
    """Move ``stage``'s existing outputs aside (restored by `_restore` if it fails)."""
    backups: list[tuple[Path, Path]] = []
    for o in stage.outs:
        out = root / o
        if out.exists():
            bak = out.parent / f".{out.name}.prev-{uuid.uuid4().hex[:8]}"
            os.replace(out, bak)
            backups.append((out, bak))
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
    return backups


def _restore(backups: list[tuple[Path, Path]]) -> None:
    for out, bak in backups:
        if out.is_dir():
            shutil.rmtree(out)
        elif out.exists():
            out.unlink()
        os.replace(bak, out)


def _check_outputs(stage: Stage, root: Path, returncode: int, backups: list[tuple[Path, Path]]) -> None:
    """A finished command: its previous outputs come back unless it exited 0 and wrote every out."""
    if returncode != 0:
        _restore(backups)
        raise StageFailedError(
            f"stage {stage.name} failed: `{stage.cmd}` exited with status {returncode}"
        )
    not_written = [o for o in stage.outs if not (root / o).exists()]
    if not_written:  # a stage that does not write its outs failed: the old ones come back
        _restore(backups)
        raise StageFailedError(
            f"stage {stage.name}: `{stage.cmd}` exited 0 but did not write {not_written[0]}; "
            "the previous outputs are kept"
        )
    for _, bak in backups:
        shutil.rmtree(bak) if bak.is_dir() else bak.unlink()