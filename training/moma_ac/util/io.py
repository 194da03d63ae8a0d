"""Atomic file and directory writes: a kill mid-write never leaves a half-written file in place, and a failed
write (a full disk: ENOSPC) is a MomaError naming the path and the errno, never a traceback."""
from __future__ import annotations

import errno as errnos
import glob
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

from moma_ac.util.errors import MomaError


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=p, prefix=".write-probe-", delete=True)
        probe.close()
    except OSError as e:
        raise MomaError(f"output directory {str(p)!r} is not writable: {e.strerror or e}") from None
    return p


def write_error(path: str | os.PathLike, e: OSError) -> MomaError:
    """The one-line error of a failed write: the path, the system's reason and the errno's name (ENOSPC...)."""
    name = errnos.errorcode.get(e.errno, str(e.errno)) if e.errno is not None else "no errno"
    return MomaError(f"cannot write {str(path)!r}: {e.strerror or e} ({name})")


def fsync_dir(path: str | os.PathLike) -> None:
    """Make the directory's entries (a rename into it, a new file) durable: without it a power loss can undo a
    rename that a kill could not."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def file_sha256(path: str | os.PathLike) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the file a normal file's mode
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException as e:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise write_error(path, e) from None
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def remove_temp_leftovers(directory: str | os.PathLike) -> list[Path]:
    """Delete the `.<name>.<random>.tmp` files and directories that atomic_write_bytes and new_temp_dir leave
    when the writer is killed (SIGKILL, power loss) before its rename. Never the only copy of anything: the
    final path is only ever replaced by a rename. Returns what was removed."""
    removed = []
    for p in Path(directory).glob(".*.tmp"):
        shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def new_temp_dir(final: Path) -> Path:
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".tmp"))
        tmp.chmod(0o777 & ~_umask())  # mkdtemp makes 0700
    except OSError as e:
        raise write_error(final.parent, e) from None
    return tmp


def aside_dir(final: Path) -> Path:
    """The fixed `.<name>.old` where versions before kept the previous `final` during replace_dir (read back by
    checkpoint recovery only; replace_dir never writes nor deletes it)."""
    return final.with_name(f".{final.name}.old")


def aside_dirs(final: Path) -> list[Path]:
    """The copies of `final` moved aside by a replace_dir a kill stopped: its own `.<name>.<random>.old`
    (newest first), then a previous version's `.<name>.old`."""
    mine = sorted((p for p in final.parent.glob(f".{glob.escape(final.name)}.*.old") if p.is_dir() and not p.is_symlink()),
                  key=lambda p: p.stat().st_mtime, reverse=True)
    legacy = aside_dir(final)
    return mine + ([legacy] if legacy.is_dir() and not legacy.is_symlink() else [])


def replace_dir(tmp: Path, final: Path, on_step: Callable[[str], None] | None = None) -> None:
    """Move a fully written temp directory into place. The old one is moved aside first, to a fresh
    `.<name>.<random>.old` made in this call (never an existing directory), then deleted, so at every moment one
    complete copy is in place or aside: a reader that finds no `final` finds the previous one aside
    (aside_dirs, moma_ac.core.checkpoint.recover). It deletes only that aside copy. on_step(name) after each
    step: "final->old", "tmp->final", "old removed" (fault-injection tests kill the process there)."""
    step = on_step or (lambda name: None)
    old = None
    try:
        if final.exists():
            old = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".old"))
            os.replace(final, old)  # onto the empty directory just made: nothing else is ever replaced
            step("final->old")
        os.replace(tmp, final)
        fsync_dir(final.parent)
        step("tmp->final")
    except OSError as e:
        if old is not None:  # put the previous copy back (or drop the empty directory made for it)
            try:
                os.replace(old, final) if not final.exists() else old.rmdir()
            except OSError:
                pass
        raise write_error(final, e) from None
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    step("old removed")
