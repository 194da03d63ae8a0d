"""Lossy and slow links (issue 17 section 5): the fault relay (tests/helpers/fault_relay.py) between the sim and the
agents drops and delays observation and action messages. Lockstep under 5% loss and 2 ms: the episode completes
and each agent's missed steps are exactly the steps whose observation or answer the relay dropped; with 2 ms and
no loss the returns equal an offline evaluation; realtime under loss counts misses and nothing crashes."""
import json
import os
import signal

import numpy as np
import pytest
from std_srvs.srv import SetBool

from conftest import offline_returns
from ros_graph import PY, REPO, policy_cmd, sim_cmd

RELAY = str(REPO / "tests" / "helpers" / "fault_relay.py")


def start(procs, lis, path, tmp_path, loss: float, delay_ms: float, **sim):
    from fault_relay import relay_remaps
    stats = tmp_path / "relay.json"
    qos = "best_effort" if sim.get("mode") == "realtime" else "reliable"  # the sim's control_qos, on every link
    relay = procs.start("relay", [PY, RELAY, "--agents", "2", "--loss", str(loss), "--delay-ms", str(delay_ms),
                                  "--seed", "0", "--spare-start", "--stats", str(stats), "--control-qos", qos])
    lis.wait_for(lambda: lis.node.count_subscribers("/moma/agent_1/observation") >= 1, 30, "the relay")
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i, control_qos=qos) + relay_remaps(i))
    lis.wait_for(lambda: all(f"agent_{i}_policy" in lis.diag for i in range(2)), 60, "the agents")
    sim_proc = procs.start("sim", sim_cmd(episodes=1, paused=True, **sim))
    if sim.get("mode") == "realtime":  # paused, it publishes nothing: unpause once its links are discovered
        lis.wait_for(lambda: "sim" in lis.diag and lis.node.count_subscribers("/moma/agent_1/action") >= 2, 60,
                     "the sim up and subscribed to the relay's actions")
        assert lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=False)).success
        return relay, sim_proc, stats
    # the agents answer the start-up observation through the relay (re-sent while paused), with the sim's omega
    # (its active_preference reaches them directly: under load that can come after their first answers); then
    # the sim runs
    omega = sim.get("preference")
    acting = lambda i: json.loads(lis.diag.get(f"agent_{i}_policy", {}).get("omega", "null"))
    lis.wait_for(lambda: all(lis.diag.get(f"agent_{i}_policy", {}).get("last_stamp_ns") == "0" and
                             (omega is None or np.allclose(acting(i), omega)) for i in range(2)),
                 60, "both agents answering stamp 0 through the relay, with the sim's omega")
    assert lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=False)).success
    return relay, sim_proc, stats


def stop_relay(relay, stats) -> dict:
    os.killpg(relay.pid, signal.SIGINT)
    assert relay.wait(timeout=20) == 0
    return json.loads(stats.read_text())


def test_lockstep_under_loss_and_delay_misses_exactly_the_dropped_steps(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    steps = 100
    relay, sim, stats_file = start(procs, lis, path, tmp_path, 0.05, 2.0, max_episode_steps=steps, action_timeout=0.5)
    assert sim.wait(timeout=180) == 0, procs.log("sim")
    lis.wait_for(lambda: lis.episodes, 10, "the episode")
    ep = lis.episodes[0]
    assert ep["steps"] == steps
    stats = stop_relay(relay, stats_file)
    for i in range(2):
        s = stats[f"agent_{i}"]
        obs, act = s["observation"], s["action"]
        stepped = sorted(set(obs["forwarded_stamps"]) | set(obs["dropped_stamps"]))[:steps]
        # a step is lost to agent i when its observation did not reach the agent or its answer did not reach the
        # sim (--spare-start: stamp 0, asked several times at start-up and again at the unpause, is never dropped)
        lost = [t for t in stepped if t not in set(obs["forwarded_stamps"]) or t not in set(act["forwarded_stamps"])]
        print(f"agent {i}: relay dropped {obs['dropped']} of {obs['dropped'] + obs['forwarded']} observations and "
              f"{act['dropped']} of {act['dropped'] + act['forwarded']} actions; steps lost {len(lost)}, "
              f"the sim's deadline_misses {ep['deadline_misses'][i]} of {steps}")
        assert obs["dropped"] > 0 and act["dropped"] > 0
        assert ep["deadline_misses"][i] == len(lost)  # every step answered or counted as a miss, nothing else
        answered = {stamp for stamp, _, _ in lis.actions[i]}
        assert set(stepped) - set(lost) <= answered


def test_lockstep_with_delay_and_no_loss_returns_what_offline_evaluation_returns(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    omega, seed, steps = [0.7, 0.3], 2, 80
    relay, sim, stats_file = start(procs, lis, path, tmp_path, 0.0, 2.0, max_episode_steps=steps, seed=seed,
                                   preference=omega)
    assert sim.wait(timeout=120) == 0, procs.log("sim")
    lis.wait_for(lambda: lis.episodes, 10, "the episode")
    ep = lis.episodes[0]
    assert ep["deadline_misses"] == [0, 0]
    np.testing.assert_allclose(ep["return"], offline_returns(path, omega, [seed], steps)[0], rtol=0, atol=1e-9)
    stats = stop_relay(relay, stats_file)
    assert all(stats[f"agent_{i}"][d]["dropped"] == 0 and stats[f"agent_{i}"][d]["forwarded"] >= steps
               for i in range(2) for d in ("observation", "action"))


def test_realtime_under_loss_counts_misses_and_nothing_crashes(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    # 0.06 s: just over one control period (0.05 s), so an answer lost on the link is a missed step
    relay, sim, stats_file = start(procs, lis, path, tmp_path, 0.05, 2.0, mode="realtime", max_episode_steps=200,
                                   action_timeout=0.06)
    assert sim.wait(timeout=120) == 0, procs.log("sim")
    lis.wait_for(lambda: lis.episodes, 10, "the episode")
    ep = lis.episodes[0]
    assert ep["steps"] == 200
    assert all(procs.procs[f"agent_{i}"].poll() is None for i in range(2))
    stats = stop_relay(relay, stats_file)
    for i in range(2):
        s = stats[f"agent_{i}"]
        print(f"realtime agent {i}: relay dropped {s['observation']['dropped']} observations, "
              f"{s['action']['dropped']} actions; the sim's deadline_misses {ep['deadline_misses'][i]} of 200")
        assert s["observation"]["dropped"] + s["action"]["dropped"] > 0
        assert 0 < ep["deadline_misses"][i] <= 200
        assert "Traceback" not in procs.log(f"agent_{i}")
