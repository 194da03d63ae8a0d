"""One writer per run directory: a trainer, a sweep's run or a capsule unpack claims the directory first, so a
second sweep over the same --out, or a `moma-train --resume` beside a running sweep, is refused with a clear
message instead of two processes writing one run's checkpoint and metrics.

The claim is an flock on RUN/.run.lock: the kernel drops it when its holder exits, however it exits (SIGKILL,
power loss), so a killed run never leaves a stale lock behind. The file itself stays (removing it would race
with the next claimant) and records the last holder, which the refusal names."""
from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
import warnings
from pathlib import Path

from moma_ac.util.errors import MomaError

LOCK_FILE = ".run.lock"

# lock file -> [fd, claims]: one process may claim its run more than once (a sweep job, then its Trainer)
_held: dict[str, list[int]] = {}


class RunInUse(MomaError):
    """The run directory is claimed by another process."""


def _holder(fd: int) -> str:
    try:
        h = json.loads(os.pread(fd, 4096, 0) or b"{}")
        return f"pid {h['pid']} on {h['host']}, since {h['since']}"
    except (OSError, ValueError, KeyError, TypeError):  # written by nobody yet, or being written right now
        return "a process that has not said which"


class RunLock:
    """An exclusive claim on one run directory, for as long as it is held (`with RunLock(dir):` or
    acquire()/release()). Re-entrant within a process; exclusive between processes."""

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / LOCK_FILE
        self._key: str | None = None  # the resolved lock file while held (a later chdir cannot change it)

    @property
    def held(self) -> bool:
        return self._key is not None

    def acquire(self) -> "RunLock":
        if self.held:
            return self
        key = str(self.path.resolve())
        if key not in _held:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _holder(fd)
                os.close(fd)
                raise RunInUse(f"run directory {str(self.path.parent)!r} is in use by another process ({holder}): "
                               "two trainers must not write one run; wait for it to finish, stop it, or choose "
                               "another --out") from None
            except OSError as e:  # a filesystem without flock (some network mounts): run, but say so
                if e.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                    os.close(fd)
                    raise
                warnings.warn(f"{self.path}: cannot lock ({e.strerror}); nothing stops a second trainer "
                              "writing this run", stacklevel=2)
            me = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
            _held[key] = [fd, 0]
        _held[key][1] += 1
        self._key = key
        return self

    def release(self) -> None:
        if not self.held:
            return
        key, self._key = self._key, None
        _held[key][1] -= 1
        if _held[key][1] == 0:
            os.close(_held.pop(key)[0])  # closing the last descriptor drops the flock

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
