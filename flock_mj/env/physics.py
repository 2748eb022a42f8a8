"""A dm_control Physics for mocap UAVs: named read-outs and the fast kinematics-plus-sensing
step.
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control.mujoco import engine

from flock_mj.env.mjcf import build_xml
from flock_mj.env.uav import UavConfig
from flock_mj.env.world import City

# Columns of the (K, 4) view on mjData.userdata that holds the UAV state MuJoCo has no field for.
_HEADING, _SPEED, _ARRIVED, _CRASHED = range(4)


class FlockPhysics(engine.Physics):
    """Physics of one city and K UAVs.

    All state lives in MjData: positions and headings in `mocap_pos`/`mocap_quat`, headings, speeds
    and arrived/crashed flags in `userdata`, so copying or pickling the physics keeps everything.
    Views on these arrays are cached once per compiled model; the step path touches no names.
    """

    _uav_config: UavConfig

    @classmethod
    def from_city(cls, city: City, uav: UavConfig, arrival_radius: float) -> FlockPhysics:
        physics = cls.from_xml_string(build_xml(city, uav, arrival_radius))
        physics.bind_city(city, uav)
        return physics

    def load_city(self, city: City, uav: UavConfig, arrival_radius: float) -> None:
        """Recompiles the model for a new city and places the UAVs at its start."""
        self.reload_from_xml_string(build_xml(city, uav, arrival_radius))
        self.bind_city(city, uav)

    def bind_city(self, city: City, uav: UavConfig) -> None:
        """Caches ids and views, and sets the start state. Called after every compile."""
        m, d = self.model.ptr, self.data.ptr
        self._m, self._d = m, d
        self._uav_config = uav
        k = len(city.start_positions)
        self._k = k
        mocap_ids = m.body_mocapid[[m.body(f"uav_{i}").id for i in range(k)]]
        if not np.array_equal(mocap_ids, np.arange(k)):
            raise RuntimeError("UAV mocap ids must be 0..K-1 in order")
        self._anchor = int(m.body_mocapid[m.body("flock_anchor").id])
        self._pos = d.mocap_pos[:k]
        self._quat = d.mocap_quat[:k]
        self._state = d.userdata.reshape(k, 4)
        self._ranges = d.sensordata.reshape(k, uav.num_rangefinders)
        self._range_max = uav.rangefinder_range
        self._buildings = np.asarray(city.buildings)
        tall = self._buildings[:, 3] > uav.altitude
        self._tall = self._buildings[tall]
        self._target = np.asarray(city.target)
        self._pos[:, 2] = uav.altitude
        self._state[:] = 0.0
        self.set_uav_state(city.start_positions, city.start_headings, np.zeros(k))
        self.sense()

    # ----------------------------------------------------------------------------------------
    # Stepping
    def step(self, nstep: int = 1) -> None:
        """Senses at the current mocap poses: the whole MuJoCo work of one control step."""
        del nstep  # Kinematic bodies: one sensing call per control step, however many sub-steps.
        self.sense()
        self._d.time += self._m.opt.timestep

    def sense(self) -> None:
        """Updates body poses and rangefinders (mj_kinematics + mj_sensorPos, see MUJOCO-FACTS)."""
        mujoco.mj_kinematics(self._m, self._d)
        mujoco.mj_sensorPos(self._m, self._d)

    def after_reset(self) -> None:
        mujoco.mj_kinematics(self.model.ptr, self.data.ptr)
        mujoco.mj_sensorPos(self.model.ptr, self.data.ptr)

    def set_uav_state(
        self, positions: np.ndarray, headings: np.ndarray, speeds: np.ndarray
    ) -> None:
        """Writes (K, 2) positions, (K,) headings and (K,) speeds into MjData (sense() follows)."""
        self._pos[:, :2] = positions
        self._quat[:, 0] = np.cos(headings / 2)
        self._quat[:, 3] = np.sin(headings / 2)
        self._state[:, _HEADING] = headings
        self._state[:, _SPEED] = speeds

    def mark_finished(self, arrived: np.ndarray, crashed: np.ndarray) -> None:
        """Sets the (K,) arrived and crashed flags (they never clear within an episode)."""
        self._state[arrived, _ARRIVED] = 1.0
        self._state[crashed, _CRASHED] = 1.0

    def move_camera_anchor(self, xy: np.ndarray) -> None:
        """Moves the `follow` camera's anchor body to `xy` (2,) metres at flight altitude."""
        self._d.mocap_pos[self._anchor, :2] = xy
        mujoco.mj_kinematics(self._m, self._d)

    def step_views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Live views for the task's step path, valid until the next compile.

        Returns:
            mocap positions (K, 3), mocap quaternions (K, 4), flight state (K, 4) with columns
            heading, speed, arrived, crashed, and raw rangefinder readings (K, R).
        """
        return self._pos, self._quat, self._state, self._ranges

    # ----------------------------------------------------------------------------------------
    # Named read-outs (copies, so callers may keep them)
    @property
    def num_uavs(self) -> int:
        return self._k

    @property
    def uav_config(self) -> UavConfig:
        return self._uav_config

    def uav_positions(self) -> np.ndarray:
        """(K, 2) metres."""
        return self._pos[:, :2].copy()

    def uav_headings(self) -> np.ndarray:
        """(K,) radians from the x axis, wrapped to (-pi, pi], as in eq. (1)."""
        return self._state[:, _HEADING].copy()

    def uav_speeds(self) -> np.ndarray:
        """(K,) m/s."""
        return self._state[:, _SPEED].copy()

    def uav_arrived(self) -> np.ndarray:
        """(K,) bool."""
        return self._state[:, _ARRIVED] > 0.5

    def uav_crashed(self) -> np.ndarray:
        """(K,) bool."""
        return self._state[:, _CRASHED] > 0.5

    def uav_active(self) -> np.ndarray:
        """(K,) bool: still flying (neither arrived nor crashed)."""
        return (self._state[:, _ARRIVED] + self._state[:, _CRASHED]) < 0.5

    def raw_rangefinders(self) -> np.ndarray:
        """(K, R) MuJoCo's readings: metres, clamped at the range, -1 for a miss."""
        return self._ranges.copy()

    def rangefinders(self) -> np.ndarray:
        """(K, R) metres; misses read the maximum range."""
        r = self._ranges
        return np.where(r < 0.0, self._range_max, r)

    def buildings(self) -> np.ndarray:
        """(N, 4) x, y, radius, height in metres: every building of the episode."""
        return self._buildings.copy()

    def tall_buildings(self) -> np.ndarray:
        """(M, 4) the buildings taller than the flight altitude: the only ones a UAV can hit."""
        return self._tall

    def target_position(self) -> np.ndarray:
        """(2,) metres."""
        return self._target.copy()

