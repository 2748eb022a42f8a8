"""A dm_control Physics for mocap UAVs: eq. (1) and sensing as its step, named read-outs, and new
cities written into a model compiled once.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
from collections.abc import Iterator
from typing import Any

import mujoco
import numba
import numpy as np
from dm_control.mujoco import engine, wrapper

from flock_mj.env import kernels, rays
from flock_mj.env.buffers import FlightBuffers, FlightParams, plain
from flock_mj.env.columns import (
    ACTION_WIDTH,
    ARRIVED_FLAG,
    CRASHED_FLAG,
    FLIGHT_COLUMNS,
    FLYING,
    HEADING,
    SPEED,
)
from flock_mj.env.mjcf import HIDDEN_Z, STATIC_FRAMES, ModelLayout, build_xml, top_view_extent
from flock_mj.env.uav import UavConfig
from flock_mj.env.world import City
from flock_mj.errors import WorldError


@dataclasses.dataclass(frozen=True)
class EpisodeGeometry:
    """What the task collides with this episode, beside the model (read-only arrays)."""

    buildings: np.ndarray
    """(N, 4) x, y, radius, height, metres: every building."""
    tall: np.ndarray
    """(M, 4) the buildings taller than the altitude, in their geom slots' order."""
    walls: np.ndarray
    """(M, 3) x, y and contact radius (building radius + UAV radius) of the tall buildings,
    sorted by x (`kernels.advance` tests only the walls within reach of each UAV's x)."""
    target: np.ndarray
    """(2,) metres."""

    @classmethod
    def of(cls, city: City, uav: UavConfig) -> EpisodeGeometry:
        buildings = np.array(city.buildings, dtype=float).reshape(-1, 4)
        tall, walls = np.empty_like(buildings), np.empty((len(buildings), 3))
        m = _split_tall(buildings, uav.altitude, uav.radius, tall, walls)
        return cls.frozen(buildings, tall[:m], walls[:m], np.array(city.target, dtype=float))

    @classmethod
    def frozen(cls, buildings: np.ndarray, tall: np.ndarray, walls: np.ndarray,
               target: np.ndarray) -> EpisodeGeometry:
        """The geometry of these arrays, made read-only."""
        for arr in (buildings, tall, walls, target):
            arr.setflags(write=False)
        return cls(buildings, tall, walls, target)


