"""Rendering: MP4 frames and size, moving and non-blank frames, UAV markers (of a visible size)
and trails on the pixels the top camera projects them to (perspective or orthographic), the
follow camera's anchor, the caption, both GL backends, argument checks."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import mujoco
import numpy as np
import pytest
from env_helpers import mark_finished

import flock_mj
from flock_mj.baselines.controllers import GreedyController
from flock_mj.env.mjcf import uav_colour
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.task import Outcome
from flock_mj.errors import ConfigError
from flock_mj.evaluation.rollout import Recording
from flock_mj.viz.caption import draw_caption
from flock_mj.viz.gl import probe_backend
from flock_mj.viz.markers import HALO_SCALE, MARKER_MIN_PX
from flock_mj.viz.rendering import FlockRenderer, episode_caption, render_episode, save_frame

pytestmark = pytest.mark.gl

FRAMES = 12
W, H = 160, 120


def _env(task: str = "navigate_open", k: int = 3, seed: int = 1) -> FlockEnvironment:
    return flock_mj.load(task, {"num_uavs": k, "random": seed})


def _frames(path: Path) -> list[np.ndarray]:
    """Every frame of a video, decoded by imageio-ffmpeg."""
    return [np.asarray(f) for f in imageio.mimread(path, memtest=False)]


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> tuple[Recording, list[np.ndarray]]:
    path = tmp_path_factory.mktemp("video") / "episode.mp4"
    _, recording = render_episode(_env(), GreedyController(), path, camera="both", width=W,
                                  height=H, max_steps=FRAMES - 1, progress=False)
    return recording, _frames(path)


def test_mp4_has_requested_frames_and_size(video: tuple[Recording, list[np.ndarray]]) -> None:
    recording, frames = video
    assert len(frames) == FRAMES
    assert all(f.shape == (H, 2 * W, 3) for f in frames)  # "both": two W x H views
    assert recording.positions.shape[0] == FRAMES


def test_save_frame_writes_the_videos_frame(tmp_path: Path) -> None:
    path = tmp_path / "v.mp4"
    render_episode(_env(), GreedyController(), path, camera="top", width=W, height=H,
                   max_steps=4, progress=False)
    frames = _frames(path)
    png = save_frame(path, 3, tmp_path / "f" / "frame.png")
    np.testing.assert_array_equal(np.asarray(imageio.imread(png)), frames[3])
    assert not np.array_equal(frames[3], frames[0])
    with pytest.raises(ConfigError, match=r"frame 5: the video .* has frames 0-4"):
        save_frame(path, 5, tmp_path / "g.png")


def test_frames_are_not_blank_and_change(video: tuple[Recording, list[np.ndarray]]) -> None:
    recording, frames = video
    for f in frames:
        assert f.std() > 10, "a flat (blank or black) frame"
        assert (f.max(axis=2) < 10).mean() < 0.3, "mostly black"
    moved = np.hypot(*(recording.positions[-1] - recording.positions[0]).T)
    assert moved.min() > 10.0  # the flock did move...
    for a, b in itertools.pairwise(frames):  # ... and so does every frame
        assert np.abs(a.astype(int) - b.astype(int)).max() > 30


def _top_projection(env: FlockEnvironment, xyz: np.ndarray, width: int, height: int
                    ) -> np.ndarray:
    """(n, 2) pixel (col, row) of world points in the `top` camera: straight down from its
    position, image x along world +x and image up along world +y; MuJoCo's fovy is the vertical
    view angle (degrees) of a perspective camera and the view's height (metres) of an
    orthographic one."""
    m = env.physics.model.ptr
    top = m.camera("top").id
    cam, fovy = m.cam_pos[top], float(m.cam_fovy[top])
    if m.cam_projection[top] == mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC:
        px_per_m = np.full(len(xyz), height / fovy)
    else:
        px_per_m = (height / 2) / math.tan(math.radians(fovy) / 2) / (cam[2] - xyz[:, 2])
    col = width / 2 + px_per_m * (xyz[:, 0] - cam[0])
    row = height / 2 - px_per_m * (xyz[:, 1] - cam[1])
    return np.column_stack([col, row])


def _make_orthographic(env: FlockEnvironment) -> None:
    """Switches the compiled model's top camera to orthographic over the whole city."""
    m = env.physics.model.ptr
    top = m.camera("top").id
    m.cam_projection[top] = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
    m.cam_fovy[top] = 1.08 * env.task.config.world.side


def _colour_near(img: np.ndarray, col: float, row: float, rgb: np.ndarray, radius: int = 1
                 ) -> float:
    """Smallest colour distance to `rgb` (0..255) in a (2r+1)^2 window around a pixel."""
    c, r = int(col), int(row)
    patch = img[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1]
    return float(np.linalg.norm(patch.astype(float) - rgb, axis=2).min())


