"""Decentralised execution across a network: the sim and the agents in separate network namespaces
joined by a veth pair; DDS traffic has to cross it (shared-memory transport disabled)."""
import os
import subprocess
import uuid

import numpy as np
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


def test_weights_swap_reaches_agents_on_another_host_without_the_bundles_files(two_hosts, actor_and_bundle,
                                                                               second_bundle, tmp_path):
    """Issue 17's must-show: the agents run in their own network namespace and their own working directory,
    which holds only the bundle they started with; the trainer's host deletes the new bundle's files before it
    sends them, and the agents still swap: a lockstep episode then returns what an offline evaluation of the new
    bundle returns (and not what the old one returns)."""
    import json
    import shutil

    from conftest import offline_returns
    from ros_graph import PY, REPO
    sim_ns, agent_ns = two_hosts
    _, first = actor_and_bundle
    agent_host, trainer_host = tmp_path / "agent_host", tmp_path / "trainer_host"
    agent_host.mkdir()
    shutil.copytree(first, agent_host / "bundle")
    shutil.copytree(second_bundle, trainer_host / "bundle")  # the trainer's export, deleted before it is sent
    reference = tmp_path / "reference"  # the test's own copy, for the offline check; given to no node
    shutil.copytree(second_bundle, reference)
    shutil.rmtree(second_bundle)
    procs = Processes(fresh_domain_id(), tmp_path)
    procs.env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")
    procs.env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    omega, seed, steps = [0.3, 0.7], 5, 60
    try:
        procs.start("sim", sim_cmd(episodes=1, max_episode_steps=steps, seed=seed, preference=omega, paused=True),
                    prefix=["ip", "netns", "exec", sim_ns])
        for i in range(2):  # started from their own directory, with a relative bundle path
            procs.start(f"agent_{i}", ["sh", "-c", f'cd "{agent_host}" && exec "$0" "$@"',
                                       *policy_cmd("bundle", i, weights_cache=f"cache_{i}")],
                        prefix=["ip", "netns", "exec", agent_ns])
        out = tmp_path / "result.json"
        host = procs.start("trainer_host", [PY, str(REPO / "tests" / "helpers" / "netns_trainer_host.py"), "--bundle",
                                            str(trainer_host / "bundle"), "--agents", "2", "--out", str(out)],
                           prefix=["ip", "netns", "exec", sim_ns])
        assert host.wait(timeout=180) == 0, procs.log("trainer_host") + procs.log("agent_0")
        assert not (trainer_host / "bundle").exists()
        result = json.loads(out.read_text())
        np.testing.assert_allclose(result["episode"]["return"], offline_returns(reference, omega, [seed], steps)[0],
                                   rtol=0, atol=1e-9)
        assert not np.allclose(result["episode"]["return"], offline_returns(first, omega, [seed], steps)[0])
        for i in range(2):
            assert f"switched to 'weights " in procs.log(f"agent_{i}")
            # the agent host kept what it received: a restart there resumes the new weights without any file sent
            assert (agent_host / f"cache_{i}" / f"agent_{i}.safetensors").read_bytes() == \
                (reference / f"agent_{i}.safetensors").read_bytes()
        assert sorted(p.name for p in agent_host.iterdir()) == ["bundle", "cache_0", "cache_1"]
    finally:
        procs.close()
