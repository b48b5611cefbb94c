"""Antipodal sampling: the classic geometric two-finger grasp proposer (GPD, Dex-Net).

Contacts are sampled on the functional part, with open3d normals turned toward the initial
camera. Each contact gives two closing axes:

- *through* the part, along the inward normal: the opposite contact is searched along it, and an
  observed point whose normal lies in the friction cone makes an observed antipodal pair. One
  view rarely sees both sides of a part (the underside of a lid, the back of a bar or bail), so
  where no opposite point is seen the back face is taken parallel to the seen one, as far away
  as the part is seen to reach along the axis and at least ``hidden_thickness_m``;
- *across* the part, in the tangent plane, perpendicular to the part's length: a bar's width is
  seen even when its back is not, as the run of points through the contact along that axis.

A pair whose far contact is not seen scores lower. The approach is swept around each closing
axis. A candidate survives when no point of the whole scene cloud (functional part, rest of the
object, table rim) is inside its fingers or palm, nothing but the functional part is between its
fingers (points within a voxel of the part count as part) and enough of it is, and its palm is not in space the camera cannot see (which stops
grasps reaching in from under a lid or through the table). The score is a weighted mean of
antipodality, clearance and centring, each in [0, 1].

Deterministic for a seed: voxelisation sorts, and every random draw comes from one generator.

Example:
    >>> proposer = AntipodalProposer()
    >>> grasps = proposer.propose(scene, max_grasps=50, seed=0)   # a GraspScene
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from stages.grasping.grasp_array import GraspSet, ParallelJawGripper, grasp_rotation
from stages.grasping.proposers import DEFAULT_CONTACTS, GraspScene, finish, register_proposer

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AntipodalConfig:
    """Settings of the antipodal sampler (lengths in metres)."""

    voxel_size_m: float = 0.005  # both clouds are voxel-downsampled to this first
    normal_radius_m: float = 0.012  # neighbourhood of the normal estimate
    normal_max_nn: int = 30  # most neighbours of the normal estimate
    num_contacts: int = DEFAULT_CONTACTS  # first contacts sampled on the functional part
    friction_coef: float = 0.5  # the friction cone's half-angle is atan(friction_coef)
    tube_radius_m: float = 0.004  # how far from the closing line an opposite point may be
    across_radius_m: float = 0.02  # neighbourhood whose principal axes give the across axis
    # Least thickness assumed where the part's back is unseen. Lids run 4-12 mm (laptop) and
    # 12-25 mm (toilet); too thick puts the far finger into the seat or base under a closed lid.
    # 12 mm was chosen on train placements (bench/grasp.py --split train: 10, 12, 15 mm).
    hidden_thickness_m: float = 0.012
    finger_clearance_m: float = 0.005  # opening beyond the part on each side
    num_approaches: int = 12  # approach directions swept around each closing axis
    depth_m: float = 0.02  # how far the fingers reach beyond the grasp centre
    min_grasped_points: int = 4  # functional points that must lie between the fingers
    # Other points this close to the part may lie between the fingers (one voxel): a segmenter's
    # boundary errors on a thin handle otherwise reject all its grasps (faucet test 6: 350 of 584
    # handle points masked, 0 grasps; 24/24 faucets with it, train placements unchanged).
    part_dilation_m: float = 0.005
    clearance_full_m: float = 0.01  # obstacle distance that earns the full clearance score
    occlusion_tolerance_m: float = 0.01  # the palm may be this far behind the seen surface
    hidden_pair_weight: float = 0.6  # antipodality factor of a pair whose far contact is unseen
    weights: tuple[float, float, float] = (0.5, 0.25, 0.25)  # antipodality, clearance, centring
    gripper: ParallelJawGripper = field(default_factory=ParallelJawGripper)

    @property
    def cone_rad(self) -> float:
        return float(np.arctan(self.friction_coef))


def voxel_downsample(points: NDArray[np.float64], voxel_m: float) -> NDArray[np.float64]:
    """The centroid of the points in each occupied voxel, in sorted voxel order."""
    if len(points) == 0:
        return np.zeros((0, 3))
    cells = np.floor(points / voxel_m).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, k], minlength=len(counts))
                     for k in range(3)], axis=1)
    return sums / counts[:, None]


def camera_normals(points: NDArray[np.float64], camera_xyz: NDArray[np.float64], radius_m: float,
                   max_nn: int) -> NDArray[np.float64]:
    """Unit surface normals of ``points``, each turned toward the camera at ``camera_xyz``."""
    import open3d as o3d  # here, not at the top: it takes a second to import

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=max_nn))
    normals = np.asarray(cloud.normals).copy()
    to_camera = camera_xyz - points
    to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
    # A point with too few neighbours has no usable normal: let it face the camera.
    lonely = np.linalg.norm(normals, axis=1) < 0.5
    normals[lonely] = to_camera[lonely]
    # open3d's own orientation step is the same sign flip; doing it here keeps it explicit.
    normals[np.sum(normals * to_camera, axis=1) < 0] *= -1
    return normals


class DepthImage:
    """The nearest observed depth per pixel, rebuilt from the cloud, for visibility tests."""

    def __init__(self, scene: GraspScene) -> None:
        self.K = scene.camera_K
        self.T_cam_robot = np.linalg.inv(scene.camera_pose)
        self.width, self.height = (int(v) for v in scene.image_size)
        uv, z = self._project(scene.points)
        depth = np.full(self.width * self.height, np.inf)
        inside = self._inside(uv, z)
        np.minimum.at(depth, uv[inside, 1] * self.width + uv[inside, 0], z[inside])
        self.depth = depth.reshape(self.height, self.width)

    def _project(self, points: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        pc = points @ self.T_cam_robot[:3, :3].T + self.T_cam_robot[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = pc[:, :2] / z[:, None] @ self.K[:2, :2].T + self.K[:2, 2]
        return np.round(np.nan_to_num(uv, nan=-1.0, posinf=-1.0, neginf=-1.0)).astype(np.int64), z

    def _inside(self, uv: NDArray[np.int64], z: NDArray[np.float64]) -> NDArray[np.bool_]:
        return ((z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < self.width) & (uv[:, 1] >= 0)
                & (uv[:, 1] < self.height))

    def hidden(self, points: NDArray[np.float64], tolerance_m: float) -> NDArray[np.bool_]:
        """True where a point lies more than ``tolerance_m`` behind the surface the camera saw."""
        uv, z = self._project(points)
        inside = self._inside(uv, z)
        seen = np.full(len(points), np.inf)
        seen[inside] = self.depth[uv[inside, 1], uv[inside, 0]]
        return z > seen + tolerance_m


@dataclass
class _Pairs:
    """Contact pairs: a closing axis, centre and part width each."""

    centre: NDArray[np.float64]  # (P, 3)
    closing: NDArray[np.float64]  # (P, 3) unit closing axis (y)
    part_width_m: NDArray[np.float64]  # (P,) the part's extent between the contacts
    antipodality: NDArray[np.float64]  # (P,)
    observed: NDArray[np.bool_]  # (P,) both contacts were seen

    @classmethod
    def concat(cls, parts: list[_Pairs]) -> _Pairs:
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)))


def _contiguous_extent(along: NDArray[np.float64], gap_m: float) -> float:
    """How far the sorted distances ``along`` run from 0 without a gap wider than ``gap_m``."""
    extent = 0.0
    for a in np.sort(along):
        if a - extent > gap_m:
            break
        extent = a
    return extent


def _through_pairs(cfg: AntipodalConfig, part: NDArray[np.float64], normals: NDArray[np.float64],
                   contacts: NDArray[np.int64], tree: cKDTree) -> _Pairs:
    """Closing axes through the part: search along each contact's inward normal for its opposite."""
    reach = cfg.gripper.max_width_m - 2 * cfg.finger_clearance_m
    cos_cone = np.cos(cfg.cone_rad)
    p, n = part[contacts], normals[contacts]
    inward = -n
    hits = tree.query_ball_point(p + inward * reach / 2, reach / 2 + cfg.tube_radius_m)
    centre, closing = p + inward * cfg.hidden_thickness_m / 2, inward.copy()
    width = np.full(len(p), cfg.hidden_thickness_m)
    antipodality = np.full(len(p), cfg.hidden_pair_weight)
    observed = np.zeros(len(p), bool)
    for i, neighbours in enumerate(hits):
        q_idx = np.asarray(neighbours, dtype=np.int64)
        v = part[q_idx] - p[i]
        along = v @ inward[i]
        perp = np.linalg.norm(v - along[:, None] * inward[i], axis=1)
        ok = (along > cfg.voxel_size_m) & (along < reach) & (perp < cfg.tube_radius_m)
        if not ok.any():
            continue
        q_idx, v, along = q_idx[ok], v[ok], along[ok]
        u = v / np.linalg.norm(v, axis=1, keepdims=True)
        cos_p = u @ inward[i]  # the pushing direction inside p's cone
        # q's outward normal should be +u. Facing the camera is the right orientation only for
        # surfaces the camera sees, and an opposite contact usually faces away, so the sign of
        # q's normal is not trusted; taking the first surface along the axis keeps the pair on
        # one piece of material.
        cos_q = np.abs(np.sum(u * normals[q_idx], axis=1))
        antipodal = (cos_p >= cos_cone) & (cos_q >= cos_cone)
        if antipodal.any():
            j = np.flatnonzero(antipodal)[np.argmin(along[antipodal])]  # the first surface
            angle = np.arccos(np.clip(min(cos_p[j], cos_q[j]), -1.0, 1.0))
            centre[i], closing[i] = p[i] + v[j] / 2, u[j]
            width[i] = np.linalg.norm(v[j]) + cfg.voxel_size_m  # centroids sit inside the outline
            antipodality[i] = 1.0 - angle / cfg.cone_rad
            observed[i] = True
            continue
        # The back is hidden: the part reaches at least as far as it is seen along the axis.
        seen = _contiguous_extent(along, 2 * cfg.voxel_size_m) + cfg.voxel_size_m
        thickness = max(seen, cfg.hidden_thickness_m)
        centre[i], width[i] = p[i] + inward[i] * thickness / 2, thickness
    return _Pairs(centre, closing, width, antipodality, observed)


