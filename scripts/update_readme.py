"""Copy the generated result tables (docs/results/*.md) into README.md and docs/*.md.

Each table lives between a pair of markers, `<!-- name:start -->` and `<!-- name:end -->`, in
whichever file shows it; the same section may appear in several files. Run from the repository
root (scripts/results.sh runs it last):

    .venv/bin/python scripts/update_readme.py

Only the lines between markers change; a second run changes nothing.
"""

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
    "p1-retrain": ("docs/results/p1_retrain.md",),
    "study": ("docs/results/study/study.md",),
    "study-large": ("docs/results/study_large/study.md", "docs/results/study_k200/study.md",
                    "docs/results/study_k200_ref/study.md"),
    "swarm-ablation": ("docs/results/swarm_ablation_a.md", "docs/results/swarm_ablation_b.md"),
    "barrier-quick": ("docs/results/barrier_quick.md",),
    "ppo-curves": ("docs/results/ppo_curves.md",),
    "ppo-b10": ("docs/results/ppo_b10.md",),
    "masac-curves": ("docs/results/masac_curves.md",),
    "masac-b1": ("docs/results/masac_b1.md",),
    "benchmarl-curves": ("docs/results/benchmarl_curves.md",),
    "benchmarl-b1": ("docs/results/benchmarl_b1.md",),
}
"""Section -> the tables it shows; several tables are merged under the first one's header."""
VERBATIM: dict[str, str] = {
    "swarm-seeds": "docs/results/swarm_seeds.md",
    "swarm-seeds-compiled": "docs/results/swarm_seeds_compiled.md",
    "swarm-ablation-shield": "docs/results/swarm_ablation_shield/ablation.md",
    "swarm-v1-seeds": "docs/results/swarm_v1_seeds.md",
    "seeds-p1": "docs/results/seeds_p1_mixed.md",
    "seeds-p1-compiled": "docs/results/seeds_p1_compiled.md",
    "seeds-p1-onednn": "docs/results/seeds_p1_onednn.md",
    "seeds-p1-compiled-6-10": "docs/results/seeds_p1_compiled_6_10.md",
    "compare-p1-onednn": "docs/results/compare_p1_onednn.md",
    "seeds-p2": "docs/results/seeds_p2.md",
    "seeds-p1-k3": "docs/results/seeds_p1_k3.md",
    "seeds-mappo-b1": "docs/results/seeds_mappo_b1.md",
    "seeds-ippo-b1": "docs/results/seeds_ippo_b1.md",
    "seeds-masac-b1": "docs/results/seeds_masac_b1.md",
    "study-learners": "docs/results/study_learners/learners.md",
    "seeds-benchmarl-mappo-b1": "docs/results/seeds_benchmarl_mappo_b1.md",
    "seeds-benchmarl-ippo-b1": "docs/results/seeds_benchmarl_ippo_b1.md",
}
"""Section -> a report shown whole (its tables and their headings), its "## " title dropped."""
START = re.compile(r"^<!-- ([A-Za-z0-9_-]+):start -->$", re.M)


def documents(root: Path) -> list[Path]:
    """The files whose markers are filled: README.md and docs/*.md (not docs/results)."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def table_lines(path: Path) -> list[str]:
    """The Markdown table rows of a file (lines starting with "|")."""
    return [line for line in path.read_text().splitlines() if line.startswith("|")]


def merged(paths: tuple[str, ...], root: Path = Path(".")) -> str | None:
    """The tables of `paths` as one: the first's header, then every table's rows (None if one
    of the files is missing)."""
    tables = [table_lines(root / p) for p in paths if (root / p).exists()]
    if len(tables) < len(paths):
        return None
    rows = [line for table in tables for line in table[2:]]
    return "\n".join(tables[0][:2] + rows)


def verbatim(source: str, root: Path = Path(".")) -> str | None:
    """The report `source` without its "## " title lines (None if it is missing)."""
    path = root / source
    if not path.exists():
        return None
    return "\n".join(line for line in path.read_text().strip().splitlines()
                     if not line.startswith("## ")).strip()


def bodies(root: Path) -> dict[str, str | None]:
    """Every section's generated text, None where a source file is missing."""
    out: dict[str, str | None] = {name: merged(src, root) for name, src in SECTIONS.items()}
    out.update({name: verbatim(src, root) for name, src in VERBATIM.items()})
    return out


def replace_section(text: str, name: str, body: str) -> tuple[str, int]:
    """`text` with the lines between <!-- name:start --> and <!-- name:end --> set to `body`,
    and how many marker pairs were found."""
    key = re.escape(name)
    pattern = re.compile(rf"(<!-- {key}:start -->\n)(?:.*?\n)?(<!-- {key}:end -->)", re.S)

    def fill(match: re.Match[str]) -> str:
        return f"{match.group(1)}{body}\n{match.group(2)}"

    return pattern.subn(fill, text)


def markers(text: str) -> list[str]:
    """The section names of the start markers in `text`, in order."""
    return START.findall(text)


def filled(text: str, sections: dict[str, str | None]) -> tuple[str, list[str]]:
    """`text` with every known section that has a body filled in, and the names it filled."""
    done = []
    for name, body in sections.items():
        if body is None:
            continue
        text, n = replace_section(text, name, body)
        if n:
            done.append(name)
    return text, done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default=".", help="the repository root (default: here)")
    args = parser.parse_args()
    root = Path(args.root)
    sections = bodies(root)
    for name, body in sections.items():
        if body is None:
            sources = SECTIONS.get(name) or (VERBATIM[name],)
            print(f"skip {name}: missing one of {list(sources)}")
    shown: dict[str, list[str]] = {name: [] for name in sections}
    for doc in documents(root):
        if not doc.exists():
            continue
        text = doc.read_text()
        for name in markers(text):
            if name not in sections:
                print(f"warning: {doc.relative_to(root)} has markers for unknown section {name!r}")
        new, done = filled(text, sections)
        for name in done:
            shown[name].append(str(doc.relative_to(root)))
        if new != text:
            doc.write_text(new)
    for name, files in shown.items():
        if sections[name] is not None:
            where = ", ".join(files) if files else "no markers in README.md or docs/*.md"
            print(f"{name}: {where}")


if __name__ == "__main__":
    main()
