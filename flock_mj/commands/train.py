"""Train Flocking-DDPG. Every TrainConfig field is a flag: its dotted path in kebab-case.

    flock-mj train --run-dir runs/p1 --task.protocol I --seed 1
    flock-mj train --preset table2_mixed_p1 --run-dir runs/p1 --seed 2 --resume
    flock-mj train --run-dir runs/x --task.protocol II --task.reward.mutual-amplitude 3

Exits with status 1 and a one-line reason on a bad config, a run directory in use, full or
unwritable, or a diverged run.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from flock_mj.agent.config import ARCHITECTURES, SHIELDS, TrainConfig
from flock_mj.agent.presets import PRESETS, merged, preset
from flock_mj.agent.training import train, train_config
from flock_mj.cli import add_config_flags, config_values
from flock_mj.commands.common import check_out_files, command_parser
from flock_mj.env.rewards import MUTUAL_SHAPES
from flock_mj.env.suite import ALL_TASKS
from flock_mj.env.task import PROTOCOLS

CHOICES: dict[str, Sequence[str]] = {
    "task_name": ALL_TASKS,
    "task.protocol": PROTOCOLS,
    "task.reward.mutual_shape": MUTUAL_SHAPES,
    "agent.architecture": ARCHITECTURES,
    "shield": SHIELDS,
}
"""TrainConfig fields that take one of a few values (the config checks them)."""


def add_train_flags(parser: argparse.ArgumentParser) -> None:
    """--preset and one flag per TrainConfig field (`train_values` reads them back)."""
    parser.add_argument("--preset", default=None, choices=sorted(PRESETS),
                        help="start from a named configuration (flags refine it)")
    add_config_flags(parser, TrainConfig, CHOICES, title="TrainConfig")


def train_values(args: argparse.Namespace) -> dict[str, Any]:
    """The TrainConfig values the flags give: the preset's, refined by the config flags."""
    return merged(preset(args.preset), config_values(args))


def build_parser() -> argparse.ArgumentParser:
    parser = command_parser("train", __doc__, usage=(
        "%(prog)s [-h] [--resume] [--export PATH] [--preset NAME] [--<TrainConfig field> "
        "VALUE ...]"))
    parser.add_argument("--resume", action="store_true",
                        help="continue RUN_DIR/checkpoint.pt exactly where it stopped (a run "
                             "killed before its first checkpoint starts over)")
    parser.add_argument("--export", default=None, metavar="PATH",
                        help="also write the final actor as a policy file here")
    add_train_flags(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = train_config(train_values(args))
    if args.export:
        check_out_files([args.export], "--export")
    trainer = train(config, resume=args.resume)
    if args.export:
        trainer.export_policy(args.export)
        print(f"policy written to {args.export}")
    print(f"done: {trainer.episode} episodes, {trainer.updates} updates, "
          f"{trainer.wall_s / 60:.1f} min of training")
    return 0
