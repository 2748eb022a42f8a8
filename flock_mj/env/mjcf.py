"""MJCF for one episode: the city's buildings, K mocap UAVs drawn with sites only, their
rangefinders, cameras.
"""

from __future__ import annotations

import math

import numpy as np

from flock_mj.env.uav import UavConfig
from flock_mj.env.world import City

TALL_RGBA = "0.80 0.42 0.30 1"
"""Buildings taller than the flight altitude: geoms the rays can hit."""
SHORT_RGBA = "0.55 0.62 0.70 1"
"""Buildings at or below the altitude: sites, which rays never test."""
UAV_COLOURS = (
    (0.12, 0.47, 0.71), (1.0, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50),
    (0.74, 0.74, 0.13), (0.09, 0.75, 0.81),
)


def uav_rgba(i: int) -> str:
    r, g, b = UAV_COLOURS[i % len(UAV_COLOURS)]
    return f"{r} {g} {b} 1"


def _f(x: float) -> str:
    # 9 decimals: the model must hold the geometry the task collides with. Rounded to 4, a
    # building shifts by up to 5e-5 m and the fan turns by up to 7.5e-6 rad, which moves a
    # grazing ray's reading by millimetres.
    return f"{x:.9f}".rstrip("0").rstrip(".")


def build_xml(city: City, uav: UavConfig, arrival_radius: float) -> str:
    """The compiled-ready MJCF of `city` with K = len(city.start_positions) UAVs.

    Buildings taller than `uav.altitude` are cylinder geoms (`building_<i>`); the rest are cylinder
    sites of the same name, rendered but never tested by rays, since a horizontal ray at the
    altitude cannot meet them. UAVs are mocap bodies `uav_<k>` with sites only, so no ray ever
    hits a UAV; their rangefinders are `uav_<k>/rf_<j>`.
    """
    side = city.side
    k = len(city.start_positions)
    cx = cy = side / 2
    top_height = (side / 2) / math.tan(math.radians(45 / 2)) * 1.08 + 200.0
    parts = [
        '<mujoco model="flock_city">',
        '  <compiler angle="radian"/>',
        '  <option timestep="1"/>',
        f'  <size nuserdata="{4 * k}"/>',
        "  <visual>",
        '    <global offwidth="1920" offheight="1080" fovy="45"/>',
        '    <quality offsamples="0" numslices="12" numstacks="1" shadowsize="0"/>',
        '    <map znear="0.0005" zfar="4"/>',
        '    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>',
        "  </visual>",
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.86 0.88 0.84" '
        'rgb2="0.80 0.83 0.78" width="512" height="512"/>',
        '    <material name="ground" texture="grid" texrepeat="14 14"/>',
        "  </asset>",
        "  <worldbody>",
        f'    <light name="sun" directional="true" pos="{_f(cx)} {_f(cy)} 2000" dir="-0.3 -0.2 -1" '
        'castshadow="false"/>',
        f'    <geom name="ground" type="plane" pos="{_f(cx)} {_f(cy)} 0" '
        f'size="{_f(side)} {_f(side)} 1" material="ground"/>',
        f'    <camera name="top" pos="{_f(cx)} {_f(cy)} {_f(top_height)}" xyaxes="1 0 0 0 1 0" '
        'fovy="45"/>',
    ]
    for i, (x, y, r, h) in enumerate(city.buildings):
        kind = "geom" if h > uav.altitude else "site"
        rgba = TALL_RGBA if h > uav.altitude else SHORT_RGBA
        parts.append(
            f'    <{kind} name="building_{i}" type="cylinder" pos="{_f(x)} {_f(y)} {_f(h / 2)}" '
            f'size="{_f(r)} {_f(h / 2)}" rgba="{rgba}"/>'
        )
    tx, ty = city.target
    parts.append(
        f'    <site name="target" type="cylinder" pos="{_f(tx)} {_f(ty)} {_f(uav.altitude / 2)}" '
        f'size="{_f(arrival_radius)} {_f(uav.altitude / 2)}" rgba="0.1 0.8 0.2 0.35"/>'
    )
    angles = uav.rangefinder_angles()
    sensors = []
    for u, ((x, y), w) in enumerate(zip(city.start_positions, city.start_headings, strict=True)):
        rgba = uav_rgba(u)
        parts += [
            f'    <body name="uav_{u}" mocap="true" pos="{_f(x)} {_f(y)} {_f(uav.altitude)}" '
            f'euler="0 0 {_f(float(w))}">',
            f'      <site name="uav_{u}/hull" type="box" size="2.5 1.2 0.5" rgba="{rgba}"/>',
            f'      <site name="uav_{u}/nose" type="sphere" pos="3 0 0" size="1.2" rgba="{rgba}"/>',
        ]
        for j, a in enumerate(angles):
            parts.append(
                f'      <site name="uav_{u}/rf_{j}" size="0.2" rgba="1 1 1 0" '
                f'zaxis="{_f(math.cos(a))} {_f(math.sin(a))} 0"/>'
            )
            sensors.append(
                f'    <rangefinder name="uav_{u}/rf_{j}" site="uav_{u}/rf_{j}" '
                f'cutoff="{_f(uav.rangefinder_range)}"/>')
        parts.append("    </body>")
    centre = city.start_positions.mean(axis=0)
    parts += [
        f'    <body name="flock_anchor" mocap="true" pos="{_f(centre[0])} {_f(centre[1])} '
        f'{_f(uav.altitude)}">',
        '      <camera name="follow" pos="-260 -260 230" xyaxes="0.7071 -0.7071 0 0.38 0.38 0.84" '
        'fovy="45"/>',
        "    </body>",
    ]
    parts += ["  </worldbody>", "  <sensor>", *sensors, "  </sensor>", "</mujoco>"]
    return "\n".join(parts)


def building_mask(buildings: np.ndarray, altitude: float) -> np.ndarray:
    """(N,) bool: which buildings reach above `altitude` (and are therefore geoms)."""
    return buildings[:, 3] > altitude
