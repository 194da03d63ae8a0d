"""Reading what another party may have written (bundle files, key files) with a bound and a fence: a file is read
only when it is a regular file inside its directory and no larger than a cap, checked before a byte is read, so
a symlink to a huge file, a FIFO or a device, or a name like `../x` fails with one MomaError instead of stalling
or growing the reader."""
from __future__ import annotations

import os
import stat
from pathlib import Path

from moma_ac.util.errors import MomaError


class FileRefused(MomaError):
    pass


def plain_name(name, what: str) -> str:
    """`name` if it is a plain file name (no directory part, not `.`/`..`, no NUL), else FileRefused."""
    if not isinstance(name, str) or name in ("", ".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise FileRefused(f"{what}: {name!r} is not a plain file name inside the bundle directory")
    return name


def confined_path(directory: str | Path, name: str, what: str) -> Path:
    """directory/name resolved, refused unless it stays inside the resolved directory (a symbolic link is followed
    only when it points inside it: a bundle may link one of its files to another, never out)."""
    root = Path(directory).resolve()
    path = root / plain_name(name, what)
    target = path.resolve()
    if target != root and root not in target.parents:
        raise FileRefused(f"{what}: {name!r} is a symbolic link out of the bundle directory (to {str(target)!r})")
    return target


def read_bounded(path: str | Path, max_bytes: int, what: str, *, private: bool = False) -> bytes:
    """The bytes of the regular file at `path`, refused (FileRefused) when it is not one, when it is larger than
    `max_bytes` (checked on the open descriptor before reading, and again while reading: it may grow), or, with
    `private`, when its group or others may read or write it (a key file must be mode 0600 or stricter)."""
    try:
        # O_NONBLOCK: opening a FIFO returns at once (fstat then refuses it) instead of waiting for a writer
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FileRefused(f"{what}: {str(path)!r} does not exist") from None
    except OSError as e:
        raise FileRefused(f"{what}: cannot open {str(path)!r} ({e.strerror})") from None
    with os.fdopen(fd, "rb", buffering=0) as f:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(f"{what}: {str(path)!r} is not a regular file")
        if private and st.st_mode & 0o077:
            raise FileRefused(f"{what}: {str(path)!r} has mode {stat.S_IMODE(st.st_mode):04o}: a key file must be "
                              f"readable by its owner only (chmod 600)")
        if st.st_size > max_bytes:
            raise FileRefused(f"{what}: {str(path)!r} is {st.st_size} bytes, more than the cap of {max_bytes}")
        chunks, total = [], 0
        while chunk := f.read(min(1 << 20, max_bytes + 1 - total)):
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise FileRefused(f"{what}: {str(path)!r} grew past the cap of {max_bytes} bytes while read")
        return b"".join(chunks)
