"""Copy generated result tables into README.md between their <!-- name:start/end --> markers."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

SECTIONS: dict[str, tuple[str, ...]] = {
    "table2": ("docs/results/table2.md",),
    "table2-extra": ("docs/results/sb3_td3.md", "docs/results/table2_onnx.md"),
    "reward-ablation": ("docs/results/ablation_default.md", "docs/results/ablation_amp15.md",
                        "docs/results/ablation_printed_amp3.md",
                        "docs/results/table2_paper_faithful.md"),
    "study": ("docs/results/study/study.md",),
    "swarm-ablation": ("docs/results/swarm_ablation_a.md", "docs/results/swarm_ablation_b.md"),
}
"""README section -> the tables it shows; several tables are merged under the first header."""
VERBATIM: dict[str, str] = {
    "swarm-seeds": "docs/results/swarm_seeds.md",
    "seeds-p1": "docs/results/seeds_p1_mixed.md",
    "seeds-p2": "docs/results/seeds_p2.md",
    "seeds-p1-k3": "docs/results/seeds_p1_k3.md",
}
"""README section -> a report shown whole (its tables and their headings), title line dropped."""


def table_lines(path: Path) -> list[str]:
    """The Markdown table rows of a file (lines starting with "|")."""
    return [line for line in path.read_text().splitlines() if line.startswith("|")]


def merged(paths: tuple[str, ...]) -> str | None:
    """The tables of `paths` as one: the first's header, then every table's rows (None if one
    of the files is missing)."""
    tables = [table_lines(Path(p)) for p in paths if Path(p).exists()]
    if len(tables) < len(paths):
        return None
    rows = [line for table in tables for line in table[2:]]
    return "\n".join(tables[0][:2] + rows)


def replace_section(text: str, name: str, body: str) -> tuple[str, int]:
    """`text` with the lines between <!-- name:start --> and <!-- name:end --> set to `body`,
    and how many marker pairs were found."""
    pattern = re.compile(rf"(<!-- {name}:start -->\n)(?:.*?\n)?(<!-- {name}:end -->)", re.S)

    def fill(match: re.Match[str]) -> str:
        return f"{match.group(1)}{body}\n{match.group(2)}"

    return pattern.subn(fill, text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--readme", default="README.md")
    args = parser.parse_args()
    readme = Path(args.readme)
    text = readme.read_text()
    for name, sources in SECTIONS.items():
        body = merged(sources)
        if body is None:
            print(f"skip {name}: missing one of {list(sources)}")
            continue
        text, n = replace_section(text, name, body)
        print(f"{name}: {'updated' if n else 'no markers in README'} from {list(sources)}")
    for name, source in VERBATIM.items():
        path = Path(source)
        if not path.exists():
            print(f"skip {name}: missing {source}")
            continue
        body = "\n".join(line for line in path.read_text().strip().splitlines()
                         if not line.startswith("## "))
        text, n = replace_section(text, name, body.strip())
        print(f"{name}: {'updated' if n else 'no markers in README'} from {source}")
    readme.write_text(text)


if __name__ == "__main__":
    main()
