"""`moma-stack estop [--release]` against a real realtime sim (issue 37): stepping stops (the steps counter on
/diagnostics constant across diagnostics rounds, step_rate measured 0) and resumes on --release once the agents
answer; no sim: exit 1 with the ROS environment named. A burst of preference requests is coalesced (issue 37
item 4): the sim applies the newest once per tick, each replaced request's verdict says "superseded by <id>", and
the "preference now" line is rate-limited."""
import json
import subprocess
import threading

from rclpy.qos import QoSProfile
from std_msgs.msg import Float32MultiArray, String

from moma_common import graph

from ros_graph import PY, REPO, SimRounds, sim_cmd

SCRIPTED = str(REPO / "tests" / "helpers" / "scripted_agent.py")


def scripted(agent):
    return [PY, SCRIPTED, "--task", "HalfCheetah-2x3", "--agent", str(agent), "--control", "0.3"]


def estop(procs, *flags):
    return subprocess.run([PY, "-m", "moma_bringup.stack", "estop", *flags], env=procs.env, capture_output=True,
                          text=True, timeout=120)


def start_stack(procs, lis, **params):
    procs.start("sim", sim_cmd(mode="realtime", max_episode_steps=100000, **params))
    procs.start("agent_0", scripted(0))
    procs.start("agent_1", scripted(1))
    lis.wait_for(lambda: int(lis.diag.get("sim", {}).get("steps", 0)) > 10, 90, "the realtime sim stepping")


def test_moma_stack_estop_stops_stepping_and_release_resumes(ros):
    procs, lis = ros
    rounds = SimRounds(lis)
    start_stack(procs, lis)
    done = estop(procs)
    assert done.returncode == 0 and "ESTOP latched at step" in done.stdout, (done.stdout, done.stderr)
    k = len(rounds.rounds)
    lis.wait_for(lambda: len(rounds.since(k)) >= 4, 30, "four diagnostics rounds after the e-stop")
    stopped = rounds.since(k + 1)  # the round in flight when it engaged may predate it
    assert {r["estop"] for r in stopped} == {"True"} and len({r["steps"] for r in stopped}) == 1, stopped
    assert stopped[-1]["step_rate"] == "0.0", stopped  # measured, not the rate of the last 100 steps before it
    again = estop(procs)  # latched: engaging again is a no-op that says so
    assert again.returncode == 0 and f"ESTOP latched at step {stopped[-1]['steps']}" in again.stdout, again.stdout

    released = estop(procs, "--release")
    assert released.returncode == 0 and "released at step" in released.stdout, (released.stdout, released.stderr)
    held_at = int(stopped[-1]["steps"])
    lis.wait_for(lambda: int(lis.diag["sim"]["steps"]) > held_at + 20 and float(lis.diag["sim"]["step_rate"]) > 5,
                 60, "stepping again after the release (the agents answer)")
    assert procs.procs["sim"].poll() is None

    lost = estop(procs, "--namespace", "/nobody", "--wait", "1")
    assert lost.returncode == 1 and "no sim found" in lost.stderr and "ROS_DOMAIN_ID" in lost.stderr, lost.stderr


def test_a_burst_of_preference_requests_is_coalesced(ros):
    procs, lis = ros
    start_stack(procs, lis, realtime_factor=0.25)  # a tick every 200 ms: a burst lands between two ticks
    verdicts, lock = {}, threading.Lock()

    def on_verdict(m):
        v = json.loads(m.data)
        with lock:
            verdicts[v["id"]] = v
    lis.node.create_subscription(String, "/moma/preference_verdict", on_verdict,
                                 QoSProfile(depth=1000, reliability=graph.VERDICTS.reliability,
                                            durability=graph.VERDICTS.durability))
    pub = lis.node.create_publisher(Float32MultiArray, "/moma/preference", 1000)
    lis.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the sim subscribed to preference")
    ids = [f"burst/{k}" for k in range(40)]
    omegas = [[0.2, 0.8] if k % 2 else [0.8, 0.2] for k in range(40)]
    log_before = procs.log("sim").count("preference now")
    for rid, w in zip(ids, omegas):
        pub.publish(graph.preference_request(w, rid))
    # the last request is sent again (same id, judged once) until its verdict comes, as moma-pref does
    for _ in range(40):
        try:
            lis.wait_for(lambda: ids[-1] in verdicts, 0.5, "the last request's verdict")
            break
        except AssertionError:
            pub.publish(graph.preference_request(omegas[-1], ids[-1]))
    with lock:
        got = dict(verdicts)
    assert got[ids[-1]]["accepted"] and [round(x, 6) for x in got[ids[-1]]["active"]] == omegas[-1], got[ids[-1]]
    superseded = {rid: v for rid, v in got.items() if rid in ids and not v["accepted"]}
    assert superseded, got  # the old sim applied every one of them (and logged a line each)
    for rid, v in superseded.items():
        by = v["reason"].removeprefix("superseded by ")
        assert by in ids and ids.index(by) > ids.index(rid), v
    lis.wait_for(lambda: int(lis.diag["sim"].get("superseded_preferences", 0)) >= len(superseded), 10,
                 "superseded_preferences counted on /diagnostics")
    lines = procs.log("sim").count("preference now") - log_before
    assert lines <= 3, f"{lines} 'preference now' lines for one burst"
