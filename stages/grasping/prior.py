"""The grasp prior, one placement at a time: segment -> propose -> map -> collide -> IK.

Phase one of the method as library code. The single stages (`dex segment`, `dex propose-grasps`,
`dex map-grasps`, `dex solve-ik`) run one step over a whole artifact and call the per-step
functions here (:func:`map_scene`, :func:`solve_scene`); :class:`GraspPrior` chains all of them
for one capture and is what `dex plan-inits` and `bench/grasp.py` run. Scene ``index`` seeds the
random steps the way the single stages seed scene ``index`` of an artifact, so the chain and the
stages run one after the other give the same joint angles.

Besides the grasp, a plan holds the start states of the two weaker priors the paper compares
with: MGP (the palm at the pre-grasp position, home orientation, open hand) and MGPR (the
pre-grasp palm pose, open hand). They start from the pre-grasp pose, backed off the part, so an
open hand does not start inside it.

Example::

    prior = GraspPrior("laptop", PriorSettings(), segmenter=OracleSegmenter())  # datasets.scenes
    plan = prior.plan(capture, index=0)
    plan.grasp_qpos, plan.seconds    # (22,) start joints; seconds per step
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stages.core.errors import ConfigError
from stages.core.seeding import derive_seed
from stages.datasets.scenes import Segmenter
from stages.grasping.collision import ArmCloudChecker, HandModel
from stages.grasping.grasp_array import GraspSet
from stages.grasping.hand_map import (
    DEFAULT_HAND_TYPES,
    DEFAULT_TABLE_PATH,
    PALM_FACE_X_M,
    DexterousGrasps,
    HandTable,
    RejectReason,
    Selection,
    SelectionConfig,
    hand_types_named,
    map_to_hand_types,
    select_grasps,
    split_hand_types,
)
from stages.grasping.ik import ArmIK, GraspIK, solve_first_reachable
from stages.grasping.proposers import DEFAULT_PROPOSER, GraspScene, check_contacts, get_proposer
from stages.sim.tasks.control import ARM_DOF, HAND_DOF

STEPS: tuple[str, ...] = ("segment", "propose", "map_collide", "ik", "priors")
N_JOINTS = ARM_DOF + HAND_DOF


@dataclass(frozen=True)
class MapSettings:
    """How two-finger grasps become dexterous grasps and which survive (`dex map-grasps`)."""

    width_clearance_m: float = 0.01  # added to each grasp width: fingertips start off the part
    pregrasp_opening_m: float = 0.03  # the pre-grasp hand is shaped for a part this much wider
    pregrasp_backoff_m: float = 0.05  # the pre-grasp palm stands this far back along the approach
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    # The hand types each two-finger grasp maps to (``HAND_TYPE_NAMES``): the paper's four by
    # default; "front_pinch" (ours) puts the palm on a lid's edge, "back_hook" (ours) on its top.
    hand_types: tuple[str, ...] = split_hand_types(DEFAULT_HAND_TYPES)

    def __post_init__(self) -> None:
        hand_types_named(self.hand_types)


@dataclass(frozen=True)
class IKSettings:
    """The arm IK of `dex solve-ik`."""

    batch: int = 8  # candidates per batched solve
    rounds: int = 2  # seed rounds per solve
    seeds_per_round: int = 8  # seeds per target and round
    seed: int = 0  # root of the random IK seeds
    # A cloud point within this of the arm's collision meshes (at the grasp or the pre-grasp)
    # rules the candidate out; the hand is checked by map-grasps.
    arm_margin_m: float = 0.005


CHOOSE_RULES: tuple[str, ...] = ("camera", "goal", "palm")


@dataclass(frozen=True)
class PriorSettings:
    """Everything a plan depends on besides the capture and the segmenter."""

    proposer: str = DEFAULT_PROPOSER
    # Which collision-free candidate wins: "camera", the one closest to the initial camera (the
    # paper's rule), or "goal", the one whose palm is closest to the functional part's goal point
    # (where the task's "grasped" rule wants the palm), or "palm", the one whose palm face is
    # closest to the segmented functional part (the laptop's and faucet's "grasped" needs the
    # palm touching it).
    choose: str = "camera"
    # Hand types that win over the others whatever their rank (ours; empty: the paper's rule
    # alone): the chosen grasp is the best-ranked reachable candidate of these types, and one
    # of another type only where none of these is collision-free and reachable. The bucket's
    # pinches and tripods on the bail let go of it when the arm lifts; its power wraps hold.
    prefer_hand_types: tuple[str, ...] = ()
    max_grasps: int = 50
    # First contacts the antipodal proposer samples on the functional part (ours; None: its
    # default, 128). Grasps at a lid's free edge, the back hook's, come from the few contacts
    # within 2 cm of it: on 120 placements of laptop test instance 6, back hooks were found on
    # 69 with 128, 98 with 512, 107 with 1024.
    contacts: int | None = None
    seed: int = 0  # root seed of the proposer and of the segmenter's sub-cloud draws
    table_path: Path = DEFAULT_TABLE_PATH
    mapping: MapSettings = field(default_factory=MapSettings)
    ik: IKSettings = field(default_factory=IKSettings)

    def __post_init__(self) -> None:
        check_contacts(self.proposer, self.contacts)
        if self.prefer_hand_types:
            hand_types_named(self.prefer_hand_types)
            missing = [n for n in self.prefer_hand_types if n not in self.mapping.hand_types]
            if missing:
                raise ConfigError(f"preferred hand types {', '.join(missing)} are not among the "
                                  f"hand types {', '.join(self.mapping.hand_types)}; add them to "
                                  "--hand-types")


def map_scene(
    grasps: GraspSet,
    cloud: NDArray[np.floating],
    camera_position: NDArray[np.floating],
    table_top_z_m: float,
    table: HandTable,
    model: HandModel,
    settings: MapSettings = MapSettings(),
) -> tuple[DexterousGrasps, Selection]:
    """One scene's two-finger grasps to dexterous candidates, and the verdict on each."""
    candidates = map_to_hand_types(grasps, table, settings.width_clearance_m,
                                   settings.pregrasp_opening_m, settings.pregrasp_backoff_m,
                                   hand_types_named(settings.hand_types))
    verdict = select_grasps(candidates, cloud, camera_position, table_top_z_m, model,
                            settings.selection)
    return candidates, verdict


