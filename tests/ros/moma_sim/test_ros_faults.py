"""Realtime mode, and dead / restarted policy nodes (real processes, own ROS_DOMAIN_ID each)."""
import os
import signal
import time

import pytest

from moma_ac.deploy.joint_state import preference_key

from ros_graph import policy_cmd, sim_cmd




@pytest.fixture
def hopper_bundle(tmp_path):
    import torch
    from moma_ac.deploy import bundle
    from moma_ac.core import testbed
    from moma_ac.core.networks import MultiHeadActor
    torch.manual_seed(0)
    s = testbed.task_spec("Hopper-3x1")
    return bundle.export(MultiHeadActor(s.obs_dim, s.act_dims, s.n_objectives, (64, 64)), s, tmp_path / "hopper",
                         algorithm="moma-td3", steps=0, seed=0)


def test_realtime_mode_runs_at_control_rate_with_held_actions(ros3, hopper_bundle):
    procs, lis = ros3
    for i in range(3):
        procs.start(f"agent_{i}", policy_cmd(hopper_bundle, i))
    procs.start("sim", sim_cmd(task="Hopper-3x1", mode="realtime", episodes=0, max_episode_steps=125))
    # realtime does not wait for agents: once they answer, an episode runs with no action older than
    # action_timeout (early episodes may have misses while the agents start)
    lis.wait_for(lambda: any(e["deadline_misses"] == [0, 0, 0] for e in lis.episodes), 90,
                 "a realtime episode with every agent answering")
    good = next(e for e in lis.episodes if e["deadline_misses"] == [0, 0, 0])
    assert good["mode"] == "realtime" and (good["steps"] == 125 or good["terminated"])
    lis.wait_for(lambda: "step_rate" in lis.diag.get("sim", {}), 10, "sim diagnostics")

def test_killed_agent_gets_zero_torque_then_rejoins_with_current_omega(ros3, hopper_bundle):
    procs, lis = ros3
    procs.start("sim", sim_cmd(task="Hopper-3x1", episodes=0, max_episode_steps=100000, action_timeout=0.2))
    for i in range(3):
        procs.start(f"agent_{i}", policy_cmd(hopper_bundle, i))
    lis.wait_for(lambda: len(lis.actions[1]) > 30, 60, "agent 1 answering")
    lis.publish_preference([0.3, 0.7])
    lis.wait_for(lambda: bool(lis.actions[1]) and lis.actions[1][-1][1] == preference_key([0.3, 0.7]), 10,
                 "agent 1 on the new omega")
    os.kill(procs.procs["agent_1"].pid, signal.SIGKILL)
    procs.procs["agent_1"].wait(timeout=5)
    lis.wait_for(lambda: int(lis.diag.get("sim/agent_1", {}).get("deadline_misses", 0)) >= 3, 20,
                 "the sim stepping on with zero torque for agent 1 (deadline misses)")
    steps_then = int(lis.diag["sim"]["steps"])
    n_before = len(lis.actions[1])
    t0 = time.monotonic()
    procs.start("agent_1_restarted", policy_cmd(hopper_bundle, 1, initial_preference=[1.0, 0.0]))
    lis.wait_for(lambda: len(lis.actions[1]) > n_before + 5, 60, "the restarted agent 1 answering")
    rejoin_s = time.monotonic() - t0
    # the owner (the sim) republishes omega latched: the restarted process gets (0.3, 0.7), not its own
    # initial_preference (1, 0), without anyone publishing it again (its very first answers may precede that
    # delivery; the sim re-asks such steps until the agent acts with the owner's omega)
    lis.wait_for(lambda: lis.actions[1][-1][1] == preference_key([0.3, 0.7]), 10,
                 "the restarted agent on the latched omega")
    assert int(lis.diag["sim"]["steps"]) >= steps_then
    print(f"restarted agent answered {rejoin_s:.2f}s after its process started")
    assert procs.procs["sim"].poll() is None and procs.procs["agent_0"].poll() is None
