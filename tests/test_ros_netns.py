"""Decentralised execution across a network: the sim and the agents in separate network namespaces
joined by a veth pair; DDS traffic has to cross it (shared-memory transport disabled)."""
import os
import subprocess
import uuid

import pytest

from ros_graph import Processes, fresh_domain_id, policy_cmd, sim_cmd


def sh(*cmd):
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    tag = uuid.uuid4().hex[:6]
    sim_ns, agent_ns = f"moma_sim_{tag}", f"moma_agt_{tag}"
    probe = sh("ip", "netns", "add", sim_ns)
    if probe.returncode != 0:
        if os.environ.get("CI") == "true":  # CI runs as root with the capability: losing it is a failure
            pytest.fail(f"ip netns refused under CI=true: {probe.stderr.strip()}")
        pytest.skip(f"ip netns refused here: {probe.stderr.strip()}")
    try:
        steps = [("ip", "netns", "add", agent_ns),
                 ("ip", "link", "add", f"vs{tag}", "netns", sim_ns, "type", "veth", "peer", "name", f"va{tag}",
                  "netns", agent_ns)]
        for ns, dev, addr in ((sim_ns, f"vs{tag}", "10.231.7.1/24"), (agent_ns, f"va{tag}", "10.231.7.2/24")):
            steps += [("ip", "-n", ns, "addr", "add", addr, "dev", dev), ("ip", "-n", ns, "link", "set", dev, "up"),
                      ("ip", "-n", ns, "link", "set", "lo", "up"),
                      ("ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)]
        for cmd in steps:
            r = sh(*cmd)
            assert r.returncode == 0, f"{' '.join(cmd)}: {r.stderr}"
        yield sim_ns, agent_ns
    finally:
        for ns in (sim_ns, agent_ns):
            sh("ip", "netns", "del", ns)


def test_episode_completes_across_network_namespaces(two_hosts, actor_and_bundle, tmp_path):
    sim_ns, agent_ns = two_hosts
    _, path = actor_and_bundle
    procs = Processes(fresh_domain_id(), tmp_path)
    procs.env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")  # discovery must reach the other host
    procs.env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"  # no shared memory: data crosses the veth
    try:
        sim = procs.start("sim", sim_cmd(episodes=1, max_episode_steps=50), prefix=["ip", "netns", "exec", sim_ns])
        for i in range(2):
            procs.start(f"agent_{i}", policy_cmd(path, i), prefix=["ip", "netns", "exec", agent_ns])
        # the sim steps only once every agent has answered: exit 0 means the episode ran over the veth
        assert sim.wait(timeout=120) == 0, procs.log("sim")
        assert "episode 0: return" in procs.log("sim") and "in 50 steps" in procs.log("sim")
    finally:
        procs.close()
