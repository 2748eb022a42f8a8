"""The `flock-mj` command (`python -m flock_mj`, the scripts/ wrappers): each command's help
lists its flags, flags are kebab-case only, and bad input fails with one line and status 1
before any episode, training or rendering starts."""

from __future__ import annotations

import argparse
import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

from flock_mj import commands
from flock_mj.agent.config import TrainConfig
from flock_mj.cli import add_config_flags, config_values, field_paths, flag_name
from flock_mj.commands import common
from flock_mj.commands import demo as demo_command
from flock_mj.commands import evaluate as evaluate_command
from flock_mj.commands import render as render_command
from flock_mj.commands import study as study_command
from flock_mj.commands import train as train_command
from flock_mj.env.suite import ALL_TASKS
from flock_mj.env.task import PROTOCOLS
from flock_mj.errors import FlockError
from flock_mj.policies import NAMES

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = {"train": "train.py", "evaluate": "evaluate.py", "study": "study.py",
           "render": "render.py", "export": "export_onnx.py", "demo": "demo.py"}
"""Command -> its thin wrapper in scripts/."""
FLAGS = {
    "train": ["--resume", "--export", "--preset", "--run-dir", "--task-name", "--task.num-uavs",
              "--task.protocol {I,II}", "--task.reward.mutual-shape {printed,peaked}",
              "--agent.actor-lr", "--agent.architecture {mlp,deepsets,attention}",
              "--flock-sizes", "--shield {none,barrier}", "--agent.smoothness",
              "--checkpoint-every", "--time-limit", "--progress {true,false}",
              "{swarm,swarm_shielded,table2_mixed_p1,table2_p1,table2_p2}",
              "--task-name {navigate,navigate_open}"],
    "evaluate": ["--policies", "--sizes", "--protocols {I,II}", "--episodes",
                 "--task-name {navigate,navigate_open}", "--seed-start", "--workers", "--single",
                 "--out", "--title", "--ray", "--address", "--num-cpus", "--max-retries",
                 "protocol1_safe"],
    "study": ["--controllers", "--sizes", "--episodes", "--task-name {navigate,navigate_open}",
              "--seed-start", "--workers", "--out", "--ray", "--address"],
    "render": ["--policy", "--task-name {navigate,navigate_open}", "--num-uavs",
               "--protocol {I,II}", "--seed", "--camera {both,top,follow}", "--width",
               "--height", "--fps", "--max-steps", "--rays", "--no-trail", "--no-caption",
               "--out", "--record", "--frame", "--frame-out", "--quiet"],
    "export": ["--policy", "--out", "--precision {float64,float32}"],
    "demo": ["--policy", "--num-uavs", "--seed", "--out", "--rays"],
}
"""Command -> text its --help must show: flags, and the choices of choice flags."""


