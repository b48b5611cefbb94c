"""The xArm6 + Allegro model without a simulator: names, limits, imagined points, batched FK.

Everything here reads ``data/robots/xarm6_allegro.urdf`` and nothing else, so grasp mapping and IK
can run without pybullet (importing pybullet prints to stdout and needs a physics client).
Poses are in the *robot base frame*: the frame of the URDF root ``link_base``.

Example:
    >>> kin = HandArmKinematics()
    >>> q = torch.zeros(4, 22, dtype=torch.float64)
    >>> kin.frames(q, ["palm_center"])["palm_center"].shape
    torch.Size([4, 4, 4])
    >>> kin.imagined_points(q).shape
    torch.Size([4, 96, 3])
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytorch_kinematics as pk
import torch

from stages.core.errors import SimulationError

ROBOT_URDF = Path(__file__).resolve().parents[3] / "data" / "robots" / "xarm6_allegro.urdf"

ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 7))
FINGERS: tuple[str, ...] = ("ff", "mf", "rf", "th")
HAND_JOINT_NAMES: tuple[str, ...] = tuple(f"{f}_j{i}" for f in FINGERS for i in range(4))
JOINT_NAMES: tuple[str, ...] = ARM_JOINT_NAMES + HAND_JOINT_NAMES

# xArm6 limits as pybullet_data ships them; Allegro limits from the published hand model.
ARM_LOWER = np.array([-2 * np.pi, -2.059, -3.927, -2 * np.pi, -1.69297, -2 * np.pi])
ARM_UPPER = np.array([2 * np.pi, 2.0944, 0.19198, 2 * np.pi, np.pi, 2 * np.pi])
_FINGER_LOWER = [-0.47, -0.196, -0.174, -0.227]
_FINGER_UPPER = [0.47, 1.61, 1.709, 1.618]
HAND_LOWER = np.array(_FINGER_LOWER * 3 + [0.263, -0.105, -0.189, -0.162])
HAND_UPPER = np.array(_FINGER_UPPER * 3 + [1.396, 1.163, 1.644, 1.719])
JOINT_LOWER = np.concatenate([ARM_LOWER, HAND_LOWER])
JOINT_UPPER = np.concatenate([ARM_UPPER, HAND_UPPER])

ARM_LINK_NAMES: tuple[str, ...] = (
    "link_base",
    "link1",
    "link2",
    "link3",
    "link4",
    "link5",
    "link6",
)
PALM_LINK = "palm"
PALM_CENTER_LINK = "palm_center"
TIP_LINK_NAMES: tuple[str, ...] = tuple(f"{f}_tip" for f in FINGERS)

# DexArt's 96 imagined hand points: 8 on each of the 12 moving finger phalanges. The finger base
# links are left out: they sit on the palm and barely move (abduction only).
IMAGINED_LINKS: tuple[str, ...] = tuple(
    f"{f}_{part}" for f in FINGERS for part in ("proximal", "medial", "distal")
)
POINTS_PER_LINK = 8


def _floats(text: str) -> np.ndarray:
    return np.array([float(x) for x in text.split()])


def _collision_points(link: ET.Element) -> np.ndarray:
    """8 deterministic points on a link's collision surface, in the link frame.

    A box link gives its 8 corners. A distal link (box plus capsule fingertip) gives points on the
    capsule, which is the part that touches objects: a ring of 4 where the cylinder meets the tip
    cap and a ring of 4 at the capsule centre, turned 45 degrees. Both rings lie above the distal
    box, so every point is on the outer surface of the union.
    """
    shapes = {}
    for collision in link.iter("collision"):
        origin = collision.find("origin")
        centre = _floats(origin.get("xyz", "0 0 0")) if origin is not None else np.zeros(3)
        geometry = collision.find("geometry")[0]
        shapes[geometry.tag] = (geometry, centre)
    if "capsule" in shapes:
        capsule, centre = shapes["capsule"]
        radius = float(capsule.get("radius"))
        half_length = float(capsule.get("length")) / 2
        angles = np.arange(4) * np.pi / 2
        rings = [(half_length, angles), (0.0, angles + np.pi / 4)]
        return np.array(
            [
                centre + [radius * np.cos(a), radius * np.sin(a), dz]
                for dz, ring in rings
                for a in ring
            ]
        )
    box, centre = shapes["box"]
    half = _floats(box.get("size")) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return centre + signs * half


def read_urdf(path: Path = ROBOT_URDF) -> ET.Element:
    """Parse a robot URDF, raising a ``SimulationError`` that names the file if it is missing."""
    if not path.is_file():
        raise SimulationError(
            f"robot URDF not found at {path}; it is part of the dex repository (data/robots/), "
            "restore it with git checkout"
        )
    return ET.parse(path).getroot()


@functools.cache
def imagined_points_local(path: Path = ROBOT_URDF) -> np.ndarray:
    """The imagined points of ``IMAGINED_LINKS`` in their link frames, shape (12, 8, 3), read-only."""
    links = {link.get("name"): link for link in read_urdf(path).iter("link")}
    points = np.stack([_collision_points(links[name]) for name in IMAGINED_LINKS])
    points.flags.writeable = False
    return points


def imagined_points_from_poses(link_poses: np.ndarray) -> np.ndarray:
    """Place the imagined points with the poses of ``IMAGINED_LINKS``.

    Args:
        link_poses: (..., 12, 4, 4) homogeneous poses of the imagined links, in ``IMAGINED_LINKS``
            order, in any frame.

    Returns:
        (..., 96, 3) points in the frame of ``link_poses``, link-major (8 per link).
    """
    rotation, translation = link_poses[..., :3, :3], link_poses[..., None, :3, 3]
    points = np.einsum("...lij,lpj->...lpi", rotation, imagined_points_local()) + translation
    return points.reshape(*points.shape[:-3], -1, 3)


def urdf_bytes_for_pk(path: Path = ROBOT_URDF) -> bytes:
    """The URDF as pytorch-kinematics accepts it: bytes (lxml refuses a ``str`` with an XML
    declaration) and without ``<transmission>`` blocks, which its parser rejects."""
    root = read_urdf(path)
    for transmission in root.findall("transmission"):
        root.remove(transmission)
    return ET.tostring(root)


class HandArmKinematics:
    """Batched forward kinematics of the xArm6 + Allegro on pytorch-kinematics.

    Joint vectors are (B, 22) in ``JOINT_NAMES`` order (arm, then ff, mf, rf, th); frames are
    returned in the robot base frame.

    Args:
        urdf_path: the composed robot URDF.
        dtype: floating type of the chain and of every result.
        device: torch device of the chain.
    """

    def __init__(
        self,
        urdf_path: Path = ROBOT_URDF,
        dtype: torch.dtype = torch.float64,
        device: str | torch.device = "cpu",
    ) -> None:
        self.chain = pk.build_chain_from_urdf(urdf_bytes_for_pk(urdf_path)).to(
            dtype=dtype, device=device
        )
        self.dtype, self.device = dtype, torch.device(device)
        pk_names = self.chain.get_joint_parameter_names()
        if sorted(pk_names) != sorted(JOINT_NAMES):
            raise SimulationError(
                f"{urdf_path} has movable joints {pk_names}; expected {list(JOINT_NAMES)}"
            )
        # pk orders joints by its tree traversal; this maps our order onto it.
        self._to_pk = torch.tensor([JOINT_NAMES.index(n) for n in pk_names], device=self.device)
        self._imagined_local = torch.tensor(
            imagined_points_local(urdf_path), dtype=dtype, device=self.device
        )

    def _check(self, q: torch.Tensor) -> torch.Tensor:
        if q.ndim != 2 or q.shape[1] != len(JOINT_NAMES):
            raise ValueError(f"q must be (B, {len(JOINT_NAMES)}), got {tuple(q.shape)}")
        return q.to(dtype=self.dtype, device=self.device)[:, self._to_pk]

    def frames(self, q: torch.Tensor, names: Sequence[str]) -> dict[str, torch.Tensor]:
        """Poses of the named links.

        Args:
            q: (B, 22) joint positions in ``JOINT_NAMES`` order, radians.
            names: link names, e.g. ``["palm_center", *TIP_LINK_NAMES]``.

        Returns:
            Link name to (B, 4, 4) homogeneous pose in the robot base frame.
        """
        th = self._check(q)
        unknown = sorted(set(names) - set(self.chain.get_frame_names(exclude_fixed=False)))
        if unknown:
            raise ValueError(f"unknown link(s) {unknown}")
        transforms = self.chain.forward_kinematics(th, self.chain.get_frame_indices(*names))
        return {name: transforms[name].get_matrix() for name in names}

    def imagined_points(self, q: torch.Tensor) -> torch.Tensor:
        """DexArt's imagined hand points.

        Args:
            q: (B, 22) joint positions in ``JOINT_NAMES`` order, radians.

        Returns:
            (B, 96, 3) points in the robot base frame, link-major in ``IMAGINED_LINKS`` order.
        """
        poses = self.frames(q, IMAGINED_LINKS)
        stacked = torch.stack([poses[name] for name in IMAGINED_LINKS], dim=1)  # (B, 12, 4, 4)
        points = (
            torch.einsum("blij,lpj->blpi", stacked[..., :3, :3], self._imagined_local)
            + stacked[:, :, None, :3, 3]
        )
        return points.reshape(q.shape[0], -1, 3)
