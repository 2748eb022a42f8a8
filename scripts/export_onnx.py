"""Export a learned policy's actor to ONNX: state (batch, 17) -> action (batch, 2) in rad and
throttle, checked with onnx.checker (full_check) and against the torch policy.

    .venv/bin/python scripts/export_onnx.py --policy protocol1 --out protocol1.onnx
    .venv/bin/python scripts/export_onnx.py --policy protocol1 --out p1_f32.onnx --precision float32
"""

from __future__ import annotations

import argparse

import numpy as np

from flock_mj.adapters.onnx import PRECISIONS, OnnxPolicy, export
from flock_mj.policies import SHIPPED, load_policy, policy_file


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True,
                        help=f"a shipped policy ({', '.join(SHIPPED)}) or a checkpoint path")
    parser.add_argument("--out", required=True, help="the .onnx file to write")
    parser.add_argument("--precision", default="float64", choices=PRECISIONS,
                        help="the graph's arithmetic (float64: torch's actions to float32 "
                             "rounding; float32: faster)")
    args = parser.parse_args()
    source = policy_file(args.policy)
    out = export(source, args.out, args.precision)
    states = np.random.default_rng(0).uniform(-1.0, 1.0, (4096, 17)).astype(np.float32)
    torch_actions = load_policy(str(source))({"state": states})
    error = np.abs(OnnxPolicy(out)({"state": states}) - torch_actions).max()
    print(f"written: {out} ({out.stat().st_size / 1024:.0f} kB, {args.precision})\n"
          f"over 4096 random states: max |onnx - torch policy| = {error:.2e}")

if __name__ == "__main__":
    main()
