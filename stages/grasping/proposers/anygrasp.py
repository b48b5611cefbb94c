"""AnyGrasp, the paper's proposer, for users who have its SDK and a licence.

AnyGrasp (``from gsnet import AnyGrasp``) is closed: it needs CUDA, MinkowskiEngine 0.5.4, a
licence tied to one machine and a checkpoint that is not public, so it cannot be installed
with dex; where it is missing, building this backend raises a one-line ``DexError`` saying so.
Where it is present, the whole cloud goes to ``get_grasp`` in the camera frame (so its own
collision detection sees everything), cut to the box around the functional part, and the
grasps whose centres are off the functional part are dropped. The checkpoint path comes from
``$DEX_ANYGRASP_CHECKPOINT``.

Example:
    >>> proposer = AnyGraspProposer()   # DEX_ANYGRASP_CHECKPOINT=/path/checkpoint_detection.tar
    >>> grasps = proposer.propose(scene, max_grasps=50, seed=0)
"""

from __future__ import annotations

import logging
import os
import types
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from stages.core.errors import DexError
from stages.grasping.grasp_array import GraspSet
from stages.grasping.proposers import GraspScene, finish, register_proposer

log = logging.getLogger(__name__)

CHECKPOINT_ENV = "DEX_ANYGRASP_CHECKPOINT"


@dataclass(frozen=True)
class AnyGraspConfig:
    """Settings of the AnyGrasp backend (lengths in metres); the SDK's names where it has them."""

    checkpoint_path: str | None = None  # None reads $DEX_ANYGRASP_CHECKPOINT
    max_gripper_width: float = 0.1  # the SDK accepts at most 0.1
    gripper_height: float = 0.03
    lims_margin_m: float = 0.05  # the workspace box reaches this far past the functional part
    on_part_m: float = 0.015  # a grasp centre must be this close to a functional point


@register_proposer("anygrasp")
class AnyGraspProposer:
    """The AnyGrasp SDK's ``get_grasp`` with collision detection, restricted to the functional part.

    Args:
        config: the backend's settings.

    Raises:
        DexError: the SDK is not installed, or no checkpoint is given.
    """

    name = "anygrasp"

    def __init__(self, config: AnyGraspConfig | None = None) -> None:
        self.config = cfg = config or AnyGraspConfig()
        try:
            from gsnet import AnyGrasp
        except ImportError as e:
            raise DexError(
                "the anygrasp proposer needs the AnyGrasp SDK (`from gsnet import AnyGrasp`, with "
                "CUDA, MinkowskiEngine 0.5.4 and a licence for this machine), which is not "
                f"installed ({e}); use --proposer antipodal or contact-graspnet instead"
            ) from e
        checkpoint = cfg.checkpoint_path or os.environ.get(CHECKPOINT_ENV)
        if not checkpoint:
            raise DexError(f"the anygrasp proposer needs its checkpoint: set {CHECKPOINT_ENV} to "
                           "the path of the SDK's checkpoint_detection.tar")
        self.net = AnyGrasp(types.SimpleNamespace(
            checkpoint_path=checkpoint, max_gripper_width=min(cfg.max_gripper_width, 0.1),
            gripper_height=cfg.gripper_height, top_down_grasp=False, debug=False,
        ))
        self.net.load_net()

    def propose(self, scene: GraspScene, max_grasps: int, seed: int) -> GraspSet:
        del seed  # the SDK is deterministic and takes no seed
        cfg = self.config
        if not scene.functional_mask.any():
            return GraspSet.empty()
        points = scene.points_in_camera().astype(np.float32)
        part = points[scene.functional_mask]
        lo, hi = part.min(axis=0) - cfg.lims_margin_m, part.max(axis=0) + cfg.lims_margin_m
        lims = [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]]
        # The scenes carry no colour; the SDK wants some, in [0, 1].
        colors = np.full_like(points, 0.5)
        gg, _ = self.net.get_grasp(points, colors, lims=[float(v) for v in lims],
                                   apply_object_mask=True, dense_grasp=False,
                                   collision_detection=True)
        if gg is None or len(gg) == 0:
            return GraspSet.empty()
        gg = gg.nms().sort_by_score()
        grasps = GraspSet.from_array(np.asarray(gg.grasp_group_array)).transformed(scene.camera_pose)
        near = cKDTree(scene.functional_part).query(grasps.translation.astype(float))[0]
        log.info("anygrasp: %d grasps, %d on the functional part", len(grasps),
                 int((near <= cfg.on_part_m).sum()))
        return finish(grasps[near <= cfg.on_part_m], max_grasps)
