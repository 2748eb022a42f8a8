"""The across-seed table (per-seed cells, mean, IQM, bootstrap 95% CI; `evaluation.seeds`) of
policies trained elsewhere, from the JSON that `flock-mj evaluate` wrote for them.

    flock-mj evaluate --policies runs/mappo_s1/policy.pt runs/mappo_s2/policy.pt --out out/m
    .venv/bin/python scripts/seed_table.py --eval out/m.json --seeds 1 2 \\
        --policies runs/mappo_s1/policy.pt runs/mappo_s2/policy.pt --out docs/results/seeds_m
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from flock_mj.errors import ConfigError, FlockError
from flock_mj.evaluation.cells import Cell
from flock_mj.evaluation.seeds import write_seed_report


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--eval", required=True, help="the JSON flock-mj evaluate wrote")
    parser.add_argument("--policies", nargs="+", required=True, help="one per seed, in order")
    parser.add_argument("--seeds", nargs="+", type=int, required=True)
    parser.add_argument("--title", default="")
    parser.add_argument("--out", required=True, help="writes OUT.md and OUT.json")
    args = parser.parse_args()
    try:
        if len(args.policies) != len(args.seeds):
            raise ConfigError(f"{len(args.policies)} policies for {len(args.seeds)} seeds; "
                              "give one policy per seed")
        names = {f.name for f in dataclasses.fields(Cell)}
        rows = json.loads(Path(args.eval).read_text())
        fields: list[dict[str, Any]] = [
            {k: tuple(v) if isinstance(v, list) else v for k, v in row.items() if k in names}
            for row in rows]
        cells = [Cell(**f) for f in fields]
        by_seed = {seed: [c for c in cells if c.policy == policy]
                   for seed, policy in zip(args.seeds, args.policies, strict=True)}
        empty = [p for p, s in zip(args.policies, args.seeds, strict=True) if not by_seed[s]]
        if empty:
            raise ConfigError(f"no cells of {empty} in {args.eval}")
        md, js = write_seed_report(by_seed, args.out, args.title)
        print(md.read_text())
        print(f"written: {md} {js}")
    except (FlockError, OSError, json.JSONDecodeError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
