"""Procedural buckets: a free, heavy body (round or square, maybe tapered) with a light bail.

Object frame: bottom centred on the origin. The bail pivots about +y on two ears below the
rim; q = 0 is the bail upright, q > 0 tips it down towards +x (the task's base yaw pi turns
that side to the robot). The bail rests down on a joint stop found at generation time: the
largest tilt (at most ``MAX_DOWN_RAD``) at which it still clears the wall. The wall is a ring
of boxes, so the moving body has convex collision shapes only. Body shapes alternate with the
index, so every split has both.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from stages.sim.objects.builder import (
    JointSpec,
    LinkSpec,
    ObjectModel,
    Shape,
    at_z,
    box,
    capsule_between,
    cylinder,
    loft,
    rounded,
    rounded_rect,
    tilted_box_ring,
    tube,
)

BODY_SHAPES = ("round", "square")
BOTTOM_THICKNESS_M = 0.012
MAX_DOWN_RAD = 1.45  # the bail lies almost level: reachable from above, as DexArt starts it
CLEARANCE_M = 0.003
WALL_SEGMENTS = 16
ARC_POINTS = 25


def sample_params(rng: np.random.Generator, index: int) -> dict[str, Any]:
    """Shape parameters of one bucket; the body is ``BODY_SHAPES[index % 2]``."""
    square = BODY_SHAPES[index % len(BODY_SHAPES)] == "square"
    return {
        "body_shape": BODY_SHAPES[index % len(BODY_SHAPES)],
        "bottom_radius_m": rounded(rng.uniform(0.075, 0.11)),  # half-side when square
        "taper": rounded(rng.uniform(1.0, 1.25)),  # top radius / bottom radius
        "height_m": rounded(rng.uniform(0.16, 0.26)),
        "wall_thickness_m": rounded(rng.uniform(0.006, 0.01)),
        "pivot_drop_m": rounded(rng.uniform(0.012, 0.03)),  # pivot below the rim
        # The bail: straight legs up from the ears, then a superellipse arc (exponent 2 is an
        # ellipse, higher is boxier) rising bail_rise_ratio * half-width above them. A square
        # body needs legs taller than its half-side, or the bail's arms would cut through the
        # flat side walls as it tips down; there the legs are derived, here only their extra.
        "bail_leg_extra_m": rounded(rng.uniform(0.0, 0.03)),
        "bail_rise_ratio": rounded(rng.uniform(0.5, 0.9) if square else rng.uniform(0.9, 1.3)),
        "bail_squareness": rounded(rng.uniform(2.5, 4.0) if square else rng.uniform(2.0, 3.0)),
        "bar_radius_m": rounded(rng.uniform(0.006, 0.009)),
        "grip": bool(rng.uniform() < 0.5),
        "grip_length_m": rounded(rng.uniform(0.07, 0.1)),
        "grip_radius_extra_m": rounded(rng.uniform(0.004, 0.006)),
        "body_mass_kg": rounded(rng.uniform(1.2, 1.8)),
        "handle_mass_kg": rounded(rng.uniform(0.08, 0.14)),
    }


def _outline(p: dict[str, Any], half: float) -> np.ndarray:
    if p["body_shape"] == "round":
        t = np.linspace(0.0, 2 * np.pi, WALL_SEGMENTS, endpoint=False)
        return half * np.stack([np.cos(t), np.sin(t)], axis=1)
    return rounded_rect(2 * half, 2 * half, 0.15 * half, n_corner=4)


def _outer_half(p: dict[str, Any], z: np.ndarray | float) -> np.ndarray | float:
    """Outer radius (half-side) of the wall at height ``z``."""
    rb = p["bottom_radius_m"]
    return rb + (p["taper"] - 1.0) * rb * np.asarray(z) / p["height_m"]


def _bail_path(w: float, leg: float, h: float, squareness: float) -> np.ndarray:
    """The bail's centreline in the handle frame (pivot axis along y through the origin)."""
    t = np.linspace(0.0, np.pi, ARC_POINTS)
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / squareness
    arc = np.stack([np.zeros_like(t), w * np.sign(c) * np.abs(c) ** e, leg + h * s**e], axis=1)
    if leg <= 0.0:
        return arc
    rise = np.linspace(0.0, leg, 4)[:-1]
    up = np.stack([np.zeros(3), np.full(3, w), rise], axis=1)
    down = up[::-1] * np.array([1.0, -1.0, 1.0])
    return np.vstack([up, arc, down])


def _down_angle(p: dict[str, Any], path: np.ndarray, z_pivot: float) -> float:
    """The largest tilt, up to MAX_DOWN_RAD, before the bail would touch the body."""
    margin = p["bar_radius_m"] + CLEARANCE_M
    height = p["height_m"]
    last_clear = 0.0
    for phi in np.arange(0.0, MAX_DOWN_RAD + 1e-9, 0.01):
        x = path[:, 2] * np.sin(phi)
        z = z_pivot + path[:, 2] * np.cos(phi)
        y = path[:, 1]
        radial = np.hypot(x, y) if p["body_shape"] == "round" else np.maximum(np.abs(x), np.abs(y))
        inside = (z > -margin) & (z < height + margin) & (radial < _outer_half(p, z) + margin)
        if inside.any():
            break
        last_clear = float(phi)
    return last_clear


