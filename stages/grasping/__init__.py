"""Phase one's grasping: two-finger grasp proposals on the functional part.

- ``grasp_array``: graspnetAPI's 17-float grasp layout (``GraspSet``) and the parallel-jaw
  gripper it describes.
- ``proposers``: the backends, chosen by name (``antipodal``, ``contact-graspnet``, ``anygrasp``).
"""
