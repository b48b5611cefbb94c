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
        version=1,
        producer="dex plan-inits --task TASK --out OUT.zarr",
        arrays={
            "instance": ArraySpec(("init",), "int32"),
            "seed": ArraySpec(("init",), "int32"),  # placement seed: the env re-places the object
            "object_xyz": ArraySpec(("init", "xyz"), "float64"),  # robot base frame
            "object_yaw": ArraySpec(("init",), "float64"),
            "palm_pose": ArraySpec(("init", "row", "col"), "float64"),  # palm frame, robot base frame
            "grasp_qpos": ArraySpec(("init", "joint"), "float64"),  # 22: arm from IK + hand B
            "mgp_qpos": ArraySpec(("init", "joint"), "float64"),  # palm position only, open hand
            "mgpr_qpos": ArraySpec(("init", "joint"), "float64"),  # position + rotation, open hand
            "hand_type": ArraySpec(("init",), "int8"),
            "valid": ArraySpec(("init",), "bool"),  # a reachable, collision-free grasp was found
        },
        description="planned initial grasps keyed by (instance, placement seed): the start "
        "states of the grasp-based init modes of the task environments",
    )
)
