"""Generalisation study: controllers x flock sizes on held-out cities; resumable; writes table,
JSON, plot.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from flock_mj.evaluation import distributed
from flock_mj.evaluation.runner import EVAL_SEED_START, single_thread
from flock_mj.evaluation.study import CONTROLLERS, SIZES, run_study
from flock_mj.viz.figures import plot_success


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--task", default="navigate")
    parser.add_argument("--seed-start", type=int, default=EVAL_SEED_START)
    parser.add_argument("--workers", type=int, default=2, help="local processes")
    parser.add_argument("--out", default="out/study")
    distributed.add_ray_flags(parser)
    args = parser.parse_args()
    single_thread()  # this process evaluates too (workers=1): small nets, one thread
    ray = distributed.ray_config(args)
    start = time.perf_counter()
    if ray is not None:
        with distributed.cluster(ray):
            cells = distributed.run_study_ray(args.out, args.controllers, args.sizes,
                                              args.episodes, args.task, args.seed_start,
                                              config=ray)
    else:
        cells = run_study(args.out, args.controllers, args.sizes, args.episodes, args.task,
                          args.seed_start, args.workers)
    wall_s = time.perf_counter() - start
    plot_success(cells, Path(args.out) / "success_vs_size.png")
    print((Path(args.out) / "study.md").read_text())
    print(f"written: {args.out}/study.md, study.json, success_vs_size.png")
    print(f"study wall-clock: {wall_s:.1f} s ({'Ray' if ray else f'{args.workers} workers'})")


if __name__ == "__main__":
    main()
