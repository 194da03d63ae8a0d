"""Safe omega changes: `moma-pref --ramp` walks omega to its target in small steps, each one switched on all
agents on the same control step; a policy node refuses omegas outside its configured region (omega_min/max)."""
import subprocess

import numpy as np
import pytest

from conftest import BIN
from moma_ac.deploy.omega import ramp
from ros_graph import policy_cmd, sim_cmd


def last_answer_per_stamp(actions):
    by_stamp = {}
    for stamp, omega, _ in actions:
        by_stamp[stamp] = omega  # a re-asked step: the last answer is the one the sim stepped with
    return by_stamp


def answers_per_stamp(actions):
    by_stamp = {}
    for stamp, omega, _ in actions:
        by_stamp.setdefault(stamp, set()).add(omega)
    return by_stamp


def test_ramp_walks_omega_in_steps_and_each_step_switches_all_agents_together(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=1_000_000, preference=[0.9, 0.1]))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 50, 120, "50 steps")
    r = subprocess.run([str(BIN / "moma-pref"), "0.1", "0.9", "--ramp", "4.0", "--rate", "5", "--wait", "20"],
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
    # and from the agents' side: at each stamp both agents gave an answer with one omega, unless one missed its
    # deadline. Not "their last answers agree": a re-asked step's second round of answers can come after the sim
    # stepped with the first (the ramp moves omega every 50 ms), and the sim then ignores them
    with lis.cond:
        given = [answers_per_stamp(lis.actions[i]) for i in range(2)]
    apart = [(s, given[0][s], given[1][s]) for s in common[:-1] if not given[0][s] & given[1][s]]
    assert len(apart) <= misses, apart
    # The sim's own count above covers every step; the checks here run on what the recorder saw. A reliable
    # reader that falls behind the writers' history (graph.LOCKSTEP, depth 100) loses samples for good, and the
    # lockstep stack steps hundreds of times a second: a recorder starved for 0.6 s on a loaded CI machine missed
    # 189 steps in a row. So the recorder must have seen most steps, not all; the ramp holds each of its points
    # 200 ms, so that such a gap skips a few points, not half of them
    dt = int(np.diff(common).min())  # the control step
    spanned = range(common[0], common[-1] + 1, dt)
    unseen = [s for s in spanned if not (s in given[0] and s in given[1])]
    assert len(unseen) <= len(spanned) / 2, (len(unseen), len(spanned))
    seen = [answers[0][s] for s in common]
    distinct = [w for k, w in enumerate(seen) if k == 0 or w != seen[k - 1]]
    assert distinct[0] == tuple(np.float32([0.9, 0.1]).tolist()) and distinct[-1] == target
    firsts = [w[0] for w in distinct]
    assert firsts == sorted(firsts, reverse=True)  # monotone along the line, never back
    # every omega the team stepped with is one of the ramp's points (0.04 apart), none made up on the way; how
    # many of them a control step caught depends on the machine (a loaded CI stalled the stack 0.35 s once, and
    # with points 50 ms apart the team went from one point to one 7 points on): at least half of them, not one jump
    points = ramp([0.9, 0.1], [0.1, 0.9], 4.0, 5)
    off = [w for w in distinct[1:] if np.abs(points - w).max(axis=1).min() > 1e-6]  # float32 on the wire
    assert not off, off
    assert len(distinct) >= 10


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


def test_the_ramp_walks_the_line_in_equal_steps_on_the_simplex():
    steps = ramp([0.9, 0.1], [0.1, 0.9], 1.0, 20)
    assert steps.shape == (20, 2) and np.allclose(steps.sum(axis=1), 1) and (steps >= 0).all()
    assert np.allclose(np.diff(np.r_[[[0.9, 0.1]], steps], axis=0), [-0.04, 0.04])  # start excluded, equal steps
    assert steps[-1].tolist() == [0.1, 0.9]  # the end exactly: the target is what the agents settle on
    assert ramp([1, 0, 0], [0, 0, 1], 0.01, 20).tolist() == [[0, 0, 1]]  # shorter than one step: one jump
