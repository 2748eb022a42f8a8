"""Episode videos: top-down and follow views with UAV markers, trails, rangefinder rays and a
caption (step, flying / arrived / crashed counts, policy name), as MP4.

The GL backend is fixed when MuJoCo is first imported; scripts call
`flock_mj.viz.gl.select_backend()` first (see that module). Overlays are extra geoms written
into `mujoco.Renderer.scene` after `update_scene`. Each view has its own Renderer; trail
segments never change once drawn, and `update_scene` leaves the scene beyond its own geoms
alone, so each frame writes only the new and the moving geoms (Python's per-geom cost, ~5 µs,
would otherwise dominate long episodes). The caption is drawn into the pixels with numpy
(`flock_mj.viz.caption`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import mujoco
import numpy as np
from tqdm import tqdm

from flock_mj.env.physics import FlockPhysics, every_frame
from flock_mj.env.suite import TIME_LIMIT, FlockEnvironment
from flock_mj.env.task import Outcome
from flock_mj.errors import ConfigError
from flock_mj.evaluation.rollout import EpisodeResult, Policy, Recording, run_episode
from flock_mj.viz.caption import draw_caption
from flock_mj.viz.markers import (
    MARKER_MIN_PX,
    MARKER_RADIUS,
    follow_markers,
    ray_segments,
    top_markers,
)
from flock_mj.viz.views import TopCamera, View, apply_view_settings, line, uav_rgba

CAMERAS = ("both", "top", "follow")
"""`camera` choices: "both" puts top (left) and follow (right) side by side."""
TRAIL_WIDTH_PX = 2.0
RAY_WIDTH_PX = 1.0
MAX_TRAIL_GEOMS = 20_000
"""Trails are thinned to every n-th step so that all UAVs' trails fit in this many segments."""
DEFAULT_FRAMES = TIME_LIMIT + 1
"""Frames of an episode at the default time limit: the reset and every step."""


class FlockRenderer:
    """Renders frames of a physics' current state; build it after `env.reset()`.

    Every `frame()` call also extends the trails, so call it once per step. Close it explicitly
    (or use it as a context manager): OSMesa raises at exit otherwise.

    In the top view every overlay is lifted above the tallest building along its camera ray
    (`TopCamera`), so it lands on its true pixel and no roof can hide it.
    """

    def __init__(self, physics: FlockPhysics, *, camera: str = "both", width: int = 640,
                 height: int = 480, show_rays: bool = False, trail: bool = True,
                 max_frames: int = DEFAULT_FRAMES):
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
        heights = physics.buildings()[:, 3]
        lift = max(self._altitude, float(heights.max()) if len(heights) else 0.0) + 5.0
        self._top = TopCamera(m, self._altitude, lift, height)
        self._top_radius = max(MARKER_RADIUS, MARKER_MIN_PX * self._top.metres_per_px)
        self._ground = m.geom("ground").id
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0  # rays are ours
        apply_view_settings(m)
        trail_geoms = k * max_frames // self._stride if trail else 0
        max_geom = m.ngeom + m.nsite + k * (5 + nr) + trail_geoms + 64
        names = ("top", "follow") if camera == "both" else (camera,)
        self._views: list[View] = []
        try:
            for name in names:
                self._views.append(View(m, name, width, height, max_geom))
        except Exception:
            self.close()
            raise

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, 3) of the frames `frame()` returns."""
        return (self._height, self._width * len(self._views), 3)

    def frame(self, caption: Sequence[str] = ()) -> np.ndarray:
        """Advances the trails to the current state and renders it: uint8 `shape`.

        Args:
            caption: text lines drawn at the top-left (of the follow view in "both", where the
                sky is, so that no part of the city is hidden); see `episode_caption`.
        """
        ph = self._physics
        pos = np.column_stack([ph.uav_positions(), np.full(self._k, self._altitude)])
        active = ph.uav_active()
        if self._trail and self._frame_count % self._stride == 0:
            self._extend_trail(pos)
        self._frame_count += 1
        if any(v.camera == "follow" for v in self._views):
            ph.move_camera_anchor(pos[active, :2].mean(axis=0) if active.any()
                                  else pos[:, :2].mean(axis=0))
        with every_frame(self._m):  # camera and light poses, world-body ones too
            mujoco.mj_camlight(self._m, self._d)  # neither sense() nor a step sets them
        headings = ph.uav_headings()
        rays = ray_segments(ph, self._d, self._rf_sites) if self._show_rays else None
        for view in self._views:
            view.renderer.update_scene(self._d, camera=view.camera, scene_option=self._option)
            view.ground_as_box(self._m, self._ground)
            self._draw(view, pos, headings, active, rays)
            view.renderer.render(out=view.buffer)
        if len(self._views) == 1:
            return draw_caption(self._views[0].buffer.copy(), caption)
        image = np.concatenate([v.buffer for v in self._views], axis=1)
        return draw_caption(image, caption, corner=(0, self._width))  # over the follow view's sky

    def close(self) -> None:
        for view in self._views:
            view.close()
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

    def _place(self, top: bool, p: np.ndarray, dz: float) -> np.ndarray:
        return self._top.lift(p, dz)[0] if top else p + np.array([0.0, 0.0, dz])

    def _draw(self, view: View, pos: np.ndarray, headings: np.ndarray, active: np.ndarray,
              rays: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> None:
        scene = view.renderer.scene
        top = view.camera == "top"
        i = scene.ngeom
        if i != view.base:  # a different scene layout: every trail segment is rewritten
            view.base, view.written = i, 0
        i = (top_markers(view.geoms, i, self._top, self._top_radius, pos, headings, active)
             if top else follow_markers(view.geoms, i, pos, active))
        if self._trail:
            last = self._history[-1] if self._history else pos
            a, b = self._place(top, last, 0.0), self._place(top, pos, 0.0)
            for u in range(self._k):
                line(view.geoms[i], a[u], b[u], TRAIL_WIDTH_PX, uav_rgba(u))
                i += 1
        if rays is not None:
            starts, ends, colours = rays
            a, b = self._place(top, starts, 0.5), self._place(top, ends, 0.5)
            for j in range(len(a)):
                line(view.geoms[i], a[j], b[j], RAY_WIDTH_PX, colours[j])
                i += 1
        fits = min(len(self._segments), len(view.geoms) - i)  # more frames than max_frames: cut
        for s in range(view.written, fits):
            u, p, q = self._segments[s]
            line(view.geoms[i + s], self._place(top, p, 0.0), self._place(top, q, 0.0),
                 TRAIL_WIDTH_PX, uav_rgba(u))
        view.written = max(view.written, fits)
        scene.ngeom = i + view.written


def episode_caption(step: int, step_limit: float, outcome: Outcome, label: str = ""
                    ) -> list[str]:
    """The two caption lines of a frame: "<label>  step s/limit" and the outcome counts."""
    arrived, crashed = int(outcome.arrived.sum()), int(outcome.crashed.sum())
    flying = len(outcome.arrived) - arrived - crashed
    limit = f"/{int(step_limit)}" if math.isfinite(step_limit) else ""
    head = f"step {step}{limit}"
    return [f"{label}  {head}" if label else head,
            f"flying {flying}  arrived {arrived}  crashed {crashed}"]


class _VideoSink:
    """run_episode's on_step hook: renders each step and appends it to the MP4."""

    def __init__(self, path: Path, fps: float, frames: int, label: str | None, progress: bool,
                 renderer_kwargs: dict[str, Any]):
        self.path, self.fps, self.frames, self.label = path, fps, frames, label
        self.renderer_kwargs = renderer_kwargs
        self.renderer: FlockRenderer | None = None
        self.writer: Any = None
        self.bar = tqdm(total=frames, unit="frame", desc=path.name, disable=not progress)

    def __call__(self, env: FlockEnvironment) -> None:
        if self.renderer is None:  # after reset; it checks camera and size before any file
            self.renderer = FlockRenderer(env.physics, max_frames=self.frames,
                                          **self.renderer_kwargs)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = imageio.get_writer(
                self.path, format="FFMPEG", mode="I", fps=self.fps, codec="libx264", quality=8,
                macro_block_size=2, ffmpeg_log_level="error")
        caption = () if self.label is None else episode_caption(
            env.task.step_count, env.step_limit, env.task.outcome(), self.label)
        self.writer.append_data(self.renderer.frame(caption))
        self.bar.update()

    def close(self) -> None:
        self.bar.close()
        if self.writer is not None:
            self.writer.close()
        if self.renderer is not None:
            self.renderer.close()


