"""Training speed, side by side in one run (one thread, batch 64 unless told otherwise).

- update: ms per DDPG update (sampling included) of flock_mj's Flocking-DDPG (also with the actor's
  half not forked onto a second thread, and not compiled by TorchScript), Stable-Baselines3's
  DDPG `train()` on the same sizes (17-300-400-2; SB3 joins the action at the critic's input)
  and a plain eager PyTorch DDPG of the paper's networks (`agent.reference.PlainDDPG`);
  the update's eight largest matrix products alone are timed beside them, the floor of an
  update on one thread; where oneDNN is usable (`agent.products`), the same update and products
  by the other product path too (oneDNN beside the default torch.mm);
- adam: one Adam step on the same flat (127,001,) parameter (the critic's size, weight decay
  1e-2): flock_mj's `FlatAdam`, `torch.optim.Adam(fused=True)` and `(foreach=True)` (the
  hand-written Adam that FlatAdam replaced is gone; its last timings are in `agent/adam.py`);
- step: the training step and its parts at K = 3 (environment, noisy inference, storing,
  sampling, update);
- p1-step: whole Protocol I training steps (`--preset table2_mixed_p1`), the update's large
  products by torch.mm (the default) and by oneDNN, two trainers of one seed interleaved
  (`--p1-episodes`);
- swarm: ms per update of the large-flock learner (`--preset swarm_shielded`'s networks, deep
  sets and attention): `SwarmDDPG.update` (compiled by TorchScript, the actor's gradient on
  a second thread) against the same on one thread (`parallel=False`), the same update
  not compiled (`agent.reference.uncompiled_swarm_update`, the same bits) and the update as
  first written (`agent.reference.eager_swarm_update`, per-network calls and torch's foreach
  Adam);
- swarm-step: whole large-flock training steps at K = 20 (`--swarm-sizes`; `swarm_shielded`,
  its filter on), with `SwarmDDPG.update`, the same on one thread, the uncompiled update, and
  the barrier filter's numpy statement in place of the compiled filter (`NumpyFilter`; all
  four give the same bits, so the same episodes).

SB3 is a benchmark-only extra: `pip install -e .[sb3]`. Example:
    python scripts/benchmark_train.py --only update adam --rounds 9
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch
from benchmarks import interleaved

from flock_mj.agent import flush, presets, products, swarm, update
from flock_mj.agent.adam import FlatAdam
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG, UpdateInfo
from flock_mj.agent.reference import (
    PlainDDPG,
    UncompiledSwarmDDPG,
    eager_swarm_update,
    uncompiled_swarm_update,
)
from flock_mj.agent.replay import Batch, ReplayBuffer
from flock_mj.agent.training import Trainer, train_config
from flock_mj.policy_api import Observation
from flock_mj.safety.barrier import BarrierFilter, Decision

SECTIONS = ("update", "adam", "step", "p1-step", "swarm", "swarm-step")


def filled_replay(cfg: DDPGConfig, seed: int = 0) -> ReplayBuffer:
    """A full replay memory of random transitions (1% terminal)."""
    rng = np.random.default_rng(seed)
    n = cfg.replay_size
    replay = ReplayBuffer(n, 17, 2)
    replay.add(rng.uniform(-1, 1, (n, 17)).astype(np.float32),
               rng.uniform(-1, 1, (n, 2)).astype(np.float32), rng.normal(0, 5, n),
               rng.uniform(-1, 1, (n, 17)).astype(np.float32), rng.random(n) < 0.01)
    return replay


def sampled(update: Callable[[Batch], object], replay: ReplayBuffer, batch: int,
            rng: np.random.Generator) -> Callable[[], object]:
    """One update on a fresh sample of `batch` rows, as a call with no arguments."""
    return lambda: update(replay.sample(batch, rng))


def sb3_update(cfg: DDPGConfig, replay: ReplayBuffer) -> Callable[[], object]:
    """SB3's DDPG with the same layer sizes and the same transitions: one `train()` call per
    update, as SB3 trains by default (train_freq=1, gradient_steps=1)."""
    import gymnasium as gym
    from stable_baselines3 import DDPG
    from stable_baselines3.common.logger import configure

    class Boxes(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (17,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    model = DDPG("MlpPolicy", Boxes(), learning_rate=cfg.critic_lr, buffer_size=len(replay),
                 learning_starts=0, batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma,
                 policy_kwargs={"net_arch": list(cfg.hidden)}, device="cpu", seed=0)
    model.set_logger(configure(None, []))
    buf = model.replay_buffer
    assert buf is not None
    buf.observations[:, 0] = replay.state
    buf.next_observations[:, 0] = replay.next_state
    buf.actions[:, 0] = replay.action
    buf.rewards[:, 0] = replay.reward[:, 0]
    buf.dones[:, 0] = 1.0 - replay.not_done[:, 0]
    buf.full = True
    return lambda: model.train(gradient_steps=1, batch_size=cfg.batch_size)


class UncompiledDDPG(FlockingDDPG):
    """Flocking-DDPG with `agent.update.gradients` run by the Python interpreter."""

    def gradients(self, batch: Batch) -> UpdateInfo:
        return UpdateInfo(*update.gradients(self._a, self._ag, self._c, self._cg, self._at,
                                            self._ct, *batch, self.config.gamma, False,
                                            torch.get_num_threads(), self.onednn))


def largest_products(cfg: DDPGConfig, batch: int, onednn: bool) -> Callable[[], object]:
    """The eight (L, H1) x (H1, H2)-sized matrix products of one update, alone (no other
    work), at the update's shapes: the critic's shared state part, the actor's forward and two
    backward products, the targets' two forward products and the critic's two backward ones
    (`agent.update`), through oneDNN or torch.mm (`agent.products`). A floor: what one update
    costs on one thread with nothing but its largest products."""
    h1, h2 = cfg.hidden
    g = torch.Generator().manual_seed(0)
    x, w = torch.randn(batch, h1, generator=g), torch.randn(h1, h2, generator=g)
    xt, d = torch.randn(h1, batch, generator=g), torch.randn(batch, h2, generator=g)
    out, grad, back = torch.empty(batch, h2), torch.empty(h1, h2), torch.empty(batch, h1)

    def eight() -> None:
        for _ in range(4):  # forward: shared critic state part, actor, two targets
            products.mm_into(out, x, w, onednn)
        for _ in range(2):  # weight gradients: actor w2, critic w2 (state rows)
            products.mm_into(grad, xt, d, onednn)
        for _ in range(2):  # input gradients through w2: actor, critic
            products.mm_into(back, d, w.t(), onednn)
    return eight


def _products(onednn: bool) -> str:
    return "oneDNN" if onednn else "torch.mm"


def bench_update(args: argparse.Namespace) -> None:
    cfg = DDPGConfig(batch_size=args.batch)
    replay, rng = filled_replay(cfg), np.random.default_rng(1)
    ours, serial = FlockingDDPG(cfg), FlockingDDPG(cfg, parallel=False)
    uncompiled, plain = UncompiledDDPG(cfg, parallel=False), PlainDDPG(cfg)
    fns: dict[str, Callable[[], object]] = {
        "flock_mj Flocking-DDPG": sampled(ours.update, replay, args.batch, rng),
        "  same, not forked": sampled(serial.update, replay, args.batch, rng),
        "  same, not compiled": sampled(uncompiled.update, replay, args.batch, rng),
    }
    other = not ours.onednn  # the other product path, beside the default (agent.products)
    if products.USABLE:
        twin = FlockingDDPG(cfg, onednn=other)
        fns[f"  same, products by {_products(other)}"] = sampled(twin.update, replay,
                                                                 args.batch, rng)
    fns["plain eager PyTorch DDPG"] = sampled(plain.update, replay, args.batch, rng)
    fns[f"its 8 largest products alone ({_products(ours.onednn)})"] = largest_products(
        cfg, args.batch, ours.onednn)
    if products.USABLE:
        fns[f"  the same by {_products(other)}"] = largest_products(cfg, args.batch, other)
    try:
        fns["Stable-Baselines3 DDPG train()"] = sb3_update(cfg, replay)
    except ImportError as e:
        print(f"(Stable-Baselines3 skipped: {e}; pip install -e .[sb3])")
    for fn in fns.values():  # warm-up, and past Adam's first steps
        for _ in range(50):
            fn()
    times = interleaved(fns, args.calls, args.rounds)
    print(f"\nDDPG update, batch {args.batch}, {args.threads} intra-op thread(s) (the forked "
          f"update's actor half runs on torch's inter-op pool), its large products by "
          f"{_products(ours.onednn)}, median of {args.rounds} interleaved rounds x {args.calls} "
          f"updates (sampling included)")
    ours_s = times["flock_mj Flocking-DDPG"]
    for name, t in times.items():
        print(f"  {name:32s} {t * 1e3:7.3f} ms/update  ({t / ours_s:4.2f}x flock_mj)")


def bench_adam(args: argparse.Namespace) -> None:
    n, g = 127_001, torch.Generator().manual_seed(0)
    p0, grad = torch.randn(n, generator=g) * 0.05, torch.randn(n, generator=g) * 0.01
    flat = FlatAdam(p0.clone(), grad.clone(), 1e-3, (0.9, 0.999), 1e-8, 1e-2)
    fns: dict[str, Callable[[], object]] = {"flock_mj FlatAdam": flat.step}
    for fused in (True, False):
        p = p0.clone().requires_grad_(True)
        p.grad = grad.clone()
        opt = torch.optim.Adam([p], lr=1e-3, weight_decay=1e-2, fused=fused or None,
                               foreach=not fused)
        fns[f"torch.optim.Adam({'fused' if fused else 'foreach'}=True)"] = opt.step
    times = interleaved(fns, args.calls, args.rounds)
    print(f"\nAdam step on one flat ({n},) parameter, weight decay 1e-2, {args.threads} "
          f"thread(s), median of {args.rounds} rounds x {args.calls} steps")
    ours_s = times["flock_mj FlatAdam"]
    for name, t in times.items():
        print(f"  {name:32s} {t * 1e3:7.3f} ms/step  ({t / ours_s:4.2f}x flock_mj)")


def bench_step(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(train_config({"run_dir": tmp, "agent": {"learning_starts": 0,
                                                                  "batch_size": args.batch}}))
    trainer.replay = replay = filled_replay(trainer.config.agent)
    env, agent, rng = trainer.env, trainer.agent, np.random.default_rng(2)
    ts = env.reset()
    x = ts.observation["state"]
    action = trainer.explore(x)
    rows = (x, action, np.zeros(len(x)), x, np.zeros(len(x), bool))

    def env_step() -> None:
        nonlocal ts
        ts = env.reset() if ts.last() else env.step(action * trainer.scale)

    parts = interleaved({
        "env.step (K=3)": env_step, "noisy inference": lambda: trainer.explore(x),
        "store (3 rows)": lambda: replay.add(*rows),
        "sample (64 rows)": lambda: replay.sample(args.batch, rng),
        "update": sampled(agent.update, replay, args.batch, rng),
    }, args.calls, args.rounds)
    steps, start = trainer.total_steps, time.perf_counter()
    for _ in range(3):
        trainer.run_episode()
    step_s = (time.perf_counter() - start) / (trainer.total_steps - steps)
    print(f"\nTraining step, K = 3, batch {args.batch}, {args.threads} thread(s)")
    for name, t in parts.items():
        print(f"  {name:32s} {t * 1e3:7.3f} ms")
    print(f"  {'full step (3 episodes)':32s} {step_s * 1e3:7.3f} ms; 188,593 steps (the shipped "
          f"Protocol I run) take {188_593 * step_s / 60:.1f} min at this rate (goal: 5 min)")


def interleaved_episodes(trainers: dict[str, Trainer], episodes: int, untimed: int,
                         count: Callable[[Trainer], int]
                         ) -> tuple[dict[str, list[float]], dict[str, list[dict[str, float]]]]:
    """Each trainer runs `episodes` episodes, one of each in turn; returns, per trainer, the
    seconds per unit of `count` (steps or updates) of every episode after the first `untimed`
    that added some, and every episode's log row."""
    per_unit: dict[str, list[float]] = {name: [] for name in trainers}
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in trainers}
    for episode in range(episodes):
        for name, trainer in trainers.items():
            before, start = count(trainer), time.perf_counter()
            rows[name].append(trainer.run_episode())
            added = count(trainer) - before
            if episode >= untimed and added:
                per_unit[name].append((time.perf_counter() - start) / added)
    return per_unit, rows


