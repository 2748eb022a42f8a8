"""The two-group seed comparison against hand-computed and brute-force oracles, its checks on
bad input, and scripts/compare_seeds.py end to end on small seed tables."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flock_mj.errors import ConfigError
from flock_mj.evaluation import seed_compare as sc

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "compare_seeds.py"


def brute_force_p(a: list[float], b: list[float]) -> float:
    """Two-sided p of the difference of means over every split of the pooled values: twice the
    smaller tail, counting ties with the observed value in both tails, at most 1."""
    pooled, n_b = np.array(a + b), len(b)
    observed = float(np.mean(b) - np.mean(a))
    gaps = []
    for chosen in itertools.combinations(range(len(pooled)), n_b):
        mask = np.zeros(len(pooled), bool)
        mask[list(chosen)] = True
        gaps.append(pooled[mask].mean() - pooled[~mask].mean())
    gaps_arr = np.array(gaps)
    tol = 1e-12 * max(1.0, abs(observed))  # the same sums in another order
    upper = np.mean(gaps_arr >= observed - tol)
    lower = np.mean(gaps_arr <= observed + tol)
    return float(min(1.0, 2 * min(upper, lower)))


def test_hand_computed_cases() -> None:
    # 2 + 2 values: 6 splits, gaps 2, 1, 0, 0, -1, -2; the observed 2 is the largest.
    d = sc.compare([1.0, 2.0], [3.0, 4.0], 3, "I", "mean_return")  # not a rate: any range
    assert (d.mean_a, d.mean_b, d.difference) == (1.5, 3.5, 2.0)
    assert d.exact and d.p_value == pytest.approx(2 / 6)
    # Every value of B above every value of A, 3 + 3: 2 of the 20 splits are as extreme.
    d = sc.compare([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 7, "I", "success_rate")
    assert d.p_value == pytest.approx(0.1) and d.difference_ci == (1.0, 1.0)
    # The same values in both groups: no difference, nothing to reject.
    d = sc.compare([0.9, 0.95, 0.99], [0.99, 0.9, 0.95], 5, "I", "success_rate")
    assert d.difference == pytest.approx(0.0) and d.p_value == pytest.approx(1.0)


@pytest.mark.parametrize("sizes", [(5, 4), (3, 6), (4, 4)])
def test_exact_p_value_equals_brute_force(sizes: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(sizes))
    a = rng.uniform(0.85, 1.0, sizes[0]).round(3).tolist()
    b = rng.uniform(0.80, 1.0, sizes[1]).round(3).tolist()
    d = sc.compare(a, b, 7, "I", "success_rate")
    assert d.exact
    assert d.p_value == pytest.approx(brute_force_p(a, b), abs=1e-12)
    assert d.difference_ci[0] <= d.difference <= d.difference_ci[1]
    assert d.a == tuple(a) and d.b == tuple(b)


def test_drawn_permutations_are_seeded_and_near_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    # 9 + 9 seeds: 48,620 splits; with at most 20,000 counted they are drawn.
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0.9, 1.0, 9).tolist(), rng.uniform(0.88, 0.99, 9).tolist()
    monkeypatch.setattr(sc, "PERMUTATIONS", 20_000)
    assert sc.arrangements(9, 9) == 48_620
    first = sc.compare(a, b, 3, "I", "success_rate")
    again = sc.compare(a, b, 3, "I", "success_rate")
    assert not first.exact and first == again
    # Twice a tail estimated from 20,000 draws: sd <= 2 * sqrt(0.25 / 20,000) = 0.0071.
    assert first.p_value == pytest.approx(brute_force_p(a, b), abs=4 * 0.0071)


def test_exact_up_to_the_permutation_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    a, b = [0.9, 0.95, 0.97], [0.8, 0.85, 0.99]  # 3 + 3 seeds: 20 splits
    monkeypatch.setattr(sc, "PERMUTATIONS", 20)
    exact = sc.compare(a, b, 3, "I", "success_rate")
    assert exact.exact and exact.p_value == pytest.approx(brute_force_p(a, b), abs=1e-12)
    monkeypatch.setattr(sc, "PERMUTATIONS", 19)
    assert not sc.compare(a, b, 3, "I", "success_rate").exact


@pytest.mark.parametrize(("a", "b", "what"), [
    ([0.9], [0.8, 0.7], r"group A holds values of shape \(1,\) .* protocol I; allowed"),
    ([0.9, 0.8], [], r"group B holds values of shape \(0,\)"),
    ([[0.9, 0.8], [0.7, 0.6]], [0.8, 0.7], r"shape \(2, 2\)"),
    ([0.9, float("nan")], [0.8, 0.7], "not finite"),
    ([0.9, 0.8], [98.0, 97.0], r"values \[98.0, 97.0\]; allowed: rates in \[0, 1\]"),
])
def test_bad_groups_are_refused(a: list[float], b: list[float], what: str) -> None:
    with pytest.raises(ConfigError, match=what):
        sc.compare(a, b, 3, "I", "success_rate")


def seed_table(path: Path, values: dict[tuple[int, str], list[float]], first: int = 1) -> Path:
    """A seed-table JSON as `evaluation.seeds.write_seed_report` writes its aggregates, its
    seeds numbered from `first`."""
    aggregates = [{"num_uavs": k, "protocol": "I", "metric": metric,
                   "values": {str(first + s): v for s, v in enumerate(vals)}}
                  for (k, metric), vals in values.items()]
    path.write_text(json.dumps({"aggregates": aggregates}))
    return path


def test_files_pool_their_seeds_and_must_hold_the_same_cells(tmp_path: Path) -> None:
    one = seed_table(tmp_path / "one.json", {(3, "success_rate"): [0.9, 0.95],
                                             (3, "crash_rate"): [0.01, 0.02]})
    two = seed_table(tmp_path / "two.json", {(3, "success_rate"): [0.99],
                                             (3, "crash_rate"): [0.0]}, first=3)
    pooled = sc.seed_values([one, two])
    assert pooled[(3, "I", "success_rate")] == [0.9, 0.95, 0.99]
    assert pooled[(3, "I", "crash_rate")] == [0.01, 0.02, 0.0]
    odd = seed_table(tmp_path / "odd.json", {(5, "success_rate"): [0.9, 0.8]})
    with pytest.raises(ConfigError, match="other cells"):
        sc.seed_values([one, odd])
    with pytest.raises(ConfigError, match=r"seed\(s\) \['1', '2'\] of .*one.json are also in "):
        sc.seed_values([one, one])
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ConfigError, match="not a seed table"):
        sc.seed_values([tmp_path / "bad.json"])
    with pytest.raises(ConfigError, match="cannot read"):
        sc.seed_values([tmp_path / "none.json"])
    with pytest.raises(ConfigError, match="share no cell"):
        sc.compare_groups(pooled, sc.seed_values([odd]))


def test_script_writes_the_tables(tmp_path: Path) -> None:
    a = seed_table(tmp_path / "a.json", {(3, "success_rate"): [0.99, 0.98, 1.0],
                                         (7, "success_rate"): [0.97, 0.99, 0.98]})
    b = seed_table(tmp_path / "b.json", {(3, "success_rate"): [0.9, 0.92, 0.91],
                                         (7, "success_rate"): [0.97, 0.99, 0.98]})
    out = tmp_path / "cmp"
    run = subprocess.run([sys.executable, str(SCRIPT), "--a", str(a), "--b", str(b),
                          "--a-name", "old", "--b-name", "new", "--metrics", "success_rate",
                          "--out", str(out)], capture_output=True, text=True, check=True)
    md = out.with_suffix(".md").read_text()
    assert md in run.stdout
    assert "| 3 | I | 3, 99.0% | 3, 91.0% | -8.0 [" in md
    (same,) = [line for line in md.splitlines() if line.startswith("| 7 |")]
    assert same.startswith("| 7 | I | 3, 98.0% | 3, 98.0% | +0.0 [") and same.endswith(
        "| 1.000 |")
    record = json.loads(out.with_suffix(".json").read_text())
    first = record["differences"][0]
    assert (first["num_uavs"], first["p_value"]) == (3, pytest.approx(0.1))
    failed = subprocess.run([sys.executable, str(SCRIPT), "--a", str(tmp_path / "none.json"),
                             "--b", str(b)], capture_output=True, text=True)
    assert failed.returncode == 1 and "cannot read" in failed.stderr
