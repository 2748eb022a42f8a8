"""ms per gradient update: flock_mj's Flocking-DDPG next to plain eager PyTorch DDPG, and per
training step.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np
import torch
from benchmarks import interleaved

from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.reference import PlainDDPG
from flock_mj.agent.replay import ReplayBuffer
from flock_mj.agent.training import Trainer, train_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)
    cfg = DDPGConfig(batch_size=args.batch)
    rng = np.random.default_rng(0)
    replay = ReplayBuffer(cfg.replay_size, 17, 2)
    n = cfg.replay_size
    replay.add(rng.uniform(-1, 1, (n, 17)).astype(np.float32),
               rng.uniform(-1, 1, (n, 2)).astype(np.float32), rng.normal(0, 5, n),
               rng.uniform(-1, 1, (n, 17)).astype(np.float32), rng.random(n) < 0.01)
    ours, plain = FlockingDDPG(cfg), PlainDDPG(cfg)
    times = interleaved({
        "flock_mj": lambda: ours.update(replay.sample(args.batch, rng)),
        "plain": lambda: plain.update(replay.sample(args.batch, rng)),
    }, args.calls, args.rounds)
    # A full training step: environment step, actor inference, storing, sampling and update.
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(train_config({"run_dir": tmp, "progress": False,
                                        "threads": args.threads,
                                        "agent": {"learning_starts": 0,
                                                  "batch_size": args.batch}}))
        trainer.replay = replay
        steps_before = trainer.total_steps
        import time
        start = time.perf_counter()
        for _ in range(3):
            trainer.run_episode()
        step_s = (time.perf_counter() - start) / (trainer.total_steps - steps_before)
    print(f"batch {args.batch}, {args.threads} thread(s), median of {args.rounds} rounds "
          f"x {args.calls} updates")
    print(f"{'plain eager PyTorch DDPG':32s} {times['plain'] * 1e3:7.2f} ms/update")
    print(f"{'flock_mj Flocking-DDPG':32s} {times['flock_mj'] * 1e3:7.2f} ms/update")
    print(f"{'speed-up':32s} {times['plain'] / times['flock_mj']:7.2f}x")
    print(f"{'full training step (K=3)':32s} {step_s * 1e3:7.2f} ms/step "
          "(env + inference + store + sample + update)")
    budget = 1000 * 500 * step_s / 60
    print(f"paper budget (1000 x 500 steps) at this rate: {budget:.0f} min")


if __name__ == "__main__":
    main()
