"""Train MAPPO or IPPO (TorchRL's PPO loss), or MASAC or ISAC (TorchRL's SAC loss), one actor
shared by every UAV, on Protocol I with Flocking-DDPG's budget in flock steps (--budget 1) or a
multiple of it (on-policy learners need more samples: --budget 10), then export the actor as a
flock_mj policy file.

    .venv/bin/python scripts/train_torchrl.py --algorithm mappo --seed 1 --out runs/mappo1
    .venv/bin/python scripts/train_torchrl.py --algorithm masac --seed 1 --out runs/masac1
    flock-mj evaluate --policies runs/mappo1/policy.pt --sizes 3 5 7 --out out/mappo1

Writes OUT/policy.pt and OUT/log.csv (one row per batch). Bad input exits with one line before
training starts.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
from pathlib import Path
from typing import Any

from flock_mj.errors import EnvironmentFault, FlockError


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algorithm", default="mappo", choices=["mappo", "ippo", "masac", "isac"])
    parser.add_argument("--budget", type=float, default=1.0,
                        help="multiple of Flocking-DDPG's 177,132 flock steps")
    parser.add_argument("--num-uavs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/mappo", help="writes policy.pt and log.csv")
    args = parser.parse_args()
    try:
        from flock_mj.adapters import torchrl_ppo, torchrl_sac

        if not args.budget > 0:
            raise torchrl_ppo.ConfigError(f"--budget = {args.budget}; allowed: a number > 0")
        learner: Any = torchrl_sac if args.algorithm in torchrl_sac.ALGORITHMS else torchrl_ppo
        base = learner.SACConfig() if learner is torchrl_sac else learner.PPOConfig()
        config = dataclasses.replace(base, algorithm=args.algorithm, num_uavs=args.num_uavs,
                                     seed=args.seed, frames=round(base.frames * args.budget))
        fields = ["frames", "episodes", "return",
                  *(["updates", "alpha"] if learner is torchrl_sac else ["skipped"]), "wall_s"]
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        with (out / "log.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fields)
            writer.writeheader()

            def log(row: dict[str, float]) -> None:
                writer.writerow(row)
                f.flush()
                print(f"{row['frames']:.0f} flock steps, {row['episodes']:.0f} episodes, mean "
                      f"return per UAV {row['return']:.1f}, {row['wall_s']:.0f} s", flush=True)

            actor, rows = learner.train(config, log)
        path = learner.export_policy(actor, config, out / "policy.pt",
                                     {"train_wall_s": round(rows[-1]["wall_s"], 1)})
        print(f"policy written to {path}")
    except (FlockError, EnvironmentFault, ImportError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
