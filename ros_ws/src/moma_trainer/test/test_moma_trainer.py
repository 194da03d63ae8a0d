"""`colcon test` entry point of moma_trainer: its tests live in the repository's tests/, beside the fixtures and
helpers they share with the rest of the suite; this runs them from there."""
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[4]
TESTS = ['tests/test_ros_graph.py::test_trainer_node_exports_and_agents_hot_swap']


def test_moma_trainer_suite():
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *TESTS], cwd=REPO)
    assert result.returncode == 0