@pytest.mark.parametrize("projection", ["model", "orthographic"])
@pytest.mark.parametrize("task", ["navigate_open", "navigate"])
def test_uavs_visible_where_the_top_camera_projects_them(task: str, projection: str) -> None:
    env = _env(task, k=5, seed=2)
    ts = env.reset()
    if projection == "orthographic":
        _make_orthographic(env)
    policy = GreedyController()
    for _ in range(4):
        ts = env.step(policy(ts.observation))
    alt = env.task.config.uav.altitude
    pos = np.column_stack([env.physics.uav_positions(), np.full(5, alt)])
    with FlockRenderer(env.physics, camera="top", width=640, height=480) as renderer:
        img = renderer.frame()
    assert img.shape == (480, 640, 3)
    pix = _top_projection(env, pos, 640, 480)
    for k, (col, row) in enumerate(pix):
        rgb = np.array(uav_colour(k)) * 255
        assert _colour_near(img, col, row, rgb) < 20, f"UAV {k} not drawn at pixel {col, row}"
        # and not just anywhere: the point mirrored through the image centre shows no UAV
        assert _colour_near(img, 640 - col, 480 - row, rgb, radius=3) > 60


@pytest.mark.parametrize("size", [(640, 480), (320, 240)])
def test_top_view_markers_are_at_least_the_minimum_size(size: tuple[int, int]) -> None:
    # One UAV in the open. Its opaque disc must cover a circle of MARKER_MIN_PX - 1 pixels
    # (one pixel of anti-aliased rim) less the heading tick across it (2 px x radius); its halo
    # must tint at least half of a circle HALO_SCALE times larger, less 2 px. Measured here:
    # ~40 disc and ~138 tinted pixels, against bounds of 20 and 56.
    width, height = size
    env = _env(k=1, seed=0)
    env.reset()
    pos = np.column_stack([env.physics.uav_positions(), [env.task.config.uav.altitude]])
    with FlockRenderer(env.physics, camera="top", width=width, height=height,
                       trail=False) as renderer:
        img = renderer.frame().astype(float)
    col, row = _top_projection(env, pos, width, height)[0]
    r = MARKER_MIN_PX
    n = int(HALO_SCALE * r) + 4
    patch = img[int(row) - n:int(row) + n + 1, int(col) - n:int(col) + n + 1]
    distance = np.linalg.norm(patch - np.array(uav_colour(0)) * 255, axis=2)
    assert (distance < 40).sum() >= math.pi * (r - 1) ** 2 - 2 * r
    assert (distance < 100).sum() >= math.pi * (HALO_SCALE * r - 2) ** 2 / 2


def test_trail_passes_through_the_start() -> None:
    env = _env(k=3, seed=4)
    ts = env.reset()
    policy = GreedyController()
    alt = env.task.config.uav.altitude
    start = np.column_stack([env.physics.uav_positions(), np.full(3, alt)])
    with FlockRenderer(env.physics, camera="top", width=640, height=480) as renderer:
        renderer.frame()
        for _ in range(15):
            ts = env.step(policy(ts.observation))
            img = renderer.frame()
    moved = np.hypot(*(env.physics.uav_positions() - start[:, :2]).T)
    assert moved.min() > 40.0  # the markers have left the start
    for k, (col, row) in enumerate(_top_projection(env, start, 640, 480)):
        assert _colour_near(img, col, row, np.array(uav_colour(k)) * 255) < 40


def test_follow_camera_tracks_centroid_of_flying_uavs() -> None:
    env = _env(k=4, seed=3)
    env.reset()
    physics = env.physics
    mark_finished(physics, np.array([True, False, False, False]), np.zeros(4, bool))
    with FlockRenderer(physics, camera="follow", width=W, height=H) as renderer:
        img = renderer.frame()
    m = physics.model.ptr
    anchor = physics.data.ptr.mocap_pos[m.body_mocapid[m.body("flock_anchor").id]]
    np.testing.assert_allclose(anchor[:2], physics.uav_positions()[1:].mean(axis=0))
    assert img.std() > 10


def test_rays_and_no_trail_still_render(tmp_path: Path) -> None:
    path = tmp_path / "rays.mp4"
    result, recording = render_episode(_env("navigate", k=2, seed=0), GreedyController(), path,
                                       camera="top", width=W, height=H, max_steps=3,
                                       show_rays=True, trail=False, progress=False)
    assert result.steps == 3 and recording.positions.shape == (4, 2, 2)
    assert len(_frames(path)) == 4


