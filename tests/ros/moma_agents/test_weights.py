"""Weights over the graph (issue 17): `moma-announce --send-weights` sends each agent its own manifest + safetensors
on agent_<i>/policy_weights; the node verifies them like a bundle's files, switches between two steps, refuses
bad ones (counted, old weights kept), never sees another agent's, and resumes them from its cache on restart."""
import hashlib
import io
import json
import os
import signal
import subprocess

import numpy as np
import torch

from conftest import BIN, offline_returns
from ros_graph import policy_cmd, sim_cmd


def test_weights_over_the_graph_swap_each_agent_to_its_own(ros, actor_and_bundle, second_bundle, tmp_path):
    procs, lis = ros
    _, first = actor_and_bundle
    cache = tmp_path / "cache_0"
    procs.start("agent_0", policy_cmd(first, 0, weights_cache=str(cache)))
    procs.start("agent_1", policy_cmd(first, 1))
    bundle_of = lambda i: lis.diag.get(f"agent_{i}_policy", {}).get("bundle", "")
    lis.wait_for(lambda: bundle_of(0) and bundle_of(1), 60, "both agents up")
    r = subprocess.run([str(BIN / "moma-announce"), str(second_bundle), "--send-weights", "--wait", "30"], env=procs.env,
                       capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    manifest = json.loads((second_bundle / "manifest.json").read_text())
    for i in range(2):
        sha = manifest["agents"][i]["sha256"]
        lis.wait_for(lambda: bundle_of(i).startswith(f"weights {sha[:12]} from "), 20, f"agent {i} on its new weights")
    # each agent subscribes to its own weights topic only: agent 0's file never reaches agent 1
    for i in range(2):
        subs = {t for t, _ in lis.node.get_subscriber_names_and_types_by_node(f"agent_{i}_policy", "/moma")}
        assert {t for t in subs if t.endswith("/policy_weights")} == {f"/moma/agent_{i}/policy_weights"}
    # they act as the second bundle does: a lockstep episode returns what offline evaluation of it returns
    omega, seed, steps = [0.6, 0.4], 4, 60
    # started paused: the agents are up, and a 60-step episode would be over before the listener matched the sim
    procs.start("sim", sim_cmd(seed=seed, episodes=1, max_episode_steps=steps, preference=omega, paused=True))
    lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim's episode topic")
    from std_srvs.srv import SetBool
    assert lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=False)).success
    lis.wait_for(lambda: len(lis.episodes) == 1, 60, "the episode on the new weights")
    np.testing.assert_allclose(lis.episodes[0]["return"], offline_returns(second_bundle, omega, [seed], steps)[0],
                               rtol=0, atol=1e-9)
    assert not np.allclose(lis.episodes[0]["return"], offline_returns(first, omega, [seed], steps)[0])
    # a restarted agent 0 resumes the weights it received last, from its cache
    os.kill(procs.procs["agent_0"].pid, signal.SIGKILL)
    procs.procs["agent_0"].wait(timeout=10)
    lis.diag.pop("agent_0_policy", None)
    procs.start("agent_0_restarted", policy_cmd(first, 0, weights_cache=str(cache)))
    lis.wait_for(lambda: bundle_of(0) == str(cache), 60, "the restarted agent on its cached weights")
    assert "resuming the weights received last" in procs.log("agent_0_restarted")


