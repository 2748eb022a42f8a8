"""Each UAV's flockmates in its own frame (x forward, y left), decoded from the observation: the
k-nearest slots or every UAV's position; shared by the barrier filter and ORCA."""

from __future__ import annotations

import numpy as np

from flock_mj.policy_api import Observation


def from_slots(obs: Observation, speed: np.ndarray, radius: float, max_speed: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, k, 2) positions (m), (K, k, 2) absolute velocities (m/s) and (K, k) distances (m) of
    the "neighbours" slots, scaled back from the task's `neighbour_radius` and 2 max_speed."""
    feats = np.asarray(obs["neighbours"], dtype=np.float64)
    rel = feats[..., 0:2] * radius
    vel = feats[..., 2:4] * (2.0 * max_speed)
    vel[..., 0] += speed[:, None]  # relative velocity + own (v, 0) in own frame
    return rel, vel, feats[..., 4] * radius


def from_positions(obs: Observation, speed: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, K, 2) positions and absolute velocities of every UAV j in UAV i's frame ([i, j]),
    and (K, K) distances, from "position" and "heading"."""
    pos = np.asarray(obs["position"], dtype=np.float64)
    heading = np.asarray(obs["heading"], dtype=np.float64)
    cw, sw = np.cos(heading), np.sin(heading)
    diff = pos[None, :, :] - pos[:, None, :]  # [i, j] = p_j - p_i
    vx, vy = speed * cw, speed * sw
    rel = np.stack([cw[:, None] * diff[..., 0] + sw[:, None] * diff[..., 1],
                    cw[:, None] * diff[..., 1] - sw[:, None] * diff[..., 0]], axis=-1)
    vel = np.stack([cw[:, None] * vx[None, :] + sw[:, None] * vy[None, :],
                    cw[:, None] * vy[None, :] - sw[:, None] * vx[None, :]], axis=-1)
    return rel, vel, np.hypot(diff[..., 0], diff[..., 1])
