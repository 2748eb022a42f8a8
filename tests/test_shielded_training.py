"""Shielded training (`TrainConfig.shield`, `DDPGConfig.smoothness`): the replay holds the
actions that flew, the shield keeps an adversarial explorer from crashing, CAPS's temporal term
against a hand computation, the config checks, and policies trained in a shield loading inside
it."""

from __future__ import annotations

import copy
import dataclasses
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import dm_env
import numpy as np
import pytest
import torch
from agent_helpers import swarm_batch
from env_helpers import teleport

import flock_mj
from flock_mj import policies
from flock_mj.agent import checkpoint
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.policy import ActorPolicy
from flock_mj.agent.presets import merged, preset
from flock_mj.agent.reference import eager_swarm_update
from flock_mj.agent.swarm import SwarmDDPG, agent_input
from flock_mj.agent.training import Trainer, shield, train, train_config
from flock_mj.config import to_dict
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.uav import UavConfig
from flock_mj.errors import CheckpointError, ConfigError
from flock_mj.safety.barrier import BarrierConfig, BarrierFilter, stopping_distance

UAV = UavConfig()
GAP = 2 * UAV.radius + BarrierConfig().uav_margin
RADIUS = 80.0
"""The tiny runs' neighbour radius: not the default 100, so a shield that ignored the task's
radius would differ from the one these tests build."""


def tiny(run_dir: Path, **overrides: Any) -> Any:
    """The swarm_shielded preset cut down to seconds: one short episode of 4 UAVs."""
    values = merged(preset("swarm_shielded"), {
        "episodes": 1, "time_limit": 30, "flock_sizes": (4,), "seed": 3,
        "run_dir": str(run_dir), "progress": False, "tensorboard": False,
        "task": {"neighbour_radius": RADIUS},
        "agent": {"hidden": (16, 16), "embed_size": 8, "learning_starts": 20,
                  "batch_size": 8, "replay_size": 500}})
    return train_config(merged(values, overrides))


class Recorder:
    """Wraps a Trainer's explore, shield and environments, keeping what each gave or got.

    Half the flock's explored actions are replaced by full throttle straight on, so that the
    shield has something to change; UAV 1 starts 35 m short of the target, so that it arrives
    at the first step and stores no transition after it."""

    def __init__(self, trainer: Trainer, monkeypatch: pytest.MonkeyPatch):
        self.explored: list[np.ndarray] = []
        self.nominal: list[np.ndarray] = []
        self.filtered: list[np.ndarray] = []
        self.flown: list[np.ndarray] = []
        self.observations: list[dict[str, np.ndarray]] = []  # before each step, and the last
        explore = trainer.explore

        def recorded_explore(inputs: np.ndarray) -> np.ndarray:
            action = explore(inputs)
            action[::2] = (0.0, 1.0)
            self.explored.append(action.copy())
            return action

        monkeypatch.setattr(trainer, "explore", recorded_explore)
        if trainer.shield is not None:
            filter_ = trainer.shield.filter

            def recorded_filter(obs: Mapping[str, np.ndarray], nominal: np.ndarray
                                ) -> np.ndarray:
                out = filter_(obs, nominal)
                self.nominal.append(np.array(nominal))
                self.filtered.append(np.array(out))
                return out

            monkeypatch.setattr(trainer.shield, "filter", recorded_filter)
        for env in trainer.envs.values():
            monkeypatch.setattr(env, "reset", self._observed(self._near_target(env)))
            monkeypatch.setattr(env, "step", self._observed(env.step, record_action=True))

    @staticmethod
    def _near_target(env: FlockEnvironment) -> Callable[[], Any]:
        reset = env.reset

        def near_target() -> Any:
            ts = reset()
            pos = env.physics.uav_positions()
            heading = ts.observation["heading"].copy()
            pos[1], heading[1] = env.physics.target_position() - (35.0, 0.0), 0.0
            obs = teleport(env, pos, heading, ts.observation["speed"])
            return dm_env.TimeStep(ts.step_type, ts.reward, ts.discount, obs)
        return near_target

    def _observed(self, method: Callable[..., Any], record_action: bool = False
                  ) -> Callable[..., Any]:
        def wrapped(*args: Any) -> Any:
            if record_action:
                self.flown.append(np.array(args[0]))
            ts = method(*args)
            self.observations.append({k: np.array(v) for k, v in ts.observation.items()})
            return ts
        return wrapped

    def active(self) -> list[np.ndarray]:
        """(K,) bool per step: the UAVs flying before it (those that store a transition)."""
        return [obs["active"] > 0.5 for obs in self.observations[:-1]]


