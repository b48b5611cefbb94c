"""pybullet, imported once without the build-time banner it prints on import.

The banner goes straight to the C-level stdout, where it would corrupt the output of a stage
that prints a table or JSON; every dex module imports pybullet through here::

    from stages.sim.bullet import p
"""

from __future__ import annotations

import os
import sys


def _import_quietly():
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout (some embedded runners): import as is
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        import pybullet
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _import_quietly()