def medians_against(times: dict[str, list[float]], reference: str
                    ) -> dict[str, tuple[float, float]]:
    """Each entry's median, and its ratio to the median of `reference`."""
    ref = float(np.median(times[reference]))
    return {name: (float(np.median(t)), float(np.median(t)) / ref) for name, t in times.items()}


def bench_p1_step(args: argparse.Namespace) -> None:
    """Whole Protocol I training steps (`--preset table2_mixed_p1`, K drawn from 3, 5, 7), two
    trainers of one seed with the update's large products by torch.mm (the default) and by
    oneDNN (`agent.products`), their episodes interleaved in one process. The two differ in the last
    bits of those products, so their episodes part after a few; per update, they compare."""
    if not products.USABLE:
        print("\n(p1-step skipped: oneDNN's linear op is not usable here)")
        return
    values = presets.merged(presets.preset("table2_mixed_p1"),
                            {"progress": False, "tensorboard": False})
    trainers: dict[str, Trainer] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, onednn in enumerate((False, True)):
            trainer = Trainer(train_config({**values, "run_dir": f"{tmp}/{i}"}))
            trainer.agent = FlockingDDPG(trainer.config.agent, trainer.task_config.state_size,
                                         2, seed=trainer.config.seed, onednn=onednn)
            trainers[_products(onednn)] = trainer
        # Timed per update, so only the episodes after the replay's learning_starts count.
        per_update, _ = interleaved_episodes(trainers, args.p1_episodes, 0,
                                             lambda trainer: trainer.updates)
    print(f"\nProtocol I training step (table2_mixed_p1, one update per step after "
          f"{trainers['torch.mm'].config.agent.learning_starts} steps), {args.threads} thread(s), "
          f"median over the episodes with updates of {args.p1_episodes} interleaved episodes each")
    for name, (t, ratio) in medians_against(per_update, "torch.mm").items():
        print(f"  products by {name:9s} {t * 1e3:7.3f} ms/step  ({ratio:4.2f}x torch.mm; "
              f"{len(per_update[name])} episodes, {trainers[name].updates:,} updates)")


