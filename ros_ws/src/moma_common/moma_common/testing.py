"""`colcon test` entry points: every package's tests live in the repository's tests/ (beside the fixtures and
helpers the whole suite shares); a package's test/ file runs its part of them from there."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]  # ros_ws/src/moma_common/moma_common/testing.py


def run_repo_tests(*paths: str) -> None:
    """pytest on these paths of tests/, in the repository; fails the calling test when they fail."""
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *paths], cwd=REPO)
    assert result.returncode == 0, f"{' '.join(paths)}: pytest exited {result.returncode}"
