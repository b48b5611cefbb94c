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
from contextlib import AbstractContextManager, contextmanager

import numpy as np

_LIBC = ctypes.CDLL(None)  # for fflush: C's stdio buffers, not Python's


@contextmanager
def _fds_to(target: int, fds: tuple[int, ...]) -> Iterator[None]:
    """Within the block, what C code writes to ``fds`` goes to the file descriptor ``target``."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = {fd: os.dup(fd) for fd in fds}
    except (OSError, ValueError):  # no real stdio (some embedded runners): leave it as is
        yield
        return
    try:
        for fd in fds:
            os.dup2(target, fd)
        yield
    finally:
        _LIBC.fflush(None)  # what is still in C's stdio buffers goes to ``target``
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)


def _import_quietly():
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        with _fds_to(devnull, (1, 2)):
            import pybullet
    finally:
        os.close(devnull)
    return pybullet


p = _import_quietly()


def rotation_matrix(quaternion) -> np.ndarray:
    """(3, 3) rotation of a pybullet quaternion (x, y, z, w)."""
    return np.asarray(p.getMatrixFromQuaternion(list(quaternion))).reshape(3, 3)


@contextmanager
def silenced() -> Iterator[None]:
    """Within the block, what C code writes to stdout and stderr is dropped (V-HACD's progress)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        with _fds_to(devnull, (1, 2)):
            yield
    finally:
        os.close(devnull)


def stdout_to_stderr() -> AbstractContextManager[None]:
    """Within the block (``with stdout_to_stderr():``), what C code writes to stdout (fd 1)
    goes to stderr (fd 2)."""
    return _fds_to(2, (1,))
