"""Seeded determinism, the compiled MJCF (names, buildings), and how built-up the city is."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from env_helpers import make

import flock_mj
from flock_mj.baselines.controllers import GreedyController
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.world import cluster_radius, generate_city


def _trajectory(env: FlockEnvironment, steps: int = 40) -> list[dict[str, np.ndarray]]:
    greedy = GreedyController()
    ts = env.reset()
    observations = [ts.observation]
    for t in range(steps):
        action = greedy(ts.observation) + 0.1 * np.sin(t)  # vary the actions a little
        ts = env.step(action)
        observations.append(ts.observation)
        if ts.last():
            break
    return observations


def test_same_seed_same_city_and_trajectory() -> None:
    a = flock_mj.load("navigate", {"random": 21, "num_uavs": 5})
    b = flock_mj.load("navigate", {"random": 21, "num_uavs": 5})
    traj_a, traj_b = _trajectory(a), _trajectory(b)
    np.testing.assert_array_equal(a.physics.buildings(), b.physics.buildings())
    assert len(traj_a) == len(traj_b) > 10
    for oa, ob in zip(traj_a, traj_b, strict=True):
        assert oa.keys() == ob.keys()
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key], err_msg=key)
    # The trajectory is not trivial: the flock moved.
    assert np.abs(traj_a[-1]["position"] - traj_a[0]["position"]).max() > 50.0


def test_second_reset_and_other_seed_give_new_cities() -> None:
    env = flock_mj.load("navigate", {"random": 22})
    other = flock_mj.load("navigate", {"random": 23})

    def city(e: FlockEnvironment) -> tuple[np.ndarray, ...]:
        e.reset()
        return e.physics.buildings(), e.physics.uav_positions(), e.physics.target_position()

    first, second, third = city(env), city(env), city(other)
    for x, y in ((first, second), (first, third), (second, third)):
        for u, v in zip(x, y, strict=True):
            assert u.shape == v.shape and not np.allclose(u, v)


def test_observations_share_no_memory() -> None:
    env = make("navigate", 24)
    ts1 = env.step(np.zeros((3, 2)))
    ts2 = env.step(np.zeros((3, 2)))
    for key in ts1.observation:
        assert not np.shares_memory(ts1.observation[key], ts2.observation[key]), key


_NAMED = {
    "body": mujoco.mjtObj.mjOBJ_BODY, "geom": mujoco.mjtObj.mjOBJ_GEOM,
    "site": mujoco.mjtObj.mjOBJ_SITE, "sensor": mujoco.mjtObj.mjOBJ_SENSOR,
    "camera": mujoco.mjtObj.mjOBJ_CAMERA, "light": mujoco.mjtObj.mjOBJ_LIGHT,
    "material": mujoco.mjtObj.mjOBJ_MATERIAL, "texture": mujoco.mjtObj.mjOBJ_TEXTURE,
}


@pytest.mark.parametrize("num_uavs", [1, 3, 7, 50])
def test_mjcf_compiles_with_every_element_named(num_uavs: int) -> None:
    env = make("navigate", 25, num_uavs=num_uavs)
    m = env.physics.model.ptr
    counts = {"body": m.nbody, "geom": m.ngeom, "site": m.nsite, "sensor": m.nsensor,
              "camera": m.ncam, "light": m.nlight, "material": m.nmat, "texture": m.ntex}
    for kind, n in counts.items():
        assert n > 0, kind
        first = 1 if kind == "body" else 0  # body 0 is MuJoCo's unnamed world
        names = [mujoco.mj_id2name(m, _NAMED[kind], i) for i in range(first, n)]
        assert all(names), f"unnamed {kind}: ids {[i for i, s in enumerate(names) if not s]}"
        assert len(set(names)) == len(names), f"duplicate {kind} names"
    k = num_uavs
    assert m.nmocap == k + 1 and m.nsensor == 9 * k
    for u in range(k):
        assert m.body(f"uav_{u}").mocapid[0] == u
        for j in range(9):
            assert m.sensor(f"uav_{u}/rf_{j}").type[0] == mujoco.mjtSensor.mjSENS_RANGEFINDER
            assert m.site(f"uav_{u}/rf_{j}").bodyid[0] == m.body(f"uav_{u}").id
        # The UAV is drawn with sites only, so that no ray can hit it.
        assert m.body(f"uav_{u}").geomnum[0] == 0
    assert m.site("target").type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
    for name in ("top", "follow"):
        assert m.camera(name).id >= 0
    tall = env.physics.buildings()[:, 3] > 100.0
    slots = env.task.config.world.num_buildings
    assert m.ngeom == 1 + slots and m.nsite == slots + 1 + k * 11  # ground + slots; target, UAVs
    visible = [m.geom(f"building_{j}").rgba[3] > 0 for j in range(slots)]
    assert sum(visible) == tall.sum()  # one geom slot in use per tall building
    assert env.physics.rangefinders().shape == (k, 9)


def test_buildings_readout_equals_model() -> None:
    """Tall buildings fill the geom slots in order, the rest the site slots; unused slots are
    hidden (alpha 0, far below the ground). Checked over several resets of one model."""
    env = make("navigate", 26)
    m = env.physics.model.ptr
    slots = env.task.config.world.num_buildings
    for _ in range(3):
        buildings = env.physics.buildings()
        assert len(buildings) == slots > 50
        tall, short = buildings[buildings[:, 3] > 100.0], buildings[buildings[:, 3] <= 100.0]
        assert 0 < len(tall) < len(buildings)
        for filled, element in ((tall, m.geom), (short, m.site)):
            prefix = "building" if element == m.geom else "low_building"
            for j in range(slots):
                e = element(f"{prefix}_{j}")
                assert e.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
                if j < len(filled):
                    x, y, r, h = filled[j]
                    np.testing.assert_array_equal(e.pos, [x, y, h / 2])
                    np.testing.assert_array_equal(e.size[:2], [r, h / 2])
                    assert e.rgba[3] == 1.0
                else:
                    assert e.rgba[3] == 0.0 and e.pos[2] < -500.0
        np.testing.assert_array_equal(env.physics.tall_buildings(), tall)
        heights, radii = buildings[:, 3], buildings[:, 2]
        assert heights.min() >= 30.0 and heights.max() <= 200.0  # U(30, 200), §3.1
        assert radii.min() >= 10.0 and radii.max() <= 30.0
        assert buildings[:, :2].min() >= 0.0 and buildings[:, :2].max() <= 1414.0
        env.reset()


def test_start_and_target_are_clear_of_buildings() -> None:
    env = flock_mj.load("navigate", {"random": 27, "num_uavs": 7})
    for _ in range(5):
        env.reset()
        b = env.physics.buildings()
        for p in (*env.physics.uav_positions(), env.physics.target_position()):
            assert (np.hypot(*(b[:, :2] - p).T) - b[:, 2]).min() > 20.0
        centre = env.physics.uav_positions().mean(axis=0)
        assert np.hypot(*(env.physics.target_position() - centre)) >= 800.0


def _segment_meets_circle(a: np.ndarray, b: np.ndarray, circles: np.ndarray) -> bool:
    ab = b - a
    s = np.clip(((circles[:, :2] - a) @ ab) / (ab @ ab), 0.0, 1.0)
    closest = a + s[:, None] * ab
    return bool(np.any(np.hypot(*(circles[:, :2] - closest).T) < circles[:, 2]))


def test_default_city_is_complex() -> None:
    """Straight lines from the start cluster's centre to the target meet a building taller than
    100 m in two thirds of cities (measured 267 of seeds 0-399, 66.8%, with 120 buildings); at
    least 60% must: 2.8 binomial standard deviations (2.4%) below the measured share. The city
    is drawn without compiling it, exactly as reset draws it."""
    config = flock_mj.load("navigate").task.config
    env = make("navigate", 5)
    city = generate_city(config.world, config.num_uavs, config.arrival_radius,
                         np.random.RandomState(5))
    np.testing.assert_array_equal(city.buildings, env.physics.buildings())  # same draw as reset
    blocked = 0
    for seed in range(400):
        city = generate_city(config.world, config.num_uavs, config.arrival_radius,
                             np.random.RandomState(seed))
        tall = city.buildings[city.buildings[:, 3] > config.uav.altitude]
        blocked += _segment_meets_circle(city.start_positions.mean(axis=0), city.target, tall)
    assert blocked >= 240, f"only {blocked} of 400 start-target lines meet a tall building"


def test_the_city_depends_on_the_seed_alone() -> None:
    """The same seed gives the same buildings, start centre and target at every flock size."""
    world = flock_mj.load("navigate").task.config.world
    for seed in (0, 1, 2, 3):
        cities = [generate_city(world, k, 40.0, np.random.RandomState(seed))
                  for k in (1, 3, 7, 20, 50)]
        for city in cities[1:]:
            np.testing.assert_array_equal(city.buildings, cities[0].buildings)
            np.testing.assert_array_equal(city.target, cities[0].target)
        # The start grid is centred on the start centre: UAV means agree within a grid step.
        centres = np.array([c.start_positions.mean(axis=0) for c in cities])
        assert np.ptp(centres, axis=0).max() < world.start_spacing


@pytest.mark.parametrize("num_rangefinders", [1, 5, 13])
def test_any_rangefinder_count(num_rangefinders: int) -> None:
    env = flock_mj.load("navigate", {"random": 3, "uav": {"num_rangefinders": num_rangefinders}})
    ts = env.reset()
    assert ts.observation["state"].shape == (3, 8 + num_rangefinders)
    assert ts.observation["ranges"].shape == (3, num_rangefinders)
    ts = env.step(np.zeros((3, 2)))
    assert np.all(np.abs(ts.observation["state"]) <= 1.0)


@pytest.mark.parametrize("num_uavs", [1, 7, 20])
def test_city_rules_hold_over_many_seeds(num_uavs: int) -> None:
    """The README's city rules, checked on 60 cities per flock size."""
    from flock_mj.env.world import cluster_radius, start_offsets

    world = flock_mj.load("navigate").task.config.world
    offsets = start_offsets(num_uavs, world.start_spacing)
    for seed in range(60):
        city = generate_city(world, num_uavs, 40.0, np.random.RandomState(seed))
        b = city.buildings
        # building walls at least building_gap apart
        d = np.hypot(b[:, None, 0] - b[None, :, 0], b[:, None, 1] - b[None, :, 1])
        gaps = d - b[:, None, 2] - b[None, :, 2]
        np.fill_diagonal(gaps, np.inf)
        assert gaps.min() >= world.building_gap
        # start centre and target inside the edge margin, far enough apart
        start = city.start_positions - offsets  # jitter left
        centre = start.mean(axis=0)
        assert np.ptp(start, axis=0).max() <= 2 * world.start_jitter + 1e-9  # grid + jitter
        t = city.target
        assert world.edge_margin <= t.min() and t.max() <= world.side - world.edge_margin
        assert np.hypot(*(t - centre)) >= world.min_start_target_distance
        # headings: bearing to the target +- heading_noise
        bearing = np.arctan2(t[1] - centre[1], t[0] - centre[0])
        off = np.angle(np.exp(1j * (city.start_headings - bearing)))
        assert np.abs(off).max() <= world.heading_noise + 1e-9
        # the reserved start area plus start_clearance is free of building walls
        reserved = max(cluster_radius(num_uavs, world),
                       cluster_radius(world.reserved_flock_size, world))
        walls = np.hypot(*(b[:, :2] - centre).T) - b[:, 2]
        assert walls.min() >= reserved + world.start_clearance - world.start_jitter - 1e-9