def _help(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as done:
        commands.main(list(argv))
    assert done.value.code == 0
    return capsys.readouterr().out


def _fails(capsys: pytest.CaptureFixture[str], command: str, *argv: str) -> str:
    """The one stderr line of `flock-mj command argv`, which must exit with status 1."""
    assert commands.main([command, *argv]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"flock-mj {command}: error: "), err
    return lines[0]


@pytest.fixture
def no_work(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any episode, study, training or GL set-up a command starts fails the test."""
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the command started work before refusing its input")

    monkeypatch.setattr(evaluate_command, "evaluate_policies", refuse)
    monkeypatch.setattr(evaluate_command.distributed, "cluster", refuse)
    monkeypatch.setattr(study_command, "run_study", refuse)
    monkeypatch.setattr(train_command, "train", refuse)
    monkeypatch.setattr(render_command, "select_backend", refuse)
    monkeypatch.setattr(demo_command, "select_backend", refuse)


def test_top_level_help_lists_every_command(capsys):
    out = _help(capsys, "--help")
    for name, summary in commands.COMMANDS.items():
        assert name in out and summary in " ".join(out.split())


@pytest.mark.parametrize("command", sorted(commands.COMMANDS))
def test_each_command_help_lists_its_flags_and_choices(capsys, command):
    if command == "export":
        pytest.importorskip("onnx", reason="the ONNX export needs the extra: flock_mj[onnx]")
    out = _help(capsys, command, "--help")
    assert out.startswith(f"usage: flock-mj {command} ")
    for text in FLAGS[command]:
        assert text in out, f"{text!r} missing from `flock-mj {command} --help`"
    if command == "train":  # every TrainConfig field, kebab-case
        for path in field_paths(TrainConfig):
            assert flag_name(path) + " " in out


def test_python_m_flock_mj_is_the_command():
    done = subprocess.run([sys.executable, "-m", "flock_mj", "--help"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: flock-mj ") and all(c in done.stdout
                                                             for c in commands.COMMANDS)
    done = subprocess.run([sys.executable, "-m", "flock_mj", "nosuch"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 2 and "invalid choice: 'nosuch'" in done.stderr


def test_the_console_script_if_installed():
    script = Path(sys.executable).parent / "flock-mj"
    if not script.exists():
        pytest.skip("flock-mj is not installed in this environment (pip install -e . adds it)")
    done = subprocess.run([str(script), "evaluate", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and "--task-name" in done.stdout, done.stderr


@pytest.mark.parametrize("command", sorted(SCRIPTS))
def test_the_scripts_are_the_commands(monkeypatch, capsys, command):
    if command == "export":
        pytest.importorskip("onnx", reason="the ONNX export needs the extra: flock_mj[onnx]")
    path = ROOT / "scripts" / SCRIPTS[command]
    assert len(path.read_text().splitlines()) <= 10  # a thin wrapper
    monkeypatch.setattr(sys, "argv", [str(path), "--help"])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(path), run_name="__main__")
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: flock-mj {command} ")


def test_an_unknown_policy_fails_in_one_line_before_any_episode(capsys, no_work, tmp_path):
    out = tmp_path / "never" / "table"
    line = _fails(capsys, "evaluate", "--policies", "greedy", "nosuch", "--episodes", "1",
                  "--out", str(out))
    assert "'nosuch'" in line
    line = _fails(capsys, "study", "--controllers", "greedy", "nosuch", "--episodes", "1",
                  "--out", str(out))
    assert "'nosuch'" in line
    assert not out.parent.exists()


def test_through_python_m_the_error_is_one_line_without_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "flock_mj", "evaluate", "--policies", "nosuch",
                           "--episodes", "1", "--out", str(tmp_path / "t")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.splitlines()[-1].startswith("flock-mj evaluate: error: no policy "
                                                   "'nosuch'"), done.stderr
    assert done.stdout == "" and not list(tmp_path.iterdir())


@pytest.mark.parametrize(("flags", "expected"), [
    (["--sizes", "3", "0"], "TaskConfig.num_uavs = 0"),
    (["--episodes", "0"], "episodes = 0"),
    (["--workers", "0"], "workers = 0"),
])
def test_bad_sizes_and_counts_fail_before_any_episode(capsys, no_work, tmp_path, flags, expected):
    out = str(tmp_path / "t")
    assert expected in _fails(capsys, "evaluate", "--policies", "greedy", *flags, "--out", out)
    assert expected in _fails(capsys, "study", "--controllers", "greedy", *flags, "--out", out)
    assert not list(tmp_path.iterdir())


def test_an_unwritable_out_fails_before_any_work(capsys, no_work, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    under = str(blocker / "sub" / "x")
    for command, argv in [
            ("evaluate", ["--policies", "greedy", "--episodes", "1", "--out", under]),
            ("study", ["--controllers", "greedy", "--episodes", "1", "--out", under]),
            ("study", ["--controllers", "greedy", "--episodes", "1", "--out", str(blocker)]),
            ("render", ["--policy", "greedy", "--out", under + ".mp4"]),
            ("render", ["--policy", "greedy", "--out", str(tmp_path / "v.mp4"), "--record",
                        under + ".npz"]),
            ("demo", ["--out", under]),
            ("train", ["--run-dir", str(tmp_path / "run"), "--export", under + ".pt"])]:
        line = _fails(capsys, command, *argv)
        assert str(blocker) in line and ("not a directory" in line), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_a_read_only_out_directory_is_refused(capsys, no_work, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        line = _fails(capsys, "evaluate", "--policies", "greedy", "--episodes", "1", "--out",
                      str(locked / "t"))
    finally:
        locked.chmod(0o700)
    assert f"cannot write into directory {locked}" in line and not list(locked.iterdir())


def test_an_out_that_is_a_directory_is_refused(capsys, no_work, tmp_path):
    (tmp_path / "t.md").mkdir()
    line = _fails(capsys, "evaluate", "--policies", "greedy", "--episodes", "1", "--out",
                  str(tmp_path / "t"))
    assert "is a directory" in line


def test_a_bad_config_value_fails_in_one_line(capsys, no_work, tmp_path):
    line = _fails(capsys, "train", "--run-dir", str(tmp_path / "run"), "--agent.tau", "0")
    assert "DDPGConfig.tau = 0.0" in line
    assert not (tmp_path / "run").exists()


def test_an_environment_fault_fails_in_one_line(capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    monkeypatch.setattr(evaluate_command, "single_thread", lambda: None)  # keep this process's
    line = _fails(capsys, "evaluate", "--policies", "greedy", "--sizes", "2", "--episodes", "1",
                  "--out", str(tmp_path / "t"), "--ray")
    assert "pip install 'flock_mj[ray]'" in line


def test_a_multi_line_message_is_printed_on_one_line(capsys, monkeypatch):
    def fails(argv: list[str]) -> int:
        raise FlockError("first line\n  second line")

    monkeypatch.setattr(evaluate_command, "main", fails)
    assert _fails(capsys, "evaluate") == "flock-mj evaluate: error: first line second line"


@pytest.mark.parametrize(("command", "flags"), [
    ("train", ["--run_dir", "x"]),
    ("train", ["--task_name", "navigate"]),
    ("train", ["--task.num_uavs", "3"]),
    ("train", ["--agent.actor_lr", "1e-4"]),
    ("train", ["--task.num", "3"]),  # no abbreviations either
    ("evaluate", ["--task", "navigate"]),
    ("evaluate", ["--seed_start", "0"]),
    ("study", ["--task", "navigate"]),
    ("render", ["--uavs", "7"]),
    ("render", ["--num_uavs", "7"]),
    ("render", ["--task", "navigate"]),
    ("demo", ["--uavs", "7"]),
])
def test_old_spellings_are_rejected_by_argparse(capsys, no_work, command, flags):
    with pytest.raises(SystemExit) as done:
        commands.main([command, *flags])
    assert done.value.code == 2
    assert f"unrecognized arguments: {' '.join(flags)}" in capsys.readouterr().err


def test_config_flags_are_kebab_case_and_map_back_to_field_names():
    assert flag_name("task.reward.step_penalty") == "--task.reward.step-penalty"
    parser = argparse.ArgumentParser(allow_abbrev=False)
    add_config_flags(parser, TrainConfig)
    args = parser.parse_args(["--run-dir", "r", "--task.num-uavs", "5", "--agent.hidden", "8",
                              "9", "--task.reward.step-penalty", "-2", "--flock-sizes", "3",
                              "5", "--progress", "false"])
    assert config_values(args) == {"run_dir": "r", "task": {"num_uavs": 5,
                                                             "reward": {"step_penalty": -2.0}},
                                   "agent": {"hidden": [8, 9]}, "flock_sizes": [3, 5],
                                   "progress": False}
    with pytest.raises(KeyError, match="nosuch"):
        add_config_flags(argparse.ArgumentParser(), TrainConfig, {"nosuch": ("a",)})


def test_the_spelled_out_names_match_the_package():
    # render and demo parse their flags before MuJoCo loads, so they cannot import these.
    assert common.TASK_NAMES == ALL_TASKS
    assert common.POLICY_NAMES == NAMES
    assert common.PROTOCOL_NAMES == PROTOCOLS


def test_importing_the_commands_loads_no_mujoco():
    code = ("import sys, flock_mj.commands, flock_mj.commands.render, flock_mj.commands.demo; "
            "print(sorted(m for m in ('mujoco', 'dm_control', 'torch') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stderr
