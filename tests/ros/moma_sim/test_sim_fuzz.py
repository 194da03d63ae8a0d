"""Contained faults (issue 37 item 2): a seeded fuzz of every input of the sim (each agent's action topic,
preference, policy_bundle; the ~/reset, ~/pause, ~/estop and parameter services), 1000 malformed messages per
topic. The sim refuses every one, counts it (the counters equal what it received) and keeps running; once its
agents come, it steps and accepts a valid omega.

Before: a malformed policy_bundle (a manifest with "agents": [0, 1]) ended the sim (FATAL AttributeError)."""
import random

from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32MultiArray, String
from std_srvs.srv import SetBool, Trigger

from moma_ac import task_spec
from moma_interfaces.msg import AgentAction

import fuzz
from ros_graph import PY, REPO, sim_cmd

N = 1000
SCRIPTED = str(REPO / "tests" / "helpers" / "scripted_agent.py")
FAST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=N, reliability=ReliabilityPolicy.RELIABLE)
# what a latched subscription (policy_bundle) matches: a transient_local writer
FAST_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=N, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def random_parameter(rng):
    name = rng.choice(["preference", "policy_bundle", "paused", "task", "seed", "use_sim_time", "nope", ""])
    kind = rng.choice([ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE,
                       ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE_ARRAY,
                       ParameterType.PARAMETER_BYTE_ARRAY, ParameterType.PARAMETER_NOT_SET])
    v = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_BOOL:
        v.bool_value = rng.random() < 0.5
    elif kind == ParameterType.PARAMETER_INTEGER:
        v.integer_value = rng.randint(-2**63, 2**63 - 1)
    elif kind == ParameterType.PARAMETER_DOUBLE:
        v.double_value = rng.choice(fuzz.SPECIAL)
    elif kind == ParameterType.PARAMETER_STRING:
        v.string_value = fuzz.text(rng)
    elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        v.double_array_value = fuzz.floats(rng)
    elif kind == ParameterType.PARAMETER_BYTE_ARRAY:
        v.byte_array_value = [bytes([rng.randrange(256)]) for _ in range(rng.randint(0, 5))]
    return ParameterMsg(name=name, value=v)


def test_every_malformed_input_is_refused_counted_and_the_sim_steps_on(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    rng = random.Random(37)
    spec = task_spec("HalfCheetah-2x3")
    bad = fuzz.malformed_bundles(tmp_path, path)
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000))  # lockstep; alone it waits for its agents
    lis.wait_for(lambda: "sim" in lis.diag, 60, "the sim's diagnostics")
    node = lis.node
    inputs = [(AgentAction, f"/moma/agent_{i}/action", lambda i=i: fuzz.action(rng, spec.agents[i].actuated_joints),
               FAST) for i in range(2)]
    inputs += [(Float32MultiArray, "/moma/preference", lambda: fuzz.preference(rng, 2), FAST),
               (String, "/moma/policy_bundle", lambda: String(data=fuzz.bundle_path(rng, bad)), FAST_LATCHED)]
    for kind, topic, make, qos in inputs:
        fuzz.publish_all(lis, node.create_publisher(kind, topic, qos), [make() for _ in range(N)], topic)
    # services: random requests (they cannot be malformed at the type level; they must not end the node)
    for srv, name in ((Trigger, "reset"), (SetBool, "pause"), (SetBool, "estop")):
        for _ in range(30):
            req = srv.Request() if srv is Trigger else SetBool.Request(data=rng.random() < 0.5)
            assert lis.call(srv, f"/moma/sim/{name}", req).success
    keys = {"sim/agent_0": ["received_actions", "rejected_actions"], "sim/agent_1": ["received_actions", "rejected_actions"],
            "sim": ["received_preference", "rejected_preferences", "received_policy_bundle", "rejected_bundles"]}
    got = fuzz.settled(lis, "/moma/", keys)
    print("received / refused per input:", got)
    for i in range(2):
        a = got[f"sim/agent_{i}"]
        assert int(a["received_actions"]) > 0 and a["rejected_actions"] == a["received_actions"], a
    s = got["sim"]
    # a request id seen before is judged once (moma-pref re-sends until its verdict comes): counted as repeated
    assert int(s["received_preference"]) > 0, s
    assert int(s["rejected_preferences"]) + int(s.get("repeated_requests", 0)) == int(s["received_preference"]), s
    assert int(s["received_policy_bundle"]) > 0 and s["rejected_bundles"] == s["received_policy_bundle"], s
    assert "rejected_requests" not in s  # every service request was served
    # the parameter service: wrong types, unknown and read-only names, bad values
    client = node.create_client(SetParameters, "/moma/sim/set_parameters")
    assert client.wait_for_service(timeout_sec=20)
    for _ in range(20):
        fut = client.call_async(SetParameters.Request(parameters=[random_parameter(rng) for _ in range(10)]))
        lis.wait_for(lambda: fut.done(), 30, "set_parameters' answer")
    assert procs.procs["sim"].poll() is None, procs.log("sim")[-3000:]

    # alive and stepping: released, resumed, agents come, a valid omega is accepted
    assert lis.call(SetBool, "/moma/sim/estop", SetBool.Request(data=False)).success
    assert lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=False)).success
    for i in range(2):
        procs.start(f"agent_{i}", [PY, SCRIPTED, "--task", "HalfCheetah-2x3", "--agent", str(i), "--control-qos",
                                   "reliable"])
    lis.wait_for(lambda: int(lis.diag.get("sim", {}).get("steps", 0)) > 50, 60, "the sim stepping")
    lis.publish_preference([0.5, 0.5])
    lis.wait_for(lambda: any(v["accepted"] and v["source"] == "topic" for v in lis.verdicts), 20, "a valid omega accepted")
    assert procs.procs["sim"].poll() is None