def test_bad_weights_are_refused_counted_and_the_old_ones_keep_running(ros, actor_and_bundle, second_bundle):
    from moma_interfaces.msg import PolicyWeights
    procs, lis = ros
    _, first = actor_and_bundle
    procs.start("agent_0", policy_cmd(first, 0))
    lis.wait_for(lambda: "agent_0_policy" in lis.diag, 60, "agent 0 up")
    pub = lis.node.create_publisher(PolicyWeights, "/moma/agent_0/policy_weights", lis.graph.LATCHED)
    manifest = (second_bundle / "manifest.json").read_text()
    data = (second_bundle / "agent_0.safetensors").read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    wrong_task = json.dumps({**json.loads(manifest), "task_id": "Hopper-3x1"})
    # a pickle (torch.save of the state dict) that the manifest names with its own sha256: only the format is wrong
    buf = io.BytesIO()
    torch.save({"trunk.0.weight": torch.zeros(2, 2)}, buf)
    pickled = buf.getvalue()
    m = json.loads(manifest)
    m["agents"][0]["sha256"] = hashlib.sha256(pickled).hexdigest()
    pickle_manifest = json.dumps(m)
    other_version = json.dumps({**json.loads(manifest), "format_version": 99})
    bads = [dict(sha256=sha, safetensors=data[:-7]),                     # truncated file
            dict(sha256="0" * 64, safetensors=data),                     # sha256 not the manifest's
            dict(sha256=sha, safetensors=data, agent=1),                 # another agent's weights on this topic
            dict(sha256=sha, safetensors=data, manifest_json=wrong_task),
            dict(sha256=sha, safetensors=data, manifest_json=other_version),
            dict(sha256=sha, safetensors=b"not safetensors"),
            dict(sha256=m["agents"][0]["sha256"], safetensors=pickled, manifest_json=pickle_manifest)]
    lis.wait_for(lambda: pub.get_subscription_count() >= 1, 30, "agent 0's weights subscription")
    for k, bad in enumerate(bads, start=1):  # one at a time: latched depth 1
        fields = {"source": "test", "agent": 0, "manifest_json": manifest, **bad}
        pub.publish(PolicyWeights(**fields))
        lis.wait_for(lambda: lis.diag.get("agent_0_policy", {}).get("rejected_weights") == str(k), 20,
                     f"refusal {k} counted")
        assert lis.diag["agent_0_policy"]["bundle"] == str(first)
    log = procs.log("agent_0")
    for needle in ("sha256 does not match", "the message's sha256 differs", "weights for agent 1",
                   "is for task 'Hopper-3x1'", "format_version 99", "not a valid safetensors file"):
        assert needle in log, needle


def test_trainer_node_sends_each_exported_bundle_as_weights(ros, actor_and_bundle, tmp_path):
    from ros_graph import PY
    procs, lis = ros
    _, path = actor_and_bundle
    # an agent "on another host": it cannot use the announced path (its policy_bundle topic is remapped away)
    procs.start("agent_1", policy_cmd(path, 1) + ["-r", "/moma/policy_bundle:=/elsewhere"])
    lis.wait_for(lambda: "agent_1_policy" in lis.diag, 60, "agent 1 up")
    out = tmp_path / "trainer_run"
    trainer = procs.start("trainer", [PY, "-m", "moma_trainer.trainer_node", "--ros-args", "-p", "steps:=200",
                                      "-p", f"out:={out}", "-p", "eval_every_episodes:=2", "-p", "eval_weights:=2",
                                      "-p", "eval_episodes:=1", "-p", "max_episode_steps:=50",
                                      "-p", "learning_starts:=100", "-p", "send_weights:=true"])
    assert trainer.wait(timeout=180) == 0, procs.log("trainer")
    final = sorted((out / "bundles").iterdir())[-1]
    sha = json.loads((final / "manifest.json").read_text())["agents"][1]["sha256"]
    # (the same weights exported twice are not swapped twice: the source may name the first export)
    lis.wait_for(lambda: lis.diag.get("agent_1_policy", {}).get("bundle", "").startswith(f"weights {sha[:12]} from "),
                 20, "agent 1 on the final export's weights")


def rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for pid {pid}")


