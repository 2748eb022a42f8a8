"""A safety filter with a guarantee: a discrete-time barrier on braking distance.

`BarrierFilter(inner, uav)` wraps any policy. Each step it takes the inner (nominal) action and,
for every UAV at once, picks among a small set of candidate (steering, throttle) actions around
it the one closest to the nominal that keeps the barrier conditions; the nominal itself when it
keeps them. The derivation, the assumptions under which no UAV can collide, and what they cost
are in docs/safety_filter.md; in short:

- Eq. (1) moves a UAV in a straight line over each 1 s step, at its new heading and speed. A
  candidate action with new speed v' and new heading w' *commits* the UAV to the segment of
  length d_b(v') = v' + (v' - a) + (v' - 2a) + ... (positive terms, a the throttle limit) from
  its position along w': this step's move, then braking straight at full throttle.
  Braking is the backup action: its committed segment is the tail of the current one.
- Pairs (reciprocal): every UAV runs the filter. For two UAVs within the sensing radius, the
  line half way across the shortest gap between their current braking segments separates them;
  each keeps its committed segment at least r + m_u / 2 on its own side. Both can, since
  braking keeps the segment where it was, so the gap stays >= 2 r + m_u for ever.
- Buildings, seen only by the rangefinders: buildings are cylinders of radius >= rho. Then a
  building within delta = r + m_b of a segment means a disc of radius rho, centre within
  rho + delta of the segment, that meets no ray before its reading. A candidate is certified
  when every such centre is within rho of a ray's free part (or within rho + delta of the UAV,
  which the barrier already keeps free). The check is exact in polar rings and conservative
  between them.

Only the observation is read: each UAV's rangefinders, speed and heading, and its flockmates'
relative positions and velocities, from the "neighbours" slots when the task has them
(`num_neighbours` > 0), else from "position", "heading" and "speed" of the flying UAVs within
the sensing radius. No physics read-out is needed. No Python loop runs over UAVs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from flock_mj.config import check_choice, check_range, field_names
from flock_mj.env.actions import non_finite
from flock_mj.env.uav import UavConfig
from flock_mj.errors import ActionError, ConfigError, FlockError
from flock_mj.policy_api import Observation, Policy
from flock_mj.safety import barrier_kernel, certificate, flockmates

NEIGHBOUR_SOURCES = ("auto", "position", "neighbours")
"""Where flockmates are read: "neighbours" (the k-nearest slots), "position" (every flying UAV
within the sensing radius), "auto" (the slots when the observation has them)."""
_EPS = 1e-9


def braking_distance(speed: np.ndarray | float, max_throttle: float = 1.0) -> np.ndarray:
    """d_b(v) = v + (v - a) + (v - 2a) + ..., positive terms only: the path flown in one step
    at speed v followed by braking at full throttle a (m, for 1 s steps)."""
    v = np.maximum(np.asarray(speed, dtype=np.float64), 0.0)
    n = np.floor(v / max_throttle)  # the terms v - a, ..., v - n a after the first
    return (n + 1.0) * v - max_throttle * n * (n + 1.0) / 2.0


def stopping_distance(speed: np.ndarray | float, max_throttle: float = 1.0) -> np.ndarray:
    """The path a UAV flying at `speed` now covers if it brakes from the next step on:
    d_b(v - a) (0 below a)."""
    v = np.asarray(speed, dtype=np.float64)
    return braking_distance(np.maximum(v - max_throttle, 0.0), max_throttle)


@dataclasses.dataclass(frozen=True)
class BarrierConfig:
    """Margins, the geometry assumed of the world, and the candidate actions. Metres."""

    uav_margin: float = 1.0
    """m_u: two UAVs' committed segments stay 2 r + m_u apart (the env crashes them at 2 r)."""
    building_margin: float = 0.5
    """m_b: a committed segment stays r + m_b from every building (the env crashes at r)."""
    min_building_radius: float = 10.0
    """rho: every building taller than the altitude is a cylinder of at least this radius
    (`WorldConfig.radius_range[0]`). A gap between two rays can hide a smaller one nearer."""
    sensing_radius: float | None = None
    """"position" source: flockmates farther than this are ignored. None: the smallest radius
    that allows full speed, 2 d_b(max_speed) + 2 r + m_u (113 m for the default UAV). A smaller
    one caps the speed (see `BarrierFilter.speed_cap`)."""
    neighbour_source: str = "auto"
    """One of `NEIGHBOUR_SOURCES`."""
    neighbour_radius: float | None = None
    """The task's `neighbour_radius` (the "neighbours" slots are divided by it, and it is the
    sensing radius of that source). None: the inner policy's `task_kwargs` value, else 100."""
    steer_fractions: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    """Candidate steering angles, in units of max_steer, beside the nominal's."""
    nominal_steer_offsets: tuple[float, ...] = (-0.25, 0.25)
    """Candidate steering angles relative to the nominal one, in units of max_steer."""
    throttle_fractions: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
    """Candidate throttles, in units of max_throttle, beside the nominal's."""
    radial_step: float = 0.5
    """Ring width of the rangefinder certificate: finer certifies a little more, costs more."""
    check_buildings: bool = True
    """False: leave the buildings out (a world without any, e.g. "navigate_open"), so that
    only flockmates constrain the UAVs and full speed stays allowed."""

    def __post_init__(self) -> None:
        name = "BarrierConfig"
        for attr in ("uav_margin", "building_margin", "min_building_radius", "radial_step"):
            check_range(name, attr, getattr(self, attr), 0.0, low_open=True)
        for attr in ("sensing_radius", "neighbour_radius"):
            if getattr(self, attr) is not None:
                check_range(name, attr, getattr(self, attr), 0.0, low_open=True)
        check_choice(name, "neighbour_source", self.neighbour_source, NEIGHBOUR_SOURCES)
        for attr in ("steer_fractions", "nominal_steer_offsets", "throttle_fractions"):
            for x in getattr(self, attr):
                check_range(name, attr, x, -1.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Flockmates:
    """Each UAV's observed flockmates in its own frame (x forward, y left), (K, N) slots."""

    position: np.ndarray
    """(K, N, 2) metres, relative to the observing UAV."""
    velocity: np.ndarray
    """(K, N, 2) m/s, absolute (not relative), in the observing UAV's frame."""
    mask: np.ndarray
    """(K, N) bool: the slot holds a flying flockmate."""
    sensing_radius: float
    """Every flying UAV within this distance is in a slot (the assumption the guarantee needs)."""
    saturated: np.ndarray
    """(K,) bool: every slot is full and fewer than K - 1, so flockmates within the radius
    may be missing."""


class FilterInputs(NamedTuple):
    """What the filter reads besides the flockmates, checked (`BarrierFilter.inputs`)."""

    nominal: np.ndarray
    """(K, 2) float64, C-contiguous: the nominal actions, action-spec units."""
    speed: np.ndarray
    """(K,) float64 m/s."""
    active: np.ndarray
    """(K,) bool: the flying UAVs."""
    ranges: np.ndarray
    """(K, R) float64 rangefinder readings, metres."""


class Decision(NamedTuple):
    """One call's choice for every UAV."""

    action: np.ndarray
    """(K, 2) the filtered actions, action-spec units."""
    modified: np.ndarray
    """(K,) bool: flying UAVs whose action was changed."""
    infeasible: np.ndarray
    """(K,) bool: flying UAVs for which no candidate kept every condition."""
    active: np.ndarray
    """(K,) bool: the flying UAVs."""
    saturated: np.ndarray
    """(K,) bool: `Flockmates.saturated`."""


class BarrierFilter:
    """inner(obs) made safe: the closest candidate action that keeps the barrier.

    Args:
        inner: the nominal policy, obs -> (K, 2); None for a filter that is only given
            nominal actions (`filter`), as training's shield is.
        uav: the UAV's limits and rangefinder fan (`TaskConfig.uav`).
        config: margins, assumed geometry and candidates; fields may instead be given as
            keyword arguments (`BarrierFilter(p, uav, uav_margin=2.0)`).

    Attributes:
        last_modified: (K,) bool, the UAVs whose action the last call changed.
        last_infeasible: (K,) bool, the UAVs for which no candidate kept every condition at
            the last call (possible only where the assumptions were broken: the state broke the
            barrier already); they got the candidate with the largest worst pair slack.
        interventions, infeasible: the same, counted over all calls (UAV-steps).
        saturated: UAV-steps whose "neighbours" slots were all full.

    Raises:
        ConfigError: an unknown keyword argument or a value out of range.
    """

    def __init__(self, inner: Policy | None, uav: UavConfig, config: BarrierConfig | None = None,
                 **overrides: Any):
        unknown = sorted(set(overrides) - set(field_names(BarrierConfig)))
        if unknown:
            raise ConfigError(f"unknown BarrierConfig field(s) {unknown}; allowed: "
                              f"{field_names(BarrierConfig)}")
        self.inner = inner
        self.uav = uav
        self.config = dataclasses.replace(config or BarrierConfig(), **overrides)
        c = self.config
        self._angles = uav.rangefinder_angles()
        self._min_gap = 2.0 * uav.radius + c.uav_margin
        self._clearance = uav.radius + c.building_margin  # delta
        full = 2.0 * float(braking_distance(uav.max_speed, uav.max_throttle)) + self._min_gap
        self.sensing_radius = c.sensing_radius if c.sensing_radius is not None else full
        """Flockmates farther than this are ignored by the "position" source."""
        # Rings of the rangefinder certificate, from rho + delta out past the longest commit.
        rho_out = c.min_building_radius + self._clearance
        longest = float(braking_distance(uav.max_speed, uav.max_throttle))
        count = max(1, math.ceil(longest / c.radial_step))
        self._rings = rho_out + c.radial_step * np.arange(count + 1)
        # Copies of the rays' intervals 2 pi away matter only when the fan's edge intervals
        # (half-widths < pi / 2) can cross the back; missing them would only under-report.
        self._fan_wraps = uav.rangefinder_fov > math.pi + 1e-9
        # The candidates' fixed parts, in action-spec units.
        self._steer_offsets = uav.max_steer * np.asarray(c.nominal_steer_offsets, dtype=np.float64)
        self._steer_values = uav.max_steer * np.asarray(c.steer_fractions, dtype=np.float64)
        self._throttle_values = uav.max_throttle * np.asarray(c.throttle_fractions,
                                                              dtype=np.float64)
        self.last_modified = np.zeros(0, dtype=bool)
        self.last_infeasible = np.zeros(0, dtype=bool)
        self.interventions = 0
        self.infeasible = 0
        self.saturated = 0
        self._caps: dict[float, float] = {}

    # ------------------------------------------------------------------------------------------
    # The policy contract
    @property
    def per_uav(self) -> bool:
        """`policy_api.Policy`: each UAV's own rows suffice only with the "neighbours" source
        (the "position" source reads the others' rows) and an inner policy that is per UAV."""
        inner_per_uav = self.inner is None or self.inner.per_uav
        return self.config.neighbour_source == "neighbours" and inner_per_uav

    @property
    def neighbour_radius(self) -> float:
        """The radius the "neighbours" slots are normalised by: the config's, else the inner
        policy's task's, else the task default 100 m."""
        if self.config.neighbour_radius is not None:
            return float(self.config.neighbour_radius)
        kwargs = self.inner.task_kwargs if self.inner is not None else {}
        return float(kwargs.get("neighbour_radius", 100.0))

    @property
    def stateful(self) -> bool:
        """`policy_api.Policy`: the inner policy's (the counters never change an action)."""
        return self.inner is not None and self.inner.stateful

    @property
    def task_kwargs(self) -> dict[str, Any]:
        """`policy_api.Policy`: the inner policy's task."""
        return dict(self.inner.task_kwargs) if self.inner is not None else {}

    def speed_cap(self, sensing_radius: float) -> float:
        """The largest speed v with 2 d_b(v) + 2 r + m_u <= `sensing_radius`: two flockmates
        that did not see each other at the last step cannot break the barrier below it."""
        uav = self.uav
        if sensing_radius in self._caps:
            return self._caps[sensing_radius]
        lo, hi = 0.0, uav.max_speed
        room = sensing_radius - self._min_gap
        if 2.0 * float(braking_distance(hi, uav.max_throttle)) <= room:
            lo = hi
        elif room > 0.0:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if 2.0 * float(braking_distance(mid, uav.max_throttle)) <= room:
                    lo = mid
                else:
                    hi = mid
        self._caps[sensing_radius] = lo
        return lo

    # ------------------------------------------------------------------------------------------
    def __call__(self, obs: Observation) -> np.ndarray:
        """(K, 2) actions: the inner policy's where they keep the barrier, else the closest
        candidate that does (braking straight when no other does).

        Raises:
            ConfigError: the filter was built without an inner policy (use `filter`)."""
        if self.inner is None:
            raise ConfigError("BarrierFilter(inner=None) has no policy to call; use "
                              "filter(obs, nominal) with the nominal actions")
        return self.filter(obs, self.inner(obs))

    def filter(self, obs: Observation, nominal: np.ndarray) -> np.ndarray:
        """(K, 2) actions: `nominal` (action-spec units, (K, 2)) where it keeps the barrier,
        else the closest candidate that does. The shield of training (`TrainConfig.shield`)
        calls this with the exploring actor's actions. Compiled (`barrier_kernel`); the same
        actions, bit for bit, as `filter_reference`."""
        decision = self.decide(obs, nominal)
        self.last_modified = decision.modified
        self.last_infeasible = decision.infeasible
        self.interventions += int(decision.modified.sum())
        self.infeasible += int(decision.infeasible.sum())
        self.saturated += int((decision.saturated & decision.active).sum())
        return decision.action

    def decide(self, obs: Observation, nominal: np.ndarray) -> Decision:
        """`filter`'s decision without touching the counters.

        Raises:
            ActionError: `nominal` is not (K, 2) for the observation's K UAVs, or not finite.
            FlockError: an observation the filter reads is mis-shaped or not finite.
        """
        nominal, speed, active, ranges = self.inputs(obs, nominal)
        uav, c = self.uav, self.config
        mates = self.flockmates(obs)
        cap = self.speed_cap(mates.sensing_radius)
        steers, throttles, steer, throttle = barrier_kernel.candidates(
            nominal, uav.max_steer, uav.max_throttle, self._steer_offsets, self._steer_values,
            self._throttle_values)
        g = self.certificate_geometry
        action, modified, infeasible = barrier_kernel.decide(
            nominal, active, speed, ranges, np.ascontiguousarray(mates.position),
            np.ascontiguousarray(mates.velocity), np.ascontiguousarray(mates.mask),
            steers, throttles, steer, throttle, np.cos(steer), np.sin(steer), uav.max_steer,
            uav.max_throttle, uav.max_speed, self._min_gap / 2.0, _EPS, cap,
            c.check_buildings, g.angles, g.rings, g.rho, g.clearance, g.max_range,
            g.fan_wraps)
        return Decision(action, modified, infeasible, active, mates.saturated)

    def filter_reference(self, obs: Observation, nominal: np.ndarray) -> Decision:
        """`decide` stated in vectorised numpy (with the compiled building certificate,
        `certified`): the definition the compiled filter is tested against, and a readable
        statement of it. `candidates`, `pair_slack`, `separating_lines` and `certified` are its
        parts; the compiled filter does not call them. Raises as `decide` does."""
        nominal, speed, active, ranges = self.inputs(obs, nominal)
        uav = self.uav
        steer, throttle = self.candidates(nominal)
        new_speed = np.clip(speed[:, None] + throttle, 0.0, uav.max_speed)
        length = braking_distance(new_speed, uav.max_throttle)  # (K, C) committed segments
        end = length[..., None] * np.stack([np.cos(steer), np.sin(steer)], axis=-1)
        backup = steer.shape[1] - 1
        mates = self.flockmates(obs)
        slack = self.pair_slack(speed, mates, end)  # (K, C)
        cap = self.speed_cap(mates.sensing_radius)
        steers, throttles = self.candidate_grid(nominal)
        grid_length = braking_distance(
            np.clip(speed[:, None] + throttles, 0.0, uav.max_speed), uav.max_throttle)
        ok_obstacle = np.ones(steer.shape, dtype=bool)  # braking (last) keeps the current one
        ok_obstacle[:, :backup] = self.certified(ranges, steers, grid_length).reshape(
            len(speed), backup)
        ok_cap = new_speed <= cap + _EPS
        ok_cap[:, backup] = True
        feasible = (slack >= -_EPS) & ok_obstacle & ok_cap
        cost = (((steer - steer[:, :1]) / uav.max_steer) ** 2
                + ((throttle - throttle[:, :1]) / uav.max_throttle) ** 2)
        choice = np.argmin(np.where(feasible, cost, np.inf), axis=1)
        stuck = ~feasible.any(axis=1)
        if stuck.any():  # the state broke the barrier already: the largest worst pair slack
            fallback = np.argmax(np.where(ok_obstacle & ok_cap, slack, -np.inf), axis=1)
            choice = np.where(stuck, fallback, choice)
        rows = np.arange(len(choice))
        action = nominal.copy()
        changed = active & (choice != 0)
        action[changed, 0] = steer[rows, choice][changed]
        action[changed, 1] = throttle[rows, choice][changed]
        return Decision(action, changed, stuck & active, active, mates.saturated)

    def inputs(self, obs: Observation, nominal: np.ndarray) -> FilterInputs:
        """The nominal actions and the observation's arrays the filter reads, checked.

        Raises:
            ActionError: `nominal` is not numeric, not (K, 2) or not finite.
            FlockError: "speed", "active" or "ranges" is mis-shaped, or "speed" or "ranges"
                is not finite.
        """
        speed = np.ascontiguousarray(obs["speed"], dtype=np.float64)
        k, rays = len(speed), len(self._angles)
        try:
            values = np.array(nominal, dtype=np.float64, order="C")
        except (TypeError, ValueError) as e:
            raise ActionError(f"nominal actions {nominal!r} are not numeric ({e}); allowed: "
                              f"a ({k}, 2) array of finite floats") from e
        if values.shape != (k, 2):
            raise ActionError(f"nominal actions have shape {values.shape}; allowed: ({k}, 2), "
                              "one (steering, throttle) row per UAV of the observation")
        if not np.isfinite(values).all():
            raise ActionError(f"{non_finite(values, 'nominal actions')}; allowed: finite floats")
        active = np.ascontiguousarray(np.asarray(obs["active"]) > 0.5)
        ranges = np.ascontiguousarray(obs["ranges"], dtype=np.float64)
        for name, array, shape in (("speed", speed, (k,)), ("active", active, (k,)),
                                   ("ranges", ranges, (k, rays))):
            if array.shape != shape:
                raise FlockError(f"observation {name!r} has shape {array.shape}; allowed: "
                                 f"{shape} for {k} UAVs and {rays} rangefinders")
        for name, array in (("speed", speed), ("ranges", ranges)):
            if not np.isfinite(array).all():
                raise FlockError(f"observation {name!r} has non-finite values "
                                 f"{array[~np.isfinite(array)][:6].tolist()}; allowed: finite")
        return FilterInputs(values, speed, active, ranges)

    def candidate_grid(self, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, S) steering angles and (K, T) throttles, clipped to the limits, each with the
        nominal's first; every pair of them is a candidate."""
        uav = self.uav
        s0 = np.clip(nominal[:, 0], -uav.max_steer, uav.max_steer)
        a0 = np.clip(nominal[:, 1], -uav.max_throttle, uav.max_throttle)
        k = len(s0)
        steers = np.concatenate([
            s0[:, None],
            np.clip(s0[:, None] + self._steer_offsets[None, :], -uav.max_steer, uav.max_steer),
            np.broadcast_to(self._steer_values, (k, len(self._steer_values))),
        ], axis=1)
        throttles = np.concatenate([
            a0[:, None],
            np.broadcast_to(self._throttle_values, (k, len(self._throttle_values))),
        ], axis=1)
        return steers, throttles

    def candidates(self, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, C) steering and throttle of every candidate: the grid's pairs, steering-major,
        the nominal first, and braking straight (0, -max_throttle) appended last."""
        steers, throttles = self.candidate_grid(nominal)
        k, nt = len(steers), throttles.shape[1]
        steer = np.concatenate([np.repeat(steers, nt, axis=1), np.zeros((k, 1))], axis=1)
        throttle = np.concatenate([np.tile(throttles, (1, steers.shape[1])),
                                   np.full((k, 1), -self.uav.max_throttle)], axis=1)
        return steer, throttle

    # ------------------------------------------------------------------------------------------
    # Flockmates
    def source(self, obs: Observation) -> str:
        """Where flockmates are read for `obs`: "neighbours" or "position" ("auto" resolved)."""
        source = self.config.neighbour_source
        if source == "auto":
            source = "neighbours" if "neighbours" in obs else "position"
        return source

    def flockmates(self, obs: Observation) -> Flockmates:
        """Each UAV's flockmates in its own frame, from the configured source.

        Raises:
            ConfigError: the "neighbours" source without the "neighbours" observation.
            FlockError: a filled "neighbours" slot, or a flying UAV's "position" or "heading",
                is not finite: a NaN would otherwise read as no flockmate (a NaN distance is
                never within the radius) or as a broken barrier.
        """
        source = self.source(obs)
        active = np.asarray(obs["active"]) > 0.5
        speed = np.asarray(obs["speed"], dtype=np.float64)
        if source == "neighbours":
            if "neighbours" not in obs:
                raise ConfigError("BarrierFilter(neighbour_source='neighbours') needs the "
                                  "'neighbours' observation: load the task with num_neighbours "
                                  "> 0, or use neighbour_source='position'")
            mask = (np.asarray(obs["neighbour_mask"]) > 0.5) & active[:, None]
            radius = self.neighbour_radius
            rel, vel, _ = flockmates.from_slots(obs, speed, radius, self.uav.max_speed)
            _refuse_non_finite(mask & ~(np.isfinite(rel).all(axis=2)
                                        & np.isfinite(vel).all(axis=2)),
                               "filled 'neighbours' slots at (uav, slot)")
            # Full slots may leave flockmates in range out, unless they hold every other UAV.
            saturated = mask.all(axis=1) & (0 < mask.shape[1] < len(speed) - 1)
            return Flockmates(rel, vel, mask, radius, saturated)
        _refuse_non_finite(active & ~(
            np.isfinite(np.asarray(obs["position"], dtype=np.float64)).all(axis=1)
            & np.isfinite(np.asarray(obs["heading"], dtype=np.float64))),
            "the 'position' or 'heading' of flying UAVs")
        rel, vel, dist = flockmates.from_positions(obs, speed)
        k = len(speed)
        mask = (active[:, None] & active[None, :] & ~np.eye(k, dtype=bool)
                & (dist <= self.sensing_radius))
        return Flockmates(rel, vel, mask, self.sensing_radius, np.zeros(k, dtype=bool))

    def pair_slack(self, speed: np.ndarray, mates: Flockmates, end: np.ndarray) -> np.ndarray:
        """(K, C) the worst slack over each UAV's flockmates of each candidate's committed
        segment [0, end] (own frame) against the separating line of the pair, metres (inf
        without flockmates); >= 0 keeps the pair barrier."""
        normal, offset = self.separating_lines(speed, mates)
        reach = np.maximum(end[:, :, None, 0] * normal[:, None, :, 0]
                           + end[:, :, None, 1] * normal[:, None, :, 1], 0.0)
        slack = offset[:, None, :] - (self._min_gap / 2.0) - reach
        slack = np.where(mates.mask[:, None, :], slack, np.inf)
        return slack.min(axis=2) if slack.shape[2] else np.full(end.shape[:2], np.inf)

    def separating_lines(self, speed: np.ndarray, mates: Flockmates
                         ) -> tuple[np.ndarray, np.ndarray]:
        """The line of each pair, in the observing UAV's frame: unit normal n (K, N, 2) toward
        the flockmate and offset o (K, N), the line being {x : n . x = o}, half way across the
        shortest gap between the two current braking segments (the same line both UAVs find)."""
        a = self.uav.max_throttle
        own_len = stopping_distance(speed, a)  # own segment [0, own_len * (1, 0)]
        mate_speed = np.hypot(mates.velocity[..., 0], mates.velocity[..., 1])
        mate_len = stopping_distance(mate_speed, a)
        direction = mates.velocity / np.maximum(mate_speed, 1e-12)[..., None]
        a0 = np.zeros_like(mates.position)
        d1 = np.zeros_like(mates.position)
        d1[..., 0] = own_len[:, None]
        d2 = direction * mate_len[..., None]
        ca, cb = closest_points(a0, d1, mates.position, d2)
        gap = cb - ca
        dist = np.hypot(gap[..., 0], gap[..., 1])
        toward = mates.position / np.maximum(
            np.hypot(mates.position[..., 0], mates.position[..., 1]), 1e-12)[..., None]
        normal = np.where((dist > 1e-12)[..., None], gap / np.maximum(dist, 1e-12)[..., None],
                          toward)
        offset = _dot(normal, 0.5 * (ca + cb))
        return normal, offset

    # ------------------------------------------------------------------------------------------
    # Buildings, from the rangefinders
    def certified(self, ranges: np.ndarray, directions: np.ndarray, lengths: np.ndarray
                  ) -> np.ndarray:
        """(K, S, T) bool: no building (a cylinder of radius >= rho) can come within r + m_b of
        the segment from the UAV along each of the (K, S) `directions` (own frame, rad) with
        each of the (K, T) `lengths`, given the (K, R) free lengths of the rays, and that none
        is within r + m_b of the UAV now.

        Ring by ring (s_i, s_i+1] around the UAV: the directions in which the segment's
        (rho + delta)-neighbourhood reaches past s_i must all lie in directions in which some
        ray's free part comes within rho of radius s_i+1 (both sets only shrink as s grows).
        """
        if not self.config.check_buildings:
            return np.ones((*directions.shape, lengths.shape[1]), dtype=bool)
        return certificate.certified(ranges, directions, lengths, self.certificate_geometry)

    @property
    def certificate_geometry(self) -> certificate.Geometry:
        """The rays and rings `certified` works on."""
        return certificate.Geometry(
            self._angles, self._rings, self.config.min_building_radius, self._clearance,
            self.uav.rangefinder_range, self._fan_wraps)

    # ------------------------------------------------------------------------------------------
    # Read-outs for tests and reports
    def pair_barrier(self, obs: Observation) -> np.ndarray:
        """(K, N) h of each observed pair: the gap between the two braking segments less
        2 r + m_u (inf in empty slots); the filter keeps it >= 0."""
        speed = np.asarray(obs["speed"], dtype=np.float64)
        mates = self.flockmates(obs)
        a = self.uav.max_throttle
        d1 = np.zeros_like(mates.position)
        d1[..., 0] = stopping_distance(speed, a)[:, None]
        mate_speed = np.hypot(mates.velocity[..., 0], mates.velocity[..., 1])
        d2 = (mates.velocity / np.maximum(mate_speed, 1e-12)[..., None]
              * stopping_distance(mate_speed, a)[..., None])
        ca, cb = closest_points(np.zeros_like(d1), d1, mates.position, d2)
        gap = np.hypot(*(cb - ca).transpose(2, 0, 1))
        return np.where(mates.mask, gap - self._min_gap, np.inf)


def _refuse_non_finite(bad: np.ndarray, what: str) -> None:
    """Raises FlockError naming the first few places where `bad` holds."""
    if bad.any():
        at = [tuple(int(i) for i in p) for p in np.argwhere(bad)][:6]
        raise FlockError(f"non-finite flockmates: {what} {at}; allowed: finite values")


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u . v over the last axis (2): two products and a sum, each its own ufunc call, so no
    build of numpy can fuse them (as an einsum loop compiled with contraction could)."""
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def closest_points(a0: np.ndarray, d1: np.ndarray, b0: np.ndarray, d2: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of the segments [a0, a0 + d1] and [b0, b0 + d2], (..., 2) each (Ericson,
    Real-Time Collision Detection, 5.1.9); parallel and zero-length segments included."""
    r = a0 - b0
    a, e, f, c, b = _dot(d1, d1), _dot(d2, d2), _dot(d2, r), _dot(d1, r), _dot(d1, d2)
    tiny = 1e-12
    denom = a * e - b * b
    safe_a = np.where(a > tiny, a, 1.0)
    safe_e = np.where(e > tiny, e, 1.0)
    general = np.where(denom > tiny * np.maximum(a * e, tiny),
                       np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0),
                       0.0)
    s = np.where(a > tiny, general, 0.0)
    s = np.where((a > tiny) & (e <= tiny), np.clip(-c / safe_a, 0.0, 1.0), s)
    t = np.where(e > tiny, (b * s + f) / safe_e, 0.0)
    # t outside [0, 1]: clamp it and recompute s for the clamped t.
    low, high = t < 0.0, t > 1.0
    s = np.where(low & (a > tiny), np.clip(-c / safe_a, 0.0, 1.0), s)
    s = np.where(high & (a > tiny), np.clip((b - c) / safe_a, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    return a0 + s[..., None] * d1, b0 + t[..., None] * d2
