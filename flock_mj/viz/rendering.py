"""Episode videos: top-down and follow views with UAV markers, trails and rangefinder rays, as MP4.

The GL backend is fixed when MuJoCo is first imported; scripts call
`flock_mj.viz.gl.select_backend()` first (see that module). Overlays are extra geoms written
into `mujoco.Renderer.scene` after `update_scene`. Each view has its own Renderer; trail segments never change once drawn, and
`update_scene` leaves the scene beyond its own geoms alone, so each frame writes only the new and
the moving geoms (Python's per-geom cost, ~5 µs, would otherwise dominate long episodes).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import mujoco
import numpy as np
from tqdm import tqdm

from flock_mj.env.mjcf import UAV_COLOURS
from flock_mj.env.physics import FlockPhysics
from flock_mj.env.suite import FlockEnvironment
from flock_mj.errors import ConfigError
from flock_mj.evaluation.rollout import EpisodeResult, Policy, Recording, run_episode
from flock_mj.viz.gl import INSTALL_HINTS, RenderBackendError

CAMERAS = ("both", "top", "follow")
"""`camera` choices: "both" puts top (left) and follow (right) side by side."""
MARKER_RADIUS = 12.0
"""Top view: each UAV is a flat disc of this radius (m) in its colour; a UAV site is only ~5 m."""
MARKER_MIN_PX = 4.0
"""... and of at least this many pixels, so that small videos still show the UAVs."""
FOLLOW_MARKER_RADIUS = 2.5
"""Follow view: a small sphere over each UAV (the camera is ~430 m away)."""
TRAIL_WIDTH_PX = 2.0
RAY_WIDTH_PX = 1.0
TICK_WIDTH_PX = 1.0
"""A dark tick from each UAV's centre along its heading."""
MAX_TRAIL_GEOMS = 20_000
"""Trails are thinned to every n-th step so that all UAVs' trails fit in this many segments."""
RAY_HIT_RGBA = (1.0, 0.15, 0.1, 0.9)
RAY_MISS_RGBA = (1.0, 1.0, 1.0, 0.3)
_LINE, _CYLINDER, _SPHERE, _BOX, _PLANE = (
    mujoco.mjtGeom.mjGEOM_LINE, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE,
    mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_PLANE)
_EYE = np.eye(3).ravel()
_ZERO = np.zeros(3)


def _apply_view_settings(m: Any) -> None:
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


def _rgba(k: int, alpha: float = 1.0) -> np.ndarray:
    return np.array([*UAV_COLOURS[k % len(UAV_COLOURS)], alpha], np.float32)


def _line(geom: Any, a: np.ndarray, b: np.ndarray, width: float, rgba: np.ndarray) -> None:
    mujoco.mjv_initGeom(geom, _LINE, _ZERO, _ZERO, _EYE, rgba)
    mujoco.mjv_connector(geom, _LINE, width, np.asarray(a, float), np.asarray(b, float))


class _View:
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
        if not (i < n and geoms[i].type == _PLANE and geoms[i].objid == ground):
            found = [j for j in range(n) if geoms[j].type == _PLANE and geoms[j].objid == ground]
            if not found:
                return
            i = self._ground_index = found[0]
        g = geoms[i]
        rgba, matid, texuniform = g.rgba.copy(), g.matid, g.texuniform
        texrepeat = g.texrepeat.copy()
        half = model.geom_size[ground]
        mujoco.mjv_initGeom(g, _BOX, np.array([half[0], half[1], 0.5]),
                            model.geom_pos[ground] - [0.0, 0.0, 0.5], _EYE, rgba)
        g.matid, g.texuniform = matid, texuniform
        g.texrepeat[:] = texrepeat