class _UnzeroedRenderer(mujoco.Renderer):
    """A MuJoCo renderer whose fresh scene holds garbage, as unzeroed memory may, in the
    fields of every geom slot that `mjv_initGeom` leaves as they were."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        rng = np.random.default_rng(0)
        for g in self.scene.geoms:
            g.objtype, g.objid, g.segid = (int(v) for v in rng.integers(-5, 30, 3))
            g.category, g.transparent = int(rng.choice([1, 2, 4])), int(rng.integers(0, 2))
            g.camdist = float(rng.uniform(0.0, 1e3))


def test_frames_do_not_depend_on_what_the_scenes_memory_held(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Two renderers of one state give the same pixels, one of them with garbage in its
    scene's slots (this fails when the overlays go through bare `mjv_initGeom`)."""
    env = _env("navigate", k=7, seed=3)
    env.reset()
    clean = FlockRenderer(env.physics, camera="both", width=W, height=H, show_rays=True)
    monkeypatch.setattr(mujoco, "Renderer", _UnzeroedRenderer)
    dirty = FlockRenderer(env.physics, camera="both", width=W, height=H, show_rays=True)
    try:
        for _ in range(4):
            env.step(np.tile([0.05, 1.0], (7, 1)))
            a, b = clean.frame(), dirty.frame()
            assert a.std() > 0
            np.testing.assert_array_equal(a, b)
    finally:
        clean.close()
        dirty.close()


def test_caption_counts_the_outcome() -> None:
    outcome = Outcome(arrived=np.array([True, False, False, True]),
                      crashed=np.array([False, True, False, False]),
                      collided=np.array([False, True, False, False]),
                      finish_step=np.array([30, 12, -1, 41]))
    assert episode_caption(42, 500.0, outcome, "protocol1") == [
        "protocol1  step 42/500", "flying 1  arrived 2  crashed 1"]
    assert episode_caption(0, math.inf, outcome)[0] == "step 0"


def test_caption_is_drawn_only_in_its_box() -> None:
    grey = np.full((120, 200, 3), 200, np.uint8)
    one = draw_caption(grey.copy(), ["step 1"], font_px=12)
    two = draw_caption(grey.copy(), ["step 2"], font_px=12)
    changed = np.flatnonzero((one != grey).any(axis=(0, 2)))
    rows = np.flatnonzero((one != grey).any(axis=(1, 2)))
    assert rows[0] == 0 and changed[0] == 0  # the box starts at the top-left corner
    assert rows[-1] < 30 and changed[-1] < 80  # one short line: a small box
    box = one[:rows[-1] + 1, :changed[-1] + 1]
    assert (box < 100).mean() > 0.5  # darkened behind the text...
    assert (box > 230).sum() > 10  # ... with bright glyph pixels
    differs = np.flatnonzero((one != two).any(axis=(0, 2)))
    assert len(differs) and differs.min() > 5 * 7  # only the last glyph differs
    assert draw_caption(grey.copy(), []).tolist() == grey.tolist()


def test_renderer_draws_the_caption_over_the_follow_views_top_left_only() -> None:
    env = _env(k=3, seed=1)
    env.reset()
    with FlockRenderer(env.physics, camera="both", width=W, height=H) as renderer:
        plain = renderer.frame().astype(int)
        captioned = renderer.frame(["protocol1  step 0/500"]).astype(int)  # same state
    rows, cols = np.nonzero(np.abs(plain - captioned).max(axis=2) > 0)
    assert len(rows) > 50
    assert rows.max() < H // 4 and cols.min() >= W and cols.max() < 2 * W  # follow view corner


@pytest.mark.parametrize("kwargs", [{"camera": "side"}, {"width": 161}, {"height": 0},
                                    {"max_steps": 0}, {"fps": 0}, {"width": 4096}])
def test_bad_arguments_raise(tmp_path: Path, kwargs: dict[str, Any]) -> None:
    with pytest.raises(ConfigError):
        render_episode(_env(), GreedyController(), tmp_path / "x.mp4",
                       **{"width": W, "height": H, "max_steps": 2, "progress": False, **kwargs})


_CHILD = """
import json, sys
import imageio.v2 as imageio, numpy as np
import flock_mj
from flock_mj.baselines.controllers import GreedyController
from flock_mj.viz.rendering import render_episode
env = flock_mj.load("navigate_open", {"num_uavs": 2, "random": 0})
render_episode(env, GreedyController(), sys.argv[1], camera="both", width=64, height=48,
               max_steps=3, progress=False)
with imageio.get_reader(sys.argv[1]) as r:
    frames = [np.asarray(f) for f in r]
from mujoco.rendering.classic import gl_context
print(json.dumps({"n": len(frames), "shape": list(frames[0].shape),
                  "std": float(np.std(frames[-1])), "context": gl_context.GLContext.__module__}))
"""


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_backend_renders(backend: str, tmp_path: Path) -> None:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path / "v.mp4")], env=env,
                          capture_output=True, text=True, timeout=180, check=False)
    if proc.returncode != 0:
        why = probe_backend(backend)  # only now: a second process costs seconds
        if why is not None:
            hint = "apt-get install libosmesa6" if backend == "osmesa" else "install libegl1"
            pytest.skip(f"MUJOCO_GL={backend} is unavailable here ({why}); {hint}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["n"] == 4 and out["shape"] == [48, 128, 3] and out["std"] > 10
    assert out["context"] == f"mujoco.{backend}"  # it really ran on that backend
