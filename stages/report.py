"""Report training runs: test success against env steps per task and init mode, and a table beside the paper's.

Example:

    dex report runs/*.zarr --out report/
    dex report runs/*.zarr evals/*.zarr --out report/      # with dex evaluate results

Reads `dex.run` artifacts (and, optionally, `dex.eval` artifacts of them) and writes:

- `report/curves.png`: one panel per task, test success rate (fixed test episodes,
  deterministic policy) against env steps, one line per init mode: the mean over seeds with a
  band from the lowest to the highest seed.
- `report/report.md`: per task and init mode, the seeds, env steps, final test success (mean ±
  std over seeds) and success at the paper's learning-efficiency points (laptop and toilet at
  0.1 M, bucket and faucet at 0.4 M steps: the first curve point at or after them), wall time
  and env steps/s of each run, the `dex evaluate` success where given, beside the paper's
  numbers (its Table I and learning-efficiency claims); a cell of one seed gives its value
  alone. Below the table, what the runs cost: their env steps and training wall time summed.

Runs of one task and init mode that differ in a setting, or that start from different grasp
priors (train inits with different content hashes), are separate cells, labelled with what
differs (``grasp [log_std_init=-1.0]``, ``grasp [prior=58f7172d4c33]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from stages.core.errors import ConfigError, InputNotFoundError, check_finite_fields
from stages.core.files import write_file_atomically

# The paper's reported numbers (success %, test objects; dexart-benchmark.md), for the table.
PAPER_FINAL = {  # (task, init mode) -> final success %
    ("bucket", "grasp"): 94.17, ("laptop", "grasp"): 90.0, ("faucet", "grasp"): 73.33,
    ("toilet", "grasp"): 87.88,
    ("bucket", "fixed"): 79.17, ("laptop", "fixed"): 66.67, ("faucet", "fixed"): 60.0,
    ("toilet", "fixed"): 58.57,
    ("bucket", "mgp"): 87.26, ("laptop", "mgp"): 79.33,
    ("bucket", "mgpr"): 89.02, ("laptop", "mgpr"): 87.33,
}
# The paper's learning-efficiency points: (env steps, success % with the grasp prior).
PAPER_EFFICIENCY = {"laptop": (100_000, 65.0), "toilet": (100_000, 62.0), "bucket": (400_000, 75.0),
                    "faucet": (400_000, None)}
MODE_ORDER = ("fixed", "mgp", "mgpr", "grasp")
MODE_COLOURS = {"fixed": "tab:gray", "mgp": "tab:blue", "mgpr": "tab:purple", "grasp": "tab:orange"}


@dataclass
class ReportConfig:
    inputs: list[Path] = field(default_factory=list)  # dex.run (and dex.eval) artifacts
    out: Path = Path("report")
    overwrite: bool = False

    def __post_init__(self) -> None:
        check_finite_fields(self)
        from stages.core.errors import OutputExistsError

        if (self.out / "report.md").exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} holds a report; pass --overwrite to replace it")
        if not self.inputs:
            raise ConfigError("pass at least one dex.run artifact (dex train --out RUN.zarr)")
        for p in self.inputs:
            if not p.exists():
                raise InputNotFoundError(f"{p} does not exist; check the path")


@dataclass
class _Run:
    path: Path
    task: str
    mode: str
    seed: int
    steps: np.ndarray  # curve steps
    success: np.ndarray  # curve success
    wall_s: float
    rate: float
    complete: bool
    split: str = "test"
    settings: dict | None = None
    variant: str = ""  # the settings in which this run differs from others of the report
    prior: str | None = None  # content hash of the train inits a grasp-based run started from
    evaluation: float | None = None
    evaluation_big: float | None = None  # dex evaluate --workspace big (the 16x area)


def _load(cfg: ReportConfig) -> list[_Run]:
    from stages.core.artifacts import read_artifact
    from stages.rl.runs import read_run, recorded_inits_hash

    runs: dict[str, _Run] = {}
    evals = []
    for path in cfg.inputs:
        art = read_artifact(path, ("dex.run", "dex.eval"))
        if art.schema == "dex.eval":
            start, stop = art.meta.get("episode_range", (0, None))
            if start != 0 or stop not in (None, art.meta.get("episodes_total")):
                raise ConfigError(f"{path} holds episodes {start}..{stop - 1} of "
                                  f"{art.meta['episodes_total']} only; join the shards with "
                                  "`dex evaluate --merge` and report the merged evaluation")
            evals.append(art)
            continue
        state, art = read_run(path)
        m = state.meta
        prior = None if m["init_mode"] == "fixed" else recorded_inits_hash(art, "inits")
        rates = [t["steps_per_s"] for t in state.timing if np.isfinite(t["steps_per_s"])]
        runs[art.header["content_hash"]] = _Run(
            path, m["task"], m["init_mode"], int(m["seed"]),
            np.array([p["step"] for p in state.curve]), state.curve_array("success"),
            float(art.header.get("provenance", {}).get("wall_s", float("nan"))),
            float(np.median(rates)) if rates else float("nan"), bool(m["complete"]),
            m.get("eval", {}).get("split", "test"), dict(m.get("settings", {})), prior=prior)
    for ev in evals:
        # A merged evaluation's inputs are its shards; the run is named in its meta.
        run_hash = ev.meta.get("run_hash") or next(
            (i["content_hash"] for i in ev.header["inputs"] if i["schema"] == "dex.run"), None)
        if run_hash in runs and ev.meta.get("split") == "test":
            if ev.meta.get("workspace") == "normal":
                runs[run_hash].evaluation = float(ev.meta["success"])
            elif ev.meta.get("workspace") == "big":
                runs[run_hash].evaluation_big = float(ev.meta["success"])
    if not runs:
        raise ConfigError("no dex.run artifact among the inputs; pass the runs of dex train")
    return _with_variants(list(runs.values()))


def _with_variants(runs: list[_Run]) -> list[_Run]:
    """The runs with their variant labels, sorted as the report lists them.

    A variant is what a run's settings differ in from the other runs of its task, read as it
    trained (a setting added after a run was stored reads as its "absent" value), and, for the
    runs that start from a grasp prior, the prior itself (its train inits' content hash) where
    those runs started from more than one: seeds from two priors are two cells, not one band.
    So is the budget (the run's last curve step) where the task's runs have more than one: a
    run continued to 200 k steps is not averaged with 100 k ones as their "final" success.
    """
    from stages.rl.config import RLSettings

    for task in {r.task for r in runs}:
        of_task = [r for r in runs if r.task == task]
        for r in of_task:
            r.settings = RLSettings.from_dict(r.settings).to_dict() if r.settings else {}
        keys = sorted({k for r in of_task for k in r.settings})
        differing = [k for k in keys if len({repr(r.settings.get(k)) for r in of_task}) > 1]
        priors = {r.prior for r in of_task if r.prior is not None}
        budgets = {int(r.steps[-1]) for r in of_task}
        for r in of_task:
            labels = [f"{k}={r.settings.get(k)}" for k in differing]
            if len(priors) > 1 and r.prior is not None:
                labels.append(f"prior={r.prior.removeprefix('sha256:')[:12]}")
            if len(budgets) > 1:
                labels.append(f"steps={int(r.steps[-1]) / 1e3:g}k")
            r.variant = ", ".join(labels)
    return sorted(runs, key=lambda r: (r.task, MODE_ORDER.index(r.mode), r.variant, r.seed))


def _cells(runs: list[_Run], task: str) -> list[tuple[str, list[_Run]]]:
    """(label, runs) per init mode and settings variant of ``task``, in the paper's order."""
    cells: dict[tuple[int, str], list[_Run]] = {}
    for r in runs:
        if r.task == task:
            cells.setdefault((MODE_ORDER.index(r.mode), r.variant), []).append(r)
    return [(MODE_ORDER[m] + (f" [{v}]" if v else ""), group) for (m, v), group in sorted(cells.items())]


def _at(run: _Run, step: int) -> tuple[float, int] | None:
    """(success, step) at the first curve point at or after ``step`` (None: the run stopped short)."""
    hits = np.flatnonzero(run.steps >= step)
    return None if len(hits) == 0 else (float(run.success[hits[0]]), int(run.steps[hits[0]]))


def _plot(runs: list[_Run], out: Path) -> None:
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted({r.task for r in runs})
    labels: dict[str, list[tuple[str, list[_Run]]]] = {}
    for task in tasks:
        labels[task] = []
        for cell, group in _cells(runs, task):
            label = f"{cell} ({len(group)} seed{'s' if len(group) > 1 else ''})"
            if any(r.split != "test" for r in group):
                label += ", train objects"
            labels[task].append((textwrap.fill(label, 44), group))  # variant labels run long
    # A row of panels, and under each its legend in an axes of its own, as tall as the longest
    # legend needs: long variant labels cover neither the curves nor the next panel.
    legend_lines = max(sum(label.count("\n") + 1 for label, _ in cells) for cells in labels.values())
    legend_in = max(1.1, 0.16 * legend_lines + 0.3)
    fig, axes = plt.subplots(2, len(tasks), figsize=(max(5.5, 4.2 * len(tasks)), 3.4 + legend_in),
                             squeeze=False, gridspec_kw={"height_ratios": [3.0, 3.0 * legend_in / 2.9]})
    styles = ("-", "--", ":", "-.")
    for ax, key, task in zip(axes[0], axes[1], tasks, strict=True):
        seen: dict[str, int] = {}
        for label, group in labels[task]:
            mode = group[0].mode
            grid = np.unique(np.concatenate([r.steps for r in group]))
            curves = np.array([np.interp(grid, r.steps, r.success, right=np.nan) for r in group])
            mean = np.nanmean(curves, axis=0)
            # One colour per init mode in every panel; a mode's variants differ in line style.
            colour = MODE_COLOURS[mode]
            style = styles[seen.get(mode, 0) % len(styles)]
            seen[mode] = seen.get(mode, 0) + 1
            ax.plot(grid, 100 * mean, color=colour, linestyle=style, label=label)
            if len(group) > 1:
                ax.fill_between(grid, 100 * np.nanmin(curves, axis=0), 100 * np.nanmax(curves, axis=0),
                                color=colour, alpha=0.2, linewidth=0)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        key.axis("off")
        key.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="upper center", frameon=False)
    axes[0][0].set_ylabel("test success (%)")
    fig.suptitle("test success of the deterministic policy on fixed test episodes", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f}"


def _over_seeds(values: list[float]) -> str:
    """Success % of a cell's seeds: the one value, or mean ± std (population) over several."""
    if not values:
        return "–"
    if len(values) == 1:
        return _pct(values[0])
    return f"{100 * float(np.mean(values)):.1f} ± {100 * float(np.std(values)):.1f}"


def _table(runs: list[_Run]) -> str:
    lines = ["| task | init | seeds | env steps | final test success % (mean ± std) | "
             "success % at the paper's point | paper: final % | paper: at the point % | "
             "dex evaluate % (mean ± std) | 16x area: dex evaluate % | wall min per run | env steps/s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for task in sorted({r.task for r in runs}):
        for cell, group in _cells(runs, task):
            mode = group[0].mode
            point, paper_at = PAPER_EFFICIENCY[task]
            at = [_at(r, point) for r in group]
            at_text = ("–" if any(a is None for a in at) else
                       f"{_over_seeds([a[0] for a in at])} at "
                       f"{', '.join(sorted({f'{a[1] / 1e6:.2f}' for a in at}))} M")
            evals = [r.evaluation for r in group if r.evaluation is not None]
            evals_big = [r.evaluation_big for r in group if r.evaluation_big is not None]
            paper_point = f"{paper_at:.0f} at {point / 1e6:.1f} M" if (mode == "grasp" and paper_at) else "–"
            steps = sorted({int(r.steps[-1]) for r in group})
            lines.append(
                f"| {task} | {cell}{'' if all(r.split == 'test' for r in group) else ' (train objects)'} | {len(group)} | {', '.join(f'{s / 1e3:.0f} k' for s in steps)}"
                f"{'' if all(r.complete for r in group) else ' (unfinished)'} | "
                f"{_over_seeds([float(r.success[-1]) for r in group])} | {at_text} | "
                f"{PAPER_FINAL.get((task, mode), '–')} | {paper_point} | "
                f"{_over_seeds(evals)} | {_over_seeds(evals_big)} | "
                f"{', '.join(f'{r.wall_s / 60:.0f}' for r in group)} | "
                f"{', '.join(f'{r.rate:.0f}' for r in group)} |")
    return "\n".join(lines)


def _continued(runs: list[_Run]) -> set[int]:
    """The runs that a longer run of the report continues (`dex train --resume` on a copy with
    more --steps): same task, init mode, seed, prior and settings, and a curve that is the
    longer one's first points. Their steps and wall time are the longer run's first ones."""
    def lineage(r: _Run) -> tuple:
        return r.task, r.mode, r.seed, r.prior, repr(r.settings)

    def continues(q: _Run, r: _Run) -> bool:
        n = len(r.steps)
        return (len(q.steps) > n and lineage(q) == lineage(r) and np.array_equal(q.steps[:n], r.steps)
                and np.array_equal(q.success[:n], r.success))

    return {i for i, r in enumerate(runs) if any(continues(q, r) for q in runs if q is not r)}


def _totals(runs: list[_Run]) -> str:
    """What the report's runs cost: their env steps and training wall time, summed, a run that
    another continues counted once (in the longer run)."""
    continued = _continued(runs)
    counted = [r for i, r in enumerate(runs) if i not in continued]
    steps = sum(int(r.steps[-1]) for r in counted)
    walls = [r.wall_s for r in counted if np.isfinite(r.wall_s)]
    unknown = len(counted) - len(walls)
    return (f"{len(runs)} runs, {steps / 1e6:.2f} M env steps, {sum(walls) / 3600:.1f} h of "
            f"training wall time summed over the runs"
            + (f" ({unknown} without a recorded wall time)" if unknown else "")
            + (f" ({len(continued)} of them continued by a longer run here: counted once, in it)"
               if continued else "")
            + " (dex evaluate's time not included).")


def run(cfg: ReportConfig) -> Path:
    runs = _load(cfg)
    cfg.out.mkdir(parents=True, exist_ok=True)
    png, md = cfg.out / "curves.png", cfg.out / "report.md"
    write_file_atomically(png, lambda tmp: _plot(runs, tmp))
    text = ("# dex report\n\nTest success of each run's deterministic policy on its fixed test "
            "episodes (the curve's last point; `dex evaluate` where given). The paper's numbers "
            "are from its Table I and its learning-efficiency claims (DexArt's benchmark on "
            "PartNet-Mobility objects, not ours).\n\n" + _table(runs) + "\n\n"
            + _totals(runs) + "\n\nRuns:\n\n"
            + "\n".join(f"- `{r.path}`: {r.task} {r.mode} seed {r.seed}, {int(r.steps[-1])} steps"
                        for r in runs) + "\n\n![curves](curves.png)\n")
    write_file_atomically(md, lambda tmp: tmp.write_text(text))
    typer.echo(f"wrote {png} and {md}: {len(runs)} runs over "
               f"{len({(r.task, r.mode) for r in runs})} task/init cells")
    return cfg.out


def cli(
    inputs: Annotated[list[Path], typer.Argument(help="dex.run artifacts (and dex.eval ones).")],
    out: Annotated[Path, typer.Option(help="Folder for curves.png and report.md.")] = Path("report"),
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing report.")] = False,
) -> None:
    run(ReportConfig(inputs=list(inputs), out=out, overwrite=overwrite))
