"""Copy generated result tables into README.md between their <!-- name:start/end --> markers."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

SECTIONS = {
    "table2": "docs/results/table2.md",
    "table2-paper-faithful": "docs/results/table2_paper_faithful.md",
    "study": "docs/results/study/study.md",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--readme", default="README.md")
    args = parser.parse_args()
    readme = Path(args.readme)
    text = readme.read_text()
    for name, source in SECTIONS.items():
        path = Path(source)
        if not path.exists():
            print(f"skip {name}: {source} not found")
            continue
        body = path.read_text().strip()
        body = re.sub(r"^## .*\n\n", "", body)
        pattern = re.compile(rf"(<!-- {name}:start -->\n)(?:.*?\n)?(<!-- {name}:end -->)", re.S)
        text, n = pattern.subn(lambda m, b=body: m.group(1) + b + "\n" + m.group(2), text)
        print(f"{name}: {'updated' if n else 'no markers in README'} from {source}")
    readme.write_text(text)


if __name__ == "__main__":
    main()
