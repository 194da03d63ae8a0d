"""Contained faults (issue 37 item 2): a seeded fuzz of every input of the policy node (its observation topic,
active_preference, policy_bundle, its policy_weights), 1000 malformed messages per topic and agent. Each node
refuses every one, counts it (the counters equal what it received) and keeps running; then a sim comes and both
agents answer it.

Before: a PolicyWeights whose manifest has "agents": [0, 1] ended the policy node (AttributeError, exit 1)."""
import random

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32MultiArray, String

from moma_ac import task_spec
from moma_ac.deploy import bundle as bundles
from moma_interfaces.msg import AgentObservation, PolicyWeights

import fuzz
from ros_graph import policy_cmd, sim_cmd

N = 1000
FAST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=N, reliability=ReliabilityPolicy.RELIABLE)
FAST_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=N, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# what each refusal is counted under, per input (received_<input> counts what reached the callback)
REFUSED = {"observation": ("rejected_observations", "rejected_stale_observations"),
           "active_preference": ("rejected_preferences",), "policy_bundle": ("rejected_bundles",),
           "policy_weights": ("rejected_weights",)}


def test_every_malformed_input_is_refused_counted_and_the_agents_answer_on(ros, actor_and_bundle, second_bundle,
                                                                            tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    rng = random.Random(37)
    spec = task_spec("HalfCheetah-2x3")
    bad = fuzz.malformed_bundles(tmp_path, path)
    # weights of another bundle (a running node ignores its own weights delivered again, without refusing them)
    manifest_json, files = bundles.weights_files(second_bundle)
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: all(f"agent_{i}_policy" in lis.diag for i in range(2)), 90, "both agents up")
    node = lis.node
    inputs = []
    for i in range(2):
        names = tuple(j for j, _ in dict.fromkeys(spec.agents[i].observation))
        inputs += [(AgentObservation, f"/moma/agent_{i}/observation", lambda n=names: fuzz.observation(rng, n), FAST),
                   (PolicyWeights, f"/moma/agent_{i}/policy_weights",
                    lambda i=i: fuzz.weights(rng, i, manifest_json, files[i]), FAST_LATCHED)]
    inputs += [(Float32MultiArray, "/moma/active_preference", lambda: fuzz.preference(rng, 2), FAST_LATCHED),
               (String, "/moma/policy_bundle", lambda: String(data=fuzz.bundle_path(rng, bad)), FAST_LATCHED)]
    for kind, topic, make, qos in inputs:
        fuzz.publish_all(lis, node.create_publisher(kind, topic, qos), [make() for _ in range(N)], topic)
    keys = {f"agent_{i}_policy": [k for name, refused in REFUSED.items() for k in (f"received_{name}", *refused)]
            for i in range(2)}
    got = fuzz.settled(lis, "/moma/", {n: [k for k in ks if k.startswith("received")] for n, ks in keys.items()})
    print("received / refused per input:", got)
    for i in range(2):
        d = got[f"agent_{i}_policy"]
        for name, refused in REFUSED.items():
            received = int(d.get(f"received_{name}", 0))
            assert received > 0 and sum(int(d.get(k, 0)) for k in refused) == received, (name, d)
        assert d["bundle"] == str(path) and d["omega"] == "[0.5, 0.5]", d  # nothing switched
        assert procs.procs[f"agent_{i}"].poll() is None
    # alive and answering: a sim comes, both agents answer it
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 20, 90, "both agents answering the sim")
