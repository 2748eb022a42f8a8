"""scripts/update_readme.py on a copy of the README: tables land between their markers, merged
under one header, missing sources leave a section alone, and everything else is untouched."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "update_readme.py"
README = Path(__file__).resolve().parent.parent / "README.md"
HEAD = ["| policy | K | success |", "|---|---|---|"]


def _table(path: Path, rows: list[str], title: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"## {title}\n\n" + "\n".join([*HEAD, *rows]) + "\n\nnot a table line\n")


def _between(text: str, name: str) -> list[str]:
    start, end = f"<!-- {name}:start -->\n", f"<!-- {name}:end -->"
    return text[text.index(start) + len(start):text.index(end)].splitlines()


def _run(cwd: Path, readme: Path) -> str:
    proc = subprocess.run([sys.executable, str(SCRIPT), "--readme", str(readme)], cwd=cwd,
                          capture_output=True, text=True, timeout=120, check=True)
    return proc.stdout


def test_update_readme_fills_the_markers_of_a_copy(tmp_path: Path) -> None:
    results = tmp_path / "docs" / "results"
    _table(results / "table2.md", ["| p1 | 3 | 97% |", "| p1 | 5 | 98% |"], "Table 2")
    ablations = {"ablation_default.md": "| d | 3 | 95% |",
                 "ablation_amp15.md": "| a15 | 3 | 90% |",
                 "ablation_printed_amp3.md": "| pr3 | 3 | 80% |",
                 "table2_paper_faithful.md": "| pf | 3 | 70% |"}
    for name, row in ablations.items():
        _table(results / name, [row], name)
    readme = tmp_path / "README.md"
    original = README.read_text()  # the real README's markers, copied; study.md is missing
    readme.write_text(original)

    out = _run(tmp_path, readme)
    text = readme.read_text()
    assert _between(text, "table2") == [*HEAD, "| p1 | 3 | 97% |", "| p1 | 5 | 98% |"]
    assert _between(text, "reward-ablation") == [*HEAD, *ablations.values()]
    assert _between(text, "study") == _between(original, "study")
    assert "skip study" in out
    # Outside the markers nothing changed.
    for name in ("table2", "reward-ablation"):
        text = text.replace("\n".join(_between(text, name)), "")
        original = original.replace("\n".join(_between(original, name)), "")
    assert text == original
    # A second run changes nothing.
    once = readme.read_text()
    _run(tmp_path, readme)
    assert readme.read_text() == once
