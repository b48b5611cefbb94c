"""Phase two: PPO from the grasp prior.

- ``config``: `RLSettings`, every PPO and env setting of a run, documented in one place.
- ``envs``: the task envs in worker processes; ``policy``: the paper's network, weights as arrays.
- ``trainer``: training with upstream SB3 PPO, the learning curve, checkpoints and resume.
- ``evaluation``: deterministic episodes, the same for any worker count; ``runs``: dex.run I/O.
"""
