"""Child processes that cannot outlive the process that started them (Linux: PR_SET_PDEATHSIG).

One preexec_fn for the stack's nodes (SIGINT: they stop cleanly) and the test suite's background jobs
(SIGKILL, at nice 19). The C library is loaded before the fork: a multi-threaded parent's child must not dlopen.
"""
from __future__ import annotations

import ctypes
import functools
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _in_child(parent: int, libc, sig: int, niceness: int) -> None:
    if niceness:
        os.nice(niceness)
    libc.prctl(PR_SET_PDEATHSIG, sig)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def dies_with_this_process(sig: int = signal.SIGKILL, niceness: int = 0):
    """preexec_fn for subprocess.Popen: the child gets `sig` when this process dies, however it dies (SIGKILL,
    the OOM killer), and runs at `niceness`. None where there is nothing to do (not Linux, niceness 0)."""
    if not sys.platform.startswith("linux"):
        return functools.partial(os.nice, niceness) if niceness else None
    return functools.partial(_in_child, os.getpid(), ctypes.CDLL(None, use_errno=True), int(sig), niceness)
