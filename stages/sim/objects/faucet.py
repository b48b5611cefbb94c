"""Procedural faucets: a fixed column with a spout and a handle turning about the vertical.

Object frame: base plate centred on the origin, spout pointing along -x (towards the robot),
handle on top of the column. At q = 0 the handle points along -y; turning it (q > 0, about +z)
swings it through +x, away from the spout, so no handle style sweeps over the spout.
Handle styles cycle with the index (lever, cross, knob), so every split has all three.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from stages.sim.objects.base import FAUCET_TARGET_RAD, JOINT_FRICTION_NM
from stages.sim.objects.builder import (
    JointSpec,
    LinkSpec,
    ObjectModel,
    Shape,
    box,
    capsule_between,
    cylinder,
    prism,
    rounded,
    rounded_rect,
    tube,
)

HANDLE_STYLES = ("lever", "cross", "knob")
MAX_TURN_RAD = 0.75 * np.pi


def sample_params(rng: np.random.Generator, index: int) -> dict[str, Any]:
    """Shape parameters of one faucet; the handle style is ``HANDLE_STYLES[index % 3]``."""
    style = HANDLE_STYLES[index % len(HANDLE_STYLES)]
    body_shape = str(rng.choice(["round", "square"]))
    # A gooseneck rises above the column top; only a lever (which stays on the +x side) clears it.
    spout_style = str(rng.choice(["straight", "gooseneck"])) if style == "lever" else "straight"
    params: dict[str, Any] = {
        "handle_style": style,
        "body_shape": body_shape,
        "spout_style": spout_style,
        "plate_radius_m": rounded(rng.uniform(0.035, 0.055)),
        "plate_thickness_m": rounded(rng.uniform(0.008, 0.016)),
        "body_radius_m": rounded(rng.uniform(0.016, 0.028)),
        "body_height_m": rounded(rng.uniform(0.12, 0.24)),
        "spout_radius_m": rounded(rng.uniform(0.008, 0.013)),
        "spout_height_frac": rounded(rng.uniform(0.55, 0.8)),
        "spout_length_m": rounded(rng.uniform(0.08, 0.15)),
        "gooseneck_radius_m": rounded(rng.uniform(0.05, 0.08)),
        "hub_radius_m": rounded(rng.uniform(0.014, 0.02)),
        "hub_height_m": rounded(rng.uniform(0.012, 0.025)),
        "handle_mass_kg": rounded(rng.uniform(0.1, 0.2)),
    }
    if style == "lever":
        params |= {
            "lever_length_m": rounded(rng.uniform(0.10, 0.14)),
            "lever_width_m": rounded(rng.uniform(0.014, 0.022)),
            "lever_thickness_m": rounded(rng.uniform(0.010, 0.016)),
        }
    elif style == "cross":
        params |= {
            "arm_length_m": rounded(rng.uniform(0.035, 0.055)),
            "arm_radius_m": rounded(rng.uniform(0.006, 0.009)),
            "tip_radius_m": rounded(rng.uniform(0.009, 0.013)),
        }
    else:
        params |= {
            "knob_radius_m": rounded(rng.uniform(0.02, 0.032)),
            "knob_height_m": rounded(rng.uniform(0.03, 0.05)),
            "fin_width_m": rounded(rng.uniform(0.008, 0.012)),
            "fin_height_m": rounded(rng.uniform(0.012, 0.018)),
        }
    return params


def _spout_path(p: dict[str, Any], z_spout: float) -> np.ndarray:
    rb, rs = p["body_radius_m"], p["spout_radius_m"]
    if p["spout_style"] == "gooseneck":
        rg = p["gooseneck_radius_m"]
        # The neck rises clear of the hub and of the lever's width at q = 0.
        x0 = -(max(rb, p["hub_radius_m"]) + rs + 0.01)
        t = np.linspace(0.0, np.pi, 13)
        arc = np.stack([x0 - rg + rg * np.cos(t), np.zeros_like(t), z_spout + rg * np.sin(t)], 1)
        tip = arc[-1] - np.array([0.0, 0.0, 0.02])
        return np.vstack([[-rb * 0.5, 0.0, z_spout], arc, tip])
    end_x = -(rb + p["spout_length_m"])
    bend = np.array([[end_x + rs * (1 - np.cos(a)), 0.0, z_spout - rs * np.sin(a)]
                     for a in np.linspace(0.0, np.pi / 2, 4)])
    tip = np.array([[end_x, 0.0, z_spout - rs - 0.02]])
    return np.vstack([[[-rb * 0.5, 0.0, z_spout]], bend, tip])


def _body(p: dict[str, Any]) -> LinkSpec:
    tp, rb, hb = p["plate_thickness_m"], p["body_radius_m"], p["body_height_m"]
    z_top = tp + hb
    plate = trimesh.creation.cylinder(radius=p["plate_radius_m"], height=tp, sections=24)
    plate.apply_translation((0.0, 0.0, tp / 2))
    shapes: list[Shape] = [cylinder(p["plate_radius_m"], tp, (0.0, 0.0, tp / 2))]
    if p["body_shape"] == "round":
        column = trimesh.creation.cylinder(radius=rb, height=hb, sections=20)
        column.apply_translation((0.0, 0.0, tp + hb / 2))
        shapes.append(cylinder(rb, hb, (0.0, 0.0, tp + hb / 2)))
    else:
        column = prism(rounded_rect(2 * rb, 2 * rb, 0.2 * rb), tp, z_top)
        shapes.append(box((2 * rb, 2 * rb, hb), (0.0, 0.0, tp + hb / 2)))
    # A straight spout must pass under a cross's arms: keep it below the column top.
    z_spout = min(tp + p["spout_height_frac"] * hb, z_top - p["spout_radius_m"] - 0.008)
    path = _spout_path(p, z_spout)
    spout = tube(path, p["spout_radius_m"], sections=10)
    shapes += [capsule_between(a, b, p["spout_radius_m"]) for a, b in zip(path[:-1], path[1:], strict=True)
               if np.linalg.norm(b - a) > 1e-6]
    return LinkSpec("base", trimesh.util.concatenate([plate, column, spout]), shapes, mass_kg=1.0,
                    rgba=(0.75, 0.76, 0.78, 1.0))


def _handle(p: dict[str, Any]) -> tuple[LinkSpec, tuple[float, float, float]]:
    r_hub, h_hub = p["hub_radius_m"], p["hub_height_m"]
    hub = trimesh.creation.cylinder(radius=r_hub, height=h_hub, sections=20)
    hub.apply_translation((0.0, 0.0, h_hub / 2))
    meshes = [hub]
    shapes: list[Shape] = [cylinder(r_hub, h_hub, (0.0, 0.0, h_hub / 2))]
    style = p["handle_style"]
    if style == "lever":
        length, width, thick = p["lever_length_m"], p["lever_width_m"], p["lever_thickness_m"]
        z0 = 0.5 * h_hub
        outline = rounded_rect(width, length, 0.45 * width) + np.array([0.0, -length / 2])
        meshes.append(prism(outline, z0, z0 + thick))
        shapes.append(box((width, length, thick), (0.0, -length / 2, z0 + thick / 2)))
        goal = (0.0, -0.8 * length, z0 + thick / 2)  # near the free end, where a hand wraps
    elif style == "cross":
        arm, r_arm, r_tip = p["arm_length_m"], p["arm_radius_m"], p["tip_radius_m"]
        z = 0.6 * h_hub
        for a, b in (((-arm, 0, z), (arm, 0, z)), ((0, -arm, z), (0, arm, z))):
            meshes.append(tube(np.array([a, b], dtype=float), r_arm, sections=10))
            shapes.append(capsule_between(a, b, r_arm))
        for tip in ((arm, 0, z), (-arm, 0, z), (0, arm, z), (0, -arm, z)):
            ball = trimesh.creation.icosphere(subdivisions=1, radius=r_tip)
            ball.apply_translation(tip)
            meshes.append(ball)
            shapes.append(Shape("sphere", (r_tip,), tuple(float(v) for v in tip)))
        goal = (0.0, -arm, z)
    else:
        r_k, h_k = p["knob_radius_m"], p["knob_height_m"]
        fin_w, fin_h = p["fin_width_m"], p["fin_height_m"]
        knob = trimesh.creation.cylinder(radius=r_k, height=h_k, sections=24)
        knob.apply_translation((0.0, 0.0, h_k / 2))
        fin = prism(rounded_rect(fin_w, 1.8 * r_k, 0.4 * fin_w), h_k, h_k + fin_h)
        meshes += [knob, fin]
        shapes += [cylinder(r_k, h_k, (0.0, 0.0, h_k / 2)),
                   box((fin_w, 1.8 * r_k, fin_h), (0.0, 0.0, h_k + fin_h / 2))]
        goal = (0.0, -0.6 * r_k, h_k + fin_h / 2)  # on the fin, which gives the grip
    link = LinkSpec("handle", trimesh.util.concatenate(meshes), shapes, p["handle_mass_kg"],
                    rgba=(0.85, 0.35, 0.2, 1.0))
    return link, goal


def build(params: dict[str, Any], name: str) -> ObjectModel:
    """The faucet described by ``params``."""
    body = _body(params)
    handle, goal = _handle(params)
    z_top = params["plate_thickness_m"] + params["body_height_m"]
    joint = JointSpec("handle_joint", "base", "handle", xyz=(0.0, 0.0, z_top), axis=(0.0, 0.0, 1.0),
                      lower=0.0, upper=MAX_TURN_RAD)
    return ObjectModel(
        name=name,
        base=body,
        functional=handle,
        joint=joint,
        labels={"base": "base_body", "handle": "switch"},
        goal_point_local=goal,
        start_q=0.0,
        done_q=FAUCET_TARGET_RAD,
        progress_kind="linear",
        fixed_base=True,
        joint_friction_nm=JOINT_FRICTION_NM,
    )
