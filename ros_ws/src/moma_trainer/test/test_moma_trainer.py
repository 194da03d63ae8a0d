"""`colcon test` entry point of moma_trainer (moma_common.testing says why the tests live in tests/)."""
from moma_common.testing import run_repo_tests


def test_moma_trainer_suite():
    run_repo_tests("tests/ros/moma_sim/test_ros_graph.py::test_trainer_node_exports_and_agents_hot_swap")