def preferred_first(rank: NDArray[np.floating], hand_type: NDArray[np.integer],
                    preferred: tuple[str, ...]) -> NDArray[np.int64]:
    """(K,) a rank that puts the candidates of the ``preferred`` hand types first, each group in
    the order of ``rank`` (lowest first; ties keep their index order: lexsort is stable)."""
    other = ~np.isin(hand_type, [int(t) for t in hand_types_named(preferred)])
    order = np.lexsort((np.asarray(rank, np.float64), other))
    positions = np.empty(len(order), np.int64)
    positions[order] = np.arange(len(order))
    return positions


def palm_face_distances(palm_pose: NDArray[np.floating], points: NDArray[np.floating]
                        ) -> NDArray[np.float64]:
    """(K,) each palm's face centre to the nearest of ``points`` (inf when there are none)."""
    from scipy.spatial import cKDTree

    face = palm_pose[:, :3, 3] + PALM_FACE_X_M * palm_pose[:, :3, 0]
    if len(points) == 0:
        return np.full(len(face), np.inf)
    return cKDTree(np.asarray(points, np.float64)).query(face)[0]


def solve_scene(
    ik: ArmIK,
    palm_pose: NDArray[np.floating],
    pregrasp_palm_pose: NDArray[np.floating],
    reject_reason: NDArray[np.integer],
    rank: NDArray[np.floating],
    cloud: NDArray[np.floating],
    batch: int = 8,
    arm_margin_m: float = 0.005,
) -> GraspIK:
    """IK for the kept candidates of one scene, lowest ``rank`` first (the camera distance: the
    paper's rule), until one is reachable with its pre-grasp and the arm at both is clear of
    the scene ``cloud``."""
    kept = np.flatnonzero(np.asarray(reject_reason) == RejectReason.NONE)
    order = kept[np.argsort(np.asarray(rank)[kept], kind="stable")]
    arm_check = ArmCloudChecker(cloud, margin_m=arm_margin_m) if len(order) else None
    return solve_first_reachable(ik, palm_pose, pregrasp_palm_pose, order, batch, arm_check)


@dataclass(frozen=True)
class PlannedGrasp:
    """One placement's grasp prior.

    Attributes:
        valid: a collision-free, reachable grasp was found.
        palm_pose: (4, 4) the chosen grasp's palm_center pose, robot base frame (NaN if none).
        hand_type: its ``HandType`` (-1 if none).
        grasp_qpos: (22,) arm from IK + hand B (NaN if none).
        pregrasp_qpos: (22,) the pre-grasp: backed off, hand opened.
        mgp_qpos: (22,) MGP's start: pre-grasp palm position, home palm rotation, open hand.
        mgpr_qpos: (22,) MGPR's start: pre-grasp palm pose, open hand.
        grasp_count: two-finger grasps proposed.
        reject_counts: (len(RejectReason),) candidates per reject reason (0 = kept).
        arm_collisions: reachable candidates passed over because the arm touched the scene.
        functional_points: points the segmenter called functional.
        seconds: per step of ``STEPS``.
    """

    valid: bool
    palm_pose: NDArray[np.float64]
    hand_type: int
    grasp_qpos: NDArray[np.float64]
    pregrasp_qpos: NDArray[np.float64]
    mgp_qpos: NDArray[np.float64]
    mgpr_qpos: NDArray[np.float64]
    grasp_count: int
    reject_counts: NDArray[np.int32]
    arm_collisions: int
    functional_points: int
    seconds: dict[str, float]


