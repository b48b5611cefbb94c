"""Procedural laptops: a fixed base and a lid on a hinge along the back edge.

Object frame: base centred on the origin, front (the lid's free edge) along -x, hinge along
+y at the back top edge; q = 0 is closed, q grows as the lid opens.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.sim.objects.base import (
    JOINT_FRICTION_NM,
    LAPTOP_START_Q,
    LID_DONE_Q,
    holding_mass_kg,
)
from stages.sim.objects.builder import (
    JointSpec,
    LinkSpec,
    ObjectModel,
    box,
    prism,
    rounded,
    rounded_rect,
)

NOMINAL_LID_AREA_M2 = 0.33 * 0.23
NOMINAL_LID_MASS_KG = 0.4  # pybullet-physics.md: a 0.4 kg lid worked


def sample_params(rng: np.random.Generator, index: int) -> dict[str, Any]:
    """Shape parameters of one laptop (``index`` is unused: every laptop is one family)."""
    del index
    width = rng.uniform(0.28, 0.38)
    depth = width * rng.uniform(0.62, 0.80)
    lid_depth = depth * rng.uniform(0.96, 1.0)
    # As heavy as its area says, but never too heavy for the hinge friction to hold it open.
    lid_mass = min(NOMINAL_LID_MASS_KG * width * lid_depth / NOMINAL_LID_AREA_M2,
                   holding_mass_kg(lid_depth / 2, LAPTOP_START_Q))
    return {
        "width_m": rounded(width),
        "depth_m": rounded(depth),
        "base_thickness_m": rounded(rng.uniform(0.012, 0.024)),
        "lid_depth_m": rounded(lid_depth),
        "lid_thickness_m": rounded(rng.uniform(0.004, 0.012)),
        "corner_radius_m": rounded(rng.uniform(0.002, 0.016)),
        "max_open_rad": rounded(rng.uniform(2.0, 2.4)),
        "lid_mass_kg": rounded(lid_mass),
    }


def build(params: dict[str, Any], name: str) -> ObjectModel:
    """The laptop described by ``params``."""
    w, d, tb = params["width_m"], params["depth_m"], params["base_thickness_m"]
    dl, tl, rc = params["lid_depth_m"], params["lid_thickness_m"], params["corner_radius_m"]
    base = LinkSpec(
        name="base",
        visual=prism(rounded_rect(d, w, rc), 0.0, tb),
        collisions=[box((d, w, tb), (0.0, 0.0, tb / 2))],
        mass_kg=1.2,
        rgba=(0.55, 0.57, 0.6, 1.0),
    )
    # Lid frame at the hinge; the closed lid lies on the base, reaching forward along -x.
    outline = rounded_rect(dl, w, rc) + np.array([-dl / 2, 0.0])
    lid = LinkSpec(
        name="lid",
        visual=prism(outline, 0.0, tl),
        collisions=[box((dl, w, tl), (-dl / 2, 0.0, tl / 2))],
        mass_kg=params["lid_mass_kg"],
        rgba=(0.25, 0.27, 0.32, 1.0),
    )
    joint = JointSpec("lid_hinge", "base", "lid", xyz=(d / 2, 0.0, tb), axis=(0.0, 1.0, 0.0),
                      lower=0.0, upper=params["max_open_rad"])
    return ObjectModel(
        name=name,
        base=base,
        functional=lid,
        joint=joint,
        labels={"base": "base_body", "lid": "screen"},
        goal_point_local=(-dl, 0.0, tl / 2),  # middle of the lid's free edge
        start_q=LAPTOP_START_Q,
        done_q=LID_DONE_Q,
        progress_kind="linear",
        fixed_base=True,
        joint_friction_nm=JOINT_FRICTION_NM,
    )
