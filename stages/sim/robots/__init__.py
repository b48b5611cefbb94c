"""The robot: xArm6 with dex's Allegro right hand (``data/robots/xarm6_allegro.urdf``).

- ``kinematics``: names, joint limits, imagined points and batched forward kinematics on
  pytorch-kinematics; needs no pybullet.
- ``xarm_allegro``: ``Robot``, the body in a pybullet world (motors, contacts, state).

Nothing is imported here, so ``kinematics`` stays free of pybullet.
"""
