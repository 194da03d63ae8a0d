"""`colcon test` entry point of moma_bringup (moma_common.testing says why the tests live in tests/)."""
from moma_common.testing import run_repo_tests


def test_moma_bringup_suite():
    run_repo_tests("tests/ros/moma_bringup/test_user_path.py", "tests/ros/moma_bringup/test_record.py", "tests/ros/moma_bringup/test_demo.py")
