"""moma-record: an MCAP file of a live stack, in rosbag2's layout, decoded back by mcap-ros2-support."""
import json

import numpy as np
import yaml
import signal
import sys
import time

from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages

from moma_ac.deploy.joint_state import preference_key
from ros_graph import policy_cmd, sim_cmd
from moma_bringup.record import message_definition


def wait_graph(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout}s waiting for {what}")
        time.sleep(0.05)  # polling a graph query, not synchronising on a guess


def test_record_a_lockstep_episode_to_mcap(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    out = tmp_path / "run.mcap"
    rec = procs.start("record", [sys.executable, "-m", "moma_bringup.record", "--out", str(out)])
    sim = procs.start("sim", sim_cmd(episodes=1, max_episode_steps=40, seed=2, preference=[0.6, 0.4]))
    obs0, act1 = lis.graph.observation_topic("/moma", 0), lis.graph.action_topic("/moma", 1)
    # the recorder subscribes to a topic once it has a publisher (whose QoS it records): the sim's first
    wait_graph(lambda: lis.node.count_subscribers(obs0) >= 1, 30, "the recorder's subscription to the sim")
    # the sim waits paused until both agents are up and the recorder subscribed to their actions: a 40-step
    # episode takes well under a second, shorter than a new writer's discovery of the recorder
    from std_srvs.srv import SetBool
    pause = lis.node.create_client(SetBool, "/moma/sim/pause")
    assert pause.wait_for_service(timeout_sec=20)
    answer = pause.call_async(SetBool.Request(data=True))
    lis.wait_for(lambda: answer.done(), 20, "the pause service")
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i, initial_preference=[0.6, 0.4]))
    lis.wait_for(lambda: all(f"agent_{i}_policy" in lis.diag for i in range(2)), 60, "both agents' diagnostics")
    wait_graph(lambda: lis.node.count_subscribers(act1) >= 3, 30, "the recorder's subscriptions to the agents")
    answer = pause.call_async(SetBool.Request(data=False))
    lis.wait_for(lambda: len(lis.episodes) == 1, 60, "one episode")
    assert sim.wait(timeout=20) == 0  # the sim has published everything; the recorder drains what is in flight
    rec.send_signal(signal.SIGINT)
    assert rec.wait(timeout=20) == 0, procs.log("record")
    assert out.is_file() and not out.with_name("run.mcap.partial").exists()

    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    # each channel says what its publishers offered (rosbag2's YAML), so a replay keeps latched topics latched
    qos = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"]) for c in summary.channels.values()}
    for topic, durability in (("/moma/active_preference", "transient_local"), ("/moma/episode", "transient_local"),
                              ("/moma/episode_summary", "transient_local"), (obs0, "volatile"), (act1, "volatile")):
        assert qos[topic] and {q["durability"] for q in qos[topic]} == {durability}, (topic, qos[topic])
        assert {q["reliability"] for q in qos[topic]} == {"reliable"}
    assert {q["avoid_ros_namespace_conventions"] for qs in qos.values() for q in qs} == {False}
    by_topic = {}
    for m in read_ros2_messages(str(out)):
        by_topic.setdefault(m.channel.topic, []).append(m.ros_msg)
    assert {obs0, act1, "/moma/reward", "/moma/episode", "/moma/episode_summary", "/clock", "/diagnostics"} <= set(by_topic)
    stamps = {o.header.stamp.sec * 10**9 + o.header.stamp.nanosec for o in by_topic[obs0]}
    assert len(stamps) == 40  # every step's observation (start-up re-sends share stamp 0)
    actions = by_topic[act1]
    assert len({a.header.stamp.nanosec + a.header.stamp.sec * 10**9 for a in actions}) == 40
    assert list(actions[-1].name) == ["fthigh", "fshin", "ffoot"] and len(actions[-1].control) == 3
    assert all(abs(c) <= 1 for a in actions for c in a.control)
    assert {tuple(a.preference) for a in actions} == {preference_key([0.6, 0.4])}  # the omega each answer used
    episode = json.loads(by_topic["/moma/episode"][0].data)
    assert episode["steps"] == 40 and episode["return"] == lis.episodes[0]["return"]
    # the typed summary (plottable in Foxglove / PlotJuggler) says the same as the JSON one
    typed = by_topic["/moma/episode_summary"][0]
    assert (typed.task, typed.episode, typed.steps, typed.seed, list(typed.objectives)) == \
        ("HalfCheetah-2x3", 0, 40, 2, ["forward_velocity", "control_cost"])
    np.testing.assert_allclose(typed.returns, episode["return"], rtol=0, atol=0)
    assert list(typed.deadline_misses) == episode["deadline_misses"] == [0, 0]
    # reward: labelled, stamped with the step it belongs to, one per step, summing to the return
    rewards = by_topic["/moma/reward"]
    assert len(rewards) == 40 and all(list(r.objectives) == list(typed.objectives) for r in rewards)
    assert sorted(r.header.stamp.sec * 10**9 + r.header.stamp.nanosec for r in rewards) == sorted(stamps)
    np.testing.assert_allclose(np.sum([list(r.values) for r in rewards], axis=0), episode["return"], rtol=1e-9)


def test_message_definition_lists_each_dependency_once():
    text = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    deps = [l for l in text.splitlines() if l.startswith("MSG: ")]
    assert deps == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time", "MSG: diagnostic_msgs/DiagnosticStatus",
                    "MSG: diagnostic_msgs/KeyValue"]
    assert text.count("=" * 80) == len(deps)
