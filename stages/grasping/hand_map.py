"""The map f(w) -> {B_i1, .., B_i4} from a two-finger grasp width to four Allegro hand grasps.

Frames:
    *gripper frame* -- the two-finger grasp's (graspnetAPI): x = approach, y = closing axis with
    the jaws at y = +-w/2, z = height axis, origin at the grasp centre t.
    *palm frame* -- the Allegro ``palm_center`` link (``PALM_CENTER_LINK``), the frame every
    ``palm_pose`` of dex names: 13.9 mm in front of the palm face, half-way up the palm; x out of
    the palm face, y toward the index finger, z along the fingers.

The table (``dex.hand_table``) holds, per width bin i and hand type j, the hand joints B_ij and the
palm frame in the gripper frame, so a two-finger grasp [R, t, w] maps to the dexterous grasp
palm_pose = [R, t] @ palm_in_gripper[i, j] with hand joints hand_qpos[i, j]. The paper designed its
four shapes by hand; :func:`fit_hand_table` computes them by optimising the hand's joints and its
palm pose so that each hand type's opposing contacts lie on the two jaws (see ``HAND_TYPES``).

The hand types (a jaw is the plane y = +w/2 or y = -w/2 of the gripper frame):
    POWER_WRAP (0): palm faces along the approach (palm x = gripper x), fingers across the closing
        axis toward +y (palm z = gripper y); index, middle and ring tips on the +y jaw, the thumb
        tip on the -y jaw; the palm is pulled onto the part's near face. A bar lies across the
        palm, along palm y (the bucket and faucet wraps).
    PINCH (1): palm as POWER_WRAP but held back: index tip on +y against the thumb on -y; middle
        and ring curled into the palm (the laptop and toilet "front pinch").
    TRIPOD (2): palm as PINCH; index and middle tips on +y against the thumb on -y; ring curled.
    HOOK (3): palm beside the part, its face on the -y jaw (palm x = gripper y), fingers along the
        approach (palm z = gripper x); index, middle and ring reach past the part and curl back
        so their tips press on the +y jaw; the thumb lies folded out of the way. Opposition is
        palm face against fingertips.
    FRONT_PINCH (4, ours, not one of the paper's four): palm as POWER_WRAP, its face on the
        part's near face but raised so that the knuckles are level with the +y jaw; index,
        middle and ring bent about 90 degrees at the knuckle reach in along the +y jaw (under a
        lid's free edge), the thumb on the -y jaw (on top). The lids' grasp of the scripted
        controllers (``stages.sim.tasks.scripted``), with the palm touching the part, which the
        laptop's "grasped" rule needs. The paper's four are the default types of
        ``map_to_hand_types``; this one is used where ``types`` names it.
    BACK_HOOK (5, ours): palm face on the -y jaw as HOOK's, but lying over the part (its centre
        at least 2 cm past the grasp centre along the approach) with the fingers pointing back
        against the approach; index, middle and ring reach past the part's near face and curl
        round it so their tips press on the +y jaw from below; the thumb folded. On a lid: the
        palm on its top face, the fingertips under its free edge. Used where ``types`` names it.

A fingertip's contact is its capsule surface: the tip link origin sits ``FINGERTIP_RADIUS_M``
outside the jaw. The two-finger grasp's y axis has no preferred sign but the hand has, so
:func:`canonical_grasp_frames` turns each grasp half a turn about its approach when needed so that
+y (the fingers' jaw) points down, or toward the robot when the closing axis is level: fingers
under a lid, thumb on top.

Editing the table: it is plain Zarr arrays. Open it with ``zarr.open_group(path, mode="r+")``
and write ``hand_qpos[i, j]`` (16 radians, ``HAND_JOINT_NAMES`` order), ``palm_in_gripper[i, j]``
(4x4, metres) and ``fit_error_m[i, j]`` (0 to use the entry, over ``FIT_TOLERANCE_M`` to switch it
off) for the entries to change. The header's content hash then no longer matches, which only
``Artifact.verify`` checks. To keep an edit through regeneration, change ``HAND_TYPES`` (contacts,
palm axes, nominal posture) and run ``dex build-hand-table`` again.

Example:
    >>> table = HandTable.read()  # data/hand_table.zarr
    >>> grasps = GraspSet.from_poses(np.eye(4)[None], width_m=[0.03], score=[1.0])
    >>> mapped = map_to_hand_types(grasps, table)  # each grasp -> its four dexterous grasps
    >>> mapped.palm_pose.shape
    (4, 4, 4)
    >>> cloud = np.random.default_rng(0).uniform(-0.1, 0.1, (100, 3)) + [0.5, 0.0, 0.1]
    >>> verdict = select_grasps(mapped, cloud, np.array([1.0, 0.0, 0.5]), 0.0, HandModel())
    >>> verdict.reject_reason.shape, verdict.chosen
    ((4,), -1)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError
from stages.grasping.collision import (
    FINGERTIP_RADIUS_M,
    CloudCollisionChecker,
    CollisionShape,
    HandModel,
    points_in_box,
    shape_bounding_radius,
    shape_lowest_z,
)
from stages.grasping.grasp_array import GraspSet
from stages.sim.robots.kinematics import FINGERS, HAND_LOWER, HAND_UPPER

log = logging.getLogger(__name__)

DEFAULT_TABLE_PATH = Path(__file__).resolve().parents[2] / "data" / "hand_table.zarr"

# The two-finger gripper's fingers reach this far either side of the grasp centre along the
# approach (graspnetAPI's default depth): the part fills the jaws' gap over |x| < depth.
JAW_DEPTH_M = 0.02
# Where the palm face lies in the palm frame: palm box front (x = 0.0111 in the Allegro palm
# frame) minus the palm-centre offset (0.025).
PALM_FACE_X_M = -0.0139
# The palm box in the palm frame (allegro-hand facts, shifted by the palm-centre offset).
_PALM_BOX_CENTRE = np.array([-0.0343, 0.0, 0.0])
_PALM_BOX_HALF = np.array([0.0204, 0.0565, 0.0475])
# Joint targets stay this far inside the limits, so position motors never press on the stops.
JOINT_MARGIN_RAD = 0.02
# A fitted entry is usable when its worst residual (a contact off its jaw or depth range, the hand
# inside the jaws' gap or inside itself) is at most this.
FIT_TOLERANCE_M = 0.003


class HandType(IntEnum):
    """The dexterous grasp shapes of every width bin (the ``hand_type`` axis): the paper's four, then ours."""

    POWER_WRAP = 0
    PINCH = 1
    TRIPOD = 2
    HOOK = 3
    FRONT_PINCH = 4
    BACK_HOOK = 5


