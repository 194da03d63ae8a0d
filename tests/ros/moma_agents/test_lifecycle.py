"""Managed policy nodes (issue 17 section 3): every lifecycle transition, through the standard lifecycle_msgs
services (what `ros2 lifecycle set` calls); configure with a bad bundle fails and leaves nothing to activate;
moma-stack configures and activates the agents it starts and stops when one fails."""
import os
import re
import shutil
import subprocess

import pytest

from conftest import BIN
from ros_graph import policy_cmd, sim_cmd

AGENT = "/moma/agent_1_policy"


def observation_readers(lis, agent: int) -> set[str]:
    return {i.node_name for i in lis.node.get_subscriptions_info_by_topic(f"/moma/agent_{agent}/observation")}


def sim_steps(lis) -> int:
    return int(lis.diag.get("sim", {}).get("steps", 0))


def misses(lis, agent: int) -> int:
    return int(lis.diag.get(f"sim/agent_{agent}", {}).get("deadline_misses", 0))


def answers_stop(lis, agent: int) -> None:
    """No answer of `agent` while the sim steps on (an answer already in flight may land first)."""
    s = sim_steps(lis)
    lis.wait_for(lambda: sim_steps(lis) >= s + 5, 30, "the sim stepping on")
    n, s = len(lis.actions[agent]), sim_steps(lis)
    m = misses(lis, agent)
    lis.wait_for(lambda: sim_steps(lis) >= s + 10, 30, "ten more steps")
    assert len(lis.actions[agent]) == n
    assert misses(lis, agent) >= m + 5  # the sim's missing-answer rule: zero torque after action_timeout, counted


def answers_flow(lis, agent: int) -> None:
    n = len(lis.actions[agent])
    lis.wait_for(lambda: len(lis.actions[agent]) >= n + 10, 30, f"agent {agent} answering")


@pytest.fixture
def graph_with_a_managed_agent(ros, actor_and_bundle):
    """A lockstep sim (0.1 s action timeout), agent 0 plain (autostart), agent 1 managed (autostart false)."""
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(max_episode_steps=100000, action_timeout=0.1))
    lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim")
    procs.start("agent_0", policy_cmd(path, 0))
    return procs, lis, path


def test_every_lifecycle_transition_of_a_policy_node(graph_with_a_managed_agent, actor_and_bundle):
    procs, lis, path = graph_with_a_managed_agent
    agent = procs.start("agent_1", policy_cmd(path, 1, autostart=False))
    assert lis.lifecycle_state(AGENT) == "unconfigured"
    lis.wait_for(lambda: lis.diag.get("agent_1_policy", {}).get("lifecycle") == "unconfigured", 30, "its diagnostics")
    assert lis.levels["agent_1_policy"] == 1  # WARN: no policy loaded
    assert "agent_1_policy" not in observation_readers(lis, 1)
    # a transition the state does not have is refused, counted, and the node keeps running (rclpy's own
    # handler raises and kills the node)
    assert not lis.change_state(AGENT, "activate")
    assert lis.lifecycle_state(AGENT) == "unconfigured" and agent.poll() is None
    lis.wait_for(lambda: lis.diag.get("agent_1_policy", {}).get("rejected_transitions") == "1", 10, "the refusal counted")

    assert lis.change_state(AGENT, "configure")  # load and verify; subscribed, not answering
    assert lis.lifecycle_state(AGENT) == "inactive"
    lis.wait_for(lambda: "agent_1_policy" in observation_readers(lis, 1), 20, "its observation subscription")
    # the sim re-sends the first observation until every agent has answered once: it arrives, unanswered
    lis.wait_for(lambda: int(lis.diag["agent_1_policy"].get("unanswered_inactive", 0)) >= 3, 20, "unanswered counted")
    assert not lis.actions[1] and sim_steps(lis) == 0

    assert lis.change_state(AGENT, "activate")
    assert lis.lifecycle_state(AGENT) == "active"
    answers_flow(lis, 1)
    assert lis.change_state(AGENT, "deactivate")
    assert lis.lifecycle_state(AGENT) == "inactive"
    answers_stop(lis, 1)
    assert lis.change_state(AGENT, "activate")  # again, with the policy configure loaded
    answers_flow(lis, 1)

    assert lis.change_state(AGENT, "deactivate") and lis.change_state(AGENT, "cleanup")
    assert lis.lifecycle_state(AGENT) == "unconfigured"
    lis.wait_for(lambda: "agent_1_policy" not in observation_readers(lis, 1), 20, "its subscription gone")
    lis.wait_for(lambda: lis.diag["agent_1_policy"].get("lifecycle") == "unconfigured" and
                 "bundle" not in lis.diag["agent_1_policy"], 10, "diagnostics without a policy")
    assert lis.change_state(AGENT, "configure")
    assert lis.change_state(AGENT, "shutdown")  # from inactive: finalized, and the process exits by itself
    assert agent.wait(timeout=20) == 0
    assert "shut down: exiting" in procs.log("agent_1")


