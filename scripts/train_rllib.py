"""Train RLlib's PPO on the flock, one policy shared by every UAV, on a local Ray cluster or the
one at --address; saves RLlib's checkpoint to --out.

    .venv/bin/python scripts/train_rllib.py --iterations 50 --num-uavs 3 --out runs/rllib_ppo
    .venv/bin/python scripts/train_rllib.py --address HEAD:6379 --iterations 200

Bad input (iterations or sizes below 1, a malformed or unreachable address) exits with one line
before Ray starts or any training runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flock_mj.errors import ConfigError, EnvironmentFault, FlockError
from flock_mj.evaluation import distributed


def _positive(name: str, value: int) -> int:
    if value < 1:
        raise ConfigError(f"--{name} = {value}; allowed: an integer >= 1")
    return value


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=50, help="PPO training iterations")
    parser.add_argument("--num-uavs", type=int, default=3)
    parser.add_argument("--task-name", default="navigate", choices=["navigate", "navigate_open"])
    parser.add_argument("--time-limit", type=int, default=500)
    parser.add_argument("--train-batch-size", type=int, default=4000,
                        help="UAV steps per iteration")
    parser.add_argument("--seed", type=int, default=0, help="RLlib's seed and the cities' seed")
    parser.add_argument("--address", default=None,
                        help="join this Ray cluster (host:port, ray://host:port or auto)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local cluster")
    parser.add_argument("--out", default="runs/rllib_ppo", help="RLlib checkpoint folder")
    args = parser.parse_args()
    try:
        for name in ("iterations", "num_uavs", "time_limit", "train_batch_size"):
            _positive(name.replace("_", "-"), getattr(args, name))
        if args.address is not None:
            distributed.check_address(args.address)
        from flock_mj.adapters import rllib

        config = rllib.ppo_config(args.task_name, {"num_uavs": args.num_uavs,
                                                   "random": args.seed},
                                  {"time_limit": args.time_limit},
                                  train_batch_size=args.train_batch_size,
                                  minibatch_size=min(500, args.train_batch_size), seed=args.seed)
        with distributed.cluster(distributed.RayConfig(args.address, args.num_cpus)):
            algo = config.build_algo()
            start = time.monotonic()
            for i in range(args.iterations):
                result = algo.train()
                print(f"iteration {i + 1}: {result['num_env_steps_sampled_lifetime']:.0f} UAV "
                      f"steps, mean return {result['env_runners']['episode_return_mean']:.1f}, "
                      f"{time.monotonic() - start:.0f} s", flush=True)
            saved = algo.save(str(Path(args.out).resolve()))
            algo.stop()
        if saved.checkpoint is None:
            raise FlockError(f"RLlib wrote no checkpoint under {args.out}")
        print(f"checkpoint: {saved.checkpoint.path}")
    except (FlockError, EnvironmentFault, ImportError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