class FlockRenderer:
    """Renders frames of a physics' current state; build it after `env.reset()` (which recompiles).

    Every `frame()` call also extends the trails, so call it once per step. Close it explicitly
    (or use it as a context manager): OSMesa raises at exit otherwise.

    In the top view every overlay is drawn on the camera ray through its true point but lifted
    above the tallest building, so it lands on the same pixel and no roof can hide it.
    """

    def __init__(self, physics: FlockPhysics, *, camera: str = "both", width: int = 640,
                 height: int = 480, show_rays: bool = False, trail: bool = True,
                 max_frames: int = 501):
        """Args:
            physics: the environment's physics, already reset.
            camera: one of `CAMERAS`.
            width, height: pixels of each view; "both" frames are (height, 2 * width, 3).
            show_rays: draw each flying UAV's rangefinder rays (red: hit, white: miss).
            trail: draw each UAV's path so far in its colour.
            max_frames: frames expected (reset + steps); sets how far trails are thinned.

        Raises:
            ConfigError: unknown camera, or a size the model's offscreen buffer cannot hold.
            RenderBackendError: no OpenGL context could be created.
        """
        if camera not in CAMERAS:
            raise ConfigError(f"camera = {camera!r}; allowed: {list(CAMERAS)}")
        m, d = physics.model.ptr, physics.data.ptr
        if not (0 < width <= m.vis.global_.offwidth and 0 < height <= m.vis.global_.offheight):
            raise ConfigError(f"view size {width}x{height} outside 1..{m.vis.global_.offwidth} x "
                              f"1..{m.vis.global_.offheight} (the model's offscreen buffer)")
        self._physics, self._m, self._d = physics, m, d
        self._width, self._height = width, height
        k, nr = physics.num_uavs, physics.uav_config.num_rangefinders
        self._k, self._altitude = k, physics.uav_config.altitude
        self._rf_sites = np.array([[m.site(f"uav_{u}/rf_{j}").id for j in range(nr)]
                                   for u in range(k)]).reshape(k, nr)
        self._show_rays, self._trail = show_rays, trail
        self._stride = max(1, math.ceil(k * max_frames / MAX_TRAIL_GEOMS))
        self._history: list[np.ndarray] = []  # (K, 3) trail points, every stride-th frame
        self._segments: list[tuple[int, np.ndarray, np.ndarray]] = []  # (uav, from, to)
        self._frame_count = 0
        top = m.camera("top").id
        self._top_eye = np.array(m.cam_pos[top], float)  # a world-body camera: world frame
        heights = physics.buildings()[:, 3]
        self._lift_level = max(self._altitude, float(heights.max()) if len(heights) else 0.0) + 5
        metres_per_px = (2 * (self._top_eye[2] - self._altitude)
                         * math.tan(math.radians(m.cam_fovy[top]) / 2) / height)
        self._top_radius = max(MARKER_RADIUS, MARKER_MIN_PX * metres_per_px)
        self._ground = m.geom("ground").id
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0  # rays are ours
        _apply_view_settings(m)
        trail_geoms = k * max_frames // self._stride if trail else 0
        max_geom = m.ngeom + m.nsite + k * (3 + nr) + trail_geoms + 64
        names = ("top", "follow") if camera == "both" else (camera,)
        self._views: list[_View] = []
        try:
            for name in names:
                self._views.append(_View(m, name, width, height, max_geom))
        except Exception:
            self.close()
            raise

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, 3) of the frames `frame()` returns."""
        return (self._height, self._width * len(self._views), 3)

    def frame(self) -> np.ndarray:
        """Advances the trails to the current state and renders it: uint8 `shape`."""
        ph = self._physics
        pos = np.column_stack([ph.uav_positions(), np.full(self._k, self._altitude)])
        active = ph.uav_active()
        if self._trail and self._frame_count % self._stride == 0:
            self._extend_trail(pos)
        self._frame_count += 1
        if any(v.camera == "follow" for v in self._views):
            ph.move_camera_anchor(pos[active, :2].mean(axis=0) if active.any()
                                  else pos[:, :2].mean(axis=0))
        mujoco.mj_camlight(self._m, self._d)  # camera poses: neither sense() nor reset sets them
        headings = ph.uav_headings()
        rays = self._ray_segments() if self._show_rays else None
        for view in self._views:
            view.renderer.update_scene(self._d, camera=view.camera, scene_option=self._option)
            view.ground_as_box(self._m, self._ground)
            self._draw(view, pos, headings, active, rays)
            view.renderer.render(out=view.buffer)
        if len(self._views) == 1:
            return self._views[0].buffer.copy()
        return np.concatenate([v.buffer for v in self._views], axis=1)

    def close(self) -> None:
        for view in self._views:
            view.renderer.close()
        self._views = []

    def __enter__(self) -> FlockRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------
    # Overlays
    def _extend_trail(self, pos: np.ndarray) -> None:
        if self._history:
            prev = self._history[-1]
            for u in np.flatnonzero(np.hypot(*(pos - prev)[:, :2].T) > 1e-6):
                self._segments.append((int(u), prev[u], pos[u]))
        self._history.append(pos)

    def _lift(self, p: np.ndarray, dz: float) -> tuple[np.ndarray, np.ndarray]:
        """Top view: the point on the camera ray through `p` at the overlay level + dz, and the
        factor by which lengths there shrink to keep their size in pixels."""
        eye = self._top_eye
        scale = (eye[2] - (self._lift_level + dz)) / (eye[2] - p[..., 2])
        return eye + (p - eye) * scale[..., None], scale

    def _place(self, top: bool, p: np.ndarray, dz: float) -> np.ndarray:
        return self._lift(p, dz)[0] if top else p + np.array([0.0, 0.0, dz])

    def _draw(self, view: _View, pos: np.ndarray, headings: np.ndarray, active: np.ndarray,
              rays: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> None:
        scene, geoms, k = view.renderer.scene, view.geoms, self._k
        top = view.camera == "top"
        i = scene.ngeom
        if i != view.base:  # a different scene layout: every trail segment is rewritten
            view.base, view.written = i, 0
        centre, scale = self._lift(pos, 1.0) if top else (pos + np.array([0.0, 0.0, 3.5]),
                                                               np.ones(k))
        radius = self._top_radius if top else FOLLOW_MARKER_RADIUS
        tip = self._place(top, pos + np.column_stack(
            [np.cos(headings), np.sin(headings), np.zeros(k)]) * 1.8 * radius, 1.5)
        base_tick = self._place(top, pos, 1.5)
        last = self._history[-1] if self._history else pos
        for u in range(k):
            alpha = 1.0 if active[u] else 0.4
            r = radius * scale[u]
            mujoco.mjv_initGeom(geoms[i], _CYLINDER if top else _SPHERE,
                                np.array([r, 0.3, 0.0]) if top else np.full(3, r), centre[u],
                                _EYE, _rgba(u, alpha))
            geoms[i].specular = 0.0  # true colours: the sun's highlight would add ~18/255
            i += 1
            if top:
                _line(geoms[i], base_tick[u], tip[u], TICK_WIDTH_PX,
                      np.array([0.15, 0.15, 0.15, 0.8 * alpha], np.float32))
                i += 1
        if self._trail:
            a, b = self._place(top, last, 0.0), self._place(top, pos, 0.0)
            for u in range(k):
                _line(geoms[i], a[u], b[u], TRAIL_WIDTH_PX, _rgba(u))
                i += 1
        if rays is not None:
            starts, ends, colours = rays
            a, b = self._place(top, starts, 0.5), self._place(top, ends, 0.5)
            for j in range(len(a)):
                _line(geoms[i], a[j], b[j], RAY_WIDTH_PX, colours[j])
                i += 1
        fits = min(len(self._segments), len(geoms) - i)  # more frames than max_frames: cut
        for s in range(view.written, fits):
            u, p, q = self._segments[s]
            _line(geoms[i + s], self._place(top, p, 0.0), self._place(top, q, 0.0),
                  TRAIL_WIDTH_PX, _rgba(u))
        view.written = max(view.written, fits)
        scene.ngeom = i + view.written

    def _ray_segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K*R, 3) starts, (K*R, 3) ends and (K*R, 4) colours of every rangefinder ray."""
        ph = self._physics
        ranges, raw = ph.rangefinders(), ph.raw_rangefinders()
        hits = (raw >= 0.0) & (raw < ph.uav_config.rangefinder_range)  # a clamped far hit: miss
        starts = self._d.site_xpos[self._rf_sites]  # (K, R, 3)
        dirs = self._d.site_xmat[self._rf_sites].reshape(*self._rf_sites.shape, 3, 3)[..., 2]
        ends = starts + dirs * ranges[..., None]
        colours = np.where(hits[..., None], np.array(RAY_HIT_RGBA, np.float32),
                           np.array(RAY_MISS_RGBA, np.float32))
        colours[~ph.uav_active()] = 0.0  # hidden
        return (starts.reshape(-1, 3), ends.reshape(-1, 3),
                colours.reshape(-1, 4).astype(np.float32))


