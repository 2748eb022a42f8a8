"""Static frames: the model enables MuJoCo's sleep flag, under which `mj_kinematics` leaves the
frames of static bodies (the world body's buildings, low-building sites and target) as they
are and recomputes the mocap UAVs and the camera anchor only. Every write of a new city
recomputes them all (`physics.refresh_static`). Against a twin whose model has the flag off
(every frame recomputed at every call): the same observations, rewards and step types, and
the same body, geom, site and camera frames, bit for bit, over resets, steps, copies and
pickles; and the same pixels."""

from __future__ import annotations

import pickle

import mujoco
import numpy as np
import pytest
from env_helpers import assert_same_time_step

import flock_mj
from flock_mj.env import physics as flock_physics
from flock_mj.env.mjcf import STATIC_FRAMES
from flock_mj.env.suite import FlockEnvironment
from flock_mj.viz.rendering import FlockRenderer

pytestmark = pytest.mark.skipif(not STATIC_FRAMES, reason="this MuJoCo has no sleep flag")

_SLEEP = int(mujoco.mjtEnableBit.mjENBL_SLEEP) if STATIC_FRAMES else 0
_FRAMES = ("xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat", "site_xpos",
           "site_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir")


def _twins(task: str, k: int, seed: int) -> tuple[FlockEnvironment, FlockEnvironment]:
    """The environment as shipped, and the same one with the sleep flag off in its model."""
    fast = flock_mj.load(task, {"num_uavs": k, "random": seed})
    full = flock_mj.load(task, {"num_uavs": k, "random": seed})
    assert fast.physics.model.ptr.opt.enableflags & _SLEEP
    full.physics.model.ptr.opt.enableflags &= ~_SLEEP
    return fast, full


def _assert_same_frames(a: mujoco.MjData, b: mujoco.MjData) -> None:
    for name in _FRAMES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), name)


@pytest.mark.parametrize(("task", "k"), [("navigate", 3), ("navigate", 20),
                                         ("navigate_open", 7)])
def test_episodes_and_frames_equal_those_of_full_kinematics(task: str, k: int) -> None:
    fast, full = _twins(task, k, seed=4)
    rng = np.random.default_rng(k)
    resets = 0
    for _ in range(4):  # each reset writes a new city into the compiled model
        ts_fast, ts_full = fast.reset(), full.reset()
        resets += 1
        _assert_same_frames(fast.physics.data.ptr, full.physics.data.ptr)
        for _ in range(40):
            action = np.stack([rng.uniform(-0.4, 0.4, k), rng.uniform(-1.0, 1.0, k)], axis=1)
            ts_fast, ts_full = fast.step(action), full.step(action)
            assert_same_time_step(ts_fast, ts_full)
            _assert_same_frames(fast.physics.data.ptr, full.physics.data.ptr)
            if ts_full.last():
                break
    assert resets == 4


def test_a_step_leaves_static_frames_as_they_are_and_a_city_write_renews_them() -> None:
    """What the speed rests on, and what correctness needs beside it: with the flag on, a
    step's kinematics do not touch a building's frame (MuJoCo skips static bodies); a new
    city recomputes it."""
    env = flock_mj.load("navigate", {"num_uavs": 3, "random": 1})
    env.reset()
    d = env.physics.data.ptr
    first = env.physics.model.ptr.geom("building_0").id
    poisoned = d.geom_xpos[first].copy() + 1.0
    d.geom_xpos[first] = poisoned
    env.step(np.zeros((3, 2)))
    np.testing.assert_array_equal(d.geom_xpos[first], poisoned)
    env.reset()
    np.testing.assert_array_equal(d.geom_xpos[first], env.physics.model.ptr.geom_pos[first])


def test_forward_recomputes_a_building_moved_by_hand() -> None:
    """dm_control's way to change a model: write into it, then `physics.forward()`."""
    env = flock_mj.load("navigate", {"num_uavs": 3, "random": 1})
    env.reset()
    physics = env.physics
    first = physics.model.ptr.geom("building_0").id
    physics.named.model.geom_pos["building_0", :2] += 7.0
    physics.forward()
    np.testing.assert_array_equal(physics.data.ptr.geom_xpos[first],
                                  physics.model.ptr.geom_pos[first])
    assert physics.model.ptr.opt.enableflags & _SLEEP


