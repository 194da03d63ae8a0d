"""`colcon test` entry point of moma_sim (moma_common.testing says why the tests live in tests/)."""
from moma_common.testing import run_repo_tests


def test_moma_sim_suite():
    run_repo_tests("tests/ros/moma_sim/test_ros_graph.py", "tests/ros/moma_sim/test_ros_visuals.py", "tests/ros/moma_sim/test_ros_faults.py")