def _across_pairs(cfg: AntipodalConfig, part: NDArray[np.float64], normals: NDArray[np.float64],
                  contacts: NDArray[np.int64], tree: cKDTree) -> _Pairs:
    """Closing axes across the part, in each contact's tangent plane.

    Through a bar, bail or lever seen from one side, the far contact is hidden, but the width
    across it is seen: the visible surface ends on both sides. The axis is the tangent
    perpendicular to the widest principal axis of the contact's neighbourhood (the part's
    length); the contacts are the ends of the run of points through the contact along it,
    within the cross-section slab that holds the normal.
    """
    reach = cfg.gripper.max_width_m - 2 * cfg.finger_clearance_m
    gap = 2 * cfg.voxel_size_m
    cos_cone = np.cos(cfg.cone_rad)
    p, n = part[contacts], normals[contacts]
    # The part's widest principal axis around each contact, from its neighbourhood's covariance.
    near = tree.query_ball_point(p, cfg.across_radius_m)
    owner = np.repeat(np.arange(len(p)), [len(v) for v in near])
    d = part[np.concatenate(near).astype(np.int64)] - p[owner]
    count = np.bincount(owner, minlength=len(p)).astype(float)
    mean = np.zeros((len(p), 3))
    np.add.at(mean, owner, d)
    mean /= np.maximum(count, 1)[:, None]
    cov = np.zeros((len(p), 3, 3))
    np.add.at(cov, owner, d[:, :, None] * d[:, None, :])
    cov = cov / np.maximum(count, 1)[:, None, None] - mean[:, :, None] * mean[:, None, :]
    t = np.cross(n, np.linalg.eigh(cov)[1][:, :, 2])
    t_norm = np.linalg.norm(t, axis=1)
    # Too few neighbours, or the part runs along the normal here: no across axis.
    usable = (count >= 6) & (t_norm > 0.5)
    t = t / np.maximum(t_norm, 1e-12)[:, None]
    b = np.cross(n, t)

    out: list[tuple[NDArray, NDArray, float, float, bool]] = []
    for i in np.flatnonzero(usable):
        q_idx = np.asarray(tree.query_ball_point(p[i], reach), dtype=np.int64)
        d = part[q_idx] - p[i]
        # The cross-section, no deeper along the normal than the fingers reach past the centre.
        in_slab = (np.abs(d @ b[i]) < cfg.tube_radius_m) & (np.abs(d @ n[i]) < cfg.depth_m)
        q_idx, s = q_idx[in_slab], d[in_slab] @ t[i]
        hi = _contiguous_extent(s[s >= 0], gap)
        lo = -_contiguous_extent(-s[s <= 0], gap)
        # Voxel centroids sit up to half a voxel inside the part's outline.
        width = hi - lo + cfg.voxel_size_m
        if width < gap or width > reach or max(hi, -lo) > reach - gap:
            continue
        ends = q_idx[[np.argmin(np.abs(s - lo)), np.argmin(np.abs(s - hi))]]
        cos_ends = np.abs(normals[ends] @ t[i])
        observed = bool(np.all(cos_ends >= cos_cone))
        angle = float(np.arccos(np.clip(cos_ends.min(), -1.0, 1.0)))
        # Sharp-edged sides face away from the camera: assume them parallel, as for a hidden back.
        antipodality = 1.0 - angle / cfg.cone_rad if observed else cfg.hidden_pair_weight
        out.append((part[ends].mean(axis=0), t[i], width, antipodality, observed))
    if not out:
        return _Pairs(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, bool))
    centre, closing, width, antipodality, observed = zip(*out, strict=True)
    return _Pairs(np.array(centre), np.array(closing), np.array(width), np.array(antipodality),
                  np.array(observed))


