"""The four DexArt tasks, one registered class each; the rules are in `config.TASK_RULES`."""

from __future__ import annotations

from stages.sim.tasks.base import ArticulationEnv
from stages.sim.tasks.registry import register_env


@register_env("dex/Laptop-v0")
class LaptopEnv(ArticulationEnv):
    """Open the laptop lid: progress > 0.95 while grasped (2 finger groups + palm)."""

    task = "laptop"


@register_env("dex/Faucet-v0")
class FaucetEnv(ArticulationEnv):
    """Turn the faucet handle more than 1.5 rad while grasped (2 finger groups + palm)."""

    task = "faucet"


@register_env("dex/Bucket-v0")
class BucketEnv(ArticulationEnv):
    """Lift the bucket by its bail: handle progress > 0.7 and the base lifted > 0.25 m."""

    task = "bucket"


@register_env("dex/Toilet-v0")
class ToiletEnv(ArticulationEnv):
    """Open the toilet lid: progress > 0.95 while grasped (2 finger groups, palm within 0.1 m)."""

    task = "toilet"


ENV_IDS: dict[str, str] = {cls.task: cls.env_id for cls in (LaptopEnv, FaucetEnv, BucketEnv, ToiletEnv)}
