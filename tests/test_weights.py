"""Weights over the graph (issue 17): `moma-announce --weights` sends each agent its own manifest + safetensors
on agent_<i>/policy_weights; the node verifies them like a bundle's files, switches between two steps, refuses
bad ones (counted, old weights kept), never sees another agent's, and resumes them from its cache on restart."""
import hashlib
import json
import os
import signal
import subprocess

import numpy as np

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
    r = subprocess.run([str(BIN / "moma-announce"), str(second_bundle), "--weights", "--wait", "30"], env=procs.env,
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
    other_version = json.dumps({**json.loads(manifest), "format_version": 99})
    bads = [dict(sha256=sha, safetensors=data[:-7]),                     # truncated file
            dict(sha256="0" * 64, safetensors=data),                     # sha256 not the manifest's
            dict(sha256=sha, safetensors=data, agent=1),                 # another agent's weights on this topic
            dict(sha256=sha, safetensors=data, manifest_json=wrong_task),
            dict(sha256=sha, safetensors=data, manifest_json=other_version),
            dict(sha256=sha, safetensors=b"not safetensors")]
    lis.wait_for(lambda: pub.get_subscription_count() >= 1, 30, "agent 0's weights subscription")
    for k, bad in enumerate(bads, start=1):  # one at a time: latched depth 1
        fields = {"source": "test", "agent": 0, "manifest_json": manifest, **bad}
        pub.publish(PolicyWeights(**fields))
        lis.wait_for(lambda: lis.diag.get("agent_0_policy", {}).get("rejected_weights") == str(k), 20,
                     f"refusal {k} counted")
        assert lis.diag["agent_0_policy"]["bundle"] == str(first)
    log = procs.log("agent_0")
    for needle in ("sha256 does not match", "the message's sha256 differs", "weights for agent 1",
                   "is for task 'Hopper-3x1'", "format_version 99"):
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
