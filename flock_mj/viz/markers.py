"""What marks each UAV in a view, written into a MuJoCo scene: top-view discs with halos and
heading ticks, follow-view spheres, and rangefinder rays."""

from __future__ import annotations

from typing import Any

import numpy as np

from flock_mj.env.physics import FlockPhysics
from flock_mj.viz.views import CYLINDER, EYE, SPHERE, TopCamera, line, overlay_geom, uav_rgba

MARKER_RADIUS = 6.0
"""Top view: each UAV is an opaque disc of this radius (m) in its colour (a UAV site is ~5 m),
over a translucent halo of HALO_SCALE times that radius, so that a tight flock still shows every
UAV's centre."""
MARKER_MIN_PX = 4.0
"""... the disc being at least this many pixels in radius (and its halo HALO_SCALE times more),
so that the UAVs stand out at any video size (the city is ~3.4 m per pixel at 480 px)."""
HALO_SCALE = 2.0
HALO_ALPHA = 0.45
OUTLINE_PX = 1.5
"""Top view: a dark ring this wide around each disc, so it reads over trails, halos and roofs."""
OUTLINE_RGBA = np.array([0.08, 0.08, 0.08, 1.0], np.float32)
FOLLOW_MARKER_RADIUS = 2.5
"""Follow view: a small sphere over each UAV (the camera is ~430 m away)."""
TICK_WIDTH_PX = 2.0
"""A dark tick from each UAV's centre past its disc along its heading."""
FADED = 0.4
"""Opacity factor of UAVs that no longer fly."""
RAY_HIT_RGBA = (1.0, 0.15, 0.1, 0.9)
RAY_MISS_RGBA = (1.0, 1.0, 1.0, 0.3)


def top_markers(geoms: Any, i: int, top: TopCamera, radius: float, pos: np.ndarray,
                headings: np.ndarray, active: np.ndarray) -> int:
    """Writes the top view's markers from scene geom i on; returns the next free index.

    Each layer (translucent halos, dark rims, discs, then heading ticks) lies over every UAV's
    layer below, so a tight flock still shows each UAV's disc. Finished UAVs are faded.

    Args:
        geoms: the scene's geoms; top: the camera; radius: the disc's radius at the altitude, m;
        pos: (K, 3) positions; headings: (K,) rad; active: (K,) bool.
    """
    k = len(pos)
    fade = np.where(active, 1.0, FADED)
    heading = np.column_stack([np.cos(headings), np.sin(headings), np.zeros(k)])
    tip = top.lift(pos + heading * HALO_SCALE * radius, 1.5)[0]
    base = top.lift(pos, 1.5)[0]
    layers = ((0.6, HALO_SCALE * radius, None, HALO_ALPHA),
              (0.9, radius + OUTLINE_PX * top.metres_per_px, OUTLINE_RGBA, 1.0),
              (1.2, radius, None, 1.0))
    for dz, size, rgba, opacity in layers:
        centre, scale = top.lift(pos, dz)
        for u in range(k):
            alpha = opacity * fade[u]
            colour = uav_rgba(u, alpha) if rgba is None else rgba * [1, 1, 1, alpha]
            overlay_geom(geoms[i], CYLINDER, np.array([size * scale[u], 0.1, 0.0]),
                         centre[u], EYE, colour)
            geoms[i].specular = 0.0  # true colours: the sun's highlight would add ~18/255
            i += 1
    for u in range(k):
        line(geoms[i], base[u], tip[u], TICK_WIDTH_PX,
             np.array([0.1, 0.1, 0.1, 0.9 * fade[u]], np.float32))
        i += 1
    return i


def follow_markers(geoms: Any, i: int, pos: np.ndarray, active: np.ndarray) -> int:
    """Writes a sphere over each UAV from scene geom i on; returns the next free index."""
    centre = pos + np.array([0.0, 0.0, 3.5])
    for u in range(len(pos)):
        overlay_geom(geoms[i], SPHERE, np.full(3, FOLLOW_MARKER_RADIUS), centre[u], EYE,
                     uav_rgba(u, 1.0 if active[u] else FADED))
        geoms[i].specular = 0.0
        i += 1
    return i


def ray_segments(physics: FlockPhysics, data: Any, rf_sites: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K*R, 3) starts, (K*R, 3) ends and (K*R, 4) colours of every rangefinder ray (red: hit,
    white: miss, hidden for finished UAVs); rf_sites: (K, R) site ids of the rangefinders."""
    ranges, raw = physics.rangefinders(), physics.raw_rangefinders()
    hits = (raw >= 0.0) & (raw < physics.uav_config.rangefinder_range)  # clamped far hit: miss
    starts = data.site_xpos[rf_sites]  # (K, R, 3)
    dirs = data.site_xmat[rf_sites].reshape(*rf_sites.shape, 3, 3)[..., 2]
    ends = starts + dirs * ranges[..., None]
    colours = np.where(hits[..., None], np.array(RAY_HIT_RGBA, np.float32),
                       np.array(RAY_MISS_RGBA, np.float32))
    colours[~physics.uav_active()] = 0.0
    return (starts.reshape(-1, 3), ends.reshape(-1, 3),
            colours.reshape(-1, 4).astype(np.float32))
