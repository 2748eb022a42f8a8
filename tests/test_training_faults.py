"""Training that survives faults: SIGKILL at any moment, a run directory in use, and a directory
that is read-only or full. Runs go through `scripts/train.py` in subprocesses where the claim is
about processes."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from flock_mj.agent import checkpoint, rundir
from flock_mj.agent.training import train, train_config

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = str(ROOT / "scripts" / "train.py")
TINY = ["--task-name", "navigate_open", "--task.num-uavs", "2", "--time-limit", "30",
        "--agent.hidden", "32", "32", "--agent.batch-size", "16", "--agent.replay-size", "3000",
        "--agent.learning-starts", "40", "--checkpoint-every", "1", "--progress", "false",
        "--tensorboard", "false", "--seed", "3"]


def _command(run_dir: Path, episodes: int, *extra: str) -> list[str]:
    return [sys.executable, SCRIPT, *TINY, "--episodes", str(episodes), "--run-dir",
            str(run_dir), *extra]


def _run(cmd: list[str], run_dir: Path, after_start: float | None = None,
         after_lock: float | None = None, on_tmp: str | None = None, timeout: float = 120.0
         ) -> tuple[int, str, bool, float | None]:
    """Runs `cmd`; SIGKILLs it `after_start` s after launch, `after_lock` s after it took the
    run directory's lock, or as soon as a file `on_tmp`*.tmp appears in run_dir.

    Returns:
        exit status, stderr, whether a .tmp file was left behind, and the seconds from taking
        the lock to releasing it or exiting (None if it never took it).
    """
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT)
        start, locked, released = time.monotonic(), None, None
        while proc.poll() is None:
            now = time.monotonic()
            holder = _lock_pid(run_dir)
            if locked is None and holder == proc.pid:
                locked = now
            elif locked is not None and released is None and holder != proc.pid:
                released = now
            if (after_start is not None and now - start >= after_start) or (
                    after_lock is not None and locked is not None and now - locked >= after_lock
            ) or (on_tmp is not None and _writing(run_dir, on_tmp)):
                proc.send_signal(signal.SIGKILL)
            if now - start > timeout:
                proc.kill()
                raise AssertionError(f"{cmd} ran past {timeout} s")
            time.sleep(0.0005)
        err.seek(0)
        held = None if locked is None else (released or time.monotonic()) - locked
        return proc.returncode, err.read(), _writing(run_dir, ""), held


def _writing(run_dir: Path, prefix: str) -> bool:
    """Whether a temporary file `prefix`*.tmp exists in run_dir (a write in progress)."""
    with contextlib.suppress(OSError):
        return any(p.name.startswith(prefix) and p.suffix == ".tmp" for p in run_dir.iterdir())
    return False


def _lock_pid(run_dir: Path) -> int | None:
    try:
        text = (run_dir / rundir.LOCK_NAME).read_text()
    except OSError:
        return None
    fields = dict(p.split("=", 1) for p in text.split() if "=" in p)
    return int(fields["pid"]) if fields.get("pid", "").isdigit() else None


def _assert_same_run(a: Path, b: Path) -> None:
    """Bit-for-bit the same final weights, optimiser, replay, random states and log."""
    ca = checkpoint.load(a / "checkpoint.pt", (checkpoint.TRAIN_FORMAT,))
    cb = checkpoint.load(b / "checkpoint.pt", (checkpoint.TRAIN_FORMAT,))
    for net in ("actor", "critic", "actor_target", "critic_target"):
        assert torch.equal(ca["agent"][net], cb["agent"][net]), net
    for opt in ("actor_opt", "critic_opt"):
        for key in ("m", "v"):
            assert torch.equal(ca["agent"][opt][key], cb["agent"][opt][key]), (opt, key)
        assert ca["agent"][opt]["steps"] == cb["agent"][opt]["steps"]
    for field in ("state", "action", "reward", "next_state", "not_done"):
        assert torch.equal(ca["replay"][field], cb["replay"][field]), field
    for key in ("rng", "env_random", "episode", "updates", "total_steps"):
        assert ca[key] == cb[key], key
    pa = checkpoint.load(a / "policy.pt", (checkpoint.POLICY_FORMAT,))
    pb = checkpoint.load(b / "policy.pt", (checkpoint.POLICY_FORMAT,))
    assert torch.equal(pa["actor"], pb["actor"]) and torch.equal(pa["actor"], ca["agent"]["actor"])

    def rows(run: Path) -> list[list[str]]:
        lines = (run / "log.csv").read_text().splitlines()
        header = lines[0].split(",")
        keep = [i for i, name in enumerate(header) if name not in ("wall_s", "updates_per_s")]
        return [[line.split(",")[i] for i in keep] for line in lines]

    assert rows(a) == rows(b)


def _finished(run_dir: Path, episodes: int) -> bool:
    path = run_dir / "checkpoint.pt"
    return path.exists() and checkpoint.load(path, (checkpoint.TRAIN_FORMAT,))["episode"] == \
        episodes


@pytest.mark.slow
def test_sigkill_at_random_moments_then_resume_ends_bit_identical(tmp_path):
    episodes = 16
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    t0 = time.monotonic()
    status, err, _, train_s = _run(_command(straight, episodes), straight)
    assert status == 0 and train_s is not None, err
    startup_s = time.monotonic() - t0 - train_s
    rng = np.random.default_rng(20_261_214)
    # A kill during start-up, four at random moments of the training, then two aimed at the
    # writes of the checkpoint and of the policy file; the last run is left alone.
    plan: list[tuple[float | None, float | None, str | None]] = [
        (float(rng.uniform(0, startup_s)), None, None),
        *((None, float(t), None) for t in rng.uniform(0, train_s, size=4)),
        (None, None, "checkpoint.pt"), (None, None, "policy.pt"), (None, None, None)]
    mid_write, dead = 0, None
    for kill in plan:
        status, err, left, _ = _run(_command(killed, episodes, "--resume"), killed, *kill)
        if dead is not None and _lock_pid(killed) != dead:
            # This run took the killed one's lock over, and said so before anything else.
            assert f"stale lock of process {dead}" in err, err
        if kill == (None, None, None):
            assert status == 0, err  # the last run, left alone, finishes
            break
        assert status in (0, -signal.SIGKILL), err
        mid_write += left
        dead = _lock_pid(killed)
        if _finished(killed, episodes):  # it finished before the kill: the next try starts afresh
            shutil.rmtree(killed)
            dead = None
    assert mid_write >= 1, "no kill landed while a file was being written"
    assert not list(killed.glob("*.tmp"))
    _assert_same_run(straight, killed)


@pytest.mark.slow
def test_second_run_on_a_locked_run_dir_exits_at_once_and_the_first_is_unharmed(tmp_path):
    run = tmp_path / "busy"
    first = subprocess.Popen(_command(run, 40), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 120
    while _lock_pid(run) != first.pid:
        assert first.poll() is None and time.monotonic() < deadline, "first run did not start"
        time.sleep(0.01)
    # Paused while it holds the lock, so that the others meet it however slowly they start
    # (a race on a loaded machine otherwise); it resumes once they have been refused.
    first.send_signal(signal.SIGSTOP)
    try:
        others = [subprocess.Popen(_command(run, 40, *extra), stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True, cwd=ROOT)
                  for extra in ((), ("--resume",))]
        for other in others:
            _, err = other.communicate(timeout=120)
            assert other.returncode == 1, err
            assert f"is in use by process {first.pid}" in err and "scripts/train.py" in err, err
            assert "Traceback" not in err
        assert _lock_pid(run) == first.pid
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    saved = checkpoint.load(run / "checkpoint.pt", (checkpoint.TRAIN_FORMAT,))
    lines = (run / "log.csv").read_text().splitlines()
    assert saved["episode"] == 40 and [line.split(",")[0] for line in lines[1:]] == \
        [str(e) for e in range(1, 41)]
    assert (run / rundir.LOCK_NAME).read_text() == ""  # released cleanly


def _tiny(run_dir: Path, **overrides: object) -> dict:
    base = {"episodes": 4, "time_limit": 30, "task_name": "navigate_open",
            "task": {"num_uavs": 2}, "checkpoint_every": 2, "run_dir": str(run_dir),
            "agent": {"learning_starts": 40, "hidden": [32, 32], "batch_size": 16,
                      "replay_size": 500}, "progress": False, "tensorboard": False, "seed": 5}
    base.update(overrides)
    return base


def test_a_stale_lock_is_taken_over_with_a_warning(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    run = tmp_path / "stale"
    run.mkdir()
    (run / rundir.LOCK_NAME).write_text(f"pid={dead.pid} host=elsewhere since=yesterday\n")
    with pytest.warns(UserWarning, match=rf"stale lock of process {dead.pid}\b.* on elsewhere"):
        trainer = train(train_config(_tiny(run, episodes=2)))
    assert trainer.episode == 2 and (run / rundir.LOCK_NAME).read_text() == ""


def _traversable(path: Path) -> bool:
    """Whether every user may pass through `path` and each directory above it."""
    path = path.resolve()
    return path.is_dir() and all(p.stat().st_mode & 0o001 for p in (path, *path.parents))


def _finished_run(run: Path) -> bytes:
    train(train_config(_tiny(run, episodes=2)))
    return (run / "checkpoint.pt").read_bytes()


def test_read_only_run_dir_gives_a_clear_error_and_keeps_the_checkpoint(tmp_path):
    # Under a directory an unprivileged user can traverse (a private TMPDIR would refuse the
    # forked child before the run directory's own permissions are reached).
    parent = next((Path(d) for d in (tempfile.gettempdir(), "/tmp") if _traversable(Path(d))),
                  None)
    if parent is None:
        pytest.skip("no temporary directory that every user can traverse")
    base = Path(tempfile.mkdtemp(prefix="flock_ro_", dir=parent))
    run = base / "run"
    try:
        os.chmod(base, 0o755)
        before = _finished_run(run)
        os.chmod(run, 0o555)
        message = _attempt_unprivileged(lambda: train(
            train_config(_tiny(run, episodes=4)), resume=True))
        assert message.startswith("RunDirError") and str(run) in message, message
        assert "Permission denied" in message and "EACCES" in message, message
        assert (run / "checkpoint.pt").read_bytes() == before
    finally:
        if run.exists():
            os.chmod(run, 0o755)
        shutil.rmtree(base)


def _attempt_unprivileged(fn) -> str:
    """Runs `fn` as an unprivileged user (a forked child when we are root, who ignores
    permission bits); returns 'ExceptionType: message', or '' if it raised nothing."""
    if os.geteuid() != 0:
        try:
            fn()
        except Exception as e:
            return f"{type(e).__name__}: {e}"
        return ""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: drop to nobody, try, report, and vanish without any clean-up
        text = ""
        try:
            os.setgid(65534)
            os.setuid(65534)
            fn()
        except BaseException as e:
            text = f"{type(e).__name__}: {e}"
        finally:
            os.write(write, text.encode()[:60_000])
            os.kill(os.getpid(), signal.SIGKILL)
    os.close(write)
    chunks = []
    while chunk := os.read(read, 65536):
        chunks.append(chunk)
    os.close(read)
    os.waitpid(pid, 0)
    return b"".join(chunks).decode()


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES])
def test_full_or_unwritable_disk_at_checkpoint_time_keeps_the_last_checkpoint(
        tmp_path, monkeypatch, code):
    run = tmp_path / "full"
    original = torch.save
    saves, before = [], []

    def failing_save(obj, f, *args, **kwargs):
        saves.append(f)
        if len(saves) <= 2:  # episode 2's policy and checkpoint go through
            return original(obj, f, *args, **kwargs)
        before.append((run / "checkpoint.pt").read_bytes())
        f.write(b"half a checkpoint")
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(rundir.RunDirError, match=rf"{os.strerror(code)} \({errno.errorcode[code]}"
                                                 r"\); the last checkpoint .* is intact"):
        train(train_config(_tiny(run, episodes=4)))
    assert (run / "checkpoint.pt").read_bytes() == before[0] != b""
    assert not list(run.glob("*.tmp"))
    monkeypatch.setattr(torch, "save", original)
    # Space freed: the run resumes from episode 2 and ends as an uninterrupted one.
    resumed = train(train_config(_tiny(run, episodes=4)), resume=True)
    straight = train(train_config(_tiny(tmp_path / "straight", episodes=4)))
    assert resumed.episode == 4 and torch.equal(resumed.agent.actor, straight.agent.actor)


def test_full_disk_while_logging_names_the_log(tmp_path, monkeypatch):
    run = tmp_path / "log_full"

    def full(self, row):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(rundir.CsvLog, "write", full)
    with pytest.raises(rundir.RunDirError, match=r"could not write the log .*log\.csv: No space "
                                                 r"left on device .*no checkpoint had been"):
        train(train_config(_tiny(run, episodes=2)))
