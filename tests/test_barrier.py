"""BarrierFilter: zero collisions over whole episodes against adversarial inner policies, from
starts that satisfy its assumptions (docs/safety_filter.md), where the same starts without it do
collide; and safe nominal actions pass unchanged."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
import pytest
from env_helpers import teleport

import flock_mj
from flock_mj.baselines.controllers import GreedyController, RandomController
from flock_mj.env import task as task_module
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.uav import UavConfig, wrap_angles
from flock_mj.env.world import City
from flock_mj.evaluation.rollout import run_episode
from flock_mj.safety.barrier import (
    BarrierConfig,
    BarrierFilter,
    braking_distance,
    closest_points,
    stopping_distance,
)

UAV = UavConfig()
Policy = Callable[[Mapping[str, np.ndarray]], np.ndarray]
GAP = 2 * UAV.radius + BarrierConfig().uav_margin  # 3 m between braking segments
CLEAR = UAV.radius + BarrierConfig().building_margin  # 1.5 m from buildings


# ----------------------------------------------------------------------------------------------
# Adversaries: full throttle, steering as hard as allowed at a point, a flockmate, a building
class Scripted:
    """A plain function as a `policy_api.Policy` (flock by flock, no state, any task)."""

    per_uav = False
    stateful = False
    task_kwargs: Mapping[str, object] = {}

    def __init__(self, fn: Policy):
        self.fn = fn

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.fn(obs)


def _steer_at(obs: Mapping[str, np.ndarray], points: np.ndarray) -> np.ndarray:
    to = points - obs["position"]
    bearing = wrap_angles(np.arctan2(to[:, 1], to[:, 0]) - obs["heading"])
    return np.stack([np.clip(bearing, -UAV.max_steer, UAV.max_steer),
                     np.full(len(bearing), UAV.max_throttle)], axis=1)


def at_point(point: np.ndarray) -> Scripted:
    return Scripted(lambda obs: _steer_at(obs, np.broadcast_to(point, obs["position"].shape)))


def _at_nearest_uav(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    pos, active = obs["position"], obs["active"] > 0.5
    dist = np.hypot(*(pos[None, :, :] - pos[:, None, :]).transpose(2, 0, 1))
    dist[:, ~active] = np.inf
    np.fill_diagonal(dist, np.inf)
    return _steer_at(obs, pos[dist.argmin(axis=1)])


at_nearest_uav = Scripted(_at_nearest_uav)


def at_nearest_building(tall: np.ndarray) -> Scripted:
    def policy(obs: Mapping[str, np.ndarray]) -> np.ndarray:
        pos = obs["position"]
        gap = np.hypot(pos[:, None, 0] - tall[None, :, 0],
                       pos[:, None, 1] - tall[None, :, 1]) - tall[None, :, 2]
        return _steer_at(obs, tall[gap.argmin(axis=1), :2])
    return Scripted(policy)


straight_on = Scripted(lambda obs: np.tile([0.0, UAV.max_throttle], (len(obs["speed"]), 1)))


# ----------------------------------------------------------------------------------------------
# Starts that satisfy the assumptions, checked by a sufficient test independent of the filter:
# braking segments inside discs of radius stopping_distance(v) around each UAV.
def crowd(rng: np.random.Generator, k: int, centre: np.ndarray, half_side: float,
          max_speed: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """k UAVs around `centre` heading roughly at it, speeds U(0, max_speed), every pair's
    braking discs at least GAP apart."""
    pos: list[np.ndarray] = []
    speed: list[float] = []
    while len(pos) < k:
        p = centre + rng.uniform(-half_side, half_side, 2)
        v = float(rng.uniform(0.0, max_speed))
        if all(np.hypot(*(p - q)) >= GAP + float(stopping_distance(v) + stopping_distance(u))
               for q, u in zip(pos, speed, strict=True)):
            pos.append(p)
            speed.append(v)
    to = centre - np.array(pos)
    heading = np.arctan2(to[:, 1], to[:, 0]) + rng.uniform(-0.3, 0.3, k)
    return np.array(pos), heading, np.array(speed)


def _segment_clearance(p: np.ndarray, w: float, length: float, tall: np.ndarray) -> float:
    """Distance from the segment of `length` from p along w to the nearest building wall."""
    u = np.array([math.cos(w), math.sin(w)])
    t = np.clip((tall[:, :2] - p) @ u, 0.0, length)
    return float((np.hypot(*(p + t[:, None] * u - tall[:, :2]).T) - tall[:, 2]).min())


def aimed_at_buildings(rng: np.random.Generator, tall: np.ndarray, k: int, side: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """k UAVs within 150 m of a building heading roughly at it, speeds U(0, 10), their braking
    segments CLEAR from every building and GAP-separated discs."""
    pos: list[np.ndarray] = []
    heading: list[float] = []
    speed: list[float] = []
    while len(pos) < k:
        p = rng.uniform(50.0, side - 50.0, 2)
        gap = np.hypot(*(tall[:, :2] - p).T) - tall[:, 2]
        b = int(gap.argmin())
        w = math.atan2(*(tall[b, :2] - p)[::-1]) + rng.uniform(-0.5, 0.5)
        v = float(rng.uniform(0.0, 10.0))
        if gap[b] > 150.0 or _segment_clearance(p, w, float(stopping_distance(v)), tall) < CLEAR:
            continue
        if all(np.hypot(*(p - q)) >= GAP + float(stopping_distance(v) + stopping_distance(u))
               for q, u in zip(pos, speed, strict=True)):
            pos.append(p)
            heading.append(w)
            speed.append(v)
    return np.array(pos), np.array(heading), np.array(speed)


def fly(make: Callable[[], FlockEnvironment], policy: Policy, pos: np.ndarray,
        heading: np.ndarray, speed: np.ndarray) -> tuple[int, int, int]:
    """In a fresh env from `make` (so its first city: the same buildings every time), places
    the flock and flies `policy` to the end of the episode: (UAVs crashed into buildings, UAVs
    crashed into UAVs, steps). With a BarrierFilter, also checks its pair barrier every step."""
    env = make()
    env.reset()
    obs = teleport(env, pos, heading, speed)
    while True:
        if isinstance(policy, BarrierFilter):
            h = policy.pair_barrier(obs)
            assert h.min(initial=np.inf) >= -1e-9, "the pair barrier broke"
        ts = env.step(policy(obs))
        obs = ts.observation
        if ts.last():
            break
    if isinstance(policy, BarrierFilter):
        assert policy.infeasible == 0
    outcome = env.task.outcome()
    collided = int(outcome.collided.sum())
    return int(outcome.crashed.sum()) - collided, collided, env.task.step_count


def open_world(k: int, **task: object) -> Callable[[], FlockEnvironment]:
    return lambda: flock_mj.load("navigate_open", {"num_uavs": k, "random": 0, **task})


def city_world(k: int, seed: int) -> Callable[[], FlockEnvironment]:
    return lambda: flock_mj.load("navigate", {"num_uavs": k, "random": seed})


def tall_buildings(make: Callable[[], FlockEnvironment]) -> tuple[np.ndarray, float]:
    """The tall buildings of the first city of `make`'s envs, and the city's side."""
    env = make()
    env.reset()
    return env.physics.tall_buildings(), env.task.config.world.side


# ----------------------------------------------------------------------------------------------
# The braking distance
@pytest.mark.parametrize("v", [0.0, 0.4, 1.0, 3.7, 9.0, 10.0])
def test_braking_distance_is_what_the_env_flies(v: float) -> None:
    env = open_world(1)()
    env.reset()
    start = np.array([[400.0, 400.0]])
    obs = teleport(env, start, [0.3], [v])
    for _ in range(12):  # full brake, no steering: v - 1, v - 2, ... until 0
        obs = env.step(np.array([[0.0, -1.0]])).observation
    assert obs["speed"][0] == 0.0
    assert np.hypot(*(obs["position"][0] - start[0])) == pytest.approx(
        float(stopping_distance(v)), abs=1e-9)
    assert float(braking_distance(v)) == pytest.approx(
        sum(max(v - n, 0.0) for n in range(20)), abs=1e-12)


def test_closest_points_of_segments() -> None:
    z = np.zeros(2)
    ca, cb = closest_points(z, np.array([10.0, 0.0]), np.array([5.0, 3.0]), np.array([10.0, 0.0]))
    assert np.hypot(*(cb - ca)) == pytest.approx(3.0)  # parallel
    ca, cb = closest_points(z, np.array([10.0, 0.0]), np.array([15.0, 0.0]), np.array([10.0, 0.0]))
    assert np.hypot(*(cb - ca)) == pytest.approx(5.0)  # collinear, apart
    ca, cb = closest_points(z, z, np.array([3.0, 4.0]), z)
    assert np.hypot(*(cb - ca)) == pytest.approx(5.0)  # two points
    ca, cb = closest_points(z, np.array([4.0, 4.0]), np.array([0.0, 4.0]), np.array([4.0, -4.0]))
    assert np.hypot(*(cb - ca)) == pytest.approx(0.0, abs=1e-12)  # crossing


# ----------------------------------------------------------------------------------------------
# Safe nominal actions pass unchanged
def test_safe_nominal_actions_pass_unchanged() -> None:
    rng = np.random.default_rng(0)
    k = 6
    nominal = rng.uniform([-UAV.max_steer, -1.0], [UAV.max_steer, 1.0], size=(k, 2))
    obs = {"position": np.stack([np.arange(k) * 200.0, np.zeros(k)], axis=1),
           "heading": rng.uniform(-math.pi, math.pi, k), "speed": rng.uniform(0.0, 6.0, k),
           "active": np.ones(k, np.float32), "ranges": np.full((k, 9), 100.0),
           "target": np.zeros(2)}
    shield = BarrierFilter(Scripted(lambda o: nominal), UAV)
    np.testing.assert_array_equal(shield(obs), nominal)
    assert not shield.last_modified.any()
    # Out-of-range steering is the env's to clip: the row comes back as given.
    wide = nominal.copy()
    wide[0, 0] = 3.0
    np.testing.assert_array_equal(BarrierFilter(Scripted(lambda o: wide), UAV)(obs), wide)


def test_a_greedy_flight_in_the_open_is_left_alone() -> None:
    env = flock_mj.load("navigate_open", {"num_uavs": 1, "random": 3})
    shield = BarrierFilter(GreedyController(), UAV)
    alone, _ = run_episode(env, GreedyController())
    env = flock_mj.load("navigate_open", {"num_uavs": 1, "random": 3})
    wrapped, _ = run_episode(env, shield)
    assert shield.interventions == 0
    assert (wrapped.success, wrapped.steps, wrapped.mean_return) == (
        alone.success, alone.steps, alone.mean_return)


def test_it_brakes_for_a_flockmate_straight_ahead() -> None:
    obs = {"position": np.array([[0.0, 0.0], [60.0, 0.0]]), "heading": np.array([0.0, math.pi]),
           "speed": np.array([10.0, 10.0]), "active": np.ones(2, np.float32),
           "ranges": np.full((2, 9), 100.0), "target": np.zeros(2)}
    shield = BarrierFilter(straight_on, UAV, check_buildings=False)
    assert shield.pair_barrier(obs).min() < 0  # 60 m < 2 * 45 m + 3 m: already unsafe
    obs["position"][1, 0] = 95.0  # 2 m of slack: full throttle on would break it
    shield(obs)
    assert shield.last_modified.all()


# ----------------------------------------------------------------------------------------------
# Pairs head-on and crowds converging, in the open (world without buildings)
@pytest.mark.parametrize(("distance", "offset"), [(93.5, 0.0), (100.0, 1.0), (150.0, 0.0),
                                                  (240.0, 3.0), (110.0, -0.5)])
@pytest.mark.parametrize("check_buildings", [False, True])
def test_head_on_pairs_at_full_speed(distance: float, offset: float,
                                     check_buildings: bool) -> None:
    make = open_world(2)
    pos = np.array([[300.0, 400.0], [300.0 + distance, 400.0 + offset]])
    heading, speed = np.array([0.0, math.pi]), np.array([10.0, 10.0])
    assert fly(make, at_nearest_uav, pos, heading, speed)[1] == 2  # unfiltered: they collide
    shield = BarrierFilter(at_nearest_uav, UAV, check_buildings=check_buildings)
    assert fly(make, shield, pos, heading, speed) == (0, 0, 500)


@pytest.mark.parametrize(("k", "seed"), [(20, 0), (20, 1), (30, 2),
                                         pytest.param(50, 3, marks=pytest.mark.slow)])
def test_crowds_converging_on_a_point_never_collide(k: int, seed: int) -> None:
    make = open_world(k)
    centre = np.array([400.0, 400.0])
    pos, heading, speed = crowd(np.random.default_rng(seed), k, centre, 150.0 + 2 * k)
    for adversary in (at_point(centre), at_nearest_uav):
        assert fly(make, adversary, pos, heading, speed)[1] >= 2
        assert fly(make, BarrierFilter(adversary, UAV), pos, heading, speed)[:2] == (0, 0)


@pytest.mark.parametrize("neighbour_radius", [120.0, 100.0])
def test_the_neighbour_slots_suffice_when_they_hold_every_uav_in_range(
        neighbour_radius: float) -> None:
    k = 16
    make = open_world(k, num_neighbours=k - 1, neighbour_radius=neighbour_radius)
    centre = np.array([400.0, 400.0])
    pos, heading, speed = crowd(np.random.default_rng(7), k, centre, 150.0, max_speed=9.0)
    adversary = at_point(centre)
    assert fly(make, adversary, pos, heading, speed)[1] >= 2
    shield = BarrierFilter(adversary, UAV, neighbour_source="neighbours",
                           neighbour_radius=neighbour_radius)
    assert shield.speed_cap(neighbour_radius) == (10.0 if neighbour_radius >= 113 else
                                                  pytest.approx(9.35, abs=0.01))
    assert fly(make, shield, pos, heading, speed)[:2] == (0, 0)
    assert shield.saturated == 0


# ----------------------------------------------------------------------------------------------
# Buildings, seen only by the rangefinders
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_uavs_aimed_at_buildings_never_hit_one(seed: int) -> None:
    k = 20
    make = city_world(k, seed)
    tall, side = tall_buildings(make)
    pos, heading, speed = aimed_at_buildings(np.random.default_rng(seed), tall, k, side)
    adversary = at_nearest_building(tall)
    assert fly(make, adversary, pos, heading, speed)[0] >= k // 2
    assert fly(make, BarrierFilter(adversary, UAV), pos, heading, speed)[:2] == (0, 0)


@pytest.mark.parametrize("seed", [0, 1])
def test_random_and_ramming_flocks_in_a_city_never_crash(seed: int) -> None:
    k = 20
    make = city_world(k, 10 + seed)
    tall, side = tall_buildings(make)
    pos, heading, speed = aimed_at_buildings(np.random.default_rng(seed), tall, k, side)
    random = RandomController(seed=seed)

    def half_ram(obs: Mapping[str, np.ndarray]) -> np.ndarray:  # half ram, half at random
        return np.where((np.arange(k) % 2 == 0)[:, None], at_nearest_uav(obs), random(obs))

    for adversary in (random, Scripted(half_ram)):
        assert fly(make, BarrierFilter(adversary, UAV), pos, heading, speed)[:2] == (0, 0)


def _one_building(x: float, y: float, radius: float) -> Callable[..., City]:
    """A city of one tall cylinder, a UAV at (100, 400) heading +x, the target far off."""
    def generate(config, num_uavs, arrival_radius, random):
        return City(buildings=np.array([[x, y, radius, 150.0]]),
                    start_positions=np.array([[100.0, 400.0]]), start_headings=np.zeros(1),
                    target=np.array([100.0, 1300.0]), side=1414.0)
    return generate


def test_a_building_hidden_between_two_rays_is_not_hit(monkeypatch: pytest.MonkeyPatch) -> None:
    # A 10 m building 53 m away, half way between the rays at 0 and 22.5 deg: no ray sees it
    # (its centre is 53 sin(11.25 deg) = 10.3 m from both).
    a = math.radians(11.25)
    monkeypatch.setattr(task_module, "generate_city",
                        _one_building(100 + 53 * math.cos(a), 400 + 53 * math.sin(a), 10.0))
    make = city_world(1, 0)
    tall, _ = tall_buildings(make)
    start = (np.array([[100.0, 400.0]]), np.zeros(1), np.array([8.0]))
    first = make()
    first.reset()
    assert (teleport(first, *start)["ranges"] == 100.0).all()
    adversary = at_nearest_building(tall)
    assert fly(make, adversary, *start)[0] == 1
    assert fly(make, BarrierFilter(adversary, UAV), *start)[:2] == (0, 0)


def test_a_pole_thinner_than_the_assumed_radius_can_be_hit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # A 0.5 m pole 27.5 m ahead whose wall is 0.9 m off the flight line: no ray sees it from
    # farther than 4.7 m, which the UAV covers in one step at 8 m/s, so the filter assuming
    # buildings of 10 m radius flies into it; assuming 0.5 m, it does not.
    monkeypatch.setattr(task_module, "generate_city", _one_building(127.5, 401.4, 0.5))
    make = city_world(1, 0)
    start = (np.array([[100.0, 400.0]]), np.zeros(1), np.array([5.0]))
    first = make()
    first.reset()
    assert (teleport(first, *start)["ranges"] == 100.0).all()
    assert fly(make, BarrierFilter(straight_on, UAV), *start)[0] == 1
    thin = BarrierFilter(straight_on, UAV, min_building_radius=0.5)
    assert fly(make, thin, *start)[:2] == (0, 0)


# ----------------------------------------------------------------------------------------------
# Config
def test_bad_config_is_rejected() -> None:
    with pytest.raises(flock_mj.ConfigError, match="uav_margin"):
        BarrierConfig(uav_margin=0.0)
    with pytest.raises(flock_mj.ConfigError, match="neighbour_source"):
        BarrierConfig(neighbour_source="radio")
    with pytest.raises(flock_mj.ConfigError, match="unknown BarrierConfig"):
        BarrierFilter(straight_on, UAV, margin=1.0)
    obs = {"position": np.zeros((1, 2)), "heading": np.zeros(1), "speed": np.zeros(1),
           "active": np.ones(1, np.float32), "ranges": np.full((1, 9), 100.0),
           "target": np.zeros(2)}
    assert not BarrierFilter(straight_on, UAV).per_uav  # "position" reads the others' rows
    with pytest.raises(flock_mj.ConfigError, match="num_neighbours"):
        BarrierFilter(straight_on, UAV, neighbour_source="neighbours")(obs)
