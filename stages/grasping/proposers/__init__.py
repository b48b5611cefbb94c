"""Two-finger grasp proposers, chosen by name.

Every backend turns one :class:`GraspScene` (an initial-camera cloud with its functional part
marked) into a :class:`~stages.grasping.grasp_array.GraspSet` in the robot base frame, sorted by
score, non-maximum suppressed and cut to ``max_grasps``. Backends register with
:func:`register_proposer`; a backend whose dependencies are missing still registers and raises a
one-line ``DexError`` saying what to install when it is built.

Example:
    >>> proposer = get_proposer("antipodal")
    >>> grasps = proposer.propose(scene, max_grasps=50, seed=0)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from stages.core.artifacts import Artifact, read_artifact
from stages.core.errors import (
    ConfigError,
    CorruptArtifactError,
    NotSegmentedError,
    UnknownNameError,
)
from stages.grasping.grasp_array import GraspSet


@dataclass(frozen=True)
class GraspScene:
    """What a proposer sees of one scene; every pose and point is in the robot base frame.

    Attributes:
        points: (N, 3) the initial camera's valid points.
        functional_mask: (N,) True on the functional part (``dex segment``'s output).
        camera_pose: (4, 4) ``T_robot_cam`` of the initial camera (OpenCV optical frame).
        camera_K: (3, 3) its intrinsics.
        image_size: (width, height) of its image in pixels.
    """

    points: NDArray[np.float64]
    functional_mask: NDArray[np.bool_]
    camera_pose: NDArray[np.float64]
    camera_K: NDArray[np.float64]
    image_size: tuple[int, int]

    @property
    def functional_part(self) -> NDArray[np.float64]:
        """(F, 3) the points of the functional part."""
        return self.points[self.functional_mask]

    def points_in_camera(self) -> NDArray[np.float64]:
        """(N, 3) the points in the camera's optical frame."""
        R, t = self.camera_pose[:3, :3], self.camera_pose[:3, 3]
        return (self.points - t) @ R


def read_grasp_scenes(path: str | os.PathLike[str]) -> tuple[Artifact, list[GraspScene]]:
    """Open a segmented ``dex.scenes`` artifact and unpack each scene's valid points.

    Raises:
        NotSegmentedError: the scenes have no ``functional_mask`` (not segmented yet).
    """
    art = read_artifact(path, "dex.scenes")
    if "functional_mask" not in art:
        raise NotSegmentedError(
            f"{art.path} has no functional_mask; segment it first with "
            f"`dex segment {art.path} --model MODEL` (or `--oracle-seg` for ground truth)"
        )
    points, valid, mask = art.load("points"), art.load("valid"), art.load("functional_mask")
    if mask.shape != valid.shape or mask.dtype != np.bool_:
        raise CorruptArtifactError(
            f"{art.path}: functional_mask is {mask.dtype} {mask.shape}, expected bool "
            f"{valid.shape}; re-run `dex segment`"
        )
    poses, Ks, sizes = art.load("camera_pose"), art.load("camera_K"), art.load("image_size")
    scenes = [
        GraspScene(points[i][valid[i]].astype(np.float64), mask[i][valid[i]], poses[i], Ks[i],
                   (int(sizes[i][0]), int(sizes[i][1])))
        for i in range(len(points))
    ]
    return art, scenes


class GraspProposer(Protocol):
    """A two-finger grasp proposer backend."""

    name: str

    def propose(self, scene: GraspScene, max_grasps: int, seed: int) -> GraspSet:
        """Grasps on ``scene``'s functional part: robot base frame, best first, NMS'd."""
        ...


_REGISTRY: dict[str, Callable[[], GraspProposer]] = {}


def register_proposer(name: str) -> Callable[[Callable[[], GraspProposer]], Callable[[], GraspProposer]]:
    """Class decorator: make ``get_proposer(name)`` build the decorated backend."""

    def register(factory: Callable[[], GraspProposer]) -> Callable[[], GraspProposer]:
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise ValueError(f"grasp proposer {name!r} registered twice")
        _REGISTRY[name] = factory
        return factory

    return register


DEFAULT_PROPOSER = "antipodal"
DEFAULT_CONTACTS = 128  # the antipodal backend's first contacts on the functional part


def proposer_names() -> tuple[str, ...]:
    """The registered backend names, the default first."""
    return (DEFAULT_PROPOSER, *sorted(set(_REGISTRY) - {DEFAULT_PROPOSER}))


def check_proposer(name: str) -> str:
    """Return ``name`` if it is a registered backend, else raise an error listing them."""
    if name not in _REGISTRY:
        raise UnknownNameError(
            f"unknown grasp proposer {name!r}; expected one of {', '.join(proposer_names())}"
        )
    return name


def check_contacts(name: str, contacts: int | None) -> int | None:
    """Return ``contacts`` if backend ``name`` takes it (the antipodal sampler's first contacts,
    at least 1), else raise an error naming the option; None (the backend's default) passes."""
    check_proposer(name)
    if contacts is None:
        return None
    if name != "antipodal":
        raise ConfigError(f"--contacts sets the antipodal proposer's first contacts; leave it "
                          f"out with --proposer {name}")
    if contacts < 1:
        raise ConfigError(f"--contacts must be at least 1, got {contacts}")
    return contacts


def get_proposer(name: str, contacts: int | None = None) -> GraspProposer:
    """Build the backend ``name`` with its default settings; ``contacts`` (antipodal only)
    replaces how many first contacts it samples on the functional part."""
    if check_contacts(name, contacts) is None:
        return _REGISTRY[name]()
    from stages.grasping.proposers.antipodal import AntipodalConfig

    return _REGISTRY[name](AntipodalConfig(num_contacts=contacts))  # type: ignore[call-arg]


def finish(grasps: GraspSet, max_grasps: int) -> GraspSet:
    """What every backend hands back: best first, non-maximum suppressed, at most ``max_grasps``."""
    return grasps.nms()[:max_grasps]


# The backends register themselves; the optional ones import their heavy dependencies only when
# they are built.
from stages.grasping.proposers import antipodal, anygrasp, contact_graspnet  # noqa: E402, F401
