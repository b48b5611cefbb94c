"""Task environments by id, ManiSkill style: ``@register_env("dex/Laptop-v0")`` on the class.

The decorator records the class and registers the id with gymnasium, so that
``gymnasium.make("dex/Laptop-v0", split="test")`` works once ``stages.sim.tasks`` is imported
(or, with no import, ``gymnasium.make("stages.sim.tasks:dex/Laptop-v0")``). No TimeLimit
wrapper is added: the env truncates itself after its ``horizon`` option, which also sets the
t / horizon observation and the completion bonus.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium

from stages.core.errors import UnknownNameError

REGISTERED_ENVS: dict[str, type[gymnasium.Env]] = {}


def register_env(env_id: str) -> Callable[[type[gymnasium.Env]], type[gymnasium.Env]]:
    """Class decorator: register an env class under ``env_id`` (idempotent)."""

    def decorate(cls: type[gymnasium.Env]) -> type[gymnasium.Env]:
        REGISTERED_ENVS[env_id] = cls
        cls.env_id = env_id
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"{cls.__module__}:{cls.__name__}")
        return cls

    return decorate


def env_class(env_id: str) -> type[gymnasium.Env]:
    """The class registered as ``env_id``."""
    if env_id not in REGISTERED_ENVS:
        raise UnknownNameError(f"unknown env {env_id!r}; expected one of "
                               f"{', '.join(sorted(REGISTERED_ENVS))}")
    return REGISTERED_ENVS[env_id]