@register_proposer("antipodal")
class AntipodalProposer:
    """Friction-cone antipodal pairs on the functional part, collision-checked on the scene.

    Args:
        config: the sampler's settings.
    """

    name = "antipodal"

    def __init__(self, config: AntipodalConfig | None = None) -> None:
        self.config = config or AntipodalConfig()

    def propose(self, scene: GraspScene, max_grasps: int, seed: int) -> GraspSet:
        cfg = self.config
        rng = np.random.default_rng(seed)
        part = voxel_downsample(scene.functional_part, cfg.voxel_size_m)
        if len(part) < cfg.min_grasped_points:
            log.warning("functional part has %d points after downsampling: no grasps", len(part))
            return GraspSet.empty()
        rest = voxel_downsample(scene.points[~scene.functional_mask], cfg.voxel_size_m)
        obstacles = np.concatenate([part, rest])
        is_part = np.arange(len(obstacles)) < len(part)
        may_be_held = is_part.copy()
        if cfg.part_dilation_m > 0 and len(rest):
            # Points just off the mask's edge may stand between the fingers: a segmenter's
            # boundary errors would otherwise reject every grasp of a thin handle. Only the
            # mask's own points count as held.
            near_part = cKDTree(part).query(rest, distance_upper_bound=cfg.part_dilation_m)[0]
            may_be_held[len(part):] = np.isfinite(near_part)
        normals = camera_normals(part, scene.camera_pose[:3, 3], cfg.normal_radius_m,
                                 cfg.normal_max_nn)

        contacts = rng.choice(len(part), size=min(cfg.num_contacts, len(part)), replace=False)
        tree = cKDTree(part)
        pairs = _Pairs.concat([_through_pairs(cfg, part, normals, contacts, tree),
                               _across_pairs(cfg, part, normals, contacts, tree)])
        width = pairs.part_width_m + 2 * cfg.finger_clearance_m
        fits = width <= cfg.gripper.max_width_m
        grasps = self._sweep(scene, pairs, width, fits, obstacles, is_part, may_be_held, rng)
        log.info("antipodal: %d contacts, %d observed pairs, %d collision-free grasps",
                 len(contacts), int(pairs.observed.sum()), len(grasps))
        return finish(grasps, max_grasps)

    def _sweep(self, scene: GraspScene, pairs: _Pairs, width: NDArray[np.float64],
               fits: NDArray[np.bool_], obstacles: NDArray[np.float64], is_part: NDArray[np.bool_],
               may_be_held: NDArray[np.bool_], rng: np.random.Generator) -> GraspSet:
        """Turn the approach around each pair's closing axis; keep the candidates that fit.

        ``is_part`` marks the obstacles of the functional part (they count as held between the
        fingers); ``may_be_held`` those that may lie there without rejecting the grasp.
        """
        cfg, gripper = self.config, self.config.gripper
        k = cfg.num_approaches
        y = pairs.closing[fits]
        centre, width, antipodality = pairs.centre[fits], width[fits], pairs.antipodality[fits]
        n_pairs = len(y)
        if n_pairs == 0:
            return GraspSet.empty()
        # Approaches x = cos(phi) e1 + sin(phi) e2 for k angles phi from a random phase per pair;
        # with e2 = y x e1 the height axis is z = x x y = sin(phi) e1 - cos(phi) e2.
        helper = np.where(np.abs(y[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        e1 = np.cross(y, helper)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(y, e1)
        phi = rng.uniform(0, 2 * np.pi / k, n_pairs)[:, None] + 2 * np.pi * np.arange(k) / k
        cos, sin = np.cos(phi), np.sin(phi)

        margin = cfg.clearance_full_m
        back = gripper.palm_offset_m + gripper.palm_thickness_m
        side = width / 2 + gripper.finger_thickness_m
        radius = np.linalg.norm(
            np.stack([np.full(n_pairs, max(back, cfg.depth_m)), side,
                      np.full(n_pairs, gripper.height_m / 2)], 1), axis=1) + margin
        near = cKDTree(obstacles).query_ball_point(centre, radius)
        pair_of = np.repeat(np.arange(n_pairs), [len(v) for v in near])
        point_of = np.concatenate([np.asarray(v, dtype=np.int64) for v in near])

        # Every (pair, nearby point) in the pair's (e1, e2, y) frame; only points near the
        # gripper's bounding box can touch it or cut its clearance.
        d = obstacles[point_of] - centre[pair_of]
        ly = np.sum(d * y[pair_of], axis=1)
        slab = np.abs(ly) < side[pair_of] + margin
        pair_of, point_of, d, ly = pair_of[slab], point_of[slab], d[slab], ly[slab]
        a = np.sum(d * e1[pair_of], axis=1)[:, None]
        b = np.sum(d * e2[pair_of], axis=1)[:, None]
        lx = a * cos[pair_of] + b * sin[pair_of]  # (M, k)
        lz = a * sin[pair_of] - b * cos[pair_of]
        pm, km = np.nonzero((lx > -back - margin) & (lx < cfg.depth_m + margin)
                            & (np.abs(lz) < gripper.height_m / 2 + margin))
        loc = np.stack([lx[pm, km], ly[pm], lz[pm, km]], axis=1)
        pair_m = pair_of[pm]
        candidate = pair_m * k + km
        n_cand = n_pairs * k
        body, region = gripper.distances(loc, width[pair_m], cfg.depth_m)
        inside = region == 0.0
        held = is_part[point_of[pm]] & inside
        allowed = may_be_held[point_of[pm]]
        grasped = np.bincount(candidate[held], minlength=n_cand)
        z_sum = np.bincount(candidate[held], weights=loc[held, 2], minlength=n_cand)
        # The grasped part belongs between the fingers and close to them; the rest of the scene
        # may not be there either. Clearance is 0 for a point inside the gripper or, off the
        # part, inside its closing region.
        obstacle_dist = np.where(allowed, body, np.minimum(body, region))
        other = ~(allowed & inside)
        clearance = np.full(n_cand, np.inf)
        np.minimum.at(clearance, candidate[other], obstacle_dist[other])

        approach = cos[..., None] * e1[:, None] + sin[..., None] * e2[:, None]  # (P, k, 3)
        palm = centre[:, None] - approach * (gripper.palm_offset_m + gripper.palm_thickness_m / 2)
        palm_hidden = DepthImage(scene).hidden(palm.reshape(-1, 3), cfg.occlusion_tolerance_m)

        # A voxel centroid may sit up to half a voxel from the surface points it stands for.
        keep = ((clearance > cfg.voxel_size_m / 2) & (grasped >= cfg.min_grasped_points)
                & ~palm_hidden)
        centring = 1.0 - np.abs(z_sum / np.maximum(grasped, 1)) / (gripper.height_m / 2)
        clearance_score = np.clip(clearance / cfg.clearance_full_m, 0.0, 1.0)
        w_a, w_c, w_m = cfg.weights
        score = (w_a * np.repeat(antipodality, k) + w_c * clearance_score
                 + w_m * np.clip(centring, 0.0, 1.0)) / (w_a + w_c + w_m)
        sel = np.flatnonzero(keep)
        pair_sel = sel // k
        return GraspSet(
            score=score[sel],
            width_m=width[pair_sel],
            height_m=np.full(len(sel), gripper.height_m),
            depth_m=np.full(len(sel), cfg.depth_m),
            rotation=grasp_rotation(approach.reshape(-1, 3)[sel], y[pair_sel]),
            translation=centre[pair_sel],
            object_id=np.full(len(sel), -1.0),
        )