def test_oversized_weights_and_a_flood_are_refused_and_memory_stays_bounded(ros, actor_and_bundle, second_bundle):
    """A 100 MB message is refused before it is copied or hashed (max_weights_mb); a flood of 1000 bad messages
    is refused message by message while the agent keeps answering the sim; the agent's memory does not grow with
    what it refused; good weights afterwards still swap."""
    from moma_interfaces.msg import PolicyWeights
    procs, lis = ros
    _, first = actor_and_bundle
    procs.start("sim", sim_cmd(max_episode_steps=100000))
    lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim")
    agent = procs.start("agent_0", policy_cmd(first, 0))
    procs.start("agent_1", policy_cmd(first, 1))
    lis.wait_for(lambda: len(lis.actions[0]) > 20, 60, "agent 0 answering")
    rejected = lambda: int(lis.diag.get("agent_0_policy", {}).get("rejected_weights", 0))
    pub = lis.node.create_publisher(PolicyWeights, "/moma/agent_0/policy_weights", lis.graph.LATCHED)
    lis.wait_for(lambda: pub.get_subscription_count() >= 1, 30, "agent 0's weights subscription")
    manifest = (second_bundle / "manifest.json").read_text()
    rss0 = rss_mb(agent.pid)
    big = PolicyWeights(source="test-100MB", agent=0, manifest_json=manifest, sha256="0" * 64,
                        safetensors=bytes(100 * 2**20))
    pub.publish(big)
    lis.wait_for(lambda: rejected() == 1, 120, "the 100 MB message refused")
    assert "100.0 MB is more than max_weights_mb (64)" in procs.log("agent_0")
    after_big = rss_mb(agent.pid)

    data = (second_bundle / "agent_0.safetensors").read_bytes()
    sha = json.loads(manifest)["agents"][0]["sha256"]
    for k in range(1000):  # truncated and wrong-sha messages, as fast as the publisher takes them
        pub.publish(PolicyWeights(source=f"flood-{k}", agent=0, manifest_json=manifest,
                                  sha256=sha if k % 2 else "1" * 64, safetensors=data[:-1 - k % 7]))
    # keep-last 1 on both sides: the agent takes what reaches it, each refused; the count settles
    n = lambda: len(lis.actions[0])
    lis.wait_for(lambda: rejected() > 1, 30, "the flood refused")
    steady = {"count": -1, "seen": 0}

    def settled():
        c = rejected()
        steady["seen"] = steady["seen"] + 1 if c == steady["count"] else 0
        steady["count"] = c
        return steady["seen"] >= 3  # unchanged over three diagnostics updates
    lis.wait_for(settled, 120, "the refusals settling")
    refused = rejected() - 1
    assert 1 <= refused <= 1000
    log = procs.log("agent_0")
    # one line per refusal up to a burst, then rate-limited (moma_common.inputs), each line saying how many it skipped
    lines = sum("policy weights from 'flood-" in line and "refused" in line for line in log.splitlines())
    assert 1 <= lines <= refused and (lines < refused or refused <= 20), (lines, refused)
    answered = n()
    lis.wait_for(lambda: n() >= answered + 20, 30, "agent 0 still answering after the flood")
    assert lis.diag["agent_0_policy"]["bundle"] == str(first)
    after_flood = rss_mb(agent.pid)
    trail = []
    for k in range(4):  # more 100 MB messages: memory does not grow with the refusals
        pub.publish(big)
        lis.wait_for(lambda: rejected() == refused + 2 + k, 120, f"100 MB message {k + 2} refused")
        trail.append(rss_mb(agent.pid))
    rss = [after_big, after_flood, *trail]
    print(f"agent 0 RSS MB: {rss0:.0f} before, {after_big:.0f} after a 100 MB message, {after_flood:.0f} after the "
          f"flood ({refused} of 1000 reached it, each refused), {', '.join(f'{r:.0f}' for r in trail)} after four "
          "more 100 MB messages")
    # bounded: the DDS reader may keep a received payload's buffer (one or two 100 MB), never one per message
    assert max(rss) < rss0 + 260, rss
    assert trail[-1] - trail[1] < 30, rss
    pub.publish(PolicyWeights(source="good", agent=0, manifest_json=manifest, sha256=sha, safetensors=data))
    lis.wait_for(lambda: lis.diag["agent_0_policy"]["bundle"].startswith(f"weights {sha[:12]} from good"), 30,
                 "good weights still swap")
