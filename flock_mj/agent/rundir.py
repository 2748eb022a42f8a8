"""A training run's directory: its lock, its logs, and disk errors made clear."""

from __future__ import annotations

import contextlib
import csv
import errno
import os
import socket
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from flock_mj.agent.files import TEMP_MARK, FileLock, atomic_file, lock_holder
from flock_mj.errors import CheckpointError, ConfigError, EnvironmentFault

LOCK_NAME = "lock"
"""The lock file inside a run directory."""
RUN_FILES = ("checkpoint.pt", "policy.pt", "log.csv", "tb")
"""What a run writes in its directory (besides the lock): a fresh run refuses a directory that
already holds any of them."""


class RunDirError(EnvironmentFault):
    """A run directory that cannot be created, locked or written (full, read-only, ...): a fault
    of the machine, not of the input (a RuntimeError, not a ValueError)."""


class RunDirInUseError(ConfigError):
    """A run directory that another live process is training in: choose another one or wait."""


class RunExistsError(CheckpointError):
    """A fresh run asked for a directory that already holds a run's files."""


@contextlib.contextmanager
def disk_errors(what: str, path: Path, last_good: str) -> Iterator[None]:
    """Turns an OSError while writing `what` at `path` into a RunDirError saying what is intact.

    Raises:
        RunDirError: with the system's reason (no space left, permission denied, ...).
    """
    try:
        yield
    except OSError as e:
        code = errno.errorcode.get(e.errno or 0, "?")
        raise RunDirError(f"could not write the {what} {path}: {e.strerror or e} ({code}); "
                          f"{last_good}") from e


def _describe(text: str) -> str:
    """'process 123 (cmdline) on host since time' from a lock file's contents."""
    fields = dict(part.split("=", 1) for part in text.split() if "=" in part)
    pid = fields.get("pid", "?")
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except (OSError, UnicodeDecodeError):
        command = ""
    shown = f"process {pid}" + (f" ({command[:120]})" if command else "")
    return f"{shown} on {fields.get('host', '?')}, started {fields.get('since', '?')}"


class RunLock:
    """An exclusive lock on a run directory for the life of one run (a context manager).

    The lock is a `files.FileLock` (flock(2)) on `run_dir/lock`, so the kernel releases it when
    its holder exits, however it exits (SIGKILL included). The file names the holder; a clean
    exit empties it, so a file that still names a process when the lock is acquired was left by
    a run that died, and is taken over with a warning.
    """

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_NAME
        self._lock = FileLock(self.path)
        self._created_dir = False

    def acquire(self) -> None:
        """Takes the lock, creating the directory if needed.

        Raises:
            RunDirInUseError: another live process holds the lock (the message names it).
            RunDirError: the directory cannot be created, locked or written.
        """
        self._created_dir = not self.run_dir.exists()
        with disk_errors("run directory", self.run_dir, "nothing was written"):
            self.run_dir.mkdir(parents=True, exist_ok=True)
            try:
                holder = self._lock.try_acquire()
            except OSError as e:
                if e.filename is None:  # the file opened, but flock(2) failed
                    raise RunDirError(f"cannot lock {self.path}: {e}") from e
                raise
        if holder is not None:
            raise RunDirInUseError(f"run directory {self.run_dir} is in use by "
                                   f"{_describe(holder)}; wait for it to finish, stop it, or "
                                   "choose another run_dir")
        previous = self._lock.read().strip()
        if previous:
            warnings.warn(f"{self.run_dir}: taking over the stale lock of {_describe(previous)}, "
                          "which no longer holds it (it was killed or crashed)", stacklevel=2)
        since = time.strftime("%Y-%m-%dT%H:%M:%S")
        mine = f"pid={os.getpid()} host={socket.gethostname()} since={since}\n"
        try:
            with disk_errors("lock file", self.path, "nothing else was written"):
                self._lock.write(mine)
        except RunDirError:
            self.release()
            raise

    def release(self) -> None:
        """Empties and releases the lock; removes the directory if this lock created it and
        nothing else was written there."""
        if not self._lock.held:
            return
        self._lock.release()
        if self._created_dir and [p.name for p in self.run_dir.iterdir()] == [LOCK_NAME]:
            with contextlib.suppress(OSError):
                self.path.unlink()
                self.run_dir.rmdir()

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def holder(run_dir: str | Path) -> str | None:
    """What the lock file says about the process holding `run_dir`'s training lock (the flock
    of `RunLock`), or None if no process holds it. Creates and writes nothing."""
    return lock_holder(Path(run_dir) / LOCK_NAME)