def render_episode(
    env: FlockEnvironment, policy: Policy, path: str | Path, *, camera: str = "both",
    width: int = 640, height: int = 480, fps: float = 10.0, max_steps: int | None = None,
    show_rays: bool = False, trail: bool = True, progress: bool = True, seed: int = -1,
    label: str | None = "",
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
        label: the policy's name in each frame's caption ("": counts only; None: no caption).

    Returns:
        The episode's metrics and its recording.

    Raises:
        ConfigError: a bad camera, size, fps or max_steps (before any file is written).
        RenderBackendError: no OpenGL context (see `flock_mj.viz.gl`).
    """
    if width % 2 or height % 2 or width <= 0 or height <= 0:
        raise ConfigError(f"width, height = {width}, {height} must be positive and even "
                          "(H.264 yuv420p)")
    if not fps > 0 or (max_steps is not None and max_steps < 1):
        raise ConfigError(f"need fps > 0 and max_steps >= 1; got fps={fps}, max_steps={max_steps}")
    limit = env.step_limit if max_steps is None else min(env.step_limit, max_steps)
    frames = int(limit) + 1 if math.isfinite(limit) else DEFAULT_FRAMES
    sink = _VideoSink(Path(path), fps, frames, label, progress,
                      {"camera": camera, "width": width, "height": height,
                       "show_rays": show_rays, "trail": trail})
    try:
        with env.limited_to(max_steps):
            result, recording = run_episode(env, policy, seed=seed, record=True, on_step=sink)
    finally:
        sink.close()
    assert recording is not None
    return result, recording


def save_frame(video: str | Path, index: int, path: str | Path) -> Path:
    """Writes frame `index` (0 is the reset) of an MP4 written by `render_episode` as a PNG,
    decoded from the video (so with its H.264 compression).

    Raises:
        ConfigError: the video has no frame `index` (the message gives its frame range).
    """
    reader = imageio.get_reader(str(video))
    try:
        frames = reader.count_frames()  # type: ignore[attr-defined]  # the ffmpeg reader's
        if not 0 <= index < frames:
            raise ConfigError(f"frame {index}: the video {video} has frames 0-{frames - 1}")
        image = reader.get_data(index)
    finally:
        reader.close()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(out, image)
    return out
