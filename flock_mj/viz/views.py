"""The pieces under `FlockRenderer`: one offscreen MuJoCo view per camera, the top camera's
projection (perspective or orthographic), and helpers that write overlay geoms into a scene.
"""

from __future__ import annotations

import math
import os
from typing import Any

import mujoco
import numpy as np

from flock_mj.env.mjcf import uav_colour
from flock_mj.viz.gl import INSTALL_HINTS, RenderBackendError

LINE, CYLINDER, SPHERE, BOX, PLANE = (
    mujoco.mjtGeom.mjGEOM_LINE, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE,
    mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_PLANE)
EYE = np.eye(3).ravel()
"""Identity rotation, as mjv_initGeom takes it."""
_ZERO = np.zeros(3)


def apply_view_settings(m: Any) -> None:
    """Rendering-only fixes to the compiled model, applied before the GL context is made.

    MuJoCo 4.0.1 draws cylinders without their caps at numstacks=1 (buildings look hollow from
    above and flat disc markers vanish), so at least 2 stacks. The MJCF's lights sum to ~1.6x on
    an upward face, which washes every roof out to white; these sum to ~1.0 on roofs and markers,
    so top-down colours are the true ones, and leave walls darker for depth.
    """
    m.vis.quality.numstacks = max(int(m.vis.quality.numstacks), 2)
    m.vis.headlight.ambient[:] = 0.3
    m.vis.headlight.diffuse[:] = 0.3
    m.light_diffuse[:] = 0.4


def uav_rgba(u: int, alpha: float = 1.0) -> np.ndarray:
    """(4,) float32 colour of UAV u: `flock_mj.env.mjcf.uav_colour` with `alpha`."""
    return np.array([*uav_colour(u), alpha], np.float32)


def overlay_geom(geom: Any, kind: int, size: np.ndarray, pos: np.ndarray, mat: np.ndarray,
                 rgba: np.ndarray) -> None:
    """Makes the scene geom `geom` an overlay of type `kind`: `mjv_initGeom`, and every field
    that it leaves as it was.

    `mjv_initGeom` does not set objtype, objid, category, segid, transparent or camdist, and a
    scene slot beyond `update_scene`'s geoms holds whatever its memory held (a fresh scene is
    not zeroed). `mjr_render` reads objtype, so a stale value changed a few pixels from one
    renderer to the next: the same state gave different frames.
    """
    mujoco.mjv_initGeom(geom, kind, size, pos, mat, rgba)
    geom.objtype = mujoco.mjtObj.mjOBJ_UNKNOWN
    geom.objid = -1
    geom.category = mujoco.mjtCatBit.mjCAT_DECOR
    geom.segid = -1
    geom.transparent = int(rgba[3] < 1.0)
    geom.camdist = 0.0


def line(geom: Any, a: np.ndarray, b: np.ndarray, width: float, rgba: np.ndarray) -> None:
    """Makes `geom` a line from a to b (world, metres), `width` pixels wide."""
    overlay_geom(geom, LINE, _ZERO, _ZERO, EYE, rgba)
    mujoco.mjv_connector(geom, LINE, width, np.asarray(a, float), np.asarray(b, float))


class TopCamera:
    """Where the fixed `top` camera sees things: its eye, its projection and its scale.

    Overlays of the top view are drawn on the camera ray through their true point but lifted to
    `lift_level` (above every roof), so they land on the same pixel and no building hides them:
    straight up for an orthographic camera, toward the eye for a perspective one.

    Args:
        m: the compiled model (`top` is a world-body camera looking straight down).
        altitude: the flight altitude, metres.
        lift_level: height of the overlay layer, metres.
        height: pixels of the view's height.
    """

    def __init__(self, m: Any, altitude: float, lift_level: float, height: int):
        top = m.camera("top").id
        self.eye = np.array(m.cam_pos[top], float)  # a world-body camera: world frame
        self.orthographic = int(m.cam_projection[top]) == mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
        self.lift_level = lift_level
        fovy = float(m.cam_fovy[top])  # degrees, or the view's height in metres if orthographic
        extent = fovy if self.orthographic else (
            2 * (self.eye[2] - altitude) * math.tan(math.radians(fovy) / 2))
        self.metres_per_px = extent / height
        """Metres per pixel at the flight altitude."""

    def lift(self, p: np.ndarray, dz: float) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) points on the camera rays through `p` at lift_level + dz, and (...,) factors
        by which lengths there shrink to keep their size in pixels."""
        level = self.lift_level + dz
        if self.orthographic:
            out = np.array(p, float)
            out[..., 2] = level
            return out, np.ones(out.shape[:-1])
        eye = self.eye
        scale = (eye[2] - level) / (eye[2] - p[..., 2])
        return eye + (p - eye) * scale[..., None], scale


class View:
    """One camera with its own Renderer, so that its overlay geoms persist between frames."""

    def __init__(self, model: Any, camera: str, width: int, height: int, max_geom: int):
        self.camera = camera
        try:
            self.renderer = mujoco.Renderer(model, height, width, max_geom=max_geom)
        except ValueError:
            raise
        except Exception as e:  # GL context and loader failures surface as assorted types
            raise RenderBackendError(
                f"cannot create an OpenGL context (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL', '<unset>')}): {e}. "
                f"{'; '.join(INSTALL_HINTS.values())}; see flock_mj.viz.gl.select_backend") from e
        self.geoms = self.renderer.scene.geoms  # a tuple of maxgeom wrappers: build it once
        self.buffer = np.empty((height, width, 3), np.uint8)
        self.base = -1  # scene.ngeom after update_scene when the trail was last written
        self.written = 0  # trail segments already in the scene
        self._ground_index = 0

    def ground_as_box(self, model: Any, ground: int) -> None:
        """Redraws the ground plane, in the scene only, as a thin box with the same material.

        llvmpipe spends ~3/4 of a top-down frame on MuJoCo's plane (~50 ms vs ~12 ms of CPU at
        640x480, same look), so the scene's plane becomes a box of the plane's extent.
        """
        geoms, n = self.geoms, self.renderer.scene.ngeom
        i = self._ground_index
        if not (i < n and geoms[i].type == PLANE and geoms[i].objid == ground):
            found = [j for j in range(n) if geoms[j].type == PLANE and geoms[j].objid == ground]
            if not found:
                return
            i = self._ground_index = found[0]
        g = geoms[i]
        rgba, matid, texuniform = g.rgba.copy(), g.matid, g.texuniform
        texrepeat = g.texrepeat.copy()
        half = model.geom_size[ground]
        mujoco.mjv_initGeom(g, BOX, np.array([half[0], half[1], 0.5]),
                            model.geom_pos[ground] - [0.0, 0.0, 0.5], EYE, rgba)
        g.matid, g.texuniform = matid, texuniform
        g.texrepeat[:] = texrepeat

    def close(self) -> None:
        self.renderer.close()
