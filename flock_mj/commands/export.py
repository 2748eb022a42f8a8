"""Export a learned policy's actor to ONNX: state (batch, 17) -> action (batch, 2) in rad and
throttle, checked with onnx.checker (full_check) and against the torch policy. Needs the extra:
pip install 'flock_mj[onnx]'.

    flock-mj export --policy protocol1 --out protocol1.onnx
    flock-mj export --policy protocol1 --out p1_f32.onnx --precision float32
    flock-mj evaluate --policies protocol1.onnx   # the exported file, on the held-out cities
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from types import ModuleType

from flock_mj.commands.common import check_out_files, command_parser
from flock_mj.errors import EnvironmentFault


def _onnx() -> ModuleType:
    """flock_mj.adapters.onnx, or an EnvironmentFault that names the extra to install."""
    try:
        from flock_mj.adapters import onnx
    except ImportError as e:
        raise EnvironmentFault(str(e)) from e
    return onnx


def build_parser() -> argparse.ArgumentParser:
    from flock_mj.policies import SHIPPED

    parser = command_parser("export", __doc__)
    parser.add_argument("--policy", required=True,
                        help=f"a shipped policy ({', '.join(SHIPPED)}), a policy file or a "
                             "training checkpoint")
    parser.add_argument("--out", required=True, help="the .onnx file to write")
    parser.add_argument("--precision", default="float64", choices=_onnx().PRECISIONS,
                        help="the graph's arithmetic (float64: torch's actions to float32 "
                             "rounding; float32: faster)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import numpy as np

    from flock_mj.agent.policy import ActorPolicy
    from flock_mj.policies import policy_file

    onnx = _onnx()
    args = build_parser().parse_args(argv)
    source = policy_file(args.policy)
    check_out_files([args.out])
    out = onnx.export(source, args.out, args.precision)
    states = np.random.default_rng(0).uniform(-1.0, 1.0, (4096, 17)).astype(np.float32)
    torch_actions = ActorPolicy.from_checkpoint(source)({"state": states})
    error = np.abs(onnx.OnnxPolicy(out)({"state": states}) - torch_actions).max()
    print(f"written: {out} ({out.stat().st_size / 1024:.0f} kB, {args.precision})\n"
          f"over 4096 random states: max |onnx - torch policy| = {error:.2e}")
    return 0