# The paper's four shapes: the types every two-finger grasp maps to unless told otherwise.
PAPER_HAND_TYPES: tuple[HandType, ...] = (HandType.POWER_WRAP, HandType.PINCH, HandType.TRIPOD,
                                          HandType.HOOK)
HAND_TYPE_NAMES: tuple[str, ...] = tuple(t.name.lower() for t in HandType)
# The ``--hand-types`` default of the stages: the paper's four, comma-separated.
DEFAULT_HAND_TYPES = ",".join(t.name.lower() for t in PAPER_HAND_TYPES)


def split_hand_types(text: str) -> tuple[str, ...]:
    """The names of a comma-separated ``--hand-types`` value (checked by `hand_types_named`)."""
    return tuple(n.strip() for n in text.split(",") if n.strip())


def hand_types_named(names: tuple[str, ...] | list[str]) -> tuple[HandType, ...]:
    """The hand types of ``names`` (``HAND_TYPE_NAMES``), in the order given, each once."""
    unknown = [n for n in names if n not in HAND_TYPE_NAMES]
    if unknown or not names or len(set(names)) != len(names):
        raise ConfigError(f"hand types must be distinct names from {', '.join(HAND_TYPE_NAMES)}, "
                          f"got {', '.join(names) or 'none'}")
    return tuple(HandType[n.upper()] for n in names)


_TUCKED = (0.0, 1.45, 1.55, 1.4)  # a finger curled into the palm, out of the way


@dataclass(frozen=True)
class HandTypeSpec:
    """How one hand type grasps: which contacts oppose which, and how the palm sits.

    Attributes:
        plus_jaw: fingers whose tips touch the +y jaw.
        minus_jaw: fingers whose tips touch the -y jaw; empty when the palm face does.
        palm_axes: the palm frame's x, y and z axes (rows) in gripper coordinates, before the fit
            refines them.
        nominal_qpos: 16 joint angles the fit starts from and is pulled toward.
        idle_fingers: fingers not in contact, held near their nominal posture.
        palm_on_part: pull the palm face's centre onto the part's near face (x = -JAW_DEPTH_M)
            and, unless ``palm_free_height``, onto its middle (y = 0).
        palm_free_height: with ``palm_on_part``, the contacts alone set the palm's height along
            the closing axis.
        tip_depth_m: the range along the approach the contact tips must lie in: level with the
            grasp centre, or over the far half of the jaws for a wrap or hook round the part.
        palm_max_x_m: how far along the approach the palm centre may go (the palm stays behind).
        palm_min_x_m: how far along the approach the palm centre must go at least (BACK_HOOK's
            palm lies over the part).
        fixed_spread: hold every finger's spread joint (its first) at its nominal angle as firmly
            as an idle finger's joints: curled tight, fingers turned toward each other touch in
            pybullet's boxes where the fit's spheres leave a gap.
        opposition_slack_m: how far apart along the height axis the two jaws' contact centroids
            may be (a thumb opposite any of three fingers, or anywhere on the palm face).
        part_length_m: how far along the approach past the grasp centre the fit keeps the hand
            out of the part's gap: the jaws' depth (all a two-finger grasp says of the part), or
            where the hand lies over the part (BACK_HOOK) the part under the palm and the folded
            thumb, so that the thumb's base, 6 mm proud of the palm face, does not sink into it.
    """

    plus_jaw: tuple[str, ...]
    minus_jaw: tuple[str, ...]
    palm_axes: tuple[tuple[float, float, float], ...]
    nominal_qpos: tuple[float, ...]
    idle_fingers: tuple[str, ...] = ()
    palm_on_part: bool = False
    palm_free_height: bool = False
    tip_depth_m: tuple[float, float] = (0.0, 0.0)
    opposition_slack_m: float = 0.0
    palm_max_x_m: float = -(JAW_DEPTH_M + PALM_FACE_X_M)
    palm_min_x_m: float = -np.inf
    fixed_spread: bool = False
    part_length_m: float = JAW_DEPTH_M


# Rows are the palm frame's x, y, z axes in gripper coordinates.
# Palm faces the approach, fingers toward +y: palm (x, y, z) = gripper (x, -z, y).
_FACING_APPROACH = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
# Palm face toward +y, fingers along the approach: palm (x, y, z) = gripper (y, z, x).
_BESIDE_PART = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
# Palm face toward +y, fingers back against the approach: palm (x, y, z) = gripper (y, -z, -x).
_OVER_PART = ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (-1.0, 0.0, 0.0))

