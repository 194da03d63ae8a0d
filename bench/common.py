"""Shared bench plumbing: locating the reference scripts and running them side by side."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED_BENCH = Path(os.environ.get("MOMA_SHARED_BENCH", REPO.parent / "shared" / "bench"))

SHAPES = {  # task -> (agents, padded obs, act per agent, objectives)
    "HalfCheetah-2x3": (2, 12, 3, 2),
    "HalfCheetah-6x1": (6, 9, 1, 2),
}


def reference(script: str, *args) -> dict[str, float]:
    path = SHARED_BENCH / script
    if not path.is_file():
        sys.exit(f"reference script {path} not found (set MOMA_SHARED_BENCH)")
    out = subprocess.run([sys.executable, str(path), *map(str, args)], capture_output=True, text=True, check=True).stdout
    return {k: float(v) for k, v in re.findall(r"(\w+)=([0-9.eE+-]+)", out)}


def proc_stat(pid: int | str) -> list[str]:
    """Fields of /proc/<pid>/stat after the command name (index 1 = parent pid, 11/12 = utime/stime ticks)."""
    text = open(f"/proc/{pid}/stat").read()
    return text[text.rindex(")") + 2:].split()


def cpu_seconds(stat: list[str]) -> float:
    """User + system CPU seconds of a process from its proc_stat fields."""
    return (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
