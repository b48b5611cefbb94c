"""Every artifact schema dex reads and writes, in one place.

Bump a schema's ``version`` whenever its layout changes; readers refuse other versions with a
message that names the producing command.
"""

from __future__ import annotations

from stages.core.artifacts import ArraySpec, Schema, register_schema

OBJECTS = register_schema(
    Schema(
        name="dex.objects",
        version=1,
        producer="dex objects --task TASK --out OUT.zarr",
        arrays={"index": ArraySpec(("instance",), "int32")},
        description="catalogue of object instances of one task and split",
    )
)

SCENES = register_schema(
    Schema(
        name="dex.scenes",
        version=1,
        producer="dex capture-scene --task TASK --out OUT.zarr",
        arrays={
            # Initial-camera clouds, padded to a fixed point count; `valid` marks real points.
            "points": ArraySpec(("scene", "point", "xyz"), "float32"),  # robot base frame
            "points_cam": ArraySpec(("scene", "point", "xyz"), "float32"),  # camera optical frame
            "valid": ArraySpec(("scene", "point"), "bool"),
            "labels_gt": ArraySpec(("scene", "point"), "int8"),  # PointLabel; evaluation only
            "camera_K": ArraySpec(("scene", "row", "col"), "float64"),
            "camera_pose": ArraySpec(("scene", "row", "col"), "float64"),  # T_robot_cam
            "image_size": ArraySpec(("scene", "wh"), "int32"),
            "instance": ArraySpec(("scene",), "int32"),
            "seed": ArraySpec(("scene",), "int32"),  # placement seed
            "object_xyz": ArraySpec(("scene", "xyz"), "float64"),  # robot base frame
            "object_yaw": ArraySpec(("scene",), "float64"),
        },
        description="initial-camera captures of placed objects (phase one's input); "
        "`dex segment` adds `functional_mask` (scene, point) bool",
    )
)

INITS = register_schema(
    Schema(
        name="dex.inits",
        version=2,
        producer="dex plan-inits --task TASK --out OUT.zarr",
        arrays={
            "placement": ArraySpec(("init",), "int64"),  # index k of the planned placement
            "instance": ArraySpec(("init",), "int32"),
            "seed": ArraySpec(("init",), "int32"),  # placement seed: the env re-places the object
            "object_xyz": ArraySpec(("init", "xyz"), "float64"),  # robot base frame
            "object_yaw": ArraySpec(("init",), "float64"),
            "palm_pose": ArraySpec(("init", "row", "col"), "float64"),  # palm_center, robot base frame
            "grasp_qpos": ArraySpec(("init", "joint"), "float64"),  # 22: arm from IK + hand B
            "pregrasp_qpos": ArraySpec(("init", "joint"), "float64"),  # backed off, hand opened
            "mgp_qpos": ArraySpec(("init", "joint"), "float64"),  # palm position only, open hand
            "mgpr_qpos": ArraySpec(("init", "joint"), "float64"),  # position + rotation, open hand
            "hand_type": ArraySpec(("init",), "int8"),
            "valid": ArraySpec(("init",), "bool"),  # a reachable, collision-free grasp was found
        },
        description="planned initial grasps keyed by (instance, placement seed): the start "
        "states of the grasp-based init modes of the task environments",
    )
)

GRASPS = register_schema(
    Schema(
        name="dex.grasps",
        version=1,
        producer="dex propose-grasps SCENE.zarr --out OUT.zarr",
        arrays={
            # graspnetAPI's 17 floats: score, width, height, depth, R (3x3 row-major), t, object_id;
            # gripper frame x = approach, y = closing axis; R, t in the robot base frame.
            "grasps": ArraySpec(("scene", "grasp", "field"), "float32"),
            "count": ArraySpec(("scene",), "int32"),  # rows of `grasps` that are real, per scene
        },
        description="two-finger grasp proposals [R, t, w, score] on each scene's functional part",
    )
)

HAND_TABLE = register_schema(
    Schema(
        name="dex.hand_table",
        version=1,
        producer="dex build-hand-table --out data/hand_table.zarr",
        arrays={
            "width_m": ArraySpec(("bin",), "float32"),  # bin centres of the two-finger width
            "hand_qpos": ArraySpec(("bin", "hand_type", "joint"), "float32"),  # B: 16 hand joints
            # palm_center frame in the two-finger gripper frame, per bin and hand type
            "palm_in_gripper": ArraySpec(("bin", "hand_type", "row", "col"), "float64"),
            "fit_error_m": ArraySpec(("bin", "hand_type"), "float32"),  # fingertip fit residual
        },
        description="the mapping f(w) -> {B_i1..B_i4}: four Allegro hand types per width bin",
    )
)

DEXGRASPS = register_schema(
    Schema(
        name="dex.dexgrasps",
        version=1,
        producer="dex map-grasps GRASPS.zarr --scene SCENE.zarr --out OUT.zarr",
        arrays={
            # palm_center frame, robot base frame
            "palm_pose": ArraySpec(("scene", "candidate", "row", "col"), "float64"),
            "hand_qpos": ArraySpec(("scene", "candidate", "joint"), "float32"),  # B
            # the collision-free approach: backed off along -approach, hand opened
            "pregrasp_palm_pose": ArraySpec(("scene", "candidate", "row", "col"), "float64"),
            "pregrasp_hand_qpos": ArraySpec(("scene", "candidate", "joint"), "float32"),
            "hand_type": ArraySpec(("scene", "candidate"), "int8"),
            "source_grasp": ArraySpec(("scene", "candidate"), "int32"),  # row in dex.grasps
            "reject_reason": ArraySpec(("scene", "candidate"), "int8"),  # 0 = collision-free
            "camera_distance_m": ArraySpec(("scene", "candidate"), "float32"),
            "count": ArraySpec(("scene",), "int32"),
            "chosen": ArraySpec(("scene",), "int32"),  # winning candidate, -1 if none survived
        },
        description="dexterous grasps G = [R, t, B] mapped from two-finger grasps, with the "
        "collision check's verdict and the one closest to the camera chosen",
    )
)

