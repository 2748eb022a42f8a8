"""Evaluate policies on held-out cities; writes Markdown and JSON (the README's Table 2 comes
from here).
"""

from __future__ import annotations

import argparse

from flock_mj.evaluation import distributed
from flock_mj.evaluation.report import PAPER_TABLE2, write_report
from flock_mj.evaluation.runner import EVAL_SEED_START, evaluate, single_thread


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--policies", nargs="+", default=["protocol1", "protocol2"],
                        help="names (protocol1, protocol2, classic, greedy, random) or paths")
    parser.add_argument("--sizes", nargs="+", type=int, default=[3, 5, 7])
    parser.add_argument("--protocols", nargs="+", default=None,
                        help="default: each policy's training protocol")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--task", default="navigate")
    parser.add_argument("--seed-start", type=int, default=EVAL_SEED_START)
    parser.add_argument("--workers", type=int, default=2, help="local processes")
    parser.add_argument("--single", action="store_true",
                        help="one environment per episode (the reference path), not batched")
    parser.add_argument("--out", default="out/table2", help="writes OUT.md and OUT.json")
    parser.add_argument("--title", default="Success rates on held-out cities")
    distributed.add_ray_flags(parser)
    args = parser.parse_args()
    single_thread()  # this process evaluates too (workers=1): small nets, one thread
    ray = distributed.ray_config(args)
    if ray is not None:
        with distributed.cluster(ray):
            cells = distributed.evaluate_ray(args.policies, args.sizes, args.protocols,
                                             args.episodes, args.task, args.seed_start,
                                             config=ray)
    else:
        cells = []
        for policy in args.policies:
            cells += evaluate(policy, args.sizes, args.protocols, args.episodes, args.task,
                              args.seed_start, args.workers, single=args.single)
    md, js = write_report(cells, args.out, args.title, PAPER_TABLE2)
    print(md.read_text())
    print(f"written: {md} {js}")


if __name__ == "__main__":
    main()
