"""Every node executable answers --help with its usage and exit 0, and starts nothing (issue 38: before,
`moma-trainer-node --help` started a 500k-step training run in ./runs/trainer and the sim ran forever)."""
import os
import subprocess

import pytest

from ros_graph import PY, fresh_domain_id

NODES = {  # module: a word its usage must hold (a ROS node's: one of its parameters, with its default)
    "moma_sim.sim_node": "max_episode_steps (default 1000)",
    "moma_agents.policy_node": "bundle (default '')",
    "moma_trainer.trainer_node": "steps (default 500000)",
    "moma_trainer.announce": "--send-weights",
    "moma_bringup.dashboard": "BUNDLE",
    "moma_bringup.stack": "up",
    "moma_bringup.pref": "--hold",
    "moma_bringup.record": "--out",
}


@pytest.mark.parametrize("module", list(NODES))
def test_every_node_executable_answers_help_and_starts_nothing(tmp_path, module):
    env = {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    r = subprocess.run([PY, "-m", module, "--help"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("usage:"), r.stdout[-2000:] + r.stderr[-2000:]
    assert NODES[module] in r.stdout and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())  # nothing written where it ran (the trainer's runs/trainer)
