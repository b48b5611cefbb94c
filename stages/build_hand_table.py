"""Compute the hand table f(w) -> {B_i1..B_i4}: four Allegro grasp shapes per two-finger width bin.

Example:

    dex build-hand-table --out data/hand_table.zarr --bins 8 --max-width 0.10 --overwrite

For each of `--bins` equal width bins over [0, `--max-width`] and each hand type (power wrap,
pinch, tripod, hook; see `stages.grasping.hand_map`), fits the 16 hand joints B and the palm
pose in the two-finger gripper frame with L-BFGS on pytorch-kinematics forward kinematics (about
80 s for 8 bins on one core): the
type's opposing contacts on the jaws at +-w/2 of the closing axis around the grasp centre, the
palm behind the centre, no finger inside the jaws' gap, in another finger or in the palm, joints
inside their limits. Deterministic. Writes a `dex.hand_table` artifact (`width_m`, `hand_qpos`,
`palm_in_gripper`, plus `fit_error_m`, each entry's worst residual). The committed
`data/hand_table.zarr` is this stage's output with the defaults; it is plain arrays and may be
edited by hand (see `stages.grasping.hand_map`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import ConfigError, OutputExistsError, check_finite_fields
from stages.grasping.hand_map import DEFAULT_TABLE_PATH, FIT_TOLERANCE_M, HandType


@dataclass
class BuildHandTableConfig:
    out: Path = DEFAULT_TABLE_PATH  # the dex.hand_table artifact to write
    bins: int = 8  # width bins n
    max_width_m: float = 0.10  # the bins cover [0, max_width_m] (AnyGrasp's widest opening)
    iterations: int = 300  # L-BFGS iterations per stage of each entry's fit
    overwrite: bool = False  # replace an existing table

    def __post_init__(self) -> None:
        check_finite_fields(self)
        if self.bins < 1:
            raise ConfigError(f"--bins must be at least 1, got {self.bins}")
        if not 0.0 < self.max_width_m <= 0.2:
            raise ConfigError(f"--max-width must be in (0, 0.2] m, got {self.max_width_m}")
        if self.iterations < 1:
            raise ConfigError(f"--iterations must be at least 1, got {self.iterations}")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: BuildHandTableConfig) -> Path:
    import torch

    from stages.core.artifacts import ArtifactWriter
    from stages.grasping.hand_map import default_widths, fit_hand_table

    # The fit is many small batched ops: threads cost more than they give.
    torch.set_num_threads(1)
    table = fit_hand_table(default_widths(cfg.bins, cfg.max_width_m), iterations=cfg.iterations)
    with ArtifactWriter(cfg.out, schema="dex.hand_table", stage="build-hand-table", config=cfg,
                        overwrite=cfg.overwrite) as w:
        w.array("width_m", table.width_m, dims=("bin",))
        w.array("hand_qpos", table.hand_qpos, dims=("bin", "hand_type", "joint"))
        w.array("palm_in_gripper", table.palm_in_gripper, dims=("bin", "hand_type", "row", "col"))
        w.array("fit_error_m", table.fit_error_m, dims=("bin", "hand_type"))
        w.meta.update({
            "hand_types": [t.name.lower() for t in HandType],
            "palm_frame": "palm_center",
            "gripper_frame": "x approach, y closing axis (jaws at +-w/2), z height; origin t",
            "fit_tolerance_m": FIT_TOLERANCE_M,
        })
    usable = table.usable
    worst = 1000 * table.fit_error_m.max(axis=0)
    typer.echo(
        f"wrote {cfg.out}: {cfg.bins} width bins x {len(HandType)} hand types, "
        f"{int(usable.sum())}/{usable.size} entries within {1000 * FIT_TOLERANCE_M:.0f} mm; "
        "worst fit error "
        + ", ".join(f"{t.name.lower()} {e:.1f} mm" for t, e in zip(HandType, worst, strict=True))
    )
    return cfg.out


def cli(
    out: Annotated[Path, typer.Option(help="dex.hand_table artifact to write.")] = DEFAULT_TABLE_PATH,
    bins: Annotated[int, typer.Option(help="Number of width bins n.")] = 8,
    max_width: Annotated[float, typer.Option(help="Widest two-finger width covered, metres.")] = 0.10,
    iterations: Annotated[int, typer.Option(help="L-BFGS iterations per fit stage.")] = 300,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing table.")] = False,
) -> None:
    run(BuildHandTableConfig(out, bins, max_width, iterations, overwrite))
