"""Realtime deadlines by ticks (issue 39 item 3), with real processes: the answer to the observation of tick k is
due at tick k + 1, where it is applied; a miss is an answer not there at its tick. Asserted on the sim's
per-episode miss counts and its diagnostics, never on timing: the sim ticks at 5 Hz (HalfCheetah-2x3 at
realtime_factor 0.25), so answering "within the period" means within 200 ms.

Before: freshness was measured from the observation's publication in wall time, with a default of 0.5 s (ten
periods at 20 Hz), so an agent that skipped or answered one tick late missed nothing at all."""
from ros_graph import PY, REPO, policy_cmd, sim_cmd

SCRIPTED = str(REPO / "tests" / "helpers" / "scripted_agent.py")
STEPS = 12  # per episode: episode e runs ticks 12e .. 12e + 11 (HalfCheetah never terminates)


def test_misses_are_exactly_the_ticks_without_an_answer_in_time(ros, actor_and_bundle):
    """Agent 0, a policy node, answers every observation within the period: no miss. Agent 1 (a scripted test
    agent) answers the observations of ticks k % 3 == 0 one tick late (when the next observation comes, which it
    does not answer) and never answers those of k % 3 == 1: it misses exactly those 8 of each episode's 12 ticks,
    and its late answers are counted (alone on the topic: with depth 1 a newer answer right behind would replace
    a late one before the sim takes it)."""
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("agent_0", policy_cmd(path, 0))  # control_qos '': matches the realtime sim's best effort
    procs.start("agent_1", [PY, SCRIPTED, "--task", "HalfCheetah-2x3", "--agent", "1", "--modulus", "3",
                            "--absent", "1", "--late", "0"])
    lis.wait_for(lambda: "agent_0_policy" in lis.diag and
                 all(lis.node.count_subscribers(f"/moma/agent_{i}/observation") >= 1 for i in range(2)), 60,
                 "both agents subscribed")
    procs.start("sim", sim_cmd(mode="realtime", realtime_factor=0.25, episodes=0, max_episode_steps=STEPS))
    # the start-up ends with the first episode in which agent 0 missed nothing; five episodes from the one after
    # it (the sim's first tick waits for every agent's answer to observation 0, which agent 1 gives late: the
    # first episode then has one miss fewer)
    up = lambda: next((k + 1 for k, e in enumerate(lis.episodes) if e["deadline_misses"][0] == 0), None)
    lis.wait_for(lambda: up() is not None and len(lis.episodes) >= up() + 5, 120, "five realtime episodes after start-up")
    episodes = lis.episodes[up():up() + 5]
    assert episodes[0]["mode"] == "realtime" and all(e["steps"] == STEPS for e in episodes)
    expected = sum(1 for k in range(STEPS) if k % 3 in (0, 1))
    assert expected == 8 and [e["deadline_misses"] for e in episodes] == [[0, expected]] * 5, lis.episodes
    lis.wait_for(lambda: int(lis.diag.get("sim/agent_1", {}).get("late_answers", 0)) >= 4 * 5, 20,
                 f"agent 1's late answers counted ({lis.diag.get('sim/agent_1')})")
    sim = lis.diag["sim"]
    assert sim["action_timeout_s"] == "0.2" and sim["deadline_periods"] == "1" and sim["control_qos"] == "best_effort"
    assert "late_answers" not in lis.diag["sim/agent_0"]  # never counted for the agent answering in time