def corrupt(bundle, tmp_path, agent: int):
    """A copy of `bundle` whose agent file no longer matches its manifest's sha256; returns (copy, good file)."""
    bad = tmp_path / "bad_bundle"
    shutil.copytree(bundle, bad)
    f = bad / f"agent_{agent}.safetensors"
    good = f.read_bytes()
    f.write_bytes(good[:-8] + bytes(8))
    return bad, f, good


def test_configure_with_a_bad_bundle_fails_and_the_node_cannot_be_activated(graph_with_a_managed_agent, tmp_path):
    procs, lis, path = graph_with_a_managed_agent
    bad, f, good = corrupt(path, tmp_path, 1)
    agent = procs.start("agent_1", policy_cmd(bad, 1, autostart=False))
    assert not lis.change_state(AGENT, "configure")
    assert lis.lifecycle_state(AGENT) == "unconfigured"
    lis.wait_for(lambda: lis.diag.get("agent_1_policy", {}).get("failed_configures") == "1", 20, "the failure counted")
    assert lis.levels["agent_1_policy"] == 2  # ERROR, with the reason
    assert "sha256" in procs.log("agent_1") and "configure failed" in procs.log("agent_1")
    assert not lis.change_state(AGENT, "activate")  # nothing loaded: no activate
    assert lis.lifecycle_state(AGENT) == "unconfigured"
    assert not lis.actions[1] and sim_steps(lis) == 0 and agent.poll() is None  # the sim waits for its first answer
    f.write_bytes(good)  # the file fixed in place: configure reads it again
    assert lis.change_state(AGENT, "configure") and lis.change_state(AGENT, "activate")
    answers_flow(lis, 1)


def test_moma_stack_activates_its_agents_and_stops_when_one_fails_to_configure(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    stack = procs.start("stack", [str(BIN / "moma-stack"), "up", str(path), "--max-episode-steps", "100000"])
    lis.wait_for(lambda: "configured and active" in procs.log("stack"), 90, "the stack's bring-up")
    assert [lis.lifecycle_state(f"/moma/agent_{i}_policy") for i in range(2)] == ["active", "active"]
    answers_flow(lis, 0)
    procs.close()
    assert stack.returncode == 130 and procs.log("stack").count("shut down: exiting") == 2

    bad, _, _ = corrupt(path, tmp_path, 1)
    r = subprocess.run([str(BIN / "moma-stack"), "up", str(bad)], env=procs.env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 11, r.stdout + r.stderr  # 10 + the agent's index
    assert "[stack] agent_1_policy: configure failed (its log says why); stopping the stack" in r.stdout
    assert re.search(r"\[agent_1\] .*configure failed: agent 1: .*sha256", r.stdout)
    for pid in re.findall(r"started \w+ \(pid (\d+)\)", r.stdout):  # every node it started is gone
        assert not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z"