def render_episode(
    env: FlockEnvironment, policy: Policy, path: str | Path, *, camera: str = "both",
    width: int = 640, height: int = 480, fps: float = 10.0, max_steps: int | None = None,
    show_rays: bool = False, trail: bool = True, progress: bool = True, seed: int = -1,
) -> tuple[EpisodeResult, Recording]:
    """Runs one episode of `policy` and writes it as an H.264 MP4, one frame per step.

    Args:
        env: a flock_mj environment; it is reset here (its task's random state picks the city).
        policy: maps observations to actions.
        path: the video file; parent folders are created.
        camera: "top" (whole city from above), "follow" (chase view of the flying UAVs'
            centroid) or "both" side by side.
        width, height: pixels of each view (even, for yuv420p); "both" is 2 * width wide.
        fps: frames per second of the video (one frame per 1 s step).
        max_steps: stop after this many steps (None: the environment's time limit). The video
            has steps + 1 frames: the reset and every step.
        show_rays: draw rangefinder rays; trail: draw each UAV's path so far.
        progress: show a tqdm progress bar.
        seed: reported in the result and the recording only.

    Returns:
        The episode's metrics and its recording.

    Raises:
        ConfigError: a bad camera, size, fps or max_steps.
        RenderBackendError: no OpenGL context (see `flock_mj.viz.gl`).
    """
    if width % 2 or height % 2 or width <= 0 or height <= 0:
        raise ConfigError(f"width, height = {width}, {height} must be positive and even "
                          "(H.264 yuv420p)")
    if not fps > 0 or (max_steps is not None and max_steps < 1):
        raise ConfigError(f"need fps > 0 and max_steps >= 1; got fps={fps}, max_steps={max_steps}")
    if camera not in CAMERAS:
        raise ConfigError(f"camera = {camera!r}; allowed: {list(CAMERAS)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    limit = env.step_limit if max_steps is None else min(env.step_limit, max_steps)
    frames = int(limit) + 1 if math.isfinite(limit) else 501
    renderer: FlockRenderer | None = None
    writer = imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                quality=8, macro_block_size=2, ffmpeg_log_level="error")
    bar = tqdm(total=frames, unit="frame", desc=path.name, disable=not progress)

    def on_step(e: FlockEnvironment) -> None:
        nonlocal renderer
        if renderer is None:  # after reset: the model is recompiled on every reset
            renderer = FlockRenderer(e.physics, camera=camera, width=width, height=height,
                                     show_rays=show_rays, trail=trail, max_frames=frames)
        writer.append_data(renderer.frame())
        bar.update()

    try:
        with env.limited_to(max_steps):
            result, recording = run_episode(env, policy, seed=seed, record=True,
                                            on_step=on_step)
    finally:
        bar.close()
        writer.close()
        if renderer is not None:
            renderer.close()
    assert recording is not None
    return result, recording
