"""pybullet, imported once without the build-time banner it prints on import.

The banner goes straight to the C-level stderr, where it would sit in front of a stage's
one-line error or mix with its progress; every dex module imports pybullet through here::

    from stages.sim.bullet import p

pybullet's warnings about a URDF ("No inertial data for link ...") go to the C-level stdout,
which is a stage's own output (``wrote ...``) that scripts read: `stdout_to_stderr` sends them
to stderr while a URDF loads.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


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


@contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Within the block, what C code writes to stdout (fd 1) goes to stderr (fd 2)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real stdout: nothing to keep clean
        yield
        return
    os.dup2(2, 1)
    try:
        yield
    finally:
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
