"""Every reward term of eqs. (2)-(5) against a hand computation on constructed situations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from env_helpers import clear_approach, make, teleport, zero_action

from flock_mj.baselines.controllers import GreedyController
from flock_mj.env import rewards
from flock_mj.env.suite import FlockEnvironment

SHAPES = {
    "printed": lambda d, a=3.0: a * math.exp(0.05 * (d - 20.0)),
    "peaked": lambda d, a=3.0: a * math.exp(-0.05 * abs(d - 20.0)),
}
PAPER_AMPLITUDE = {"mutual_amplitude": 3.0}
"""The paper's eq. (3) amplitude, also the default; the hand computations below use it."""


def _step_terms(env: FlockEnvironment, action: np.ndarray | None = None
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    ts = env.step(zero_action(env) if action is None else action)
    terms = env.task.reward_terms()
    np.testing.assert_allclose(sum(terms.values()), ts.reward, rtol=0, atol=1e-12)
    return ts.reward, terms


def _hand_mutual(d: float, shape: str) -> float:
    if d < 10.0:
        return -5.0
    if d > 50.0:
        return 0.0
    return SHAPES[shape](d)


@pytest.mark.parametrize("shape", ["printed", "peaked"])
@pytest.mark.parametrize("d", [3.0, 9.9, 10.1, 15.0, 20.0, 35.0, 49.9, 50.1, 80.0])
def test_mutual_one_neighbour(shape: str, d: float) -> None:
    env = make("navigate_open", 0, num_uavs=2, reward={"mutual_shape": shape, **PAPER_AMPLITUDE})
    c = env.physics.uav_positions().mean(axis=0)
    # Face to face on the x axis, at rest: each is the other's only (right-slot) neighbour.
    teleport(env, [c, c + np.array([d, 0.0])], [0.0, math.pi])
    reward, terms = _step_terms(env)
    expected = _hand_mutual(d, shape)
    np.testing.assert_allclose(terms["mutual"], expected, rtol=1e-12)
    np.testing.assert_array_equal(terms["transition"], 0.0)  # at rest: no progress
    np.testing.assert_array_equal(terms["obstacle"], 0.0)  # no buildings
    np.testing.assert_array_equal(terms["step"], -3.0)
    np.testing.assert_allclose(reward, expected - 3.0, rtol=1e-12)


@pytest.mark.parametrize("shape", ["printed", "peaked"])
def test_mutual_two_neighbours(shape: str) -> None:
    """UAV 0 has UAV 1 20 m on its left and UAV 2 30 m on its right; UAVs 1 and 2 (heading +x
    too) each see one neighbour on one side and nothing on the other."""
    f = SHAPES[shape]
    env = make("navigate_open", 1, num_uavs=3, reward={"mutual_shape": shape, **PAPER_AMPLITUDE})
    c = env.physics.uav_positions().mean(axis=0)
    teleport(env, c + np.array([[0.0, 0.0], [0.0, 20.0], [0.0, -30.0]]), np.zeros(3))
    np.testing.assert_array_equal(env.task.neighbours(), [[1, 2], [-1, 0], [0, -1]])
    _, terms = _step_terms(env)
    np.testing.assert_allclose(terms["mutual"], [f(20) + f(30), f(20), f(30)], rtol=1e-12)
    # One neighbour too far zeroes the sum; one too close gives the penalty.
    teleport(env, c + np.array([[0.0, 0.0], [0.0, 20.0], [0.0, -60.0]]), np.zeros(3))
    _, terms = _step_terms(env)
    assert terms["mutual"][0] == 0.0 and terms["mutual"][1] == pytest.approx(f(20))
    teleport(env, c + np.array([[0.0, 0.0], [0.0, 20.0], [0.0, -7.0]]), np.zeros(3))
    _, terms = _step_terms(env)
    assert terms["mutual"][0] == -5.0 and terms["mutual"][2] == -5.0


def test_lone_uav_has_no_mutual_term() -> None:
    env = make("navigate_open", 2, num_uavs=1)
    _, terms = _step_terms(env)
    np.testing.assert_array_equal(terms["mutual"], 0.0)


@pytest.mark.parametrize(("gap", "side", "expected"), [
    (5.0, False, -5.0),   # wall 5 m straight ahead
    (9.5, False, -5.0),
    (8.0, True, -5.0),    # wall 8 m to the left: the leftmost ray sees it
    (10.5, False, 0.0),   # nearest wall 10.5 m away: every ray reads more than 10
    (30.0, False, 0.0),
])
def test_obstacle(gap: float, side: bool, expected: float) -> None:
    env = make("navigate", 3, num_uavs=1)
    (x, y, r, _), u = clear_approach(env, 35.0)
    p = np.array([x, y]) + (r + gap) * u
    facing = math.atan2(-u[1], -u[0])
    teleport(env, p[None], [facing - math.pi / 2 if side else facing])
    reward, terms = _step_terms(env)
    assert terms["obstacle"][0] == expected
    assert reward[0] == pytest.approx(expected - 3.0, abs=1e-12)  # at rest: no progress
    ray = 8 if side else 4  # the leftmost ray (+pi/2), or straight ahead
    assert env.physics.rangefinders()[0, ray] == pytest.approx(gap, abs=1e-6)


@pytest.mark.parametrize(("speed", "throttle", "toward"), [
    (5.0, 1.0, True), (5.0, 1.0, False), (9.5, 1.0, True), (2.0, -1.0, True), (0.0, 0.5, False),
])
def test_transition(speed: float, throttle: float, toward: bool) -> None:
    env = make("navigate_open", 4, num_uavs=1)
    target = env.physics.target_position()
    p = env.physics.uav_positions()[0]
    bearing = math.atan2(*(target - p)[::-1])
    teleport(env, p[None], [bearing if toward else bearing + math.pi], [speed])
    reward, terms = _step_terms(env, np.array([[0.0, throttle]]))
    v = min(max(speed + throttle, 0.0), 10.0)
    d_before = math.dist(p, target)
    d_after = d_before - v if toward else d_before + v
    assert math.dist(env.physics.uav_positions()[0], target) == pytest.approx(d_after, abs=1e-9)
    expected = math.tanh(0.2 * (10.0 - v)) * (d_before - d_after)
    assert terms["transition"][0] == pytest.approx(expected, abs=1e-9)
    assert (expected > 0) == (toward and v > 0 and v < 10)  # progress pays, retreat costs
    assert reward[0] == pytest.approx(expected - 3.0, abs=1e-9)


def test_transition_sideways_with_steering() -> None:
    env = make("navigate_open", 5, num_uavs=3, world={"start_spacing": 100.0})
    rng = np.random.default_rng(5)
    target = env.physics.target_position()
    for _ in range(5):
        p, w, v = env.physics.uav_positions(), env.physics.uav_headings(), env.physics.uav_speeds()
        a = rng.uniform([-0.7, -1.0], [0.7, 1.0], size=(3, 2))
        _, terms = _step_terms(env, a)
        w2 = w + a[:, 0]
        v2 = np.clip(v + a[:, 1], 0.0, 10.0)
        p2 = p + np.column_stack([v2 * np.cos(w2), v2 * np.sin(w2)])
        d1, d2 = np.hypot(*(target - p).T), np.hypot(*(target - p2).T)
        np.testing.assert_allclose(terms["transition"], np.tanh(0.2 * (10 - v2)) * (d1 - d2),
                                   rtol=0, atol=1e-9)


def test_every_term_matches_a_hand_computation_in_a_city_flight() -> None:
    """A real 7-UAV flight with the printed reward: each term of each flying UAV recomputed
    from the observations alone (eqs. (2)-(4) and the step penalty)."""
    env = make("navigate", 6, num_uavs=7, reward=dict(rewards.PAPER_REWARD))
    assert tuple(env.task.reward_terms()) == rewards.TERMS
    greedy = GreedyController()
    ts = env.reset()
    seen = {name: 0 for name in rewards.TERMS}
    for _ in range(60):
        before = ts.observation
        d_before = np.hypot(*(before["target"] - before["position"]).T)
        ts = env.step(greedy(before))
        obs, terms = ts.observation, env.task.reward_terms()
        flew = before["active"] > 0.5
        d_after = np.hypot(*(obs["target"] - obs["position"]).T)
        transition = np.tanh(0.2 * (10.0 - obs["speed"])) * (d_before - d_after)
        slots = env.task.neighbour_distances()
        mutual = np.array([_hand_pair(row) for row in slots])
        obstacle = np.where(obs["ranges"].min(axis=1) < 10.0, -5.0, 0.0)
        for name, want in (("transition", transition), ("mutual", mutual),
                           ("obstacle", obstacle), ("step", np.full(7, -3.0)),
                           ("arrival", np.zeros(7)), ("crash", np.zeros(7))):
            np.testing.assert_allclose(terms[name][flew], want[flew], rtol=1e-9, atol=1e-9,
                                       err_msg=name)
            np.testing.assert_array_equal(terms[name][~flew], 0.0)
            seen[name] += int(np.count_nonzero(terms[name][flew]))
        if ts.last():
            break
    # Not vacuous: progress, spacing and step terms all took part.
    assert seen["transition"] > 0 and seen["mutual"] > 0 and seen["step"] > 0


def _hand_pair(slots: np.ndarray) -> float:
    """Eq. (3) over the observed slots (inf = empty), printed shape."""
    present = slots[np.isfinite(slots)]
    if len(present) == 0:
        return 0.0
    if (present < 10.0).any():
        return -5.0
    if (present > 50.0).any():
        return 0.0
    return float(sum(SHAPES["printed"](d) for d in present))


def test_configured_step_penalty() -> None:
    env = make("navigate_open", 7, num_uavs=1, reward={"step_penalty": -1.25})
    _, terms = _step_terms(env)
    np.testing.assert_array_equal(terms["step"], -1.25)


def test_arrival_reward() -> None:
    env = make("navigate_open", 8, num_uavs=1, reward={"arrival_reward": 100.0})
    target = env.physics.target_position()
    # 45 m out, heading at the target at 5 m/s; +1 throttle: 6 m, but it stops on the 40 m disc.
    teleport(env, (target - np.array([45.0, 0.0]))[None], [0.0], [5.0])
    reward, terms = _step_terms(env, np.array([[0.0, 1.0]]))
    assert env.task.outcome().arrived[0]
    np.testing.assert_allclose(env.physics.uav_positions()[0], target - np.array([40.0, 0.0]),
                               atol=1e-9)
    transition = math.tanh(0.2 * (10.0 - 6.0)) * 5.0
    assert terms["arrival"][0] == 100.0 and terms["crash"][0] == 0.0
    assert terms["transition"][0] == pytest.approx(transition, abs=1e-9)
    assert reward[0] == pytest.approx(100.0 + transition - 3.0, abs=1e-9)


def test_crash_reward() -> None:
    env = make("navigate", 9, num_uavs=1, reward={"crash_reward": -50.0, "arrival_reward": 7.0})
    (x, y, r, _), u = clear_approach(env, 20.0)
    # 5 m from the wall, facing it at 9 m/s; +1 throttle: contact after 4 m (UAV radius 1 m).
    teleport(env, (np.array([x, y]) + (r + 5.0) * u)[None], [math.atan2(-u[1], -u[0])], [9.0])
    reward, terms = _step_terms(env, np.array([[0.0, 1.0]]))
    assert env.task.outcome().crashed[0]
    np.testing.assert_allclose(env.physics.uav_positions()[0], np.array([x, y]) + (r + 1.0) * u,
                               atol=1e-9)
    assert terms["crash"][0] == -50.0 and terms["arrival"][0] == 0.0
    assert terms["obstacle"][0] == -5.0  # it stopped 1 m from the wall
    assert terms["transition"][0] == 0.0  # tanh(0.2 (10 - 10)) = 0
    assert reward[0] == pytest.approx(-50.0 - 5.0 - 3.0 + terms["mutual"][0], abs=1e-9)
