"""Flush-to-zero of subnormal floats, for the calling thread and the threads an update uses.

The CPU's flush mode is a per-thread register, and `torch.set_flush_denormal` sets the calling
thread's only: the threads of torch's inter-op pool (where `agent.update` forks the actor's
half) keep theirs. Set the mode here; a worker calls `match(threads)` before its share of an
update, so every thread of an update rounds the same way and a forked update gives the serial
one's bits (`tests/test_agent.py`).

`match` also gives the worker the caller's intra-op thread count. OpenMP keeps that count per
thread, so a pool thread started while torch ran 2 threads kept running its ops on 2 after
training set 1; its OpenMP helpers, started before flushing was turned on, then summed
unflushed, and a forked update differed from a serial one (found by the test above, run after
other tests had forked). At one intra-op thread, as training runs by default, no helper thread
takes part. With more, helper threads keep the flush mode they started with, forked or not:
bit-for-bit claims hold at one thread.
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


@torch.jit.ignore  # no `from __future__ import annotations` here: TorchScript reads the types
def match(threads: int) -> None:
    """Gives the calling (worker) thread the mode last set by `set_flush_denormal` and the
    caller's intra-op thread count `threads`; TorchScript calls it back in Python."""
    torch.set_flush_denormal(_mode["on"])
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
