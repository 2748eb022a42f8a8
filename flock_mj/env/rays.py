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

The kernel calls MuJoCo's C library from numba through the functions' addresses, passed as
arguments (pointers as 64-bit integers, as the 64-bit x86 and Arm calling conventions pass them),
so that the compiled kernel holds no address of this process and numba caches it on disk: a
kernel that called the ctypes functions directly compiled again in every process (its first
call took 0.49 s, against 0.007 s cached, in every command, evaluation worker and test
process). Where the library cannot be found or the platform is not 64-bit, `AVAILABLE` is False
and physics uses the sensors.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic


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


def _address(lib: ctypes.CDLL | None, name: str) -> int:
    """The address of C function `name` in `lib`; 0 where the library or the symbol is missing."""
    try:
        return 0 if lib is None else ctypes.cast(getattr(lib, name), ctypes.c_void_p).value or 0
    except AttributeError:
        return 0


_lib = _library()
_ADDRESSES = tuple(_address(_lib, name)
                   for name in ("mj_multiRay", "mj_kinematics", "mj_getState", "mj_setState"))
"""The addresses of `mj_multiRay`, `mj_kinematics`, `mj_getState` and `mj_setState` in this
process (0: not found)."""
AVAILABLE = all(_ADDRESSES)
"""Whether the ray kernel can run here (else physics senses with mj_sensorPos)."""

_STATE_TIME = int(mujoco.mjtState.mjSTATE_TIME)
"""The state component that is d.time alone (`mj_getState`'s and `mj_setState`'s `sig`)."""


@intrinsic
def _kinematics_at(typingctx, address, m, d):
    """Calls `void mj_kinematics(const mjModel*, mjData*)` at `address` (int64 arguments)."""
    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        fn = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [i64, i64]).as_pointer())
        builder.call(fn, [args[1], args[2]])
    return types.void(address, m, d), codegen


@intrinsic
def _state_at(typingctx, address, m, d, state, sig):
    """Calls `mj_getState` or `mj_setState` (`void f(const mjModel*, mjData*, mjtNum* state,
    int sig)`) at `address`: pointers as int64, `sig` an int."""
    def codegen(context, builder, signature, args):
        i64, i32 = ir.IntType(64), ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i64, i64, i64, i32])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [args[1], args[2], args[3],
                          context.cast(builder, args[4], signature.args[4], types.int32)])
    return types.void(address, m, d, state, sig), codegen


@intrinsic
def _multi_ray_at(typingctx, address, m, d, pnt, vec, static, body, geomid, dist, nray,
                  cutoff):
    """Calls `mj_multiRay(m, d, pnt, vec, geomgroup=NULL, flg_static, bodyexclude, geomid,
    dist, normal=NULL, nray, cutoff)` at `address`: pointers as int64, `static` a bool, `body`
    and `nray` ints."""
    def codegen(context, builder, signature, args):
        i64, i32 = ir.IntType(64), ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i64, i64, i64, i64, i64, i32, i32, i64, i64,
                                               i64, i32, ir.DoubleType()])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        tys = signature.args

        def cast(i: int, to: types.Type) -> Any:
            return context.cast(builder, args[i], tys[i], to)

        null = ir.Constant(i64, 0)
        # mjtByte flg_static: an unsigned char, passed zero-extended as C compilers pass it.
        builder.call(fn, [args[1], args[2], args[3], args[4], null, cast(5, types.uint32),
                          cast(6, types.int32), args[7], args[8], null, cast(9, types.int32),
                          cast(10, types.float64)])
    return types.void(address, m, d, pnt, vec, static, body, geomid, dist, nray,
                      cutoff), codegen


@numba.njit(cache=True, nogil=True)
def _sense(addresses, m, d, site_xpos, site_xmat, starts, bodies, vec, geomid, dist, out,
           cutoff):  # pragma: no cover - compiled
    """mj_kinematics, then each UAV's rays: (K, R) readings into `out`, -1 for a miss; the
    arrays as `RaySensor` holds them, `addresses` as `_ADDRESSES`."""
    multi_ray, kinematics = addresses[0], addresses[1]
    _kinematics_at(kinematics, m, d)  # type: ignore[call-arg]  # numba supplies typingctx
    r = out.shape[1]
    for u in range(out.shape[0]):
        s = starts[u]
        for j in range(r):
            vec[3 * j] = site_xmat[s + j, 2]
            vec[3 * j + 1] = site_xmat[s + j, 5]
            vec[3 * j + 2] = site_xmat[s + j, 8]
        _multi_ray_at(multi_ray, m, d, site_xpos[s].ctypes.data, vec.ctypes.data, True,
                      bodies[u], geomid.ctypes.data, dist.ctypes.data, r, cutoff)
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
            _ADDRESSES, model._address, data._address, data.site_xpos, data.site_xmat,
            site_ids[:, 0].astype(np.int64), model.site_bodyid[site_ids[:, 0]].astype(np.int64),
            np.zeros(3 * r), np.zeros(r, np.int32), np.zeros(r), out, float(cutoff))
        self._model, self._data = model, data  # the addresses above stay valid while held

    @property
    def arguments(self) -> tuple[Any, ...]:
        """The kernel's arguments for this flock; `sense_steps` takes a typed list of them."""
        return self._args

    def __call__(self) -> None:
        _sense(*self._args)


@numba.njit(cache=True, nogil=True)
def sense_steps(arguments, timesteps, flocks):  # pragma: no cover - compiled
    """The sensing stage of a control step of each flock b in `flocks` ((N,) int64), in one
    compiled call, as `FlockPhysics.sense_step` does it: `RaySensor.__call__` on
    `arguments[b]` (a typed list of every flock's `RaySensor.arguments`), then the step
    counted in its d.time (`timesteps[b]` added, read and written by `mj_getState` and
    `mj_setState` on d.time alone: the same float64 addition as `count_step`, without a Python
    call per flock). The vector environment's step runs `sense_step` between each flock's
    flight and settle kernels (`kernels.step_batch`); this, the sensing alone, is the floor
    that `scripts/benchmark_env.py --only floor` times the step against."""
    clock = np.empty(1)
    for b in flocks:
        sense_step(arguments[b], timesteps[b], clock)


@numba.njit(cache=True, inline="always")
def sense_step(a, timestep, clock):  # pragma: no cover - compiled
    """One flock's sensing stage (see `sense_steps`): `a` its `RaySensor.arguments`, `clock`
    a (1,) float64 scratch array."""
    _sense(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11])
    addresses, m, d = a[0], a[1], a[2]
    get_state, set_state = addresses[2], addresses[3]
    _state_at(get_state, m, d, clock.ctypes.data, _STATE_TIME)  # type: ignore[call-arg]
    clock[0] += timestep
    _state_at(set_state, m, d, clock.ctypes.data, _STATE_TIME)