class GraspPrior:
    """Phase one for one task: holds the proposer, hand table, hand model and IK solver.

    Args:
        task: laptop, faucet, bucket or toilet (sets the table height).
        settings: the steps' settings.
        segmenter: the functional-part segmenter (:class:`~stages.datasets.scenes.ModelSegmenter` or
            :class:`~stages.datasets.scenes.OracleSegmenter`).
    """

    def __init__(self, task: str, settings: PriorSettings, segmenter: Segmenter) -> None:
        from stages.sim.cameras import table_top_z
        from stages.sim.tasks.scripted import OPEN_HAND
        from stages.sim.world import HOME_QPOS

        self.task = task
        self.settings = settings
        self.segmenter = segmenter
        self.proposer = get_proposer(settings.proposer, settings.contacts)
        self.table = HandTable.read(settings.table_path)
        self.model = HandModel()
        s = settings.ik
        self.ik = ArmIK(seeds_per_round=s.seeds_per_round, rounds=s.rounds, seed=s.seed)
        self.table_z = table_top_z(task)
        self.home_palm_rotation = self.ik.forward(HOME_QPOS[None, :ARM_DOF])[0, :3, :3]
        self.open_hand = np.asarray(OPEN_HAND, np.float64)

    def plan(self, points: NDArray[np.floating], labels: NDArray[np.int8] | None,
             camera_pose: NDArray[np.floating], camera_K: NDArray[np.floating],
             image_size: tuple[int, int], index: int,
             goal_point: NDArray[np.floating] | None = None) -> PlannedGrasp:
        """Plan the grasp of one initial-camera capture.

        Args:
            points: (N, 3) the capture's cloud, robot base frame.
            labels: (N,) its ground truth (the oracle segmenter needs it), or None.
            camera_pose: (4, 4) ``T_robot_cam``; camera_K: (3, 3); image_size: (w, h).
            index: the scene's index: seeds the proposer and the segmenter's draws.
            goal_point: (3,) the functional part's goal point, robot base frame (``choose``
                "goal" ranks the candidates by their palm's distance to it).
        """
        seconds: dict[str, float] = {}
        clock = time.perf_counter()

        def lap(step: str) -> None:
            nonlocal clock
            now = time.perf_counter()
            seconds[step] = now - clock
            clock = now

        points = np.asarray(points, np.float32)
        mask = self.segmenter(self.task, points, labels, index)
        lap("segment")
        scene = GraspScene(points.astype(np.float64), mask, np.asarray(camera_pose, np.float64),
                           np.asarray(camera_K, np.float64), (int(image_size[0]), int(image_size[1])))
        s = self.settings
        grasps = self.proposer.propose(scene, s.max_grasps, derive_seed(s.seed, index))
        lap("propose")
        candidates, verdict = map_scene(grasps, scene.points, scene.camera_pose[:3, 3], self.table_z,
                                        self.table, self.model, s.mapping)
        lap("map_collide")
        if s.choose == "goal":
            if goal_point is None:
                raise ValueError("choose='goal' needs the goal point")
            rank = np.linalg.norm(candidates.palm_pose[:, :3, 3] - np.asarray(goal_point), axis=1)
        elif s.choose == "palm":
            rank = palm_face_distances(candidates.palm_pose, scene.points[mask])
        else:
            rank = verdict.camera_distance_m
        if s.prefer_hand_types:
            rank = preferred_first(rank, candidates.hand_type, s.prefer_hand_types)
        result = solve_scene(self.ik, candidates.palm_pose, candidates.pregrasp_palm_pose,
                             verdict.reject_reason, rank, scene.points,
                             s.ik.batch, s.ik.arm_margin_m)
        lap("ik")
        nan22 = np.full(N_JOINTS, np.nan)
        c = result.candidate
        palm_pose, hand_type = np.full((4, 4), np.nan), -1
        grasp_q = pregrasp_q = mgp_q = mgpr_q = nan22
        if c >= 0:
            palm_pose, hand_type = candidates.palm_pose[c], int(candidates.hand_type[c])
            grasp_q = np.concatenate([result.grasp_arm_qpos, candidates.hand_qpos[c]])
            pregrasp_q = np.concatenate([result.pregrasp_arm_qpos, candidates.pregrasp_hand_qpos[c]])
            mgp_q, mgpr_q = self._weaker_priors(candidates.pregrasp_palm_pose[c], result.pregrasp_arm_qpos)
        lap("priors")
        reject = np.bincount(verdict.reject_reason.astype(np.intp), minlength=len(RejectReason))
        return PlannedGrasp(c >= 0, palm_pose, hand_type, grasp_q, pregrasp_q, mgp_q, mgpr_q,
                            len(grasps), reject.astype(np.int32), result.arm_collisions,
                            int(mask.sum()), seconds)

    def _weaker_priors(self, pregrasp_pose: NDArray[np.float64], pregrasp_arm: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """MGP's and MGPR's start joints (NaN arm where IK finds none)."""
        mgpr_arm = pregrasp_arm  # the pre-grasp's own arm solution holds its palm pose
        mgp_pose = pregrasp_pose.copy()
        mgp_pose[:3, :3] = self.home_palm_rotation
        solved = self.ik.solve(mgp_pose[None], reference=pregrasp_arm[None])
        mgp_arm = solved.qpos[0] if solved.success[0] else np.full(ARM_DOF, np.nan)
        return (np.concatenate([mgp_arm, self.open_hand]),
                np.concatenate([mgpr_arm, self.open_hand]))
