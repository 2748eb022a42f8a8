"""Export a learned policy's actor to ONNX: state (batch, 17) -> action (batch, 2) in rad and
throttle, checked with onnx.checker (full_check) and against the torch policy.

    .venv/bin/python scripts/export_onnx.py --policy protocol1 --out protocol1.onnx
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from flock_mj.adapters.onnx import OnnxPolicy, WeightsPolicy, export, physical_actor
from flock_mj.policies import SHIPPED, load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True,
                        help=f"a shipped policy ({', '.join(SHIPPED)}) or a checkpoint path")
    parser.add_argument("--out", required=True, help="the .onnx file to write")
    args = parser.parse_args()
    source = SHIPPED.get(args.policy, Path(args.policy))
    out = export(source, args.out)
    states = np.random.default_rng(0).uniform(-1.0, 1.0, (1000, 17)).astype(np.float32)
    torch_actions = load_policy(str(source))({"state": states})
    with torch.no_grad():
        exact = physical_actor(WeightsPolicy.load(source)).double()(
            torch.from_numpy(states).double()).numpy()
    error = np.abs(OnnxPolicy(out)({"state": states}) - torch_actions).max()
    print(f"written: {out} ({out.stat().st_size / 1024:.0f} kB)\nover 1000 random states: "
          f"max |onnx - torch| = {error:.2e}; float32 torch vs float64 = "
          f"{np.abs(torch_actions - exact).max():.2e}")

if __name__ == "__main__":
    main()