# ----------------------------------------------------------------------------------------------
# The replay holds what flew
def test_the_replay_holds_the_filtered_actions_that_flew(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = Trainer(tiny(tmp_path / "run"))
    assert isinstance(trainer.shield, BarrierFilter)
    rec = Recorder(trainer, monkeypatch)
    row = trainer.run_episode()
    steps = int(row["steps"])
    active = rec.active()
    assert steps == len(rec.explored) == len(rec.filtered) == len(rec.flown) == len(active) > 5
    assert row["updates"] > 0  # the updates sampled the shielded replay
    assert active[0].all() and not active[1][1] and active[-1].sum() == 3  # UAV 1 arrived
    # The shield got the explored actions in action-spec units; the env got the shield's.
    oracle = BarrierFilter(None, UAV, neighbour_radius=RADIUS)
    for obs, explored, nominal, filtered, flown in zip(
            rec.observations, rec.explored, rec.nominal, rec.filtered, rec.flown, strict=False):
        np.testing.assert_array_equal(nominal, explored * trainer.scale)
        np.testing.assert_array_equal(flown, filtered)
        np.testing.assert_array_equal(filtered, oracle.filter(obs, nominal))
    # The replay, row for row: the flying UAVs' states and the flown actions, normalised.
    n = len(trainer.replay)
    assert n == sum(int(a.sum()) for a in active) < trainer.replay.capacity
    expected_actions = np.concatenate([(f / trainer.scale).astype(np.float32)[a]
                                       for f, a in zip(rec.flown, active, strict=True)])
    np.testing.assert_array_equal(trainer.replay.action[:n], expected_actions)
    states = np.concatenate([agent_input(obs, trainer.num_neighbours)[a]
                             for obs, a in zip(rec.observations, active, strict=False)])
    np.testing.assert_array_equal(trainer.replay.state[:n], states)
    # The shield changed some, and those rows are not the explored actions.
    explored = np.concatenate([e[a] for e, a in zip(rec.explored, active, strict=True)])
    changed = np.concatenate([((f != nom).any(axis=1))[a] for f, nom, a in
                              zip(rec.filtered, rec.nominal, active, strict=True)])
    assert changed.any() and not changed.all()
    assert (np.abs(trainer.replay.action[:n][changed] - explored[changed]) > 1e-3).any(axis=1).all()
    np.testing.assert_array_equal(trainer.replay.action[:n][~changed], explored[~changed])
    # "shielded": the share of flying UAV-steps the shield changed.
    assert row["shielded"] == pytest.approx(changed.mean(), abs=1e-12)


def test_without_a_shield_the_replay_holds_the_explored_actions(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    trainer = Trainer(tiny(tmp_path / "run", shield="none"))
    assert trainer.shield is None
    rec = Recorder(trainer, monkeypatch)
    row = trainer.run_episode()
    active = rec.active()
    assert active[0].all() and not active[-1][1]
    assert len(rec.explored) == len(rec.flown) == int(row["steps"]) > 5 and not rec.filtered
    for explored, flown in zip(rec.explored, rec.flown, strict=True):
        np.testing.assert_array_equal(flown, explored * trainer.scale)
    n = len(trainer.replay)
    expected = np.concatenate([e[a] for e, a in zip(rec.explored, active, strict=True)])
    np.testing.assert_array_equal(trainer.replay.action[:n], expected)
    assert row["shielded"] == 0.0


def test_shield_builds_the_barrier_on_the_tasks_neighbour_radius(tmp_path: Path) -> None:
    task = Trainer(tiny(tmp_path / "run")).task_config
    built = shield("barrier", task)
    assert isinstance(built, BarrierFilter) and built.inner is None
    assert built.neighbour_radius == RADIUS
    assert shield("none", task) is None


# ----------------------------------------------------------------------------------------------
# An adversarial explorer
@pytest.mark.parametrize("seed", [0, 1])
def test_the_shield_stops_a_full_throttle_explorer_crashing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, seed: int) -> None:
    """Full throttle straight on through the city: 3-5 of 8 UAVs crash without the shield
    (seeds 0 and 1), none inside it."""
    k = 8
    crashed = {}
    for kind in ("none", "barrier"):
        trainer = Trainer(tiny(tmp_path / kind, shield=kind, seed=seed, flock_sizes=(k,),
                               time_limit=60))
        monkeypatch.setattr(trainer, "explore",
                            lambda x: np.tile(np.array([0.0, 1.0], np.float32), (len(x), 1)))
        row = trainer.run_episode()
        outcome = trainer.envs[k].task.outcome()
        assert row["steps"] == 60 and row["crash_rate"] == outcome.crashed.mean()
        crashed[kind] = int(outcome.crashed.sum())
    assert crashed["none"] >= 2
    assert crashed["barrier"] == 0


# ----------------------------------------------------------------------------------------------
# CAPS's temporal smoothness
SWARM = DDPGConfig(architecture="deepsets", hidden=(16, 16), embed_size=8)


def test_smoothness_adds_the_temporal_term_to_the_actor_loss_only() -> None:
    lam, k, n = 0.7, 3, 12
    batch = swarm_batch(1, n, k)
    plain = SwarmDDPG(SWARM, 17, k, seed=4)
    smooth = SwarmDDPG(dataclasses.replace(SWARM, smoothness=lam), 17, k, seed=4)
    actor, critic = copy.deepcopy(plain.actor_net), copy.deepcopy(plain.critic_net)
    # By hand, before the update: -mean Q(s, mu(s)) and mean_i sum_j (mu(s_i) - mu(s'_i))_j^2.
    mu, mu2 = actor(batch.state), actor(batch.next_state)
    q_term = -critic(batch.state, mu).mean()
    diff = (mu - mu2).detach().double().numpy()
    temporal = sum(float(d @ d) for d in diff) / n
    assert temporal > 1e-8
    params = list(actor.parameters())
    grad_q = torch.autograd.grad(q_term, params, retain_graph=True)
    grad_t = torch.autograd.grad((mu - mu2).square().sum(1).mean(), params)

    info_plain, info_smooth = plain.update(batch), smooth.update(batch)
    assert float(info_plain.actor_loss) == pytest.approx(float(q_term.detach()), rel=1e-6)
    assert float(info_smooth.actor_loss) - float(info_plain.actor_loss) == pytest.approx(
        lam * temporal, rel=1e-4)
    # The actor's gradients, left on its parameters by the update.
    got_plain, got_smooth = _grads(plain.actor_net), _grads(smooth.actor_net)
    for g, gq in zip(got_plain, grad_q, strict=True):
        torch.testing.assert_close(g, gq, rtol=1e-5, atol=1e-8)
    for g, gq, gt in zip(got_smooth, grad_q, grad_t, strict=True):
        torch.testing.assert_close(g, gq + lam * gt, rtol=1e-5, atol=1e-8)
    assert any(not torch.allclose(a, b) for a, b in zip(got_plain, got_smooth, strict=True))
    # The critic never sees the term; the actors part.
    for a, b in zip(plain.critic_net.parameters(), smooth.critic_net.parameters(), strict=True):
        assert torch.equal(a, b)
    assert not torch.equal(plain.actor, smooth.actor)


def _grads(net: torch.nn.Module) -> list[torch.Tensor]:
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None for g in grads)
    return [g for g in grads if g is not None]


