"""Flush-to-zero of subnormal floats, for the calling thread and the threads an update uses.

The CPU's flush mode is a per-thread register, and `torch.set_flush_denormal` sets the calling
thread's only: the threads of torch's inter-op pool (where `agent.update` forks the actor's
half) and a learner's worker threads keep theirs. Set the mode here; a worker calls `match()`
before its share of an update, so every thread of an update rounds the same way and a forked
update gives the serial one's bits (`tests/test_agent.py`).
"""

import torch

_mode = {"on": False}


def set_flush_denormal(on: bool) -> None:
    """Turns flushing on or off for this thread and, from their next `match()`, the workers."""
    torch.set_flush_denormal(on)
    _mode["on"] = on


def enabled() -> bool:
    """Whether `set_flush_denormal` last turned flushing on."""
    return _mode["on"]


@torch.jit.ignore  # no `from __future__ import annotations` here: TorchScript reads `None`
def match() -> None:
    """Gives the calling (worker) thread the mode last set by `set_flush_denormal`; TorchScript
    calls it back in Python."""
    torch.set_flush_denormal(_mode["on"])
