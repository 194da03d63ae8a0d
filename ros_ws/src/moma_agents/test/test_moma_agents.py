"""`colcon test` entry point of moma_agents (moma_common.testing says why the tests live in tests/)."""
from moma_common.testing import run_repo_tests


def test_moma_agents_suite():
    run_repo_tests("tests/ros/moma_agents/test_robustness.py", "tests/deploy/test_joint_state.py", "tests/core/test_onnx.py")