IK = register_schema(
    Schema(
        name="dex.ik",
        version=1,
        producer="dex solve-ik DEXGRASPS.zarr --scene SCENE.zarr --out OUT.zarr",
        arrays={
            "grasp_qpos": ArraySpec(("scene", "joint"), "float64"),  # 22: arm + hand B
            "pregrasp_qpos": ArraySpec(("scene", "joint"), "float64"),  # collision-free approach
            "success": ArraySpec(("scene",), "bool"),
            "candidate": ArraySpec(("scene",), "int32"),  # the dexgrasp candidate solved, -1 none
            "position_error_m": ArraySpec(("scene",), "float64"),
            "rotation_error_rad": ArraySpec(("scene",), "float64"),
        },
        description="arm joint solutions for the chosen dexterous grasp and its pre-grasp",
    )
)

SEG_DATA = register_schema(
    Schema(
        name="dex.seg_data",
        version=1,
        producer="dex gen-data --task TASK --kind seg --out OUT.zarr",
        arrays={
            "sample": ArraySpec(("sample",), "int64"),  # index within the whole dataset
            "points": ArraySpec(("sample", "point", "xyz"), "float32"),  # robot base frame
            "labels": ArraySpec(("sample", "point"), "int8"),  # 1 functional part, 0 the rest
            "labels_gt": ArraySpec(("sample", "point"), "int8"),  # PointLabel
            "instance": ArraySpec(("sample",), "int32"),
            "functional_q": ArraySpec(("sample",), "float64"),
            "camera_pose": ArraySpec(("sample", "row", "col"), "float64"),  # T_robot_cam
        },
        description="initial-camera clouds above the table, functional part vs the rest, "
        "objects at varying degrees of task completion (PointNet1's training data)",
    )
)

PRETRAIN_DATA = register_schema(
    Schema(
        name="dex.pretrain_data",
        version=1,
        producer="dex gen-data --task TASK --kind pretrain --out OUT.zarr",
        arrays={
            "sample": ArraySpec(("sample",), "int64"),
            "points": ArraySpec(("sample", "point", "xyz"), "float32"),  # robot base frame
            # functional part 0, object body 1, arm 2, hand 3, -1 none
            "labels": ArraySpec(("sample", "point"), "int8"),
            "labels_gt": ArraySpec(("sample", "point"), "int8"),  # PointLabel
            "instance": ArraySpec(("sample",), "int32"),
            "robot_qpos": ArraySpec(("sample", "joint"), "float64"),
            "camera_pose": ArraySpec(("sample", "row", "col"), "float64"),  # T_robot_cam
        },
        description="RL-camera observation clouds with the robot near the object, 4-class "
        "labels (the PPO point branch's pretraining data)",
    )
)

MODEL = register_schema(
    Schema(
        name="dex.model",
        version=1,
        producer="dex train-seg DATA.zarr --val VAL.zarr --out OUT.zarr (or dex pretrain)",
        arrays={
            # Weights are under weights/<state-dict name>; meta.arch holds the architecture.
            "history/train_loss": ArraySpec(("epoch",), "float64"),
            "history/val_iou": ArraySpec(("epoch", "class"), "float64"),
        },
        description="a point-cloud segmentation net: weights, architecture, training record",
    )
)

RUN = register_schema(
    Schema(
        name="dex.run",
        version=1,
        producer="dex train --task TASK --init MODE --out OUT.zarr",
        arrays={
            # Policy weights under policy/<state-dict name>, Adam's state under optimizer/...
            "curve/step": ArraySpec(("point",), "int64"),  # env steps when evaluated
            "curve/success": ArraySpec(("point",), "float64"),  # test success rate
            "curve/progress": ArraySpec(("point",), "float64"),  # mean final progress
            "curve/return": ArraySpec(("point",), "float64"),  # mean undiscounted return
            "curve/length": ArraySpec(("point",), "float64"),  # mean episode length
        },
        description="a PPO training run: policy weights, optimizer state, its config and inputs, "
        "and the learning curve on fixed test episodes",
    )
)

EVAL = register_schema(
    Schema(
        name="dex.eval",
        version=1,
        producer="dex evaluate RUN.zarr --out OUT.zarr",
        arrays={
            "instance": ArraySpec(("episode",), "int32"),
            "placement_seed": ArraySpec(("episode",), "int32"),
            "reset_seed": ArraySpec(("episode",), "int64"),
            "planned": ArraySpec(("episode",), "bool"),  # a grasp was planned (grasp-based modes)
            "success": ArraySpec(("episode",), "bool"),
            "progress": ArraySpec(("episode",), "float64"),  # at the episode's end
            "return": ArraySpec(("episode",), "float64"),
            "length": ArraySpec(("episode",), "int32"),
        },
        description="a policy's deterministic evaluation: per-episode outcome on fixed episodes, "
        "per-object and per-task success in meta",
    )
)