@pytest.mark.parametrize("num_uavs", [3, 7])
def test_start_and_target_are_numpys_uniform_draws(num_uavs: int) -> None:
    """Each attempt at a start centre and target takes `uniform(lo, hi, 2)` and then
    `uniform(t_lo, t_hi, 2)` from the city's random state, and the first pair far enough apart
    wins. A guard for every seed's cities: a faster draw must give these values on every
    CPU, and numpy computes `low + (high - low) * u` with a fused multiply-add on some (ARM),
    so redoing that arithmetic in Python would not."""
    config = flock_mj.load("navigate", {"num_uavs": num_uavs, "random": 0}).task.config
    world = config.world
    reserved = max(cluster_radius(num_uavs, world),
                   cluster_radius(world.reserved_flock_size, world))
    lo, hi = world.edge_margin + reserved, world.side - world.edge_margin - reserved
    t_lo, t_hi = world.edge_margin, world.side - world.edge_margin
    attempts = []
    for seed in range(300):
        random = np.random.RandomState(seed)
        attempt, far = 0, False
        while not far:
            start, target = random.uniform(lo, hi, 2), random.uniform(t_lo, t_hi, 2)
            far = bool(np.hypot(*(target - start)) >= world.min_start_target_distance)
            attempt += 1
        city = generate_city(world, num_uavs, config.arrival_radius,
                             np.random.RandomState(seed))
        np.testing.assert_array_equal(city.target, target, f"seed {seed}")
        attempts.append(attempt)
    assert max(attempts) > 1  # rejected pairs were met, so the state's advance is checked too