def bench_swarm(args: argparse.Namespace) -> None:
    base = train_config(presets.preset("swarm_shielded")).agent
    state, slots = 17, 6
    width = swarm.input_size(state, slots)
    rng = np.random.default_rng(3)
    n = 20_000
    x = rng.uniform(-1, 1, (n, width)).astype(np.float32)
    x[:, state + slots * swarm.NEIGHBOUR_SIZE:] = rng.random((n, slots)) < 0.6
    replay = ReplayBuffer(n, width, 2)
    replay.add(x, rng.uniform(-1, 1, (n, 2)).astype(np.float32), rng.normal(0, 5, n),
               np.roll(x, 1, axis=0), rng.random(n) < 0.01)
    print(f"\nLarge-flock update (swarm_shielded networks, smoothness {base.smoothness}), batch "
          f"{args.batch}, {args.threads} thread(s), median of {args.rounds} interleaved rounds "
          f"x {args.calls} updates (sampling included)")
    for architecture in ("deepsets", "attention"):
        cfg = dataclasses.replace(base, architecture=architecture, batch_size=args.batch)
        ours = swarm.SwarmDDPG(cfg, state, slots, seed=0)
        serial = swarm.SwarmDDPG(cfg, state, slots, seed=0, parallel=False)
        uncompiled = swarm.SwarmDDPG(cfg, state, slots, seed=0)
        eager = swarm.SwarmDDPG(cfg, state, slots, seed=0)
        for name in ("actor", "critic"):  # the update as first written used foreach Adam
            net = getattr(eager, f"{name}_net")
            lr = cfg.actor_lr if name == "actor" else cfg.critic_lr
            decay = 0.0 if name == "actor" else cfg.critic_weight_decay
            setattr(eager, f"{name}_opt", torch.optim.Adam(
                net.parameters(), lr, betas=cfg.adam_betas, eps=cfg.adam_eps,
                weight_decay=decay, foreach=True))
        fns: dict[str, Callable[[], object]] = {
            "SwarmDDPG.update": sampled(ours.update, replay, args.batch, rng),
            "one thread (parallel=False)": sampled(serial.update, replay, args.batch, rng),
            "uncompiled_swarm_update": sampled(
                functools.partial(uncompiled_swarm_update, uncompiled), replay, args.batch, rng),
            "eager_swarm_update": sampled(functools.partial(eager_swarm_update, eager), replay,
                                          args.batch, rng),
        }
        for fn in fns.values():
            for _ in range(20):
                fn()
        times = interleaved(fns, args.calls, args.rounds)
        ours_s = times["SwarmDDPG.update"]
        for name, t in times.items():
            print(f"  {architecture:9s} {name:27s} {t * 1e3:7.3f} ms/update  "
                  f"({t / ours_s:4.2f}x SwarmDDPG.update)")