HAND_TYPES: dict[HandType, HandTypeSpec] = {
    HandType.POWER_WRAP: HandTypeSpec(
        plus_jaw=("ff", "mf", "rf"),
        minus_jaw=("th",),
        palm_axes=_FACING_APPROACH,
        nominal_qpos=(0.0, 0.7, 0.9, 0.7) * 3 + (1.2, 0.4, 0.5, 0.6),
        palm_on_part=True,
        # The thumb stands at least 34 mm proud of the palm face: with the palm on the part's
        # near face its tip lands past the jaws' far end.
        tip_depth_m=(0.0, 2 * JAW_DEPTH_M),
        opposition_slack_m=0.02,
    ),
    HandType.PINCH: HandTypeSpec(
        plus_jaw=("ff",),
        minus_jaw=("th",),
        palm_axes=_FACING_APPROACH,
        nominal_qpos=(0.0, 0.6, 0.6, 0.6) + _TUCKED * 2 + (1.3, 0.6, 0.5, 0.6),
        idle_fingers=("mf", "rf"),
    ),
    HandType.TRIPOD: HandTypeSpec(
        plus_jaw=("ff", "mf"),
        minus_jaw=("th",),
        palm_axes=_FACING_APPROACH,
        nominal_qpos=(0.0, 0.6, 0.6, 0.6) * 2 + _TUCKED + (1.3, 0.6, 0.5, 0.6),
        idle_fingers=("rf",),
    ),
    HandType.HOOK: HandTypeSpec(
        plus_jaw=("ff", "mf", "rf"),
        minus_jaw=(),
        palm_axes=_BESIDE_PART,
        nominal_qpos=(0.0, 0.5, 1.3, 1.3) * 3 + (0.3, 0.0, 0.0, 0.0),
        idle_fingers=("th",),
        tip_depth_m=(0.0, JAW_DEPTH_M),
        opposition_slack_m=0.02,
        palm_max_x_m=0.0,
    ),
    HandType.FRONT_PINCH: HandTypeSpec(
        plus_jaw=("ff", "mf", "rf"),
        minus_jaw=("th",),
        palm_axes=_FACING_APPROACH,
        nominal_qpos=(0.0, 1.2, 0.0, 0.0) * 3 + (1.2, 0.3, 0.6, 0.6),
        palm_on_part=True,
        palm_free_height=True,
        # The tips reach at most 6 cm past the palm face: deeper, the fingers hit the laptop's
        # base under the lid (on 24 train laptops a kept front pinch 16 times, against 11 with
        # 10 cm and the fingers bent 90 degrees).
        tip_depth_m=(0.0, 0.06),
        opposition_slack_m=0.03,
    ),
    HandType.BACK_HOOK: HandTypeSpec(
        plus_jaw=("ff", "mf", "rf"),
        minus_jaw=(),
        palm_axes=_OVER_PART,
        # The thumb folded back under the palm (its second joint at the limit, the third bent):
        # the least it stands proud of the palm face (8 mm, its base 6 mm) on a joint sweep.
        nominal_qpos=(0.0, 1.3, 1.4, 1.0) * 3 + (0.3, -0.08, 1.6, 0.0),
        idle_fingers=("th",),
        tip_depth_m=(-0.012, JAW_DEPTH_M),
        opposition_slack_m=0.03,
        palm_max_x_m=0.12,
        palm_min_x_m=0.02,
        fixed_spread=True,
        part_length_m=0.15,
    ),
}


@dataclass(frozen=True)
class HandTable:
    """The mapping f(w) in memory (``dex.hand_table``).

    Attributes:
        width_m: (n,) bin centres of the two-finger width.
        hand_qpos: (n, 4, 16) B per bin and hand type, radians.
        palm_in_gripper: (n, 4, 4, 4) palm frame in the gripper frame.
        fit_error_m: (n, 4) the fit's worst residual, metres; entries over ``FIT_TOLERANCE_M``
            have no usable hand shape. An optional array of the artifact (all zero if absent).
    """

    width_m: NDArray[np.float32]
    hand_qpos: NDArray[np.float32]
    palm_in_gripper: NDArray[np.float64]
    fit_error_m: NDArray[np.float32]

    @classmethod
    def read(cls, path: Path = DEFAULT_TABLE_PATH) -> HandTable:
        """Read a ``dex.hand_table`` artifact."""
        art = read_artifact(path, "dex.hand_table")
        width = art.load("width_m")
        fit_error = (art.load("fit_error_m") if "fit_error_m" in art
                     else np.zeros((len(width), len(HandType)), np.float32))
        table = cls(width, art.load("hand_qpos"), art.load("palm_in_gripper"), fit_error)
        if table.hand_qpos.shape[1] != len(HandType):
            raise ConfigError(f"{path} has {table.hand_qpos.shape[1]} hand types, expected "
                              f"{len(HandType)}; re-create it with `dex build-hand-table`")
        return table

    @property
    def usable(self) -> NDArray[np.bool_]:
        """(n, 4) entries whose fit is within tolerance."""
        return self.fit_error_m <= FIT_TOLERANCE_M

    def bin_of(self, width_m: NDArray[np.floating]) -> NDArray[np.intp]:
        """The nearest bin of each width (widths beyond the table use its end bins)."""
        return np.abs(np.asarray(width_m, dtype=np.float64)[..., None] - self.width_m).argmin(axis=-1)


