"""Procedural toilets: a fixed body (pedestal, bowl, seat, tank) and a lid, the only moving part.

Object frame: bowl centred on the origin, front along -y (the task's base yaw -pi/2 turns it to
the robot), tank at the back (+y). The lid hinges about -x at its back edge, so q > 0 lifts the
front; the tank stops it at ``max_open_rad`` (past upright). Bowl shapes alternate with the
index (round, elongated), so every split has both. The lid outline is convex and is its own
collision mesh.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from stages.sim.objects.base import (
    JOINT_FRICTION_NM,
    LID_DONE_Q,
    TOILET_START_Q,
    holding_mass_kg,
)
from stages.sim.objects.builder import (
    JointSpec,
    LinkSpec,
    ObjectModel,
    Shape,
    box,
    convex_piece,
    ellipse,
    prism,
    revolve,
    ring_prism,
    rounded,
    tilted_box_ring,
)

BOWL_SHAPES = ("round", "elongated")
NOMINAL_LID_AREA_M2 = np.pi * 0.145 * 0.18
NOMINAL_LID_MASS_KG = 0.8  # pybullet-physics.md: a 0.8 kg lid
OUTLINE_POINTS = 32
HINGE_BEHIND_CUT_M = 0.01


def sample_params(rng: np.random.Generator, index: int) -> dict[str, Any]:
    """Shape parameters of one toilet; the bowl is ``BOWL_SHAPES[index % 2]``."""
    shape = BOWL_SHAPES[index % len(BOWL_SHAPES)]
    a = rng.uniform(0.13, 0.16)
    b = a * (rng.uniform(1.05, 1.15) if shape == "round" else rng.uniform(1.25, 1.4))
    cut = rng.uniform(0.75, 0.9)
    # The lid's centre is about half its length (hinge to front edge) from the hinge. A 0.8 kg
    # lid would fall shut from the start state against 0.5 N m of joint friction, so the lid is
    # as light as the friction needs to hold it there.
    lid_mass = min(NOMINAL_LID_MASS_KG * np.pi * a * b / NOMINAL_LID_AREA_M2,
                   holding_mass_kg((cut * b + HINGE_BEHIND_CUT_M + b) / 2, TOILET_START_Q))
    return {
        "bowl_shape": shape,
        "seat_half_width_m": rounded(a),
        "seat_half_length_m": rounded(b),
        "seat_height_m": rounded(rng.uniform(0.28, 0.36)),
        "seat_thickness_m": rounded(rng.uniform(0.012, 0.02)),
        "seat_ring_width_m": rounded(rng.uniform(0.035, 0.05)),
        "lid_thickness_m": rounded(rng.uniform(0.012, 0.025)),
        "lid_back_cut": rounded(cut),  # lid outline cut flat at cut * b
        "tank_width_ratio": rounded(rng.uniform(0.85, 1.1)),  # of the seat width
        "tank_depth_m": rounded(rng.uniform(0.1, 0.15)),
        "tank_height_m": rounded(rng.uniform(0.2, 0.32)),  # above the seat
        "pedestal_ratio": rounded(rng.uniform(0.45, 0.6)),
        "max_open_rad": rounded(rng.uniform(1.7, 1.85)),
        "lid_mass_kg": rounded(lid_mass),
    }


def _lid_outline(a: float, b: float, cut: float) -> np.ndarray:
    """The ellipse (a, b) cut flat at y = cut * b: convex, counter-clockwise."""
    t0 = np.arcsin(cut)  # the cut's angle on the ellipse
    # From the back left corner round the front to the back right one; the closing edge is the cut.
    t = np.linspace(np.pi - t0, 2 * np.pi + t0, OUTLINE_POINTS)
    return np.stack([a * np.cos(t), b * np.sin(t)], axis=1)


def _lid_points_at(outline: np.ndarray, y_hinge: float, thick: float, q: float) -> np.ndarray:
    """Lid corner points in the body frame (y, z relative to the hinge) at joint angle ``q``."""
    ys = np.concatenate([outline[:, 1], outline[:, 1]]) - y_hinge
    zs = np.concatenate([np.zeros(len(outline)), np.full(len(outline), thick)])
    # Rotation about -x by q.
    return np.stack([ys * np.cos(q) + zs * np.sin(q), -ys * np.sin(q) + zs * np.cos(q)], axis=1)


def build(params: dict[str, Any], name: str) -> ObjectModel:
    """The toilet described by ``params``."""
    p = params
    a, b = p["seat_half_width_m"], p["seat_half_length_m"]
    seat_h, seat_t, ring_w = p["seat_height_m"], p["seat_thickness_m"], p["seat_ring_width_m"]
    lid_t = p["lid_thickness_m"]
    z_bowl = 0.45 * seat_h  # where the bowl meets the pedestal
    k = b / a
    y_hinge = p["lid_back_cut"] * b + HINGE_BEHIND_CUT_M
    z_hinge = seat_h + seat_t

    outline = _lid_outline(a, b, p["lid_back_cut"])
    # Tank front where the lid, opened to its stop, leans on it.
    tank_top = z_hinge + p["tank_height_m"]
    lid_open = _lid_points_at(outline, y_hinge, lid_t, p["max_open_rad"])
    below_top = lid_open[:, 1] + z_hinge <= tank_top
    y_tank = y_hinge + max(0.01, float(lid_open[below_top, 0].max()) + 0.003)
    tank_w, tank_d = 2 * a * p["tank_width_ratio"], p["tank_depth_m"]
    z_tank0 = 0.6 * seat_h

    ped = p["pedestal_ratio"] * a
    pedestal = revolve(np.array([[0, 0], [ped * 1.15, 0], [ped, z_bowl], [0, z_bowl]]), 24, k)
    bowl = revolve(np.array([[0, z_bowl], [0.7 * a, z_bowl], [a, seat_h], [a - 0.02, seat_h],
                             [0.5 * a, z_bowl + 0.04], [0, z_bowl + 0.04]]), 32, k)
    seat = ring_prism(ellipse(a, b, OUTLINE_POINTS), ellipse(a - ring_w, b - ring_w, OUTLINE_POINTS),
                      seat_h, seat_h + seat_t)
    tank = trimesh.creation.box(extents=(tank_w, tank_d, tank_top - z_tank0))
    tank.apply_translation((0.0, y_tank + tank_d / 2, (tank_top + z_tank0) / 2))
    neck_y0 = 0.5 * b
    neck = trimesh.creation.box(extents=(1.2 * ped, y_tank + tank_d - neck_y0, z_tank0))
    neck.apply_translation((0.0, (neck_y0 + y_tank + tank_d) / 2, z_tank0 / 2))
    hinge_posts = []
    for x in (-0.5 * a, 0.5 * a):
        post = trimesh.creation.box(extents=(0.02, 0.03, seat_t + 0.01))
        post.apply_translation((x, y_hinge, seat_h + (seat_t + 0.01) / 2))
        hinge_posts.append(post)

    bowl_b, bowl_t = ellipse(0.7 * a, 0.7 * b, 16), ellipse(a, b, 16)
    shapes: list[Shape] = [
        box((2 * ped, 2 * ped * k, z_bowl), (0.0, 0.0, z_bowl / 2)),
        *tilted_box_ring(bowl_b, bowl_t, 0.02, z_bowl, seat_h),
        *tilted_box_ring(ellipse(a, b, 16), ellipse(a, b, 16), ring_w, seat_h, seat_h + seat_t),
        box((tank_w, tank_d, tank_top - z_tank0), (0.0, y_tank + tank_d / 2, (tank_top + z_tank0) / 2)),
        box(neck.extents, neck.bounds.mean(axis=0)),
    ]
    body = LinkSpec("base", trimesh.util.concatenate([pedestal, bowl, seat, tank, neck, *hinge_posts]),
                    shapes, mass_kg=20.0, rgba=(0.93, 0.93, 0.9, 1.0))

    lid_mesh = prism(outline - np.array([0.0, y_hinge]), 0.0, lid_t)
    lid = LinkSpec("lid", lid_mesh, [convex_piece(lid_mesh)], p["lid_mass_kg"],
                   rgba=(0.8, 0.82, 0.85, 1.0))
    joint = JointSpec("lid_hinge", "base", "lid", xyz=(0.0, y_hinge, z_hinge), axis=(-1.0, 0.0, 0.0),
                      lower=0.0, upper=p["max_open_rad"])
    return ObjectModel(
        name=name,
        base=body,
        functional=lid,
        joint=joint,
        labels={"base": "toilet_body", "lid": "lid"},
        goal_point_local=(0.0, -(b + y_hinge), lid_t / 2),  # middle of the lid's front edge
        start_q=TOILET_START_Q,
        done_q=LID_DONE_Q,
        progress_kind="linear",
        fixed_base=True,
        joint_friction_nm=JOINT_FRICTION_NM,
        extra={"lid_length_m": rounded(b + y_hinge), "tank_front_y_m": rounded(y_tank)},
    )