def test_copies_and_pickles_carry_fresh_frames() -> None:
    fast, full = _twins("navigate", 7, seed=2)
    fast.reset()
    full.reset()
    action = np.tile([0.1, 1.0], (7, 1))
    for _ in range(5):
        fast.step(action)
        full.step(action)
    for twin in (fast.physics.copy(), pickle.loads(pickle.dumps(fast.physics))):
        assert twin.model.ptr.opt.enableflags & _SLEEP
        twin.step()
        full_twin = full.physics.copy()
        full_twin.step()
        _assert_same_frames(twin.data.ptr, full_twin.data.ptr)
        np.testing.assert_array_equal(twin.raw_rangefinders(), full_twin.raw_rangefinders())


def test_refresh_static_recomputes_and_restores_the_flag() -> None:
    env = flock_mj.load("navigate", {"num_uavs": 3, "random": 0})
    env.reset()
    m, d = env.physics.model.ptr, env.physics.data.ptr
    first = m.geom("building_0").id
    d.geom_xpos[first] += 3.0
    before = m.opt.enableflags
    flock_physics.refresh_static(m, d)
    np.testing.assert_array_equal(d.geom_xpos[first], m.geom_pos[first])
    assert m.opt.enableflags == before
    with pytest.raises(RuntimeError), flock_physics.every_frame(m):
        assert not m.opt.enableflags & _SLEEP
        raise RuntimeError("inside the block")
    assert m.opt.enableflags == before


def test_a_change_written_inside_the_reset_context_is_recomputed() -> None:
    """dm_control's way to change a model at a reset (a task's `initialize_episode`): the
    writes inside `reset_context()` are followed by `after_reset`, which must see them."""
    fast, full = _twins("navigate", 20, seed=6)
    for env in (fast, full):
        env.reset()
        physics = env.physics
        with physics.reset_context():
            env.task.initialize_episode(physics)
            physics.named.model.geom_pos[[f"building_{j}" for j in range(120)], 0] += 15.0
    _assert_same_frames(fast.physics.data.ptr, full.physics.data.ptr)
    first = fast.physics.model.ptr.geom("building_0").id
    np.testing.assert_array_equal(fast.physics.data.ptr.geom_xpos[first],
                                  fast.physics.model.ptr.geom_pos[first])
    np.testing.assert_array_equal(fast.physics.raw_rangefinders(),
                                  full.physics.raw_rangefinders())


def test_camlight_within_every_frame_recomputes_a_camera_or_light_moved_by_hand() -> None:
    env = flock_mj.load("navigate", {"num_uavs": 3, "random": 0})
    env.reset()
    m, d = env.physics.model.ptr, env.physics.data.ptr
    top, sun = m.camera("top").id, 0
    m.cam_pos[top, 2] += 100.0
    m.light_pos[sun, 2] += 50.0
    with flock_physics.every_frame(m):
        mujoco.mj_camlight(m, d)
    assert d.cam_xpos[top, 2] == m.cam_pos[top, 2]
    assert d.light_xpos[sun, 2] == m.light_pos[sun, 2]


@pytest.mark.gl
def test_the_same_pixels_as_with_full_kinematics() -> None:
    """The project's renderer (both views, the follow camera on the flock, rays drawn) over
    steps and a reset."""
    fast, full = _twins("navigate", 7, seed=3)
    fast.reset()
    full.reset()
    renderers = [FlockRenderer(env.physics, camera="both", width=160, height=120,
                               show_rays=True) for env in (fast, full)]
    action = np.tile([0.05, 1.0], (7, 1))
    try:
        for t in range(8):
            if t == 5:
                fast.reset()
                full.reset()
            fast.step(action)
            full.step(action)
            a, b = (r.frame() for r in renderers)
            assert a.std() > 0  # a frame that shows something
            np.testing.assert_array_equal(a, b)
    finally:
        for r in renderers:
            r.close()