def default_widths(bins: int, max_width_m: float) -> NDArray[np.float32]:
    """Centres of ``bins`` equal bins over [0, max_width_m]."""
    return ((np.arange(bins) + 0.5) * max_width_m / bins).astype(np.float32)


# ---- the fit ----------------------------------------------------------------------------


def _sphere_cover(shape: CollisionShape) -> tuple[NDArray[np.float64], float]:
    """Spheres that stand in for a shape in the fit: centres in the shape frame, one radius."""
    half = np.array(shape.half_extents)
    if shape.kind == "capsule":
        radius = half[0]
        n = int(np.ceil(2 * half[2] / (radius / 2))) + 1
        centres = np.zeros((n, 3))
        centres[:, 2] = np.linspace(-half[2], half[2], n)
        return centres, float(radius)
    radius = float(half.min())
    axes = []
    for h in half:
        n = int(np.ceil(2 * max(h - radius, 0.0) / radius)) + 1
        axes.append(np.linspace(-(h - radius), h - radius, n))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid, radius


def _so3_exp(omega: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of axis-angle vectors (B, 3), smooth at zero."""
    theta2 = (omega * omega).sum(-1, keepdim=True)[..., None]
    k = torch.zeros(omega.shape[0], 3, 3, dtype=omega.dtype)
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -omega[:, 2], omega[:, 1], -omega[:, 0]
    k = k - k.transpose(1, 2)
    theta = torch.sqrt(theta2 + 1e-24)
    a = torch.where(theta2 > 1e-12, torch.sin(theta) / theta, 1 - theta2 / 6)
    b = torch.where(theta2 > 1e-12, (1 - torch.cos(theta)) / (theta2 + 1e-24), 0.5 - theta2 / 24)
    return torch.eye(3, dtype=omega.dtype) + a * k + b * (k @ k)


def _box_sdf_2d(xy: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Signed distance of points (..., 2) to the centred rectangles with half-sizes (..., 2)."""
    q = xy.abs() - half
    outside = torch.clamp(q, min=0.0)
    return torch.sqrt((outside * outside).sum(-1) + 1e-12) + torch.clamp(q.max(-1).values, max=0.0)


def _box_sdf_3d(p: torch.Tensor, centre: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    q = (p - centre).abs() - half
    outside = torch.clamp(q, min=0.0)
    return torch.sqrt((outside * outside).sum(-1) + 1e-12) + torch.clamp(q.max(-1).values, max=0.0)


class _HandFit:
    """The loss of one hand type over a batch of widths, and its optimisation."""

    # Loss weights: residuals are in millimetres, angles in radians.
    W_JAW = 10.0  # contact off its jaw along the closing axis
    W_DEPTH = 1.0  # contact off its place along the approach
    W_HEIGHT = 1.0  # the two jaws' contacts not opposite each other, or off-centre in z
    W_PENETRATION = 30.0  # hand inside the part's gap, or one finger inside another or the palm
    W_PALM_ON_PART = 0.3  # POWER_WRAP: palm face off the middle of the part's near face
    W_POSTURE = 0.5  # joints off the nominal posture
    W_IDLE = 50.0  # idle fingers off their nominal posture
    W_ROTATION = 200.0  # palm turned away from its nominal axes
    W_PALM_BEHIND = 30.0  # palm centre outside [palm_min_x_m, palm_max_x_m] along the approach
    MAX_ROTATION_RAD = 0.6  # the palm stays this near its nominal axes
    W_LIMIT = 1e6  # joints past their limits (less the margin), palm turned past MAX_ROTATION_RAD

    def __init__(self, model: HandModel, spec: HandTypeSpec, widths: NDArray[np.floating]) -> None:
        self.model, self.spec = model, spec
        dt = model.dtype
        self.widths = torch.tensor(widths, dtype=dt)
        self.lo = torch.tensor(HAND_LOWER + JOINT_MARGIN_RAD, dtype=dt)
        self.hi = torch.tensor(HAND_UPPER - JOINT_MARGIN_RAD, dtype=dt)
        self.r0 = torch.tensor(spec.palm_axes, dtype=dt).T  # columns are the palm axes
        self.nominal = torch.tensor(spec.nominal_qpos, dtype=dt)
        weights = torch.full((16,), self.W_POSTURE, dtype=dt)
        for finger in spec.idle_fingers:
            i = FINGERS.index(finger)
            weights[4 * i : 4 * i + 4] = self.W_IDLE
        if spec.fixed_spread:
            weights[0:12:4] = self.W_IDLE  # ff, mf, rf spread joints
        self.posture_weights = weights
        self.plus = [FINGERS.index(f) for f in spec.plus_jaw]
        self.minus = [FINGERS.index(f) for f in spec.minus_jaw]
        # Spheres standing in for every shape; which finger (0-3) or the palm (-1) each belongs
        # to, and whether it may touch the palm (finger bases and the thumb's first two links
        # overlap the palm box by design).
        centres, radii, owner, near_palm, shape_of = [], [], [], [], []
        for s_idx, shape in enumerate(model.shapes):
            c, r = _sphere_cover(shape)
            centres.append(c)
            radii += [r] * len(c)
            shape_of += [s_idx] * len(c)
            finger = shape.link.split("_")[0]
            owner += [FINGERS.index(finger) if finger in FINGERS else -1] * len(c)
            overlaps = shape.link == "palm" or shape.link.endswith("_base") or shape.link == "th_proximal"
            near_palm += [overlaps] * len(c)
        self.sphere_local = torch.tensor(np.concatenate(centres), dtype=dt)
        self.sphere_radius = torch.tensor(radii, dtype=dt)
        self.sphere_shape = torch.tensor(shape_of)
        owner_t = torch.tensor(owner)
        self.sphere_checks_palm = ~torch.tensor(near_palm)
        # Pairs of spheres on different fingers: their links may not overlap.
        pairs = (owner_t[:, None] != owner_t[None, :]) & (owner_t[:, None] >= 0) & (owner_t[None, :] >= 0)
        self.cross_pairs = torch.triu(pairs, diagonal=1)
        self.palm_centre = torch.tensor(_PALM_BOX_CENTRE, dtype=dt)
        self.palm_half = torch.tensor(_PALM_BOX_HALF, dtype=dt)
        # The part's gap along the approach: from the jaws' near end to part_length_m.
        length = spec.part_length_m
        self.gap_half_x = (length + JAW_DEPTH_M) / 2
        self.gap_centre = torch.tensor([(length - JAW_DEPTH_M) / 2, 0.0], dtype=dt)

    def initial(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Nominal posture, nominal axes, and the palm placed so the contacts centre on t."""
        n = len(self.widths)
        q = self.nominal.repeat(n, 1)
        omega = torch.zeros(n, 3, dtype=self.model.dtype)
        with torch.no_grad():
            tips = self.model.tip_positions(q) @ self.r0.T
            contacts = tips[:, self.plus + self.minus].mean(1)
            position = -contacts
            if not self.minus:  # HOOK: start with the palm face beside the part
                face = self.r0[:, 0] * PALM_FACE_X_M
                position[:, 1] = -self.widths / 2 - face[1] - 0.01
        return q, omega, position

    def terms(self, q: torch.Tensor, omega: torch.Tensor, position: torch.Tensor,
              penetration_scale: float = 1.0) -> dict[str, torch.Tensor]:
        """Per-entry residual measures (metres) and the weighted loss per entry."""
        tips_palm, shapes_palm = self.model.tips_and_shapes(q)
        rot = self.r0 @ _so3_exp(omega)
        tips = tips_palm @ rot.transpose(1, 2) + position[:, None]
        half = self.widths / 2
        jaw = half + FINGERTIP_RADIUS_M
        plus, minus = tips[:, self.plus], tips[:, self.minus]
        jaw_err = [plus[..., 1] - jaw[:, None]]
        depth_err = [plus[..., 0]]  # along the approach
        if self.minus:
            jaw_err.append(minus[..., 1] + jaw[:, None])
            depth_err.append(minus[..., 0])
            minus_z = minus[..., 2].mean(1)
        else:
            face = (rot[:, :, 0] * PALM_FACE_X_M + position)  # palm face centre
            jaw_err.append((face[:, 1] + half)[:, None])
            minus_z = face[:, 2]
        jaw_err_t = torch.cat(jaw_err, dim=1)
        depth = torch.cat(depth_err, dim=1)
        near, far = self.spec.tip_depth_m
        depth_err_t = torch.clamp(depth - far, min=0.0) + torch.clamp(depth - near, max=0.0)
        plus_z = plus[..., 2].mean(1)
        offset = torch.clamp((plus_z - minus_z).abs() - self.spec.opposition_slack_m, min=0.0)
        height_err = torch.stack([offset, (plus_z + minus_z) / 2], dim=1)

        # Spheres in the palm frame, then the gripper frame.
        sph_palm = (
            shapes_palm[:, self.sphere_shape, :3, :3] @ self.sphere_local[None, :, :, None]
        ).squeeze(-1) + shapes_palm[:, self.sphere_shape, :3, 3]
        sph = sph_palm @ rot.transpose(1, 2) + position[:, None]
        # The part's gap: |y| < half, x from the jaws' near end to part_length_m.
        gap_half = torch.stack([torch.full_like(half, self.gap_half_x), half], dim=1)[:, None, :]
        gap_pen = torch.clamp(self.sphere_radius - _box_sdf_2d(sph[..., :2] - self.gap_centre, gap_half), min=0.0)
        palm_pen = torch.clamp(
            self.sphere_radius - _box_sdf_3d(sph_palm, self.palm_centre, self.palm_half), min=0.0
        ) * self.sphere_checks_palm
        dist = torch.cdist(sph_palm, sph_palm)
        reach = self.sphere_radius[:, None] + self.sphere_radius[None, :]
        self_pen = torch.clamp(reach - dist, min=0.0) * self.cross_pairs

        mm = 1000.0
        penetration_mm2 = (
            (mm * gap_pen).pow(2).sum(1) + (mm * palm_pen).pow(2).sum(1) + (mm * self_pen).pow(2).sum((1, 2))
        )
        past_limits = torch.clamp(self.lo - q, min=0.0) + torch.clamp(q - self.hi, min=0.0)
        over_turned = torch.clamp(omega.norm(dim=1) - self.MAX_ROTATION_RAD, min=0.0)
        palm_off_range = (torch.clamp(position[:, 0] - self.spec.palm_max_x_m, min=0.0)
                      + torch.clamp(self.spec.palm_min_x_m - position[:, 0], min=0.0))
        loss = (
            self.W_JAW * (mm * jaw_err_t).pow(2).sum(1)
            + self.W_DEPTH * (mm * depth_err_t).pow(2).sum(1)
            + self.W_HEIGHT * (mm * height_err).pow(2).sum(1)
            + penetration_scale * self.W_PENETRATION * penetration_mm2
            + (self.posture_weights * (q - self.nominal).pow(2)).sum(1)
            + self.W_ROTATION * omega.pow(2).sum(1)
            + self.W_LIMIT * (past_limits.pow(2).sum(1) + over_turned.pow(2))
            + self.W_PALM_BEHIND * (mm * palm_off_range).pow(2)
        )
        if self.spec.palm_on_part:
            face = rot[:, :, 0] * PALM_FACE_X_M + position
            target = torch.tensor([-JAW_DEPTH_M, 0.0], dtype=face.dtype)
            axes = 1 if self.spec.palm_free_height else 2
            loss = loss + self.W_PALM_ON_PART * (mm * (face[:, :axes] - target[:axes])).pow(2).sum(1)
        penetration = torch.stack(
            [gap_pen.max(1).values, palm_pen.max(1).values, self_pen.flatten(1).max(1).values], dim=1
        ).max(1).values
        return {
            "loss": loss,
            "jaw_error": jaw_err_t.abs().max(1).values,
            "depth_error": depth_err_t.abs().max(1).values,
            "penetration": penetration,
            "rotation": rot,
            "qpos": q,
        }

    def _minimise(self, params: list[torch.Tensor], penetration_scale: float, iterations: int) -> None:
        optimiser = torch.optim.LBFGS(
            params, lr=1.0, max_iter=iterations, history_size=50,
            tolerance_grad=1e-10, tolerance_change=1e-14, line_search_fn="strong_wolfe",
        )

        def closure() -> torch.Tensor:
            optimiser.zero_grad()
            loss = self.terms(*params, penetration_scale)["loss"].sum()
            loss.backward()
            return loss

        optimiser.step(closure)

    def solve(self, iterations: int, start: tuple[torch.Tensor, ...] | None = None
              ) -> dict[str, torch.Tensor]:
        """Fit from the nominal start in two stages, or from ``start`` (q, omega, position).

        From the nominal start, contacts and posture come first and every penetration term after:
        starting with penetration on traps a finger that starts on the wrong side of the part's
        gap. A ``start`` (the neighbouring bin's fit) already has each finger on its side.
        """
        initial = self.initial() if start is None else start
        q, omega, position = (t.detach().clone().requires_grad_(True) for t in initial)
        for penetration_scale in (0.0, 1.0) if start is None else (1.0,):
            self._minimise([q, omega, position], penetration_scale, iterations)
        with torch.no_grad():
            # The limit penalty leaves at most micro-radians past a limit; clip them off.
            q.clamp_(self.lo, self.hi)
            out = {name: value.detach() for name, value in self.terms(q, omega, position).items()}
        out["position"], out["omega"] = position.detach(), omega.detach()
        return out


def fit_hand_table(widths: NDArray[np.floating], iterations: int = 300,
                   model: HandModel | None = None) -> HandTable:
    """Compute every hand type's B and palm pose for each width bin (deterministic).

    Each entry is its own L-BFGS fit. The narrowest bin of a type starts from the type's nominal
    posture; every wider bin starts from its narrower neighbour's fit, which converges in half
    the time and keeps neighbouring shapes alike.

    Args:
        widths: (n,) bin centres, metres, narrowest first.
        iterations: L-BFGS iterations per stage of a fit.
        model: the hand model; the default Allegro when omitted.

    Returns:
        The table, with each entry's fit error.
    """
    model = model or HandModel()
    widths = np.asarray(widths, dtype=np.float32)
    n, types = len(widths), len(HandType)
    hand_qpos = np.zeros((n, types, 16), np.float32)
    palm_in_gripper = np.tile(np.eye(4), (n, types, 1, 1))
    fit_error = np.zeros((n, types), np.float32)
    for hand_type in HandType:
        start = None
        for i, width in enumerate(widths):
            fit = _HandFit(model, HAND_TYPES[hand_type], np.array([width], dtype=np.float64))
            out = fit.solve(iterations, start)
            start = (out["qpos"], out["omega"], out["position"])
            hand_qpos[i, hand_type] = out["qpos"][0].numpy()
            palm_in_gripper[i, hand_type, :3, :3] = out["rotation"][0].numpy()
            palm_in_gripper[i, hand_type, :3, 3] = out["position"][0].numpy()
            fit_error[i, hand_type] = max(out[k].item() for k in ("jaw_error", "depth_error", "penetration"))
        log.info("%s: fit error %s mm", hand_type.name,
                 [round(1000 * float(e), 2) for e in fit_error[:, hand_type]])
    return HandTable(widths, hand_qpos, palm_in_gripper, fit_error)


# ---- mapping two-finger grasps ------------------------------------------------------------

# Half a turn about the approach axis: the same two-finger grasp with its fingers swapped.
_FINGER_SWAP = np.diag([1.0, -1.0, -1.0])
# A closing axis this close to level has no "down" side; the robot side decides instead.
_LEVEL_COS = 0.1


def canonical_grasp_frames(rotation: NDArray[np.floating], translation: NDArray[np.floating]
                           ) -> NDArray[np.float64]:
    """Gripper poses with the closing axis turned so the fingers' jaw (+y) is the lower one.

    The two-finger grasp is symmetric under a half turn about its approach; the hand is not (the
    fingers are on +y, the thumb or palm on -y). +y is made to point down (fingers under a lid,
    thumb on top), or toward the robot base (-x) when the closing axis is within about 6 degrees
    of level.

    Args:
        rotation: (G, 3, 3) gripper axes as columns, robot base frame (z up).
        translation: (G, 3) grasp centres.

    Returns:
        (G, 4, 4) gripper poses.
    """
    rot = np.asarray(rotation, dtype=np.float64)
    closing = rot[:, :, 1]
    down = -closing[:, 2]
    toward_robot = -closing[:, 0]
    flip = np.where(np.abs(down) > _LEVEL_COS, down < 0, toward_robot < 0)
    poses = np.tile(np.eye(4), (len(rot), 1, 1))
    poses[:, :3, :3] = np.where(flip[:, None, None], rot @ _FINGER_SWAP, rot)
    poses[:, :3, 3] = translation
    return poses


@dataclass(frozen=True)
class DexterousGrasps:
    """Each two-finger grasp's dexterous grasps G = [R, t, B], one per hand type, grasp-major.

    With T hand types (the paper's four by default), candidate ``k`` is the ``k % T``-th type of
    two-finger grasp ``k // T``. Poses are of the palm
    frame (``PALM_CENTER_LINK``) in the frame the grasps were given in (the robot base frame).

    Attributes:
        palm_pose: (K, 4, 4) the grasp.
        hand_qpos: (K, 16) B.
        hand_type: (K,) ``HandType``.
        source_grasp: (K,) index of the two-finger grasp.
        width_bin: (K,) the table bin used.
        usable: (K,) the table has a fitted shape for this bin and type.
        pregrasp_palm_pose: (K, 4, 4) the pre-grasp: the hand shaped for a wider part, backed off
            along the approach.
        pregrasp_hand_qpos: (K, 16) its B.
    """

    palm_pose: NDArray[np.float64]
    hand_qpos: NDArray[np.float32]
    hand_type: NDArray[np.int8]
    source_grasp: NDArray[np.int32]
    width_bin: NDArray[np.intp]
    usable: NDArray[np.bool_]
    pregrasp_palm_pose: NDArray[np.float64]
    pregrasp_hand_qpos: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.hand_type)


def map_to_hand_types(
    grasps: GraspSet,
    table: HandTable,
    width_clearance_m: float = 0.01,
    pregrasp_opening_m: float = 0.03,
    pregrasp_backoff_m: float = 0.05,
    types: tuple[HandType, ...] = PAPER_HAND_TYPES,
) -> DexterousGrasps:
    """f(w): every two-finger grasp to its dexterous grasps, and each one's pre-grasp.

    Args:
        grasps: G two-finger grasps (robot base frame).
        table: the hand table.
        width_clearance_m: added to each grasp width before the bin lookup, so the fingertips
            start this much (half each side) off the part instead of touching it.
        pregrasp_opening_m: the pre-grasp uses the bin this much wider again (the hand open).
        pregrasp_backoff_m: the pre-grasp palm stands this far back along the approach.
        types: the hand types each grasp maps to, in candidate order (the paper's four).

    Returns:
        T G candidates, grasp-major.
    """
    frames = canonical_grasp_frames(grasps.rotation, grasps.translation)
    width = grasps.width_m.astype(np.float64) + width_clearance_m
    grasp_bin = table.bin_of(width)
    open_bin = table.bin_of(width + pregrasp_opening_m)
    n_types = len(types)
    types = np.tile(np.asarray(types, np.intp), len(grasps))
    source = np.repeat(np.arange(len(grasps)), n_types)
    bins, open_bins = grasp_bin[source], open_bin[source]
    backoff = np.eye(4)
    backoff[0, 3] = -pregrasp_backoff_m  # along -approach, in the gripper frame
    return DexterousGrasps(
        palm_pose=frames[source] @ table.palm_in_gripper[bins, types],
        hand_qpos=table.hand_qpos[bins, types],
        hand_type=types.astype(np.int8),
        source_grasp=source.astype(np.int32),
        width_bin=bins,
        usable=table.usable[bins, types],
        pregrasp_palm_pose=frames[source] @ backoff @ table.palm_in_gripper[open_bins, types],
        pregrasp_hand_qpos=table.hand_qpos[open_bins, types],
    )


# ---- choosing one: the collision check and the camera ------------------------------------

# joint2's axis passes 0.267 m above the robot base (xArm6 URDF), and over 200k random arm
# configurations the palm centre never came farther than 0.825 m from it.
SHOULDER_M = (0.0, 0.0, 0.267)
ARM_REACH_M = 0.83


class RejectReason(IntEnum):
    """Why a dexterous grasp candidate was dropped (``reject_reason`` in ``dex.dexgrasps``).

    Checked in this order; a candidate gets the first that applies.
    """

    NONE = 0  # kept: collision-free, above the table, within reach
    HAND_COLLISION = 1  # the hand at the grasp touches the scene cloud (with the safety margin)
    BELOW_TABLE = 2  # part of the hand is below the table top (plus clearance), where no camera sees
    OUT_OF_REACH = 3  # the palm centre is farther from the shoulder than the arm reaches
    NO_HAND_SHAPE = 4  # the table has no fitted shape for this width and hand type
    PREGRASP_COLLISION = 5  # the opened, backed-off pre-grasp hand touches the cloud or the table


# The order the checks run in: cheap ones first, the cloud last.
_CHECK_ORDER = (
    RejectReason.NO_HAND_SHAPE,
    RejectReason.OUT_OF_REACH,
    RejectReason.BELOW_TABLE,
    RejectReason.HAND_COLLISION,
    RejectReason.PREGRASP_COLLISION,
)


@dataclass(frozen=True)
class SelectionConfig:
    """Settings of the check that drops invalid dexterous grasps."""

    margin_m: float = 0.003  # safety margin added to every hand collision shape
    voxel_m: float = 0.004  # the cloud's voxel side before the BVH is built
    table_clearance_m: float = 0.005  # the hand keeps this far above the table top
    reach_m: float = ARM_REACH_M  # palm centre to shoulder, beyond which the arm cannot reach


@dataclass(frozen=True)
class Selection:
    """The verdict on one scene's candidates.

    Attributes:
        reject_reason: (K,) ``RejectReason``.
        camera_distance_m: (K,) palm centre to camera.
        chosen: the kept candidate closest to the camera, -1 if none was kept.
    """

    reject_reason: NDArray[np.int8]
    camera_distance_m: NDArray[np.float32]
    chosen: int

    def ranked(self) -> NDArray[np.intp]:
        """The kept candidates, closest to the camera first."""
        kept = np.flatnonzero(self.reject_reason == RejectReason.NONE)
        return kept[np.argsort(self.camera_distance_m[kept], kind="stable")]


def hand_shape_poses(model: HandModel, palm_pose: NDArray[np.float64],
                     hand_qpos: NDArray[np.floating]) -> NDArray[np.float64]:
    """(K, S, 4, 4) collision-shape poses of hands with palm poses (K, 4, 4) and joints (K, 16)."""
    with torch.no_grad():
        local = model.shape_poses(torch.as_tensor(np.asarray(hand_qpos), dtype=model.dtype)).numpy()
    return palm_pose[:, None] @ local


def select_grasps(
    candidates: DexterousGrasps,
    cloud: NDArray[np.floating],
    camera_position: NDArray[np.floating],
    table_top_z_m: float,
    model: HandModel,
    cfg: SelectionConfig = SelectionConfig(),
) -> Selection:
    """Drop the invalid candidates and choose the kept one closest to the camera (the paper's rule).

    Args:
        candidates: one scene's dexterous grasps.
        cloud: (N, 3) the scene's whole initial cloud (object and table rim), robot base frame.
        camera_position: (3,) the initial camera's position, robot base frame.
        table_top_z_m: height of the table top, robot base frame.
        model: the hand model (its shapes are what is checked).
        cfg: margins and limits.

    Returns:
        Each candidate's reject reason and camera distance, and the chosen one.
    """
    k = len(candidates)
    reason = np.zeros(k, np.int8)
    position = candidates.palm_pose[:, :3, 3]
    distance = np.linalg.norm(position - np.asarray(camera_position), axis=1).astype(np.float32)
    if k == 0:
        return Selection(reason, distance, -1)
    grasp_shapes = hand_shape_poses(model, candidates.palm_pose, candidates.hand_qpos)
    pregrasp_shapes = hand_shape_poses(model, candidates.pregrasp_palm_pose, candidates.pregrasp_hand_qpos)
    floor = table_top_z_m + cfg.table_clearance_m
    checker: CloudCollisionChecker | None = None
    for check in _CHECK_ORDER:
        todo = np.flatnonzero(reason == RejectReason.NONE)
        if len(todo) == 0:
            break
        if check is RejectReason.NO_HAND_SHAPE:
            failed = ~candidates.usable[todo]
        elif check is RejectReason.OUT_OF_REACH:
            failed = np.linalg.norm(position[todo] - np.asarray(SHOULDER_M), axis=1) > cfg.reach_m
        elif check is RejectReason.BELOW_TABLE:
            failed = shape_lowest_z(model.shapes, grasp_shapes[todo]) < floor
        else:
            if checker is None:
                # Only points a surviving hand could reach go into the BVH. Every hand checked
                # from here on stays table_clearance_m above the table top, so points lower than
                # that less the margin (the table, most of the cloud) cannot be touched.
                lower, upper = _hands_box(model.shapes, grasp_shapes[todo], pregrasp_shapes[todo])
                lower[2] = max(lower[2], floor - cfg.margin_m)
                near = points_in_box(cloud, lower - cfg.margin_m, upper + cfg.margin_m)
                checker = CloudCollisionChecker(near, model.shapes, cfg.margin_m, cfg.voxel_m)
            if check is RejectReason.HAND_COLLISION:
                failed = checker.collides(grasp_shapes[todo])
            else:
                failed = (shape_lowest_z(model.shapes, pregrasp_shapes[todo]) < floor) | checker.collides(
                    pregrasp_shapes[todo])
        reason[todo[failed]] = check
    kept = np.flatnonzero(reason == RejectReason.NONE)
    chosen = int(kept[np.argmin(distance[kept])]) if len(kept) else -1
    return Selection(reason, distance, chosen)


def _hands_box(shapes: tuple[CollisionShape, ...], *shape_poses: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The axis-aligned box that holds every shape of every pose set."""
    radius = shape_bounding_radius(shapes)[:, None]
    centres = [poses[..., :3, 3].reshape(-1, len(shapes), 3) for poses in shape_poses]
    lower = np.min([(c - radius).min(axis=0).min(axis=0) for c in centres], axis=0)
    upper = np.max([(c + radius).max(axis=0).max(axis=0) for c in centres], axis=0)
    return lower, upper
