"""Every node stops on SIGTERM as on SIGINT (issue 38; what systemd, Docker and Kubernetes send): the nodes that
serve until stopped (sim, policy, moma-record, moma-dashboard, moma-pref --hold) stop cleanly and exit 0; a tool
still waiting to finish its job (moma-pref, moma-announce) says so in one line and exits 128 + the signal. No
traceback anywhere (before: moma-pref and moma-announce died in rclpy with `RCLError: ... context is invalid` or
ExternalShutdownException). moma-stack, moma-train, moma-sweep and moma-trainer-node have tests of their own."""
import os
import signal
import time

import pytest

from conftest import BIN
from ros_graph import PY, policy_cmd, sim_cmd


def wait_for_file(path, text, timeout, proc):
    """Until `path` (a process's log or output file) exists and holds `text`: polled, as nothing else tells."""
    deadline = time.monotonic() + timeout
    while not (path.exists() and text in path.read_text(errors="replace")):
        assert proc.poll() is None, f"exited ({proc.returncode}) before writing {text!r} to {path}"
        assert time.monotonic() < deadline, f"timed out after {timeout}s waiting for {text!r} in {path}"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_serving_nodes_stop_cleanly_with_exit_0_and_waiting_tools_with_128_plus_the_signal(ros, actor_and_bundle,
                                                                                          tmp_path, sig):
    procs, lis = ros
    _, bundle = actor_and_bundle
    log = lambda name: tmp_path / f"{name}.log"
    sim = procs.start("sim", sim_cmd(task="HalfCheetah-2x3", max_episode_steps=100000))
    agents = [procs.start(f"agent_{i}", policy_cmd(bundle, i)) for i in range(2)]
    lis.wait_for(lambda: {"sim", "agent_0_policy", "agent_1_policy"} <= set(lis.diag), 60, "the sim and agents up")
    # before moma-record subscribes to the preference topic too: moma-pref publishes once one subscriber matched,
    # and the sim's volatile subscription misses what was published before it matched (no verdict then)
    hold = procs.start("hold", [str(BIN / "moma-pref"), "0.3", "0.7", "--hold", "--wait", "60"])
    wait_for_file(log("hold"), "holding (Ctrl-C to stop)", 60, hold)
    record = procs.start("record", [PY, "-m", "moma_bringup.record", "--out", str(tmp_path / "r.mcap")])
    dashboard = procs.start("dashboard", [PY, "-m", "moma_bringup.dashboard", str(bundle), "--port", "0"])
    # nothing on this namespace: they wait (for subscribers) until signalled
    pref = procs.start("pref", [str(BIN / "moma-pref"), "0.5", "0.5", "--namespace", "/nobody", "--wait", "120"])
    announce = procs.start("announce", [str(BIN / "moma-announce"), str(bundle), "--namespace", "/nobody", "--wait",
                                        "120"])
    wait_for_file(tmp_path / "r.mcap.partial", "", 60, record)  # moma-record writes there until it stops
    wait_for_file(log("dashboard"), "moma-dashboard: http://", 60, dashboard)
    lis.wait_for(lambda: lis.node.count_publishers("/nobody/preference") > 0 and
                 lis.node.count_publishers("/nobody/policy_bundle") > 0, 60, "moma-pref and moma-announce waiting")
    name = signal.Signals(sig).name
    for label, proc, code in [("pref", pref, 128 + sig), ("announce", announce, 128 + sig), ("hold", hold, 0),
                              ("dashboard", dashboard, 0), ("record", record, 0), ("agent_0", agents[0], 0),
                              ("agent_1", agents[1], 0), ("sim", sim, 0)]:
        os.kill(proc.pid, sig)
        assert proc.wait(timeout=60) == code, (label, procs.log(label))
        text = procs.log(label)
        assert "Traceback" not in text and "RCLError" not in text, (label, text)
        if code:
            assert text.strip().splitlines()[-1].endswith(f": interrupted by {name}"), (label, text)
    assert "recorded " in procs.log("record")
