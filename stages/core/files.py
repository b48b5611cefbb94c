"""Plain output files (pictures, reports) written atomically, as artifacts are."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def write_file_atomically(out: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` into a hidden sibling of ``out`` with the same suffix (so savers that go by
    the suffix pick the format), then one rename onto ``out``; a failure leaves ``out`` as it was."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.partial{out.suffix}")
    try:
        write(tmp)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