class NumpyFilter(BarrierFilter):
    """The barrier filter deciding by its numpy statement (`filter_reference`, calling the
    compiled certificate), the compiled kernel's definition."""

    def decide(self, obs: Observation, nominal: np.ndarray) -> Decision:
        return self.filter_reference(obs, nominal)


def bench_swarm_step(args: argparse.Namespace) -> None:
    """Whole training steps of `swarm_shielded` (filter, noisy actor, flock step, update) at
    each of `--swarm-sizes`: four trainers of one seed, one per update and one with the numpy
    filter. All give the same bits, so the four run the same episodes, which the section
    checks."""
    for k in args.swarm_sizes:
        swarm_step_at(args, k)


def swarm_step_at(args: argparse.Namespace, k: int) -> None:
    values = presets.merged(presets.preset("swarm_shielded"), {
        "flock_sizes": (k,), "time_limit": 200, "progress": False, "tensorboard": False,
        "agent": {"learning_starts": args.batch, "batch_size": args.batch}})
    trainers: dict[str, Trainer] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, name in enumerate(("SwarmDDPG.update", "one thread (parallel=False)",
                                  "uncompiled_swarm_update", "numpy filter")):
            trainers[name] = Trainer(train_config({**values, "run_dir": f"{tmp}/{i}"}))
    numpy_filter, shield = trainers["numpy filter"], trainers["numpy filter"].shield
    assert shield is not None
    numpy_filter.shield = NumpyFilter(None, shield.uav, shield.config)
    serial = trainers["one thread (parallel=False)"].agent
    assert isinstance(serial, swarm.SwarmDDPG)
    serial.parallel = False
    eager = trainers["uncompiled_swarm_update"]
    eager.agent = UncompiledSwarmDDPG(eager.config.agent, eager.task_config.state_size,
                                      eager.num_neighbours, seed=eager.config.seed)
    # Round 0 warms up (compiling) and is not timed.
    per_step, rows = interleaved_episodes(trainers, args.rounds + 1, 1,
                                          lambda trainer: trainer.total_steps)
    same = all(r == rows["SwarmDDPG.update"] for r in rows.values())
    steps = trainers["SwarmDDPG.update"].total_steps
    print(f"\nLarge-flock training step, K = {k} (swarm_shielded, its filter on), batch "
          f"{args.batch}, {args.threads} thread(s), one update per step, median of "
          f"{args.rounds} interleaved episodes each ({steps} steps; same episodes: {same})")
    for name, (t, ratio) in medians_against(per_step, "SwarmDDPG.update").items():
        print(f"  {name:27s} {t * 1e3:7.3f} ms/step  ({ratio:4.2f}x SwarmDDPG.update)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--calls", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--p1-episodes", type=int, default=60,
                        help="episodes per trainer of the p1-step section")
    parser.add_argument("--swarm-sizes", type=int, nargs="+", default=[20],
                        help="flock sizes of the swarm-step section")
    args = parser.parse_args()
    # Process-wide settings belong to the entry point; training applies the same ones.
    torch.set_num_threads(args.threads)
    flush.set_flush_denormal(True)
    for section in args.only:
        {"update": bench_update, "adam": bench_adam, "step": bench_step,
         "p1-step": bench_p1_step, "swarm": bench_swarm,
         "swarm-step": bench_swarm_step}[section](args)


if __name__ == "__main__":
    main()
