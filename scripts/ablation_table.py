"""Pivot tables (a row per variant, a column per flock size) of evaluated cells, for ablations:
success, UAV-UAV collisions, steering change and arrival step, from the study.json or
evaluate JSON files that `flock-mj study` / `flock-mj evaluate` wrote.

    .venv/bin/python scripts/ablation_table.py --cells docs/results/study/study.json \\
        --row "in the filter=swarm" --row "bare actor=swarm_unshielded" --out out/ablation.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flock_mj.agent.files import write_atomic
from flock_mj.errors import ConfigError, FlockError
from flock_mj.evaluation.cells import Cell
from flock_mj.evaluation.report import PIVOT_METRICS, pivot_tables


def _row(text: str) -> tuple[str, str]:
    label, sep, policy = text.rpartition("=")  # a path has no "=", a label may
    if not sep or not label or not policy:
        raise argparse.ArgumentTypeError(f"--row {text!r}: allowed: LABEL=POLICY")
    return label, policy


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", nargs="+", required=True, help="JSON lists of cells")
    parser.add_argument("--row", action="append", type=_row, required=True,
                        help="LABEL=POLICY (split at the last '='), in the order of the table")
    parser.add_argument("--metrics", nargs="+", choices=list(PIVOT_METRICS),
                        default=list(PIVOT_METRICS))
    parser.add_argument("--title", default="")
    parser.add_argument("--out", required=True, help="the Markdown file to write")
    args = parser.parse_args()
    try:
        cells = [Cell(**{**c, "success_ci": tuple(c["success_ci"]), "seeds": tuple(c["seeds"])})
                 for path in args.cells for c in json.loads(Path(path).read_text())]
        body = pivot_tables(cells, args.row, args.metrics)
    except (OSError, ValueError, TypeError) as e:
        raise ConfigError(f"cannot read the cells: {e}") from e
    except KeyError as e:
        raise ConfigError(f"{e.args[0]}; allowed: the policies of {args.cells}") from None
    write_atomic(Path(args.out), (f"## {args.title}\n\n" if args.title else "") + body)
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except FlockError as e:
        sys.exit(f"error: {e}")
