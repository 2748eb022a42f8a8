"""Latency per call of an exported policy: onnxruntime (float64 and float32 graphs) against the
torch policy, all on one thread, at the batch sizes given (default 1 and 50 UAVs).

    .venv/bin/python scripts/benchmark_export.py --policy protocol1 --batch 1 50
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from flock_mj.adapters.onnx import PRECISIONS, OnnxPolicy, export
from flock_mj.policies import load_policy, policy_file


def latency_us(policy: Callable[[dict[str, np.ndarray]], np.ndarray], states: np.ndarray,
               calls: int, repeats: int) -> tuple[float, float]:
    """(median, min) over `repeats` of the mean microseconds per call over `calls` calls."""
    obs = {"state": states}
    for _ in range(50):
        policy(obs)  # warm-up: first calls allocate and pick kernels
    means = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            policy(obs)
        means.append((time.perf_counter() - t0) / calls * 1e6)
    return float(np.median(means)), float(np.min(means))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="protocol1", help="shipped policy or checkpoint")
    parser.add_argument("--batch", nargs="+", type=int, default=[1, 50])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(1)
    source = policy_file(args.policy)
    with tempfile.TemporaryDirectory() as tmp:
        policies: dict[str, Callable[[dict[str, np.ndarray]], np.ndarray]] = {
            "torch": load_policy(str(source))}
        for precision in PRECISIONS:
            path = export(source, Path(tmp) / f"{precision}.onnx", precision)
            policies[f"onnxruntime {precision}"] = OnnxPolicy(path)
        rng = np.random.default_rng(0)
        print("| batch | runtime | median µs/call | min µs/call |\n|---|---|---|---|")
        for batch in args.batch:
            states = rng.uniform(-1.0, 1.0, (batch, 17)).astype(np.float32)
            for name, policy in policies.items():
                med, low = latency_us(policy, states, args.calls, args.repeats)
                print(f"| {batch} | {name} | {med:.1f} | {low:.1f} |")


if __name__ == "__main__":
    main()
