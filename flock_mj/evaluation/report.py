"""Table 2 reports: Markdown and JSON from evaluated cells, beside the paper's figures."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

from flock_mj.agent.files import write_atomic
from flock_mj.evaluation.cells import Cell


def markdown_table(cells: Sequence[Cell], paper: dict[tuple[str, int], float] | None = None
                   ) -> str:
    """A Markdown table of cells (and the paper's success rate per (protocol, K) if given)."""
    head = ["policy", "protocol", "K", "episodes", "success [95% CI]"]
    if paper:
        head.append("paper")
    head += ["arrived", "crash", "UAV-UAV", "arrival step", "NN dist (m)", "cohesion",
             "d steer (rad)", "d speed (m/s)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        row = [c.policy, c.protocol, str(c.num_uavs), str(c.episodes),
               f"{100 * c.success_rate:.1f}% [{100 * c.success_ci[0]:.1f}, "
               f"{100 * c.success_ci[1]:.1f}]"]
        if paper:
            ref = paper.get((c.policy, c.num_uavs))
            row.append(f"{ref:.0f}%" if ref is not None else "-")
        row += [f"{100 * c.arrival_rate:.1f}%", f"{100 * c.crash_rate:.1f}%",
                f"{100 * c.collision_rate:.1f}%", f"{c.mean_arrival_time:.0f}",
                f"{c.mean_nn_distance:.1f}", f"{c.cohesion:.2f}", f"{c.steer_change:.3f}",
                f"{c.speed_change:.2f}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


PIVOT_METRICS = {
    "success": ("success rate", lambda c: f"{100 * c.success_rate:.1f}%"),
    "collision": ("UAV-UAV collisions (share of UAVs)", lambda c: f"{100 * c.collision_rate:.1f}%"),
    "steer": ("steering change per step (rad)", lambda c: f"{c.steer_change:.3f}"),
    "arrival": ("mean arrival step", lambda c: f"{c.mean_arrival_time:.0f}"),
}
"""Metric name -> (its heading, how a cell shows it), for `pivot_tables`."""


def pivot_tables(cells: Sequence[Cell], rows: Sequence[tuple[str, str]],
                 metrics: Sequence[str] = tuple(PIVOT_METRICS)) -> str:
    """Markdown tables, one per metric: a row per (label, policy) of `rows`, a column per
    flock size of those policies' cells ("-" where a policy has no cell at a size).

    Raises:
        KeyError: an unknown metric, or a policy with no cell at all.
    """
    by_key = {(c.policy, c.num_uavs): c for c in cells}
    sizes = sorted({c.num_uavs for c in cells if c.policy in {p for _, p in rows}})
    for _, policy in rows:
        if not any((policy, k) in by_key for k in sizes):
            raise KeyError(f"no cell of policy {policy!r}")
    out = []
    for metric in metrics:
        heading, show = PIVOT_METRICS[metric]
        lines = [f"**{heading}**", "", "| | " + " | ".join(f"K = {k}" for k in sizes) + " |",
                 "|---|" + "---|" * len(sizes)]
        for label, policy in rows:
            values = [show(by_key[policy, k]) if (policy, k) in by_key else "-" for k in sizes]
            lines.append(f"| {label} | " + " | ".join(values) + " |")
        out.append("\n".join(lines) + "\n")
    return "\n".join(out)


def write_report(cells: Sequence[Cell], stem: str | Path, title: str = "",
                 paper: dict[tuple[str, int], float] | None = None) -> tuple[Path, Path]:
    """Writes `stem`.md and `stem`.json, atomically; returns their paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    md, js = stem.with_suffix(".md"), stem.with_suffix(".json")
    write_atomic(md, (f"## {title}\n\n" if title else "") + markdown_table(cells, paper))
    write_atomic(js, json.dumps([dataclasses.asdict(c) for c in cells], indent=1))
    return md, js


PAPER_TABLE2 = {("protocol1", 3): 95.0, ("protocol1", 5): 95.0, ("protocol1", 7): 90.0,
                ("protocol2", 3): 72.0, ("protocol2", 5): 69.0, ("protocol2", 7): 51.0}
"""Table 2 of the paper, success rates in percent, by shipped policy and K."""
