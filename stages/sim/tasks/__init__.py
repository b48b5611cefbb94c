"""The task environments: the paper's MDP for laptop, faucet, bucket and toilet.

Importing this package registers ``dex/Laptop-v0``, ``dex/Faucet-v0``, ``dex/Bucket-v0`` and
``dex/Toilet-v0`` with gymnasium::

    import gymnasium
    import stages.sim.tasks  # noqa: F401

    env = gymnasium.make("dex/Laptop-v0", split="test", init_mode="fixed")
    obs, info = env.reset(seed=0)

- ``config``: `EnvConfig` (options), `RewardConfig`, `ControlConfig`, `TASK_RULES`.
- ``base``: `ArticulationEnv`, the env; ``envs``: the four registered classes.
- ``control``: the action into joint targets; ``inits``: the ``dex.inits`` reader.
- ``scripted``: scripted grasps and controllers, and `write_scripted_inits`.
"""

from stages.sim.tasks.envs import ENV_IDS, BucketEnv, FaucetEnv, LaptopEnv, ToiletEnv
from stages.sim.tasks.registry import REGISTERED_ENVS, env_class, register_env


def register_envs() -> None:
    """Register the four ids with gymnasium (done on import; calling it again is a no-op)."""
    for env_id, cls in REGISTERED_ENVS.items():
        register_env(env_id)(cls)


__all__ = [
    "ENV_IDS",
    "REGISTERED_ENVS",
    "BucketEnv",
    "FaucetEnv",
    "LaptopEnv",
    "ToiletEnv",
    "env_class",
    "register_env",
    "register_envs",
]
