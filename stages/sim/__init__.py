"""The pybullet world: robot, objects, cameras and point clouds."""
