"""/diagnostics levels come from what happened recently (diagnostics.WINDOW_S), not lifetime counters: ERROR while
an agent misses deadlines, STALE while an agent gets no observations, OK again once the fault stops."""
import os
import signal

from ros_graph import policy_cmd, sim_cmd

OK, WARN, ERROR, STALE = 0, 1, 2, 3


def test_levels_go_error_and_stale_and_back_to_ok(ros, actor_and_bundle):
    from std_srvs.srv import SetBool
    procs, lis = ros
    _, path = actor_and_bundle
    # action_timeout 0.5: a loaded machine must not make the answering agent 0 miss too
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=1_000_000, action_timeout=0.5))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    level = lambda name, want: lambda: lis.levels.get(name) == want
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 50, 120, "stepping")
    lis.wait_for(level("sim/agent_1", OK), 15, "agent 1 OK in the sim's view")
    lis.wait_for(level("agent_1_policy", OK), 15, "agent 1's own status OK")
    agent_1 = procs.procs["agent_1"]
    os.kill(agent_1.pid, signal.SIGSTOP)  # agent 1 stops answering: the sim steps on with the safe action for it
    try:
        lis.wait_for(level("sim/agent_1", ERROR), 15, "ERROR for agent 1 (its safe action)")
        assert lis.levels["sim/agent_0"] == OK
    finally:
        os.kill(agent_1.pid, signal.SIGCONT)
    lis.wait_for(level("sim/agent_1", OK), 20, "OK again once agent 1 answers again")
    # the lifetime counts stay, the level recovers (ERROR came with the first missed answer: the safe action)
    assert int(lis.diag["sim/agent_1"]["deadline_misses"]) >= 1 and int(lis.diag["sim/agent_1"]["safe_stops"]) >= 1

    pause = lis.node.create_client(SetBool, "/moma/sim/pause")
    assert pause.wait_for_service(timeout_sec=20)
    answer = pause.call_async(SetBool.Request(data=True))
    lis.wait_for(lambda: answer.done(), 20, "the pause service")
    lis.wait_for(lambda: all(lis.levels.get(f"agent_{i}_policy") == STALE for i in range(2)), 15,
                 "both agents STALE while no observation arrives")
    answer = pause.call_async(SetBool.Request(data=False))
    lis.wait_for(lambda: answer.done(), 20, "the resume")
    lis.wait_for(lambda: all(lis.levels.get(f"agent_{i}_policy") == OK for i in range(2)), 15,
                 "both agents OK again once observations flow")
