"""`preference` takes publishers of any QoS (issue 39 item 4): the sim (omega's owner) reads it best effort and
volatile, which matches reliable and best-effort, volatile and transient_local writers. Four real publishers,
one process each, send a request with an id three times (a best-effort reader may lose a sample, so a sender
repeats, as moma-pref does): each gets its omega accepted on preference_verdict, and the sim judges each id once.

Before: the subscription was reliable, and a best-effort publisher was refused (RELIABILITY incompatible): no
subscriber, no verdict."""
import json
import subprocess

import numpy as np

from ros_graph import PY, REPO, sim_cmd

PUBLISHER = str(REPO / "tests" / "helpers" / "qos_publisher.py")
KINDS = [("reliable", "volatile", [0.1, 0.9]), ("reliable", "transient_local", [0.2, 0.8]),
         ("best_effort", "volatile", [0.3, 0.7]), ("best_effort", "transient_local", [0.4, 0.6])]


def test_publishers_of_every_reliability_and_durability_get_their_omega_accepted(ros):
    procs, lis = ros
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000, preference=[0.5, 0.5]))  # no agents needed
    lis.wait_for(lambda: "sim" in lis.diag, 60, "the sim's diagnostics")
    for reliability, durability, omega in KINDS:
        rid = f"test/{reliability}/{durability}"
        r = subprocess.run([PY, PUBLISHER, *map(str, omega), "--reliability", reliability, "--durability", durability,
                            "--id", rid, "--sends", "3"], env=procs.env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{reliability}, {durability}: {r.stdout}{r.stderr}"
        verdict = json.loads(r.stdout.splitlines()[-1])["verdict"]
        assert verdict["accepted"] and verdict["source"] == "topic" and verdict["reason"] == "", verdict
        assert verdict["active"] == np.float32(omega).tolist(), verdict  # float32 on the wire
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("preference") == "[0.4, 0.6]", 20, "the sim on the last omega")
    lis.wait_for(lambda: {f"test/{r}/{d}" for r, d, _ in KINDS} <= {v["id"] for v in lis.verdicts}, 20,
                 "every verdict seen by a late reader too")
    ids = [v["id"] for v in lis.verdicts if v["id"].startswith("test/")]
    assert sorted(ids) == sorted(f"test/{r}/{d}" for r, d, _ in KINDS), ids  # three sends each, one verdict each