class FlockPhysics(engine.Physics):
    """Physics of one city and K UAVs.

    The UAVs' state lives in MjData: positions and headings in `mocap_pos`/`mocap_quat`,
    headings, speeds and arrived/crashed flags in `userdata` (columns in
    `flock_mj.env.columns`). As in dm_control, the task sets the controls (`set_controls`,
    from `Navigate.before_step`) and `step` advances: eq. (1) with its contacts, then sensing.
    The model is compiled once per `ModelLayout`; `load_city` writes each new city into its
    building slots. `copy()` and pickling keep everything (the episode's geometry, the
    controls and the last step's outcomes travel with them).

    A step recomputes the frames of the mocap bodies only (`mjcf.STATIC_FRAMES`); a new city,
    a reset, `forward()` and `refresh_static` recompute every frame. After writing into the
    model's geometry, cameras or lights by hand outside a reset, call `forward()` before
    stepping, as after any change to a dm_control model.
    """

    layout: ModelLayout
    episode: EpisodeGeometry
    buffers: FlightBuffers
    """Live views for the step kernels, valid for the life of this physics."""
    params: FlightParams
    """The constants of eq. (1), from the layout."""
    kernel_buffers: tuple[Any, ...]
    kernel_params: tuple[Any, ...]
    """`buffers` and `params` as the kernels take them (`flock_mj.env.buffers.plain`)."""

    @classmethod
    def for_layout(cls, layout: ModelLayout, city: City | None = None) -> FlockPhysics:
        """The model of `layout`, with `city` already in its XML when given; without one, a
        copy (`mj_copyModel`) of the layout's model, which each process compiles once."""
        if city is None:
            physics = cls.from_model(_compiled_layout(layout).copy())
        else:
            physics = cls.from_xml_string(build_xml(layout, city))
        physics.attach(layout, None if city is None else EpisodeGeometry.of(city, layout.uav))
        return physics

    def attach(self, layout: ModelLayout, episode: EpisodeGeometry | None) -> None:
        """Looks up ids and caches views once per compiled model (also after copy or unpickle)."""
        m, d = self.model.ptr, self.data.ptr
        self.layout = layout
        k, cap = layout.num_uavs, layout.capacity
        self._m, self._d = m, d
        mocap_ids = m.body_mocapid[[m.body(f"uav_{i}").id for i in range(k)]]
        if not np.array_equal(mocap_ids, np.arange(k)):
            raise RuntimeError("UAV mocap ids must be 0..K-1 in order")
        self._anchor = int(m.body_mocapid[m.body("flock_anchor").id])
        self._geom_slots = np.array([m.geom(f"building_{j}").id for j in range(cap)], int)
        self._site_slots = np.array([m.site(f"low_building_{j}").id for j in range(cap)], int)
        self._target_site = m.site("target").id
        g0, s0 = (int(self._geom_slots[0]), int(self._site_slots[0])) if cap else (0, 0)
        if not (np.array_equal(self._geom_slots, g0 + np.arange(cap))
                and np.array_equal(self._site_slots, s0 + np.arange(cap))):
            raise RuntimeError("building slots must have consecutive ids")
        self._slot_arrays = (m.geom_pos, m.geom_size, m.geom_rgba, m.geom_rbound, m.geom_aabb,
                             g0, m.site_pos, m.site_size, m.site_rgba, s0, cap)
        """The model's arrays `load_city` writes, and where the slots start (views, made once)."""
        m.cam_fovy[m.camera("top").id] = top_view_extent(layout.side)
        self._pos = d.mocap_pos[:k]
        self._quat = d.mocap_quat[:k]
        self._state = d.userdata.reshape(k, FLIGHT_COLUMNS)
        self._ranges = d.sensordata.reshape(k, layout.uav.num_rangefinders)
        sites = np.array([[m.site(f"uav_{u}/rf_{j}").id
                           for j in range(layout.uav.num_rangefinders)] for u in range(k)],
                         int).reshape(k, layout.uav.num_rangefinders)
        self._rays = (rays.RaySensor(m, d, sites, self._ranges, layout.uav.rangefinder_range)
                      if rays.AVAILABLE and k and layout.uav.num_rangefinders else None)
        """The rays cast by `rays.RaySensor`; None: the rangefinder sensors (`sense`)."""
        _count_sensing_switch()
        self._controls = np.zeros((k, ACTION_WIDTH))
        self.buffers = FlightBuffers(self._pos, self._quat, self._state, np.zeros(k, np.int8),
                                     self._ranges)
        self.params = FlightParams(layout.uav.max_speed, layout.arrival_radius,
                                   layout.uav.radius)
        self.kernel_buffers, self.kernel_params = plain(self.buffers), plain(self.params)
        empty = City(np.zeros((0, 4)), np.zeros((k, 2)), np.zeros(k), np.zeros(2), layout.side)
        self.episode = episode if episode is not None else EpisodeGeometry.of(empty, layout.uav)

    # ----------------------------------------------------------------------------------------
    # Episodes
    def load_city(self, city: City, initial_speed: float) -> None:
        """Writes `city` into the model's slots and puts the flock at its start (no recompile).

        Every quantity MuJoCo's ray cast reads is written with the position and size: the
        bounding radius and box (a geom grown past its compiled bounding sphere is missed).
        One compiled call (`_write_city`) splits the buildings, fills every slot and clears
        the flight state.
        """
        layout = self.layout
        buildings = np.array(city.buildings, dtype=float).reshape(-1, 4)
        tall, walls = np.empty_like(buildings), np.empty((len(buildings), 3))
        target = np.array(city.target, dtype=float)
        start = np.asarray(city.start_positions, dtype=float)
        headings = np.asarray(city.start_headings, dtype=float)
        if start.shape != (layout.num_uavs, 2) or headings.shape != (layout.num_uavs,):
            raise ValueError(f"a start of {start.shape} positions and {headings.shape} headings "
                             f"for a model of {layout.num_uavs} UAVs")
        half = np.true_divide(headings, 2)  # the quaternions as `set_uav_state` writes them
        m = _write_city(buildings, target, layout.uav.altitude, layout.uav.radius,
                        self._slot_arrays, self._target_site, tall, walls, self._state,
                        self._controls, self.buffers.kind, self._pos, self._quat, start,
                        headings, np.cos(half), np.sin(half), float(initial_speed))
        if m < 0:
            raise WorldError(f"a city of {len(buildings)} buildings does not fit the "
                             f"model's {layout.capacity} building slots")
        self.episode = EpisodeGeometry.frozen(buildings, tall[:m], walls[:m], target)
        # start.mean(axis=0) as numpy computes it, without its Python wrapper
        self._d.mocap_pos[self._anchor, :2] = np.true_divide(np.add.reduce(start, 0), len(start))
        refresh_static(self._m, self._d)

    def reset(self, keyframe_id: int | None = None) -> None:
        """dm_control's reset (`mj_resetData`, then `mj_forward` without actuation), with the
        sensors off as well: `after_reset` senses once the task has written the new city and
        start, so rangefinders cast here, at the reset pose in the last city, were overwritten
        unread (at K = 50 they were a quarter of a reset). Everything else `mj_forward` derives
        (camera and light poses, inertias) comes out as before."""
        if keyframe_id is not None:
            super().reset(keyframe_id)
            return
        m, d = self.model.ptr, self.data.ptr
        opt = m.opt
        saved = opt.disableflags
        mujoco.mj_resetData(m, d)
        opt.disableflags = saved | _RESET_DISABLED
        try:
            mujoco.mj_forward(m, d)  # no warning can arise: mocap bodies, no degrees of freedom
        finally:
            opt.disableflags = saved

    # ----------------------------------------------------------------------------------------
    # Stepping
    def set_controls(self, controls: np.ndarray) -> None:
        """Sets the next step's (K, 2) steering (rad) and throttle (m/s), already clipped
        (`flock_mj.env.actions.validated`)."""
        self._controls[:] = controls

    def step(self, nstep: int = 1) -> None:
        """One control step: eq. (1) for the set controls (`kernels.advance`), then sensing at
        the new poses, the whole MuJoCo work of the step."""
        del nstep  # Kinematic bodies: one sensing call per control step, however many sub-steps.
        kernels.advance(self.kernel_buffers, self._controls, self.episode.walls,
                        self.episode.target, self.kernel_params)
        self.sense_step()

    def sense(self) -> None:
        """Updates body poses and rangefinders at the current mocap poses: `rays.RaySensor`,
        or MuJoCo's rangefinder sensors after `use_sensors()` (or where the ray kernel cannot
        run)."""
        if self._rays is not None:
            self._rays()
        else:
            sense(self._m, self._d)

    def sense_step(self) -> None:
        """The sensing stage of a control step: `sense`, and the step counted in d.time (the
        vector environment calls it on each flock, on its threads: neither path holds the
        GIL)."""
        self.sense()
        self.count_step()

    @property
    def ray_arguments(self) -> tuple[Any, ...] | None:
        """The ray kernel's arguments for this flock (`rays.sense_steps`, `kernels.step_batch`);
        None when it senses with the sensors."""
        return None if self._rays is None else self._rays.arguments

    def count_step(self) -> None:
        """Counts a control step in d.time, as `sense_step` does after sensing."""
        self._d.time += self._m.opt.timestep

    @property
    def sensing(self) -> str:
        """How the rangefinders are read: "rays" (`rays.RaySensor`) or "sensors"."""
        return "rays" if self._rays is not None else "sensors"

    def use_sensors(self) -> None:
        """Senses with MuJoCo's rangefinder sensors (`mj_sensorPos`), the definition of the
        distances, from now on (until the model is attached again); the reference path of the
        tests."""
        self._rays = None
        _count_sensing_switch()

    def after_reset(self) -> None:
        """Senses at the new start with every frame recomputed (`every_frame`), as dm_control's
        own `after_reset` runs `forward()`: whatever the reset context wrote into the model (a
        new city, or a task's own change after it) leaves no stale frame."""
        with every_frame(self.model.ptr):
            if getattr(self, "_d", None) is None:  # runs before `attach` too
                sense(self.model.ptr, self.data.ptr)
            else:
                self.sense()

    def set_uav_state(
        self, positions: np.ndarray, headings: np.ndarray, speeds: np.ndarray
    ) -> None:
        """Writes (K, 2) positions, (K,) headings and (K,) speeds into MjData (sense() follows)."""
        half = np.true_divide(headings, 2)
        self._pos[:, :2] = positions
        self._quat[:, 0] = np.cos(half)
        self._quat[:, 1:3] = 0.0
        self._quat[:, 3] = np.sin(half)
        self._state[:, HEADING] = headings
        self._state[:, SPEED] = speeds

    def forward(self) -> None:
        """dm_control's `mj_forward`, with every frame recomputed (within `every_frame`):
        after a write into the model's geometry by hand (`physics.named.model.geom_pos[...] =
        ...`), `forward()` leaves no stale frame, as in any dm_control physics; a step
        recomputes only the mocap bodies'."""
        with every_frame(self.model.ptr):
            super().forward()

    def move_camera_anchor(self, xy: np.ndarray) -> None:
        """Moves the `follow` camera's anchor body to `xy` (2,) metres at flight altitude."""
        self._d.mocap_pos[self._anchor, :2] = xy
        mujoco.mj_kinematics(self._m, self._d)

    # ----------------------------------------------------------------------------------------
    # Copies
    def copy(self, share_model: bool = False) -> FlockPhysics:
        new = super().copy(share_model)
        assert isinstance(new, FlockPhysics)
        new.attach(self.layout, self.episode)
        new.set_controls(self._controls)
        new.buffers.kind[:] = self.buffers.kind
        return new

    def __getstate__(self) -> dict[str, Any]:
        return {"data": super().__getstate__(), "layout": self.layout, "episode": self.episode,
                "controls": self._controls, "kind": self.buffers.kind}

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state["data"])
        self.attach(state["layout"], _walls_by_x(state["episode"]))
        self.set_controls(state["controls"])
        self.buffers.kind[:] = state["kind"]

    # ----------------------------------------------------------------------------------------
    # Named read-outs (copies, so callers may keep them)
    @property
    def num_uavs(self) -> int:
        return self.layout.num_uavs

    @property
    def uav_config(self) -> UavConfig:
        return self.layout.uav

    def uav_positions(self) -> np.ndarray:
        """(K, 2) metres."""
        return self._pos[:, :2].copy()

    def uav_headings(self) -> np.ndarray:
        """(K,) radians from the x axis, wrapped to (-pi, pi], as in eq. (1)."""
        return self._state[:, HEADING].copy()

    def uav_speeds(self) -> np.ndarray:
        """(K,) m/s."""
        return self._state[:, SPEED].copy()

    def uav_active(self) -> np.ndarray:
        """(K,) bool: still flying (neither arrived nor crashed)."""
        return (self._state[:, ARRIVED_FLAG] + self._state[:, CRASHED_FLAG]) < 0.5

    def raw_rangefinders(self) -> np.ndarray:
        """(K, R) the rangefinders' readings in MuJoCo's convention: metres to the nearest hit
        closer than the range, -1 for none. (MuJoCo's sensors read a hit at or beyond the
        range as the range and the ray kernel reads it as -1, a miss (see `rays`); both are
        given here as -1, so the read-out does not depend on which path sensed.)"""
        r = self._ranges
        return np.where(r >= self.layout.uav.rangefinder_range, -1.0, r)

    def rangefinders(self) -> np.ndarray:
        """(K, R) metres; misses read the maximum range."""
        r = self._ranges
        return np.where(r < 0.0, self.layout.uav.rangefinder_range, r)

    def buildings(self) -> np.ndarray:
        """(N, 4) x, y, radius, height in metres: every building of the episode."""
        return self.episode.buildings.copy()

    def tall_buildings(self) -> np.ndarray:
        """(M, 4) the buildings taller than the flight altitude: the only ones a UAV can hit."""
        return self.episode.tall.copy()

    def target_position(self) -> np.ndarray:
        """(2,) metres."""
        return self.episode.target.copy()


