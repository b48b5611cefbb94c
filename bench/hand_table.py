"""The shipped hand table's fit: each entry's fingertip-to-jaw error, and the counts the README cites.

    .venv/bin/python bench/hand_table.py [--table data/hand_table.zarr]

Reads the `dex build-hand-table` artifact (no rebuild) and prints, per width bin and hand type,
`fit_error_m` (how far the opposing fingertips end from the two-finger gripper's jaws, mm), then
how many of the entries are within 0.3 mm and within the stage's usable tolerance.
"""

from __future__ import annotations

import argparse

from stages.core.artifacts import read_artifact
from stages.grasping.hand_map import FIT_TOLERANCE_M, HandType


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", default="data/hand_table.zarr")
    args = parser.parse_args()
    art = read_artifact(args.table, "dex.hand_table")
    error = art.load("fit_error_m")
    widths = art.load("width_m")
    print(f"{'width m':>8s} " + " ".join(f"{t.name.lower():>8s}" for t in HandType) + "   (fit error, mm)")
    for w, row in zip(widths, error, strict=True):
        print(f"{float(w):8.3f} " + " ".join(f"{1000 * e:8.2f}" for e in row))
    n = error.size
    print(f"{int((error <= 3e-4).sum())}/{n} entries within 0.3 mm; {int((error <= FIT_TOLERANCE_M).sum())}/{n} "
          f"within the usable tolerance {1000 * FIT_TOLERANCE_M:.0f} mm; worst {1000 * error.max():.2f} mm")


if __name__ == "__main__":
    main()
