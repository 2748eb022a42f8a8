"""MJCF of a flock's model: building slots, K mocap UAVs drawn with sites only, their
rangefinders, cameras. One model is compiled per (flock size, building capacity); every reset
writes a new city into its slots (`FlockPhysics.load_city`), with no XML.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco

from flock_mj.env.columns import FLIGHT_COLUMNS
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
HIDDEN_Z = -1000.0
"""Unused building slots sit this far below the ground: no ray at the altitude meets them, and
their alpha 0 keeps them out of rays and pictures alike."""


def uav_colour(i: int) -> tuple[float, float, float]:
    """RGB of UAV i: one colour cycle for the model, the videos and the figures."""
    return UAV_COLOURS[i % len(UAV_COLOURS)]


@dataclasses.dataclass(frozen=True)
class ModelLayout:
    """What fixes a compiled model: everything but the city itself."""

    num_uavs: int
    capacity: int
    """Building slots of each kind (tall geoms, short sites): the world's building count."""
    side: float
    arrival_radius: float
    uav: UavConfig


def top_view_extent(side: float) -> float:
    """Height in metres the orthographic top camera shows: the city with an 8% margin."""
    return 1.08 * side


def _f(x: float) -> str:
    # repr: the shortest text that reads back as the same double, so that a model compiled from
    # this XML holds exactly the geometry that `load_city` writes into a reused one.
    return repr(float(x))


def _rgba(text: str, alpha: float) -> str:
    return " ".join([*text.split()[:3], _f(alpha)])


STATIC_FRAMES = hasattr(mujoco.mjtEnableBit, "mjENBL_SLEEP")
"""Whether this MuJoCo has the sleep flag (3.4 and later), which the model enables so that
`mj_kinematics` leaves the frames of static bodies' geoms and sites as they are: the buildings
are geoms and sites of the world body, which never moves, so each step recomputes only the
mocap UAVs. Every frame is recomputed where the model may have changed (`physics.every_frame`):
each city written (`FlockPhysics.load_city`), each reset's sensing, `FlockPhysics.forward()` and
the renderer's camera update."""


def _option() -> str:
    if STATIC_FRAMES:
        return '  <option timestep="1"><flag sleep="enable"/></option>'
    return '  <option timestep="1"/>'


def _header(layout: ModelLayout) -> list[str]:
    side, k = layout.side, layout.num_uavs
    cx = cy = side / 2
    top_height = (side / 2) / math.tan(math.radians(45 / 2)) * 1.08 + 200.0
    return [
        '<mujoco model="flock_city">',
        '  <compiler angle="radian"/>',
        _option(),
        f'  <size nuserdata="{FLIGHT_COLUMNS * k}"/>',
        "  <visual>",
        '    <global offwidth="1920" offheight="1080" fovy="45"/>',
        '    <quality offsamples="0" numslices="12" numstacks="1" shadowsize="0"/>',
        '    <map znear="0.0005" zfar="4" haze="0.5"/>',
        '    <rgba haze="0.88 0.92 0.96 1"/>',
        '    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>',
        "  </visual>",
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.86 0.88 0.84" '
        'rgb2="0.80 0.83 0.78" width="512" height="512"/>',
        '    <material name="ground" texture="grid" texrepeat="14 14"/>',
        '    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.52 0.68 0.88" '
        'rgb2="0.88 0.92 0.96" width="64" height="384"/>',
        "  </asset>",
        "  <worldbody>",
        f'    <light name="sun" directional="true" pos="{_f(cx)} {_f(cy)} 2000" '
        'dir="-0.3 -0.2 -1" castshadow="false"/>',
        f'    <geom name="ground" type="plane" pos="{_f(cx)} {_f(cy)} 0" '
        f'size="{_f(side)} {_f(side)} 1" material="ground"/>',
        # Orthographic: buildings stand straight and trails never cross roofs. Its fovy is the
        # view's height in metres, which the XML caps below 180; `top_view_extent` sets it.
        f'    <camera name="top" pos="{_f(cx)} {_f(cy)} {_f(top_height)}" xyaxes="1 0 0 0 1 0" '
        'projection="orthographic" fovy="179"/>',
    ]


def _buildings(layout: ModelLayout, city: City | None) -> list[str]:
    """Slots `building_<j>` (geoms, for tall buildings) and `low_building_<j>` (sites)."""
    altitude = layout.uav.altitude
    tall = [b for b in (city.buildings if city is not None else []) if b[3] > altitude]
    short = [b for b in (city.buildings if city is not None else []) if b[3] <= altitude]
    parts = []
    for kind, name, rgba, filled in (("geom", "building", TALL_RGBA, tall),
                                     ("site", "low_building", SHORT_RGBA, short)):
        for j in range(layout.capacity):
            if j < len(filled):
                x, y, r, h = filled[j]
                pos, size, alpha = f"{_f(x)} {_f(y)} {_f(h / 2)}", f"{_f(r)} {_f(h / 2)}", 1.0
            else:
                pos, size, alpha = f"0 0 {_f(HIDDEN_Z)}", "1 1", 0.0
            parts.append(f'    <{kind} name="{name}_{j}" type="cylinder" pos="{pos}" '
                         f'size="{size}" rgba="{_rgba(rgba, alpha)}"/>')
    return parts


def _uavs(layout: ModelLayout, city: City | None) -> tuple[list[str], list[str]]:
    uav = layout.uav
    angles = uav.rangefinder_angles()
    parts, sensors = [], []
    for u in range(layout.num_uavs):
        x, y = city.start_positions[u] if city is not None else (0.0, 0.0)
        w = city.start_headings[u] if city is not None else 0.0
        rgba = " ".join(_f(c) for c in uav_colour(u)) + " 1"
        parts += [
            f'    <body name="uav_{u}" mocap="true" pos="{_f(x)} {_f(y)} {_f(uav.altitude)}" '
            f'euler="0 0 {_f(w)}">',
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
    return parts, sensors


def build_xml(layout: ModelLayout, city: City | None = None) -> str:
    """The MJCF of `layout`, with `city` written into its slots (None: every slot hidden).

    Buildings taller than the altitude fill the geom slots `building_<j>` in their order in
    `city.buildings`; the rest fill the site slots `low_building_<j>`, rendered but never tested
    by rays (a horizontal ray at the altitude cannot meet them). UAVs are mocap bodies `uav_<k>`
    with sites only, so no ray ever hits a UAV; their rangefinders are `uav_<k>/rf_<j>`.
    """
    uav = layout.uav
    parts = _header(layout) + _buildings(layout, city)
    tx, ty = city.target if city is not None else (0.0, 0.0)
    parts.append(
        f'    <site name="target" type="cylinder" pos="{_f(tx)} {_f(ty)} {_f(uav.altitude / 2)}" '
        f'size="{_f(layout.arrival_radius)} {_f(uav.altitude / 2)}" rgba="0.1 0.8 0.2 0.35"/>'
    )
    bodies, sensors = _uavs(layout, city)
    parts += bodies
    centre = city.start_positions.mean(axis=0) if city is not None else (0.0, 0.0)
    parts += [
        f'    <body name="flock_anchor" mocap="true" pos="{_f(centre[0])} {_f(centre[1])} '
        f'{_f(uav.altitude)}">',
        '      <camera name="follow" pos="-260 -260 230" xyaxes="0.7071 -0.7071 0 0.38 0.38 0.84" '
        'fovy="45"/>',
        "    </body>",
    ]
    parts += ["  </worldbody>", "  <sensor>", *sensors, "  </sensor>", "</mujoco>"]
    return "\n".join(parts)
