"""Omega feedback that tells the truth (issue 38 item 5), with real processes on a private ROS_DOMAIN_ID: the sim
(omega's owner) publishes its verdict on every request (preference_verdict: accepted, or refused with the reason),
moma-pref waits for it and exits non-zero with the sim's reason, `moma-stack up --omega` checks omega against
the bundle before starting anything, and a sim started with a bad omega exits 2 with one line. One rule on every
path (moma_ac.deploy.omega.validate): a point of the simplex, refused otherwise, never normalised.

Before: `moma-pref 0.2 0.3 0.5` on a 2-objective task printed "-> 1 subscriber(s)" and exited 0 while the sim
refused it; `moma-stack up --preference -0.5 1.5` (or 0.2 0.3 0.5) died with the sim's traceback, exit 3; the
sim took [0.8, 0.8] as [0.5, 0.5] without a word."""
import os
import subprocess

import numpy as np
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from conftest import BIN, REPO
from ros_graph import fresh_domain_id, sim_cmd

SHIPPED = REPO / "bundles" / "HalfCheetah-2x3"


def pref(procs, *args, wait=20):
    return subprocess.run([str(BIN / "moma-pref"), *map(str, args), "--wait", str(wait)], env=procs.env,
                          capture_output=True, text=True, timeout=90)


def verdict_for(lis, request, timeout=20):
    """The sim's newest verdict on `request` (float32 values, as on the wire)."""
    want = np.float32(request).tolist()
    found = []

    def seen():
        found[:] = [v for v in lis.verdicts if v["request"] == want]
        return bool(found)
    lis.wait_for(seen, timeout, f"the sim's verdict on {request}")
    return found[-1]


def test_moma_pref_waits_for_the_sims_verdict_and_reports_a_refusal(ros):
    procs, lis = ros
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000, preference=[0.3, 0.7]))  # no agents needed
    lis.wait_for(lambda: "sim" in lis.diag, 60, "the sim's diagnostics")
    # the number of objectives is the sim's to judge: refused there, and moma-pref says so with its reason
    r = pref(procs, 0.2, 0.3, 0.5)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "the sim refused preference [0.2, 0.3, 0.5]: preference [0.2, 0.3, 0.5] has 3 values, expected 2" \
        in r.stderr and "subscriber(s)" not in r.stdout and "Traceback" not in r.stderr, r.stdout + r.stderr
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("rejected_preferences") == "1", 20, "the refusal counted")
    assert lis.diag["sim"]["preference"] == "[0.3, 0.7]"
    # what moma-pref can judge alone it refuses before publishing, with the same rule's message
    for bad, reason in (([0.8, 0.8], "sums to 1.6, not 1"), ([-1, 2], "has negative values")):
        r = pref(procs, *bad)
        assert r.returncode == 2 and reason in r.stderr and "Traceback" not in r.stderr, r.stdout + r.stderr
    # accepted: exit 0 once the latched active_preference is the request
    r = pref(procs, 0.8, 0.2)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "accepted by the sim, active_preference now [0.8, 0.2]" in r.stdout, r.stdout
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("preference") == "[0.8, 0.2]", 20, "the sim on (0.8, 0.2)")
    assert lis.diag["sim"]["rejected_preferences"] == "1"  # moma-pref's own refusals never reached the sim
    # the verdicts, latched: the start-up omega's, the refusal and the acceptance
    lis.wait_for(lambda: len(lis.verdicts) >= 3, 20, "three verdicts")
    assert [(v["source"], v["accepted"]) for v in lis.verdicts] == [("startup", True), ("topic", False), ("topic", True)]
    assert all(v["id"].startswith("moma-pref/") for v in lis.verdicts[1:])  # each answers its request by id


def test_the_sim_publishes_a_verdict_for_every_publisher_and_parameter_set(ros):
    """Any publisher (ros2 topic pub, rqt: volatile; moma-pref: latched) and `ros2 param set` get a verdict on
    preference_verdict, latched for late readers; [0.8, 0.8] is refused, not normalised."""
    procs, lis = ros
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000, preference=[0.5, 0.5]))
    lis.wait_for(lambda: any(v["source"] == "startup" for v in lis.verdicts), 60, "the start-up verdict")
    lis.publish_volatile_preference([0.8, 0.8])
    v = verdict_for(lis, [0.8, 0.8])
    assert v["source"] == "topic" and not v["accepted"] and v["active"] == [0.5, 0.5]
    assert v["reason"].startswith("preference [0.8, 0.8] sums to 1.6, not 1"), v
    lis.publish_preference([0.25, 0.75])
    v = verdict_for(lis, [0.25, 0.75])
    assert v["accepted"] and v["reason"] == "" and v["active"] == [0.25, 0.75], v
    # the parameter service: its answer and the verdict give the same reason
    result = lis.call(SetParameters, "/moma/sim/set_parameters", SetParameters.Request(parameters=[Parameter(
        name="preference", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                double_array_value=[2.0, -1.0]))])).results[0]
    v = verdict_for(lis, [2.0, -1.0])
    assert not result.successful and result.reason == v["reason"] == "preference [2.0, -1.0] has negative values"
    assert v["source"] == "parameter" and v["active"] == [0.25, 0.75]
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("rejected_preferences") == "2", 20, "both refusals counted")


def test_moma_stack_checks_preference_against_the_bundle_before_starting_anything(tmp_path):
    # its own domain, reached by nobody, should a regression start nodes after all (the stack reaps what it starts)
    env = {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    for bad, reason in ((["-0.5", "1.5"], "has negative values"), (["0.2", "0.3", "0.5"], "has 3 values, expected 2"),
                        (["0.8", "0.8"], "sums to 1.6, not 1")):
        r = subprocess.run([str(BIN / "moma-stack"), "up", str(SHIPPED), "--omega", *bad],
                           capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env)
        assert r.returncode == 2, r.stdout + r.stderr
        assert r.stderr.startswith("moma-stack: error: --omega: ") and reason in r.stderr, r.stderr
        assert "[stack] started" not in r.stdout and "Traceback" not in r.stderr, r.stdout + r.stderr


def test_a_sim_started_with_a_bad_omega_exits_2_with_one_line(ros):
    procs, _ = ros
    sim = procs.start("sim", sim_cmd(preference=[0.2, 0.3, 0.5]))
    assert sim.wait(timeout=60) == 2
    log = procs.log("sim")
    assert "preference [0.2, 0.3, 0.5] has 3 values, expected 2" in log and "Traceback" not in log, log
