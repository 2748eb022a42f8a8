"""Action checking, one definition for the task, the vector environment and the adapters.

An action is (steering rad, throttle m/s) per UAV (`columns.ACTION_FIELDS`): (2,) for one UAV,
(K, 2) for a flock, (B, K, 2) for a batch of flocks. Values outside the UAV's limits are
clipped, not refused; anything not numeric, of the wrong shape or not finite raises
ActionError with a message that names the value and what is allowed.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np

from flock_mj.env.columns import ACTION_WIDTH, STEER, THROTTLE
from flock_mj.env.uav import UavConfig
from flock_mj.errors import ActionError

_LAYOUTS = {
    1: "two numbers (steering rad, throttle), both finite",
    2: "one (steering, throttle) row per UAV",
    3: "(environment, UAV, (steering, throttle))",
}
"""What each axis of a (2,), (K, 2) or (B, K, 2) action means, for the messages."""


class Limits(NamedTuple):
    """One UAV's action limits, (2,) arrays in `columns.ACTION_FIELDS` order."""

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def of(cls, uav: UavConfig) -> Limits:
        high = np.array([uav.max_steer, uav.max_throttle])
        return cls(-high, high)


def allowed(shape: tuple[int, ...], limits: Limits) -> str:
    """The "allowed: ..." part of every ActionError message for actions of `shape`."""
    what = (f"{shape}: {_LAYOUTS[1]}" if len(shape) == 1 else
            f"a {shape} array of finite floats, {_LAYOUTS[len(shape)]}")
    steer, throttle = float(limits.high[STEER]), float(limits.high[THROTTLE])
    return (f"allowed: {what}; steering is clipped to [-{steer:.4f}, {steer:.4f}] rad and "
            f"throttle to [-{throttle}, {throttle}]")


def validated(action: Any, shape: tuple[int, ...], limits: Limits, subject: str = "action"
              ) -> np.ndarray:
    """`action` as a float64 array of `shape` (last axis ACTION_WIDTH), clipped to the limits.

    Args:
        action: anything numpy can read as floats.
        shape: (2,), (K, 2) or (B, K, 2).
        limits: the UAV's (`Limits.of(uav)`).
        subject: how messages name the action, e.g. "uav_1: action"; a batch's (B, K, 2)
            are "actions".

    Raises:
        ActionError (a ValueError): not numeric, the wrong shape, or not finite; the message
            names the offending value (for a batch, the environments that hold it).
    """
    assert shape[-1] == ACTION_WIDTH and 1 <= len(shape) <= 3, shape
    batch = len(shape) == 3
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as e:
        value = "are" if batch else f"{action!r} is"
        raise ActionError(f"{subject} {value} not numeric ({e}); {allowed(shape, limits)}") from e
    if a.shape != shape:
        raise ActionError(f"{subject} {'have' if batch else 'has'} shape {a.shape}; "
                          f"{allowed(shape, limits)}")
    out = np.empty(shape)
    if not _clipped(a.reshape(-1, ACTION_WIDTH), limits.low, limits.high,
                    out.reshape(-1, ACTION_WIDTH)):
        raise ActionError(f"{non_finite(a, subject)}; {allowed(shape, limits)}")
    return out


@numba.njit(cache=True)
def _clipped(a, low, high, out):  # pragma: no cover - compiled
    """Writes each (n, 2) row of `a` clipped to [low, high] column-wise into `out`, as
    np.minimum(np.maximum(a, low), high) does for finite values and nonzero limits (UavConfig
    keeps them > 0); returns False, with `out` partly written, where some value is not finite.
    One compiled pass in place of numpy's isfinite, maximum and minimum, three calls whose
    dispatch outweighs their work on a step's small arrays."""
    for n in range(a.shape[0]):
        for c in range(a.shape[1]):
            x = a[n, c]
            if not math.isfinite(x):
                return False
            out[n, c] = min(max(x, low[c]), high[c])
    return True


def non_finite(a: np.ndarray, subject: str) -> str:
    """What is not finite in `a` and where, for an ActionError's message."""
    bad = ~np.isfinite(a)
    where = np.nonzero(bad)
    if a.ndim == 3:
        envs = sorted(set(where[0].tolist()))
        return (f"{subject} of environments {envs} have non-finite values "
                f"{a[bad][:6].tolist()}")
    axes = ("column",) if a.ndim == 1 else ("uav", "column")
    at = list(zip(*(w.tolist() for w in where), strict=True))
    at_text = [p[0] for p in at] if a.ndim == 1 else at
    return (f"{subject} has non-finite values {a[bad].tolist()} at ({', '.join(axes)}) "
            f"{at_text}")
