"""Train MAPPO, IPPO, MASAC or ISAC with BenchMARL's own experiment runner on `navigate`
(Protocol I, K = 3, BenchMARL's default hyperparameters), with Flocking-DDPG's budget in flock
steps (--budget 1) or a multiple of it (--budget 10), then export the actor as a flock_mj policy.

    bash scripts/setup_benchmarl.sh          # its own venv, .venv-benchmarl (see the adapter)
    .venv-benchmarl/bin/python scripts/train_benchmarl.py --algorithm mappo --seed 1 \\
        --out runs/benchmarl/mappo_b1_s1
    flock-mj evaluate --policies runs/benchmarl/mappo_b1_s1/policy.pt --sizes 3 5 7 --out out/x

Writes OUT/policy.pt, OUT/log.csv (one row per batch) and BenchMARL's own files in
OUT/benchmarl. --resume continues an interrupted run from its last checkpoint. Bad input exits
with one line before training starts.
"""

from __future__ import annotations

import argparse
import sys

from flock_mj.errors import EnvironmentFault, FlockError


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algorithm", default="mappo",
                        choices=["mappo", "ippo", "masac", "isac"])
    parser.add_argument("--budget", type=float, default=1.0,
                        help="multiple of Flocking-DDPG's 177,132 flock steps")
    parser.add_argument("--num-uavs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/benchmarl", help="writes policy.pt and log.csv")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last checkpoint")
    args = parser.parse_args()
    try:
        from flock_mj.adapters import benchmarl

        config = benchmarl.BenchMARLConfig(args.algorithm, args.budget, args.num_uavs,
                                           seed=args.seed)
        path = benchmarl.train(config, args.out, resume=args.resume)
        print(f"policy written to {path}")
    except (FlockError, EnvironmentFault, ImportError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