def _walls_by_x(episode: EpisodeGeometry) -> EpisodeGeometry:
    """`episode` with its walls sorted by x, as `kernels.advance` needs them: a physics
    pickled before the walls were kept sorted comes back with them in slot order."""
    walls = episode.walls
    if (np.diff(walls[:, 0]) >= 0.0).all():
        return episode
    order = np.argsort(walls[:, 0], kind="stable")
    return EpisodeGeometry.frozen(episode.buildings.copy(), episode.tall.copy(),
                                  walls[order], episode.target.copy())


def sense(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """MuJoCo's work of one control step by its rangefinder sensors: body poses
    (mj_kinematics), then the rangefinders (mj_sensorPos, which alone would read stale poses);
    MuJoCo releases the GIL inside both calls. The reference for `rays.RaySensor`."""
    mujoco.mj_kinematics(m, d)
    mujoco.mj_sensorPos(m, d)


_SLEEP = int(mujoco.mjtEnableBit.mjENBL_SLEEP) if STATIC_FRAMES else 0


@contextlib.contextmanager
def every_frame(m: mujoco.MjModel) -> Iterator[None]:
    """Within the block, MuJoCo recomputes every frame, static bodies' too: the sleep flag is
    off in `m` (`mjcf.STATIC_FRAMES`), and back as it was after. For whatever follows a write
    into a static body's geometry, camera or light (`refresh_static`, `FlockPhysics.forward`
    and `after_reset`, the renderer's `mj_camlight`).

    It writes `m.opt.enableflags`: two threads that share one model (`copy(share_model=True)`)
    could leave the flag off, which costs speed only."""
    opt = m.opt
    saved = opt.enableflags
    opt.enableflags = saved & ~_SLEEP
    try:
        yield
    finally:
        opt.enableflags = saved


def refresh_static(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """Every body, geom and site frame recomputed (`mj_kinematics` within `every_frame`): what
    must follow a write into the model's static geometry (a city), as the kinematics of a step
    leave static frames as they are (`mjcf.STATIC_FRAMES`)."""
    with every_frame(m):
        mujoco.mj_kinematics(m, d)


@functools.lru_cache(maxsize=16)
def _compiled_layout(layout: ModelLayout) -> wrapper.MjModel:
    """The compiled model of `layout` with every slot hidden, kept for the process and never
    written: each new physics takes a copy, not a compile of the XML (a vector env of 32
    flocks builds 32 physics of one layout; evaluation's single path, one per episode)."""
    return wrapper.MjModel.from_xml_string(build_xml(layout))


_sensing_switches = 0


def sensing_switches() -> int:
    """How many times a `FlockPhysics` of this process set how it senses (`attach`,
    `use_sensors`): a caller that read every flock's `sensing` reads them again only when this
    changed (the vector environment, at every step, without a Python call per flock)."""
    return _sensing_switches


def _count_sensing_switch() -> None:
    global _sensing_switches
    _sensing_switches += 1


_RESET_DISABLED = int(mujoco.mjtDisableBit.mjDSBL_ACTUATION | mujoco.mjtDisableBit.mjDSBL_SENSOR)
"""What `FlockPhysics.reset` switches off for its `mj_forward`: actuation (as dm_control does)
and the sensors."""


@numba.njit(cache=True)
def _split_tall(buildings, altitude, uav_radius, tall, walls):  # pragma: no cover - compiled
    """Copies the buildings taller than `altitude` into the first rows of `tall` (x, y, r, h),
    in their order, and `walls` (x, y, r + uav_radius), sorted by x (a stable sort); returns
    their count."""
    m = 0
    for i in range(buildings.shape[0]):
        if buildings[i, 3] > altitude:
            for c in range(4):
                tall[m, c] = buildings[i, c]
            m += 1
    order = np.argsort(tall[:m, 0], kind="mergesort")
    for n in range(m):
        j = order[n]
        walls[n, 0], walls[n, 1] = tall[j, 0], tall[j, 1]
        walls[n, 2] = tall[j, 2] + uav_radius
    return m


@numba.njit(cache=True, inline="always")
def _write_slot(pos, size, rgba, slot, building):  # pragma: no cover - compiled
    """One building (x, y, r, h) as a visible cylinder in `slot`, or hidden below the ground
    (building None)."""
    if building is None:
        pos[slot, 0], pos[slot, 1], pos[slot, 2] = 0.0, 0.0, HIDDEN_Z
        size[slot, 0], size[slot, 1] = 1.0, 1.0
        rgba[slot, 3] = 0.0
    else:
        pos[slot, 0], pos[slot, 1], pos[slot, 2] = building[0], building[1], building[3] / 2
        size[slot, 0], size[slot, 1] = building[2], building[3] / 2
        rgba[slot, 3] = 1.0


@numba.njit(cache=True)
def _write_city(buildings, target, altitude, uav_radius, slots, target_site, tall, walls,
                flight, controls, kind, mocap_pos, mocap_quat, positions, headings, cos_half,
                sin_half, speed):  # pragma: no cover - compiled
    """`FlockPhysics.load_city`'s writes, in one call; returns the tall count, or -1 (nothing
    written) if the tall or the short buildings outnumber the slots.

    Tall buildings fill the geom slots in their order (`_split_tall`), with the bounding radius
    and box the compiler would derive from their size; the short ones fill the site slots; the
    other slots are hidden. The flight state, controls and outcomes are cleared, and the UAVs
    put at the start as `FlockPhysics.set_uav_state` does (at the altitude, with the
    quaternions of `cos_half` and `sin_half`, the cosines and sines of half the headings).
    """
    geom_pos, geom_size, geom_rgba, rbound, aabb, g0, site_pos, site_size, site_rgba, s0, cap = \
        slots
    m = _split_tall(buildings, altitude, uav_radius, tall, walls)
    short = 0
    for i in range(buildings.shape[0]):
        short += buildings[i, 3] <= altitude
    if m > cap or short > cap:
        return -1
    for j in range(cap):
        g = g0 + j
        if j < m:
            _write_slot(geom_pos, geom_size, geom_rgba, g, tall[j])
        else:
            _write_slot(geom_pos, geom_size, geom_rgba, g, None)
        radius, half = geom_size[g, 0], geom_size[g, 1]
        rbound[g] = math.sqrt(radius * radius + half * half)  # as the compiler does
        aabb[g, 0], aabb[g, 1], aabb[g, 2] = 0.0, 0.0, 0.0
        aabb[g, 3], aabb[g, 4], aabb[g, 5] = radius, radius, half
    j = 0
    for i in range(buildings.shape[0]):
        if buildings[i, 3] <= altitude:
            _write_slot(site_pos, site_size, site_rgba, s0 + j, buildings[i])
            j += 1
    for k in range(j, cap):
        _write_slot(site_pos, site_size, site_rgba, s0 + k, None)
    site_pos[target_site, 0], site_pos[target_site, 1] = target[0], target[1]
    flight[:] = 0.0
    controls[:] = 0.0
    kind[:] = FLYING
    for i in range(mocap_pos.shape[0]):
        mocap_pos[i, 0], mocap_pos[i, 1], mocap_pos[i, 2] = positions[i, 0], positions[i, 1], \
            altitude
        mocap_quat[i, 0], mocap_quat[i, 1], mocap_quat[i, 2] = cos_half[i], 0.0, 0.0
        mocap_quat[i, 3] = sin_half[i]
        flight[i, HEADING], flight[i, SPEED] = headings[i], speed
    return m
