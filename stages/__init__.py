"""dex: dexterous manipulation of articulated objects from a prior dexterous grasp pose."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dex")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+local"


def _register_envs() -> None:
    """Register the task environments with gymnasium, lazily: `import stages` then
    ``gymnasium.make("dex/Laptop-v0")``; the env module (pybullet, torch) loads on first make."""
    try:
        import gymnasium
    except ImportError:  # an install without the RL stack still has the artifact tools
        return
    for task in ("Laptop", "Faucet", "Bucket", "Toilet"):
        env_id = f"dex/{task}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"stages.sim.tasks.envs:{task}Env")


_register_envs()