def _updated_both_ways(cfg: DDPGConfig, k: int, steps: int, n: int, seed: int
                       ) -> tuple[SwarmDDPG, SwarmDDPG]:
    """One agent after `steps` of `SwarmDDPG.update`, its copy after as many of
    `eager_swarm_update`, on the same batches."""
    agent = SwarmDDPG(cfg, 17, k, seed=seed)
    eager = copy.deepcopy(agent)
    for step in range(steps):
        batch = swarm_batch(seed * 10 + step, n, k)
        agent.update(batch)
        eager_swarm_update(eager, batch)
    return agent, eager


def test_smoothness_zero_is_exactly_the_old_update() -> None:
    agent, old = _updated_both_ways(SWARM, k=3, steps=3, n=16, seed=5)
    for name in ("actor_net", "critic_net", "actor_target", "critic_target"):
        for a, b in zip(getattr(agent, name).parameters(), getattr(old, name).parameters(),
                        strict=True):
            assert torch.equal(a, b), name


@pytest.mark.parametrize("architecture", ["deepsets", "attention"])
def test_the_fused_update_is_the_eager_one(architecture: str) -> None:
    """`SwarmDDPG.update` shares the critic's encoding and stacks s and s' for the actor;
    `reference.eager_swarm_update` calls each network apart. Per row the same operations run,
    but a matrix product over 2n rows may sum in another order than over n, so gradients agree
    to float32 rounding (about 1e-7 relative). Adam divides each step by the root of the
    gradient's running square, so that relative rounding carries to the parameters as about
    1e-7 of a learning rate (1e-4) per step; 1e-5 after 5 steps leaves a factor of 1e4 (7e-9
    was measured). Only a gradient element whose sign rounding flips could move further."""
    cfg = dataclasses.replace(SWARM, architecture=architecture, smoothness=0.5,
                              actor_lr=1e-4, critic_lr=1e-4)
    agent, eager = _updated_both_ways(cfg, k=4, steps=5, n=32, seed=6)
    moved = 0.0
    for name in ("actor_net", "critic_net", "actor_target", "critic_target"):
        for a, b, start in zip(getattr(agent, name).parameters(),
                               getattr(eager, name).parameters(),
                               getattr(SwarmDDPG(cfg, 17, 4, seed=6), name).parameters(),
                               strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
            moved = max(moved, float((a - start).detach().abs().max()))
    assert moved > 1e-4  # the updates did move the parameters


# ----------------------------------------------------------------------------------------------
# Config checks
def test_an_unknown_shield_is_refused_with_the_choices() -> None:
    with pytest.raises(ConfigError, match=r"TrainConfig.shield = 'bogus'; allowed: "
                                          r"\['none', 'barrier'\]"):
        train_config({"shield": "bogus"})
    assert train_config({"shield": "barrier"}).shield == "barrier"
    assert train_config().shield == "none"


@pytest.mark.parametrize("value", [-0.5, float("nan"), float("inf")])
def test_smoothness_must_be_a_finite_non_negative_number(value: float) -> None:
    with pytest.raises(ConfigError, match=r"DDPGConfig.smoothness = .* is outside the allowed "
                                          r"range \[0.0, inf\]"):
        dataclasses.replace(SWARM, smoothness=value)


def test_smoothness_needs_a_network_with_an_autograd_update() -> None:
    with pytest.raises(ConfigError, match=r"smoothness = 0.5 needs architecture 'deepsets'.*"
                                          r"allowed: smoothness 0 with 'mlp'"):
        train_config({"agent": {"smoothness": 0.5}})  # the default architecture: the MLP
    assert DDPGConfig(smoothness=0.0).architecture == "mlp"
    assert dataclasses.replace(SWARM, smoothness=0.5).smoothness == 0.5


def test_the_swarm_shielded_preset_trains_in_the_barrier_with_smoothness() -> None:
    config = train_config(preset("swarm_shielded"))
    assert config.shield == "barrier"
    assert config.agent.architecture == "deepsets" and config.agent.smoothness > 0
    assert config.task.num_neighbours > 0 and max(config.flock_sizes) == 50


# ----------------------------------------------------------------------------------------------
# Policies trained in a shield fly in it
def head_on(task_kwargs: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Two UAVs at 6 m/s head on, their braking segments 2 m more than the barrier's gap
    apart: flying on at the same speed breaks the barrier, so any nominal short of braking
    hard is changed."""
    keys = ("protocol", "num_neighbours", "neighbour_radius")
    env = flock_mj.load("navigate_open", {**{k: task_kwargs[k] for k in keys if k in task_kwargs},
                                          "num_uavs": 2, "random": 0})
    env.reset()
    side = env.task.config.world.side
    half = float(stopping_distance(6.0, UAV.max_throttle)) + GAP / 2 + 1.0
    centre = np.array([side / 2, side / 2])
    offset = np.array([half, 0.0])
    pos = np.stack([centre - offset, centre + offset])
    return teleport(env, pos, np.array([0.0, np.pi]), np.array([6.0, 6.0]))


def _rewritten(src: Path, dst: Path, **changes: Any) -> Path:
    """A copy of the policy file `src` whose config has `changes` (None: the key removed)."""
    obj = torch.load(src, map_location="cpu", weights_only=True)
    config = json.loads(obj["config"])
    for key, value in changes.items():
        if value is None:
            config.pop(key)
        else:
            config[key] = value
    checkpoint.save_atomic({**obj, "config": json.dumps(config)}, dst)
    return dst


@pytest.fixture(scope="module")
def shielded_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("shielded") / "run"
    train(tiny(run))
    return run / "policy.pt"


def test_the_run_logs_the_share_shielded(shielded_file: Path) -> None:
    import csv

    with (shielded_file.parent / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and 0.0 <= float(rows[0]["shielded"]) <= 1.0


def test_a_policy_trained_in_the_shield_loads_inside_it(shielded_file: Path) -> None:
    policy = flock_mj.load_policy(str(shielded_file))
    assert isinstance(policy, BarrierFilter)
    assert isinstance(policy.inner, ActorPolicy) and policy.inner.shield == "barrier"
    assert policy.neighbour_radius == RADIUS
    # Evaluation reads every flockmate in range (the guarantee's assumption 3), not the slots.
    assert policy.config.neighbour_source == "position" and not policy.per_uav
    actor = ActorPolicy.from_checkpoint(shielded_file)
    obs = head_on(actor.task_kwargs)
    expected = BarrierFilter(None, actor.task_config.uav, neighbour_source="position",
                             neighbour_radius=RADIUS).filter(obs, actor(obs))
    got = policy(obs)
    np.testing.assert_array_equal(got, expected)
    assert policy.last_modified.all()
    assert not np.allclose(got, actor(obs))
    np.testing.assert_array_equal(policy.inner(obs), actor(obs))


def test_the_same_actor_without_a_shield_loads_bare(shielded_file: Path, tmp_path: Path) -> None:
    none = _rewritten(shielded_file, tmp_path / "none.pt", shield="none")
    old = _rewritten(shielded_file, tmp_path / "old.pt", shield=None)  # before the field
    bare, older = flock_mj.load_policy(str(none)), flock_mj.load_policy(str(old))
    inside = flock_mj.load_policy(str(shielded_file))
    assert isinstance(inside, BarrierFilter) and inside.inner is not None
    for policy in (bare, older):
        assert isinstance(policy, ActorPolicy) and policy.shield == "none"
        obs = head_on(policy.task_kwargs)
        np.testing.assert_array_equal(policy(obs), inside.inner(obs))
        assert not np.allclose(policy(obs), inside(obs))


def test_a_checkpoint_naming_an_unknown_shield_is_refused(shielded_file: Path,
                                                          tmp_path: Path) -> None:
    path = _rewritten(shielded_file, tmp_path / "magic.pt", shield="magic")
    with pytest.raises(CheckpointError, match=r"names shield 'magic'; allowed: "
                                              r"\['none', 'barrier'\]"):
        flock_mj.load_policy(str(path))


def test_unshielded_names_give_the_bare_actor(shielded_file: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(policies.SHIPPED, "tiny_shielded", shielded_file)
    monkeypatch.setitem(policies.UNSHIELDED, "tiny_bare", "tiny_shielded")
    assert isinstance(flock_mj.load_policy("tiny_shielded"), BarrierFilter)
    bare = flock_mj.load_policy("tiny_bare")
    assert isinstance(bare, ActorPolicy) and bare.shield == "barrier"
    assert policies.fingerprint("tiny_bare").endswith("-unshielded")


def test_the_unshielded_prefix_gives_any_files_bare_actor(shielded_file: Path) -> None:
    spec = policies.UNSHIELDED_PREFIX + str(shielded_file)
    bare, inside = flock_mj.load_policy(spec), flock_mj.load_policy(str(shielded_file))
    assert isinstance(bare, ActorPolicy) and isinstance(inside, BarrierFilter)
    obs = head_on(bare.task_kwargs)
    np.testing.assert_array_equal(bare(obs), inside.inner(obs))
    assert policies.fingerprint(spec) == policies.fingerprint(str(shielded_file)) + "-unshielded"
    with pytest.raises(CheckpointError, match="no file"):
        flock_mj.load_policy(policies.UNSHIELDED_PREFIX + "missing.pt")


def test_the_unshielded_prefix_refuses_what_has_no_shield(shielded_file: Path,
                                                          tmp_path: Path) -> None:
    none = _rewritten(shielded_file, tmp_path / "none.pt", shield="none")
    for spec, why in ((str(none), "trained without a shield"), ("greedy", "takes the path"),
                      ("swarm", "takes the path"), ("actor.onnx", "takes the path")):
        with pytest.raises(ConfigError, match=why):
            flock_mj.load_policy(policies.UNSHIELDED_PREFIX + spec)


# ----------------------------------------------------------------------------------------------
# The filter without an inner policy
class Fixed:
    """A `policy_api.Policy` that always returns the same (K, 2) actions."""

    per_uav = False
    stateful = False
    task_kwargs: Mapping[str, object] = {}

    def __init__(self, action: np.ndarray):
        self.action = action

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.action


def test_a_filter_without_an_inner_policy_filters_but_cannot_be_called() -> None:
    obs = head_on({})
    nominal = np.array([[0.0, UAV.max_throttle], [0.1, 0.0]])
    alone = BarrierFilter(None, UAV)
    with pytest.raises(ConfigError, match=r"inner=None.*filter\(obs, nominal\)"):
        alone(obs)
    assert not alone.stateful and alone.task_kwargs == {} and alone.neighbour_radius == 100.0
    assert BarrierFilter(None, UAV, neighbour_source="neighbours").per_uav
    filtered = alone.filter(obs, nominal)
    assert alone.last_modified.all() and alone.interventions == 2
    wrapped = BarrierFilter(Fixed(nominal), UAV)
    np.testing.assert_array_equal(filtered, wrapped(obs))
    # A safe nominal passes unchanged: braking hard keeps the segments where they were.
    brake = np.array([[0.0, -UAV.max_throttle], [0.0, -UAV.max_throttle]])
    np.testing.assert_array_equal(alone.filter(obs, brake), brake)
    assert not alone.last_modified.any()
    assert to_dict(alone.config) == to_dict(BarrierConfig())


def test_a_log_from_before_a_new_field_survives_two_resumes(tmp_path: Path) -> None:
    from flock_mj.agent import rundir

    path = tmp_path / "log.csv"
    path.write_text("episode,return\n1,5.0\n2,6.0\n")  # written before "shielded" existed
    for _ in range(2):
        log = rundir.CsvLog(path, ["episode", "shielded", "return"], 2)
        log.close()
    rows = rundir.read_log(path, 2)
    assert [r["return"] for r in rows] == ["5.0", "6.0"]
    assert [r["shielded"] for r in rows] == ["nan", "nan"]


def test_the_attention_heads_check_leaves_other_architectures_alone() -> None:
    assert DDPGConfig(architecture="deepsets", embed_size=6).embed_size == 6
    assert DDPGConfig(embed_size=2).architecture == "mlp"
    with pytest.raises(ConfigError, match="attention_heads = 4 does not divide embed_size = 6"):
        DDPGConfig(architecture="attention", embed_size=6)


def test_onnx_export_refuses_a_policy_that_flies_in_a_shield(shielded_file: Path) -> None:
    pytest.importorskip("onnx", reason="the ONNX export needs the extra: flock_mj[onnx]")
    from flock_mj.adapters.onnx import WeightsPolicy, physical_actor

    with pytest.raises(ConfigError, match="training shield 'barrier'; allowed: shield 'none'"):
        physical_actor(WeightsPolicy.load(shielded_file))
