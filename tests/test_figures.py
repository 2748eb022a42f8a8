"""Fig. 2, Fig. 3 and training curves are written and plot what the recording or log holds."""

from __future__ import annotations

import csv
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

import flock_mj
from flock_mj.baselines.controllers import GreedyController
from flock_mj.env.mjcf import SHORT_RGBA, TALL_RGBA
from flock_mj.evaluation.rollout import Recording, run_episode
from flock_mj.viz import figures


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Recording:
    """A short greedy episode in the city, saved and loaded back as scripts would."""
    env = flock_mj.load("navigate", {"num_uavs": 4, "random": 3},
                        environment_kwargs={"time_limit": 60})
    _, rec = run_episode(env, GreedyController(), seed=3, record=True)
    assert rec is not None
    path = tmp_path_factory.mktemp("rec") / "episode.npz"
    rec.save(path)
    return Recording.load(path)


def _y(line: Line2D) -> np.ndarray:
    return np.asarray(line.get_ydata(), float)


def _xy(line: Line2D) -> np.ndarray:
    return np.asarray(line.get_xydata(), float)


def _synthetic() -> Recording:
    """Three UAVs on the x axis at 0, 10 and 30 m; UAV 1 lands at step 2."""
    t = 4
    pos = np.zeros((t, 3, 2))
    pos[:, :, 0] = [0.0, 10.0, 30.0]
    pos[:, :, 1] = np.arange(t)[:, None] * 5.0
    active = np.ones((t, 3), bool)
    active[2:, 1] = False
    heads = np.tile([0.0, np.pi / 2, -np.pi / 2], (t, 1))
    return Recording(pos, heads, np.full((t, 3), 4.0), active, np.zeros((t - 1, 3)),
                     np.array([[50.0, 50.0, 5.0, 150.0], [80.0, 0.0, 8.0, 60.0]]),
                     np.array([10.0, 40.0]), 5.0, 100.0, 0, "I")


def _nn_loop(rec: Recording) -> np.ndarray:
    """Nearest flying neighbour, the slow way."""
    t, k = rec.active.shape
    out = np.full((t, k), np.nan)
    for s in range(t):
        for i in range(k):
            if not rec.active[s, i]:
                continue
            d = [np.linalg.norm(rec.positions[s, i] - rec.positions[s, j])
                 for j in range(k) if j != i and rec.active[s, j]]
            if d:
                out[s, i] = min(d)
    return out


def test_nearest_neighbour_series_matches_known_geometry() -> None:
    nn = figures.nearest_neighbour_series(_synthetic())
    np.testing.assert_allclose(nn[0], [10.0, 10.0, 20.0])
    np.testing.assert_allclose(nn[3], [30.0, np.nan, 30.0])  # UAV 1 is gone, and no neighbour


def test_series_match_recomputation(recording: Recording) -> None:
    np.testing.assert_allclose(figures.nearest_neighbour_series(recording), _nn_loop(recording))
    flying = recording.active
    speeds = figures.speed_series(recording)
    np.testing.assert_array_equal(np.isnan(speeds), ~flying)
    np.testing.assert_allclose(speeds[flying], recording.speeds[flying])
    heads = figures.heading_series(recording)
    assert np.nanmin(heads) >= 0 and np.nanmax(heads) < 360
    np.testing.assert_allclose(np.cos(np.radians(heads[flying])),
                               np.cos(recording.headings[flying]), atol=1e-9)


