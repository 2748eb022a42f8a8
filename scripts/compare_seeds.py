"""Two groups of training seeds compared cell by cell (`evaluation.seed_compare`): the
difference of their means across seeds, its bootstrap 95% interval and a permutation test's
p-value, from the seed-table JSON files that scripts/train_seeds.py writes. Several files in a
group pool their seeds. Example:

    .venv/bin/python scripts/compare_seeds.py --a docs/results/seeds_p1_compiled.json \\
        --b docs/results/seeds_p1_onednn.json --a-name torch.mm --b-name oneDNN \\
        --out docs/results/compare_p1_onednn
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flock_mj.agent.files import write_atomic
from flock_mj.errors import FlockError
from flock_mj.evaluation import seed_compare
from flock_mj.evaluation.seeds import SEED_METRICS


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--a", nargs="+", required=True, help="group A's seed-table JSON files")
    parser.add_argument("--b", nargs="+", required=True, help="group B's seed-table JSON files")
    parser.add_argument("--a-name", default="A")
    parser.add_argument("--b-name", default="B")
    parser.add_argument("--metrics", nargs="+", default=list(SEED_METRICS),
                        choices=SEED_METRICS)
    parser.add_argument("--out", default=None, help="writes OUT.md and OUT.json")
    args = parser.parse_args()
    try:
        diffs = seed_compare.compare_groups(seed_compare.seed_values(args.a),
                                            seed_compare.seed_values(args.b), args.metrics)
        md = seed_compare.comparison_markdown(diffs, args.a_name, args.b_name)
        print(md)
        if args.out:
            stem = Path(args.out)
            stem.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(stem.with_suffix(".md"), md)
            record = seed_compare.comparison_record(
                diffs, {"a": args.a, "b": args.b, "a_name": args.a_name, "b_name": args.b_name,
                        "command": " ".join(["scripts/compare_seeds.py", *sys.argv[1:]])})
            write_atomic(stem.with_suffix(".json"), json.dumps(record, indent=1))
            print(f"written: {stem.with_suffix('.md')} {stem.with_suffix('.json')}")
    except (FlockError, OSError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
