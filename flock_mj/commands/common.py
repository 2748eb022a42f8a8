"""What the commands share: their parser, and the checks that run before any episode.

Every check raises a `FlockError` (bad input) or an `EnvironmentFault` (a directory the disk
will not let us write, a missing extra), which the dispatcher (`flock_mj.commands.run`) prints
as one line and turns into exit status 1.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from flock_mj.config import check_int
from flock_mj.errors import ConfigError, EnvironmentFault, FlockError

PROG = "flock-mj"
"""The console command; `python -m flock_mj` is the same."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The description as written (its examples), and each flag's default after its help
    unless the help already tells it or there is none (None, False)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or action.required \
                or "default" in text:
            return text
        return f"{text} (default: %(default)s)"


def command_parser(name: str, doc: str | None, usage: str | None = None
                   ) -> argparse.ArgumentParser:
    """The parser of `flock-mj <name>`: `doc` (the command module's docstring) as the
    description; no abbreviated flags, so that each flag has one spelling."""
    return argparse.ArgumentParser(prog=f"{PROG} {name}", description=doc, usage=usage,
                                   formatter_class=HelpFormatter, allow_abbrev=False)


def _writable_dir(directory: Path, flag: str, value: str | Path) -> None:
    """Creates `directory` (and its parents) if missing and checks a file can be made in it.

    Raises:
        ConfigError: a path component is a file.
        EnvironmentFault: the directory cannot be created or written (permissions, a full or
            read-only disk).
    """
    for above in (directory, *directory.parents):
        if above.exists():
            if not above.is_dir():
                raise ConfigError(f"{flag} {value}: {above} is a file, not a directory")
            break
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".flock-mj-check-"):
            pass
    except OSError as e:
        reason = e.strerror or type(e).__name__
        where = f" ({e.filename})" if e.filename else ""
        raise EnvironmentFault(f"{flag} {value}: cannot write into directory {directory}: "
                               f"{reason}{where}") from e


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """`path` as a directory that exists (created if needed) and can be written into.

    Raises:
        ConfigError: `path` or a directory above it is a file.
        EnvironmentFault: the directory cannot be created or written.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{flag} {path}: exists and is not a directory")
    _writable_dir(out, flag, path)
    return out


def check_out_files(files: Sequence[str | Path], flag: str = "--out") -> None:
    """Each of `files` can be written: its directory exists (created if needed) and is
    writable, and the file itself is not a directory or a read-only file.

    Raises:
        ConfigError: a file is a directory or read-only, or a directory above it is a file.
        EnvironmentFault: its directory cannot be created or written.
    """
    for file in map(Path, files):
        if file.is_dir():
            raise ConfigError(f"{flag}: {file} is a directory")
        _writable_dir(file.parent, flag, file)
        if file.exists() and not os.access(file, os.W_OK):
            raise ConfigError(f"{flag}: {file} exists and is not writable")


def check_evaluation(policies: Sequence[str], sizes: Sequence[int],
                     protocols: Sequence[str] | None, episodes: int, task_name: str,
                     seed_start: int, workers: int) -> None:
    """Every (policy, flock size, protocol) cell that `cells.evaluate_policies` would run can run:
    each policy loads, and the task of each cell builds (with its first city).

    Raises:
        ConfigError, CheckpointError: naming the bad policy, size, protocol, task or count.
        EnvironmentFault: a policy needs an extra that is not installed.
    """
    from flock_mj.env import suite
    from flock_mj.evaluation.cells import evaluation_jobs

    check_int("evaluate", "workers", workers, 1)
    check_int("evaluate", "seed_start", seed_start, 0)
    if not policies:
        raise ConfigError("no policies given")
    built: list[tuple[str, dict[str, object]]] = []
    for policy in policies:
        try:
            jobs, _ = evaluation_jobs(policy, sizes, protocols, episodes, task_name, seed_start)
        except ImportError as e:  # an adapter's extra (an .onnx policy needs onnxruntime)
            raise EnvironmentFault(f"policy {policy!r}: {e}") from e
        for _, name, task, _ in jobs:
            if (name, task) in built:
                continue
            try:
                suite.load(name, {**task, "random": seed_start})
            except FlockError as e:
                raise ConfigError(f"policy {policy!r} at {task.get('num_uavs')} UAVs, "
                                  f"protocol {task.get('protocol')}: {e}") from e
            built.append((name, task))


TASK_NAMES = ("navigate", "navigate_open")
"""`flock_mj.env.suite.ALL_TASKS`, spelled out so that render and demo parse their flags before
MuJoCo loads (they choose the GL backend first); tests/test_commands.py checks the two agree."""
POLICY_NAMES = ("greedy", "random", "classic", "classic_scaled", "orca",
                "classic_scaled_barrier", "orca_barrier", "protocol1", "protocol2", "swarm",
                "swarm_v1", "swarm_v1_safe", "protocol1_safe", "swarm_v1_barrier",
                "swarm_unshielded")
"""`flock_mj.policies.NAMES`, spelled out for the same reason; checked the same way."""
PROTOCOL_NAMES = ("I", "II")
"""`flock_mj.env.task.PROTOCOLS`, likewise."""