def test_fig2_is_written_and_plots_the_recording(recording: Recording, tmp_path: Path) -> None:
    path = tmp_path / "fig2.png"
    fig = figures.plot_fig2(recording, path)
    image = imageio.imread(path)
    assert image.shape[:2] == (1000, 1200) and image.std() > 10
    top, nn_ax, speed_ax, head_ax = fig.axes[:4]
    k = recording.positions.shape[1]
    for ax, series in ((nn_ax, figures.nearest_neighbour_series(recording)),
                       (speed_ax, figures.speed_series(recording))):
        assert len(ax.lines) == k
        for u, line in enumerate(ax.lines):
            np.testing.assert_allclose(_y(line), series[:, u])
    heads = figures.heading_series(recording)
    for u, line in enumerate(head_ax.lines):
        plotted = _y(line)
        kept = ~np.isnan(plotted)  # nan only where a heading wraps past 0/360
        np.testing.assert_allclose(plotted[kept], heads[kept, u])
        assert np.isnan(heads[:, u]).sum() <= np.isnan(plotted).sum()
    paths = [line for line in top.lines if len(_xy(line)) > 1]
    for u, (line, flown) in enumerate(zip(paths, figures.flown_paths(recording), strict=True)):
        np.testing.assert_allclose(_xy(line), flown)
        np.testing.assert_allclose(flown[0], recording.positions[0, u])


def test_top_view_draws_buildings_target_and_starts() -> None:
    rec = _synthetic()
    fig = figures.plot_fig2(rec)
    top = fig.axes[0]
    circles = [p for p in top.patches if isinstance(p, Circle)]
    assert len(circles) == len(rec.buildings) + 1
    tall, short = (tuple(float(v) for v in s.split()) for s in (TALL_RGBA, SHORT_RGBA))
    assert tuple(circles[0].get_facecolor()) == pytest.approx(tall)  # 150 m > 100 m altitude
    assert tuple(circles[1].get_facecolor()) == pytest.approx(short)
    assert circles[2].center == pytest.approx(tuple(rec.target))
    assert circles[2].radius == rec.arrival_radius
    starts = [line for line in top.lines if line.get_marker() == "o"]
    np.testing.assert_allclose([_xy(line)[0] for line in starts], rec.positions[0])
    # UAV 1 stopped outside the target: a crash, marked with a cross where it ended
    assert figures.outcomes(rec) == ["flying", "crashed", "flying"]
    crosses = [line for line in top.lines if line.get_marker() == "x"]
    np.testing.assert_allclose(_xy(crosses[0])[0], rec.positions[2, 1])


def test_fig3_puts_two_recordings_side_by_side(recording: Recording, tmp_path: Path) -> None:
    other = _synthetic()
    path = tmp_path / "fig3.png"
    fig = figures.plot_fig3([recording, other], path, labels=["Protocol I", "Protocol II"])
    assert path.stat().st_size > 10_000
    left, right = fig.axes
    assert left.get_title().startswith("Protocol I:")
    assert right.get_title().startswith("Protocol II:")
    assert len([p for p in right.patches if isinstance(p, Circle)]) == len(other.buildings) + 1


def test_moving_average_matches_naive() -> None:
    v = np.array([1.0, 2.0, np.nan, 4.0, 5.0, 6.0])
    got = figures.moving_average(v, 3)
    want = [np.nanmean(v[max(0, i - 2):i + 1]) for i in range(len(v))]
    np.testing.assert_allclose(got, want)


def test_training_curves_plot_the_columns_that_exist(tmp_path: Path) -> None:
    log = tmp_path / "run" / "log.csv"
    log.parent.mkdir()
    rng = np.random.default_rng(0)
    cols = ["episode", "return", "success", "critic_loss", "term_mutual", "wall_s"]
    data = np.column_stack([np.arange(1, 41), rng.normal(size=(40, 5))])
    with open(log, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(cols)
        writer.writerows(data.tolist())
    path = tmp_path / "curves.png"
    fig = figures.plot_training_curves([log], path, window=5)
    assert path.stat().st_size > 10_000
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in shown] == ["return", "success", "critic_loss", "term_mutual"]
    raw, smooth = shown[0].lines
    np.testing.assert_allclose(np.asarray(raw.get_xdata(), float), data[:, 0])
    np.testing.assert_allclose(_y(raw), data[:, 1])
    np.testing.assert_allclose(_y(smooth), figures.moving_average(data[:, 1], 5))
    assert smooth.get_label() == "run"
