"""Train Flocking-DDPG. Every TrainConfig field is a flag, e.g. --task.protocol II --agent.tau
0.005. Exits with status 1 and a one-line reason on a bad config, a run directory in use, full or
unwritable, or a diverged run.
"""

from __future__ import annotations

import argparse
import sys

from flock_mj.agent.presets import PRESETS, merged, preset
from flock_mj.agent.training import TrainConfig, train, train_config
from flock_mj.cli import add_config_flags, config_values
from flock_mj.errors import FlockError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resume", action="store_true",
                        help="continue run_dir/checkpoint.pt exactly where it stopped (a run "
                             "killed before its first checkpoint starts over)")
    parser.add_argument("--preset", default=None, choices=sorted(PRESETS),
                        help="start from a named configuration (flags refine it)")
    parser.add_argument("--export", default=None,
                        help="also write the final actor as a policy file here")
    add_config_flags(parser, TrainConfig)
    args = parser.parse_args()
    try:
        values = merged(preset(args.preset), config_values(args))
        trainer = train(train_config(values), resume=args.resume)
        if args.export:
            trainer.export_policy(args.export)
            print(f"policy written to {args.export}")
    except FlockError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        sys.exit(1)
    print(f"done: {trainer.episode} episodes, {trainer.updates} updates, "
          f"{trainer.wall_s / 60:.1f} min of training")


if __name__ == "__main__":
    main()
