"""Safe omega changes: `moma-pref --ramp` walks omega to its target in small steps, each one switched on all
agents on the same control step; a policy node refuses omegas outside its configured region (omega_min/max)."""
import subprocess

import numpy as np
import pytest

from conftest import BIN
from ros_graph import policy_cmd, sim_cmd


def last_answer_per_stamp(actions):
    by_stamp = {}
    for stamp, omega, _ in actions:
        by_stamp[stamp] = omega  # a re-asked step: the last answer is the one the sim stepped with
    return by_stamp


def test_ramp_walks_omega_in_steps_and_each_step_switches_all_agents_together(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=1_000_000, preference=[0.9, 0.1]))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 50, 120, "50 steps")
    r = subprocess.run([str(BIN / "moma-pref"), "0.1", "0.9", "--ramp", "1.0", "--rate", "20", "--wait", "20"],
                       env=procs.env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "in 20 steps" in r.stdout, r.stdout + r.stderr
    target = tuple(np.float32([0.1, 0.9]).tolist())
    lis.wait_for(lambda: all(lis.actions[i] and lis.actions[i][-1][1] == target for i in range(2)), 30,
                 "both agents on the ramp's end")
    with lis.cond:
        answers = [last_answer_per_stamp(lis.actions[i]) for i in range(2)]
    common = sorted(set(answers[0]) & set(answers[1]))
    # the same-step rule held at every step of the ramp: the sim never stepped the team with mixed omegas, and the
    # answers seen differ only at stamps where an answer came after its deadline (the sim stepped without it)
    lis.diag.pop("sim/agent_0", None)
    lis.wait_for(lambda: "sim/agent_0" in lis.diag and "sim/agent_1" in lis.diag, 10, "fresh sim diagnostics")
    sim_diag = [lis.diag[f"sim/agent_{i}"] for i in range(2)]
    assert all(int(d.get("preference_disagreements", 0)) == 0 for d in sim_diag), sim_diag
    misses = sum(int(d.get("deadline_misses", 0)) for d in sim_diag)
    assert sum(answers[0][s] != answers[1][s] for s in common[:-1]) <= misses
    seen = [answers[0][s] for s in common]
    distinct = [w for k, w in enumerate(seen) if k == 0 or w != seen[k - 1]]
    assert distinct[0] == tuple(np.float32([0.9, 0.1]).tolist()) and distinct[-1] == target
    firsts = [w[0] for w in distinct]
    assert firsts == sorted(firsts, reverse=True)  # monotone along the line, never back
    assert len(distinct) >= 12  # the ramp's 20 steps, some possibly sharing a control step, not one jump
    assert max(abs(a - b) for a, b in zip(firsts, firsts[1:])) <= 0.2 + 1e-6


def test_a_policy_node_refuses_an_omega_outside_its_region(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=1_000_000, preference=[0.5, 0.5]))
    procs.start("agent_0", policy_cmd(path, 0, omega_min=[0.2]))  # omega_i >= 0.2: omega_0 in [0.2, 0.8]
    procs.start("agent_1", policy_cmd(path, 1))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 20, 120, "stepping")
    lis.publish_preference([0.1, 0.9])
    policy = lambda i: lis.diag.get(f"agent_{i}_policy", {})
    lis.wait_for(lambda: policy(0).get("rejected_preferences") == "1" and policy(1).get("omega") == "[0.1, 0.9]", 20,
                 "agent 0 refusing, agent 1 on the new omega")
    assert policy(0)["omega"] == "[0.5, 0.5]"
    # the team never runs with mixed omegas: the sim zeroes the refusing agent and says so
    lis.wait_for(lambda: lis.levels.get("sim/agent_0") == 2, 20, "ERROR for agent 0 on the sim's diagnostics")
    lis.publish_preference([0.3, 0.7])  # inside the region: both switch again
    lis.wait_for(lambda: policy(0).get("omega") == "[0.3, 0.7]" and policy(1).get("omega") == "[0.3, 0.7]", 20,
                 "both agents on an omega inside the region")


@pytest.mark.parametrize("params, needle", [({"omega_min": [0.6, 0.0]}, "outside the allowed region"),
                                            ({"omega_min": [0.7, 0.7]}, "no omega on the simplex"),
                                            ({"omega_max": [1.5]}, "omega_max: give 1 or 2 values in [0, 1]")])
def test_a_region_that_excludes_the_start_up_omega_is_refused_at_start_up(actor_and_bundle, params, needle):
    _, path = actor_and_bundle
    r = subprocess.run(policy_cmd(path, 0, **params), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and needle in r.stderr, r.stdout + r.stderr
