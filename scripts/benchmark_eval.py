"""Times evaluation two ways on the same cells, in one run: one fresh environment per episode
(the reference path) and the batched vector-environment path; checks they agree exactly. Each
path runs every policy's cells as the jobs of one worker pool (`evaluate_policies`, as
`flock-mj evaluate` and the study do).

    python scripts/benchmark_eval.py [--policies protocol1 protocol2] [--episodes 200]
        [--workers 2] [--repeats 1] [--landed DIR]

--landed DIR also times `DIR/scripts/evaluate.py` on the same cells (a checkout of an older
commit, e.g. `git worktree add /tmp/landed e829841`), as a subprocess with its own venv-less
import path; its cities may differ (older city rules), so only its wall-clock is compared.
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from flock_mj.evaluation.cells import evaluate_policies
from flock_mj.evaluation.executors import LocalExecutor, single_thread

R = TypeVar("R")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", nargs="+", default=["protocol1", "protocol2"])
    parser.add_argument("--sizes", nargs="+", type=int, default=[3, 5, 7])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=1,
                        help="rounds of every path one after another; the ratios are the "
                             "medians of each round's own")
    parser.add_argument("--landed", default=None, help="checkout of an older commit to time")
    args = parser.parse_args()
    single_thread()  # this process evaluates too (workers=1): small nets, one thread
    times: dict[str, list[float]] = {}
    cells: dict[str, list] = {}

    def timed(name: str, run: Callable[[], R]) -> R:
        t0 = time.perf_counter()
        result = run()
        times.setdefault(name, []).append(time.perf_counter() - t0)
        return result

    for _ in range(args.repeats):
        for name, single in (("single env per episode", True), ("batched vector env", False)):
            cells[name] = timed(name, functools.partial(
                evaluate_policies, args.policies, args.sizes, None, args.episodes,
                executor=LocalExecutor(args.workers, progress=False), single=single))
        if args.landed:
            timed("landed evaluate.py", functools.partial(run_landed, args))
    a, b = cells.values()
    same = a == b
    n = len(a) * args.episodes
    print(f"{len(a)} cells x {args.episodes} episodes ({n} episodes), {args.workers} workers, "
          f"{args.repeats} round(s)")
    for name, t in times.items():
        print(f"  {name:24s} " + " ".join(f"{x:7.1f}" for x in t) + " s")
    batched = np.array(times["batched vector env"])
    for ref in ("single env per episode", "landed evaluate.py"):
        if ref in times:
            ratios = np.array(times[ref]) / batched
            print(f"  speed-up of the batched path against {ref}: {np.median(ratios):.2f}x "
                  f"(rounds: {', '.join(f'{r:.2f}' for r in ratios)})")
    print(f"  identical cells: {same}")
    if not same:
        sys.exit(1)


def run_landed(args: argparse.Namespace) -> None:
    """`DIR/scripts/evaluate.py` of the --landed checkout on the same cells, as a subprocess."""
    cmd = [sys.executable, os.path.join(args.landed, "scripts", "evaluate.py"),
           "--policies", *args.policies, "--sizes", *map(str, args.sizes), "--episodes",
           str(args.episodes), "--workers", str(args.workers), "--out", "/tmp/landed_t2"]
    env = dict(os.environ, PYTHONPATH=args.landed)
    subprocess.run(cmd, check=True, env=env, cwd=args.landed, capture_output=True)


if __name__ == "__main__":
    main()
