"""pybullet, imported once without the build-time banner it prints on import.

The banner goes straight to the C-level stderr, where it would sit in front of a stage's
one-line error or mix with its progress; every dex module imports pybullet through here::

    from stages.sim.bullet import p
"""

from __future__ import annotations

import ctypes
import os
import sys


def _import_quietly():
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = {fd: os.dup(fd) for fd in (1, 2)}
    except (OSError, ValueError):  # no real stdio (some embedded runners): import as is
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        import pybullet

        ctypes.CDLL(None).fflush(None)  # anything still in C's stdio buffers goes to /dev/null
    finally:
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
    return pybullet


p = _import_quietly()