def _body(p: dict[str, Any], z_pivot: float, ear_y: float) -> LinkSpec:
    h, t = p["height_m"], p["wall_thickness_m"]
    rb, rt = p["bottom_radius_m"], float(_outer_half(p, h))
    outer_b, outer_t = _outline(p, rb), _outline(p, rt)
    inner_t = _outline(p, rt - t)
    inner_b = _outline(p, rb - t)
    visual = loft([at_z(outer_b, 0.0), at_z(outer_t, h), at_z(inner_t, h),
                   at_z(inner_b, BOTTOM_THICKNESS_M)])
    shapes: list[Shape] = tilted_box_ring(outer_b, outer_t, t, 0.0, h)
    if p["body_shape"] == "round":
        shapes.append(cylinder(rb, BOTTOM_THICKNESS_M, (0.0, 0.0, BOTTOM_THICKNESS_M / 2)))
    else:
        shapes.append(box((2 * rb, 2 * rb, BOTTOM_THICKNESS_M), (0.0, 0.0, BOTTOM_THICKNESS_M / 2)))
    meshes = [visual]
    ear_len = ear_y - float(_outer_half(p, z_pivot)) + 0.004
    for side in (1.0, -1.0):
        centre = (0.0, side * (ear_y - ear_len / 2), z_pivot)
        ear = trimesh.creation.cylinder(radius=0.009, height=ear_len, sections=12)
        ear.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
        ear.apply_translation(centre)
        meshes.append(ear)
        shapes.append(cylinder(0.009, ear_len, centre, (np.pi / 2, 0.0, 0.0)))
    return LinkSpec("base", trimesh.util.concatenate(meshes), shapes, p["body_mass_kg"],
                    rgba=(0.3, 0.5, 0.75, 1.0))


def _bail(p: dict[str, Any], path: np.ndarray) -> LinkSpec:
    r = p["bar_radius_m"]
    meshes = [tube(path, r, sections=10)]
    stride = 3  # capsules over every third arc point: 8 convex pieces follow the bend closely
    knots = path[::stride] if (len(path) - 1) % stride == 0 else np.vstack([path[::stride], path[-1]])
    shapes: list[Shape] = [capsule_between(a, b, r) for a, b in zip(knots[:-1], knots[1:], strict=True)]
    if p["grip"]:
        apex = path[len(path) // 2]
        r_grip, length = r + p["grip_radius_extra_m"], p["grip_length_m"]
        grip = trimesh.creation.cylinder(radius=r_grip, height=length, sections=14)
        grip.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
        grip.apply_translation(apex)
        meshes.append(grip)
        shapes.append(cylinder(r_grip, length, apex, (np.pi / 2, 0.0, 0.0)))
    return LinkSpec("handle", trimesh.util.concatenate(meshes), shapes, p["handle_mass_kg"],
                    rgba=(0.9, 0.75, 0.2, 1.0))


def build(params: dict[str, Any], name: str) -> ObjectModel:
    """The bucket described by ``params``."""
    p = params
    z_pivot = p["height_m"] - p["pivot_drop_m"]
    rim_half = float(_outer_half(p, p["height_m"]))
    # Ears stand off the rim (wider than the wall at the pivot when tapered) by the bar radius
    # plus 8 mm, so the upright bail clears it.
    ear_y = rim_half + p["bar_radius_m"] + 0.008
    leg = p["bail_leg_extra_m"]
    if p["body_shape"] == "square":
        leg += rim_half + p["bar_radius_m"] + 0.01
    # A bail lower than the rim cannot tip down past it; raise it until it can.
    rise = max(leg + p["bail_rise_ratio"] * ear_y, rim_half + 0.02)
    path = _bail_path(ear_y, leg, rise - leg, p["bail_squareness"])
    down = _down_angle(p, path, z_pivot)
    joint = JointSpec("handle_pivot", "base", "handle", xyz=(0.0, 0.0, z_pivot), axis=(0.0, 1.0, 0.0),
                      lower=-down, upper=down, effort=10.0)
    return ObjectModel(
        name=name,
        base=_body(p, z_pivot, ear_y),
        functional=_bail(p, path),
        joint=joint,
        labels={"base": "bucket_body", "handle": "handle"},
        goal_point_local=(0.0, 0.0, float(rise)),  # the middle of the bail
        start_q=down,
        done_q=0.0,
        progress_kind="symmetric",
        fixed_base=False,
        joint_friction_nm=0.0,
        extra={"down_rad": rounded(down), "bail_rise_m": rounded(rise), "bail_leg_m": rounded(leg),
               "pivot_height_m": rounded(z_pivot)},
    )
