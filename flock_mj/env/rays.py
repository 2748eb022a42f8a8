"""The rangefinders' rays cast by MuJoCo's `mj_multiRay`, one call per UAV from compiled code:
the same nine distances as the model's rangefinder sensors (`mj_sensorPos`) at a fraction of the
ray work.

Why it is the same: a rangefinder casts `mj_ray` from its site's position along its site's +z
axis, against every visible geom but those of its own body. `mj_multiRay` casts the nine rays of
one UAV from the same point (the sites share it), along the same axes read from the same
`mjData.site_xmat`, with the same exclusions, and intersects each geom with the same routine; it
first drops the geoms whose bounding spheres lie wholly beyond `cutoff`, once for all nine rays,
which is where the time goes. So a hit within the range is the same distance to the last bit.
What differs is a hit beyond the range: the sensor reads the range (its cutoff clamps), the
culled cast reads -1, a miss. The observation maps both to the range, so the environment's
observations, rewards and episodes are the same; the sensor path stays the reference in
tests/test_env_rays.py.

The kernel calls MuJoCo's C library through ctypes from numba (pointers passed as 64-bit
integers, as the 64-bit x86 and Arm calling conventions pass them). Where the library cannot be
found or the platform is not 64-bit, `AVAILABLE` is False and physics uses the sensors.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import mujoco
import numba
import numpy as np


def _library() -> ctypes.CDLL | None:
    if ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    folder = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        for path in sorted(folder.glob(pattern)):
            try:
                return ctypes.CDLL(str(path))
            except OSError:
                continue
    return None


_lib = _library()
AVAILABLE = _lib is not None
"""Whether the ray kernel can run here (else physics senses with mj_sensorPos)."""

if _lib is not None:
    _PTR = ctypes.c_int64
    _multi_ray = _lib.mj_multiRay
    _multi_ray.argtypes = [_PTR, _PTR, _PTR, _PTR, _PTR, ctypes.c_bool, ctypes.c_int, _PTR,
                           _PTR, _PTR, ctypes.c_int, ctypes.c_double]
    _multi_ray.restype = None
    _kinematics = _lib.mj_kinematics
    _kinematics.argtypes = [_PTR, _PTR]
    _kinematics.restype = None

    @numba.njit(nogil=True)
    def _sense(m: int, d: int, site_xpos: np.ndarray, site_xmat: np.ndarray,
               starts: np.ndarray, bodies: np.ndarray, vec: np.ndarray, geomid: np.ndarray,
               dist: np.ndarray, out: np.ndarray, cutoff: float) -> None:  # pragma: no cover
        _kinematics(m, d)
        r = out.shape[1]
        for u in range(out.shape[0]):
            s = starts[u]
            for j in range(r):
                vec[3 * j] = site_xmat[s + j, 2]
                vec[3 * j + 1] = site_xmat[s + j, 5]
                vec[3 * j + 2] = site_xmat[s + j, 8]
            _multi_ray(m, d, site_xpos[s].ctypes.data, vec.ctypes.data, 0, True, bodies[u],
                       geomid.ctypes.data, dist.ctypes.data, 0, r, cutoff)
            for j in range(r):
                x = dist[j]
                out[u, j] = -1.0 if x < 0.0 else min(x, cutoff)


class RaySensor:
    """Senses one compiled flock model: `mj_kinematics`, then `mj_multiRay` per UAV, writing
    the (K, R) readings into `out` (the model's sensordata, where the sensors would write).

    Args:
        model, data: the flock's mujoco.MjModel and MjData (kept alive by the physics).
        site_ids: (K, R) ids of each UAV's rangefinder sites, consecutive per UAV.
        out: (K, R) float64 array to write.
        cutoff: the rangefinders' range, metres.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, site_ids: np.ndarray,
                 out: np.ndarray, cutoff: float):
        if not AVAILABLE:
            raise RuntimeError("MuJoCo's C library was not found: sense with mj_sensorPos")
        site_ids = np.asarray(site_ids)
        if site_ids.ndim != 2 or (site_ids.shape[1] > 1
                                  and not (np.diff(site_ids, axis=1) == 1).all()):
            raise ValueError("each UAV's rangefinder sites must have consecutive ids")
        offsets = model.site_pos[site_ids]  # (K, R, 3) in each UAV's body frame
        if not (offsets == offsets[:, :1]).all() or \
                not (model.site_bodyid[site_ids] == model.site_bodyid[site_ids[:, :1]]).all():
            raise ValueError("each UAV's rangefinder sites must sit at one point of one body: "
                             "mj_multiRay casts all of a UAV's rays from one point")
        r = site_ids.shape[1]
        self._args: tuple[Any, ...] = (
            model._address, data._address, data.site_xpos, data.site_xmat,
            site_ids[:, 0].astype(np.int64), model.site_bodyid[site_ids[:, 0]].astype(np.int64),
            np.zeros(3 * r), np.zeros(r, np.int32), np.zeros(r), out, float(cutoff))
        self._model, self._data = model, data  # the addresses above stay valid while held

    def __call__(self) -> None:
        _sense(*self._args)