def remove_temporaries(run_dir: Path) -> None:
    """Deletes the half-written temporary files of a run that was killed mid-write: only the
    library's own (`files.temporary`'s names for the files of RUN_FILES), never another
    *.tmp."""
    for name in RUN_FILES:
        for tmp in run_dir.glob(f"{name}{TEMP_MARK}*.tmp"):
            tmp.unlink(missing_ok=True)


def check_fresh(run_dir: Path) -> None:
    """Refuses to start a fresh run in a directory that holds a run's files (RUN_FILES).

    Raises:
        RunExistsError: naming the first such file found.
    """
    for name in RUN_FILES:
        path = run_dir / name
        if path.exists():
            raise RunExistsError(f"{path} exists; pass resume=True (--resume) to continue it, "
                                 "or choose another run_dir")


class CsvLog:
    """The run's CSV log, one row per episode, flushed as it goes.

    On resume the rows up to the checkpoint's episode are kept (later ones are redone); the file
    is rewritten atomically first, so a kill at any moment leaves a complete log behind.
    """

    def __init__(self, path: Path, fields: Sequence[str], upto: int):
        self.path = path
        self.rows: list[dict[str, Any]] = list(read_log(path, upto))
        with atomic_file(path, "w", newline="") as f:
            # A log from before a field was added gets "nan" in it, a number read_log keeps.
            out = csv.DictWriter(f, fieldnames=list(fields), restval="nan")
            out.writeheader()
            out.writerows(self.rows)
        self._file = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=list(fields), restval="nan")

    def write(self, row: Mapping[str, Any]) -> None:
        self.rows.append(dict(row))
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_log(path: Path, upto: int) -> list[dict[str, str]]:
    """The complete rows of an existing CSV log up to episode `upto`, as the text they hold."""
    if upto == 0 or not path.exists():
        return []
    rows = []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            try:
                [float(v) for v in row.values()]
            except (TypeError, ValueError):  # a row cut short by a kill; it is redone
                continue
            if float(row["episode"]) <= upto:
                rows.append(row)
    return rows


class RunOutputs:
    """A run's CSV log, TensorBoard writer (run_dir/tb) and progress bar (a context manager).

    Args:
        run_dir: the run directory.
        fields: the CSV columns.
        episode: the episode the run starts after (its checkpoint's; 0 for a fresh run).
        episodes: the episode the run ends at (for the progress bar).
        tensorboard: also write TensorBoard scalars.
        progress: show a tqdm progress bar.
        last_good: says what survives a failed write, for the error message.
    """

    def __init__(self, run_dir: Path, fields: Sequence[str], episode: int, episodes: int,
                 tensorboard: bool, progress: bool, last_good: Callable[[], str]):
        self.path, self._last_good = run_dir / "log.csv", last_good
        with self._disk_errors():
            self.log = CsvLog(self.path, fields, episode)
        self.writer: Any = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(run_dir / "tb"), purge_step=episode + 1)
        self.bar: Any = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=episodes, initial=episode, unit="ep", dynamic_ncols=True)

    def _disk_errors(self) -> contextlib.AbstractContextManager[None]:
        return disk_errors("log", self.path, self._last_good())

    def write(self, row: Mapping[str, float]) -> None:
        """Appends one episode's row to the CSV and TensorBoard logs; advances the bar."""
        with self._disk_errors():
            self.log.write(row)
            if self.writer is not None:
                for key, value in row.items():
                    if key != "episode":
                        self.writer.add_scalar(key, value, int(row["episode"]))
        if self.bar is not None:
            recent = self.log.rows[-50:]
            mean = {key: sum(float(r[key]) for r in recent) / len(recent)
                    for key in ("return", "success")}
            self.bar.set_postfix(ret=f"{mean['return']:.0f}", success=f"{mean['success']:.2f}",
                                 ups=row["updates_per_s"])
            self.bar.update(1)

    def __enter__(self) -> RunOutputs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.log.close()
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close()
