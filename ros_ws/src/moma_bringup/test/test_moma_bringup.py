"""`colcon test` entry point of moma_bringup: its tests live in the repository's tests/, beside the fixtures and
helpers they share with the rest of the suite; this runs them from there."""
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]
TESTS = ['tests/test_user_path.py', 'tests/test_record.py', 'tests/test_demo.py']


def test_moma_bringup_suite():
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *TESTS], cwd=REPO)
    assert result.returncode == 0
