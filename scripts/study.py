"""Generalisation study: controllers x flock sizes on held-out cities; resumable; writes table,
JSON, plot.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flock_mj.evaluation.runner import EVAL_SEED_START
from flock_mj.evaluation.study import CONTROLLERS, SIZES, run_study
from flock_mj.viz.figures import plot_success


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--task", default="navigate")
    parser.add_argument("--seed-start", type=int, default=EVAL_SEED_START)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="out/study")
    args = parser.parse_args()
    cells = run_study(args.out, args.controllers, args.sizes, args.episodes, args.task,
              args.seed_start, args.workers)
    plot_success(cells, Path(args.out) / "success_vs_size.png")
    print((Path(args.out) / "study.md").read_text())
    print(f"written: {args.out}/study.md, study.json, success_vs_size.png")


if __name__ == "__main__":
    main()
