"""Articulated objects of the four tasks: procedural families and PartNet-Mobility folders.

Example::

    from stages.sim.objects import get_instance
    inst = get_instance("laptop", "train", 3)
    xyz_robot, yaw = inst.sample_placement(np.random.default_rng(0))
    inst.progress(1.0)

The generators, the PartNet loader and pybullet are imported on first use of a name that needs
them, so importing this package (as every CLI stage does) stays cheap.
"""

import importlib
from typing import Any

from stages.sim.objects.base import (
    GENERATOR_VERSION,
    N_INSTANCES,
    SPLITS,
    ObjectInstance,
    Placement,
    cache_root,
    check_instances,
    check_split,
    instance_count,
)

_LAZY = {
    "get_instance": "registry",
    "list_instances": "registry",
    "list_partnet_instances": "partnet",
    "objects_identity": "partnet",
    "check_same_objects": "partnet",
    "load_partnet_instance": "partnet",
    "SpawnedObject": "spawner",
    "base_link_position": "spawner",
    "spawn": "spawner",
}

__all__ = [
    "GENERATOR_VERSION",
    "N_INSTANCES",
    "SPLITS",
    "ObjectInstance",
    "Placement",
    "cache_root",
    "check_instances",
    "check_split",
    "instance_count",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
