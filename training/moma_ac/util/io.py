"""Atomic file and directory writes: a kill mid-write never leaves a half-written file in place."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the file a normal file's mode
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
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
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".tmp"))
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes 0700
    return tmp


def replace_dir(tmp: Path, final: Path) -> None:
    """Move a fully written temp directory into place. The old one is moved aside first, then deleted."""
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
