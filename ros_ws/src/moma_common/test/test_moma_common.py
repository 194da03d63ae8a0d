"""`colcon test` entry point of moma_common (moma_common.testing says why the tests live in tests/)."""
from moma_common.testing import run_repo_tests


def test_moma_common_suite():
    run_repo_tests("tests/ros/moma_common/test_ros_names.py", "tests/ros/moma_common/test_ros_diagnostics.py")
