"""Robustness: bad input on every boundary, dead and restarted nodes, interrupted training (issue 6)."""
import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import BIN, run_cli
from ros_graph import PY, fresh_domain_id, policy_cmd, sim_cmd




def diag_of(lis, name):
    return lis.diag.get(name, {})


# --- 5. configuration -------------------------------------------------------------------------
@pytest.mark.parametrize("cmd,text", [
    (sim_cmd(task="Nope-1x1"), "unknown task id"),
    (sim_cmd(mode="fast"), "mode must be"),
    (sim_cmd(bogus=1), "unknown parameter(s) bogus"),
    (sim_cmd(seed="abc"), "expecting type 'INTEGER'"),
    ([PY, "-m", "moma_agents.policy_node", "--ros-args", "-p", "agent:=0"], "parameter 'bundle'"),
    (policy_cmd("/nonexistent/bundle", 0), "is not a directory"),
])
def test_bad_configuration_fails_at_startup(cmd, text):
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and text in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_policy_node_refuses_a_bundle_for_another_task(actor_and_bundle):
    _, path = actor_and_bundle
    out = subprocess.run(policy_cmd(path, 0, task="Hopper-3x1"), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "trained for task 'HalfCheetah-2x3', not 'Hopper-3x1'" in out.stderr


# --- 1. topics ----------------------------------------------------------------------------------
def start_agent_0_with_observation_sender(procs, lis, path, **params):
    """Agent 0 of the bundle, and send(stamp_s, names, position, velocity, run) publishing its observations."""
    from moma_interfaces.msg import AgentObservation
    from moma_ac.core import testbed
    from moma_ac.deploy.joint_state import observation_fields
    procs.start("agent_0", policy_cmd(path, 0, **params))
    pub = lis.node.create_publisher(AgentObservation, "/moma/agent_0/observation", lis.graph.LOCKSTEP)
    lis.wait_for(lambda: "agent_0_policy" in lis.diag and pub.get_subscription_count() > 0, 30, "agent up")
    spec = testbed.task_spec("HalfCheetah-2x3").agents[0]
    names, pos, vel = observation_fields(spec, {j: 0.1 for j in spec.observed_joints},
                                         {j: 0.2 for j in spec.observed_joints})

    def send(stamp, n=names, p=pos, v=vel, run=""):
        m = AgentObservation()
        m.header.stamp.sec, m.sim_run = stamp, run
        m.name, m.position, m.velocity = list(n), [float(x) for x in p], [float(x) for x in v]
        pub.publish(m)
    return send, names, pos, vel


def one_at_a_time(send, lis):
    """send(...) that returns once the agent received that observation (received_observation counts each arrival):
    the agent keeps only the newest observation (depth 1), so a burst would be judged as its last message alone."""
    received = [0]

    def one(*args, **kw):
        send(*args, **kw)
        received[0] += 1
        lis.wait_for(lambda: diag_of(lis, "agent_0_policy").get("received_observation") == str(received[0]), 15,
                     f"observation {received[0]} received")
    return one


def test_policy_node_offers_ros2_control_commands(ros, actor_and_bundle):
    """command_topic: the same answer also as ros2_control's Float64MultiArray, scaled by command_gains."""
    from std_msgs.msg import Float64MultiArray
    procs, lis = ros
    _, path = actor_and_bundle
    commands = []
    lis.node.create_subscription(Float64MultiArray, "/moma/agent_0_effort_controller/commands",
                                 lambda m: lis._notify(lambda: commands.append(list(m.data))), 10)
    send, *_ = start_agent_0_with_observation_sender(
        procs, lis, path, command_topic="agent_0_effort_controller/commands", command_gains=[120.0, 90.0, 60.0])
    lis.wait_for(lambda: lis.node.count_publishers("/moma/agent_0_effort_controller/commands") == 1, 20, "the commands")
    send(3)
    lis.wait_for(lambda: bool(commands) and len(lis.actions[0]) == 1, 10, "an answer and its command")
    np.testing.assert_allclose(commands[0], np.array([120.0, 90.0, 60.0]) * np.array(lis.actions[0][0][2]), rtol=1e-12)
    bad = subprocess.run(policy_cmd(path, 0, command_topic="c/commands", command_gains=[1.0, 2.0]),
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "command_gains: 2 values" in bad.stderr


def test_policy_node_onnxruntime_backend_answers_like_numpy(ros, actor_and_bundle):
    """backend:=onnxruntime runs the bundle's agent_<i>.onnx (moma-export --onnx); a bundle without them is refused."""
    from moma_ac.deploy import bundle
    from moma_ac.core import onnx_export
    procs, lis = ros
    _, path = actor_and_bundle
    bad = subprocess.run(policy_cmd(path, 0, backend="onnxruntime"), capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "has no ONNX files (moma-export --onnx)" in bad.stderr, bad.stderr
    onnx_export.export_bundle(path)
    send, names, pos, vel = start_agent_0_with_observation_sender(procs, lis, path, backend="onnxruntime")
    send(7)
    lis.wait_for(lambda: len(lis.actions[0]) == 1, 10, "an answer from the onnxruntime backend")
    from moma_ac.deploy.joint_state import ObservationDecoder
    agent = bundle.load_agent(path, 0)
    obs = ObservationDecoder(agent.spec, agent.input_obs_dim).decode(names, pos, vel)
    np.testing.assert_allclose(lis.actions[0][0][2], agent.step(obs, np.array([0.5, 0.5], dtype=np.float32)), atol=1e-5)


def test_policy_node_rejects_bad_messages_and_survives_a_flood(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    send, names, pos, vel = start_agent_0_with_observation_sender(procs, lis, path)
    one = one_at_a_time(send, lis)  # each bad observation judged on its own

    one(10)
    lis.wait_for(lambda: len(lis.actions[0]) == 1, 10, "an answer to a valid observation")
    bad_nan = pos.copy()
    bad_nan[names.index("bfoot")] = float("nan")
    one(11, p=pos[:-1])                        # wrong length
    one(12, p=bad_nan)                         # NaN in an observed field
    one(13, n=[], p=[], v=[])                  # empty
    one(14, n=["x"] * len(names))              # wrong joint names
    one(5)                                     # out of order (older than the last answered)
    one(20, p=pos * 1e30, v=vel * 1e30)        # huge but finite: answered, torques bounded
    lis.wait_for(lambda: len(lis.actions[0]) == 2, 10, "an answer to the huge observation")
    stamp, _, effort = lis.actions[0][-1]
    assert stamp == 20 * 10 ** 9 and all(abs(e) <= 1 for e in effort)
    # bad preferences and bundles: rejected, the previous ones stay in force
    def counted(key, k):  # latched topics keep depth 1: each message is delivered before the next
        lis.wait_for(lambda: diag_of(lis, "agent_0_policy").get(key) == str(k), 15, f"{key} == {k}")

    for k, bad in enumerate(([], [1.0], [float("nan"), 1.0]), start=1):  # agents check their owner's omega too
        lis.publish_active_preference(bad)
        counted("rejected_preferences", k)
    truncated = tmp_path / "truncated"
    import shutil
    shutil.copytree(path, truncated)
    (truncated / "agent_0.safetensors").write_bytes((path / "agent_0.safetensors").read_bytes()[:64])
    for k, b in enumerate(("", "/nonexistent", truncated), start=1):
        lis.publish_bundle(b)
        counted("rejected_bundles", k)
    d = diag_of(lis, "agent_0_policy")
    assert d.get("rejected_observations") == "4" and d.get("rejected_stale_observations") == "1", d
    assert d["omega"] == "[0.5, 0.5]" and d["bundle"] == str(path)
    for k in range(10_000):  # a burst of 10k observations
        send(100 + k)
    lis.wait_for(lambda: lis.actions[0][-1][0] == (100 + 9_999) * 10 ** 9, 60, "the last flood message answered")
    assert procs.procs["agent_0"].poll() is None


def test_a_dead_sims_late_observation_does_not_block_a_restarted_sim(ros, actor_and_bundle):
    """Staleness is judged within one sim run (AgentObservation.sim_run): a late message of a killed
    sim, with a higher stamp, must not make the agent refuse the new sim's next steps."""
    procs, lis = ros
    _, path = actor_and_bundle
    send, *_ = start_agent_0_with_observation_sender(procs, lis, path)
    send = one_at_a_time(send, lis)  # in this order, each one judged on its own
    answered = lambda k: lis.wait_for(lambda: len(lis.actions[0]) == k, 10, f"{k} answers")
    send(50, run="sim_run=old")
    answered(1)
    send(0, run="sim_run=new")     # the restarted sim's first step
    answered(2)
    send(51, run="sim_run=old")    # the dead sim's last message, delivered late
    answered(3)
    send(1, run="sim_run=new")     # the new sim's next step: answered, not refused as older than 51
    answered(4)
    assert [a[0] for a in lis.actions[0]] == [50 * 10 ** 9, 0, 51 * 10 ** 9, 10 ** 9]
    send(0, run="sim_run=new")     # within one run the out-of-order rule still holds
    send(2, run="sim_run=new")
    answered(6)
    send(1, run="sim_run=new")
    lis.wait_for(lambda: diag_of(lis, "agent_0_policy").get("rejected_stale_observations") == "1", 15,
                 "the out-of-order observation counted")
    assert len(lis.actions[0]) == 6


def test_sim_rejects_bad_actions_and_survives_a_flood(ros):
    from moma_interfaces.msg import AgentAction, AgentObservation
    procs, lis = ros
    stamps, runs = [], []
    lis.node.create_subscription(AgentObservation, "/moma/agent_0/observation",
                                 lambda m: (stamps.append(lis.graph.stamp_to_ns(m.header.stamp)), runs.append(m.sim_run)),
                                 lis.graph.LOCKSTEP)
    pub = lis.node.create_publisher(AgentAction, "/moma/agent_0/action", lis.graph.LOCKSTEP)
    procs.start("sim", sim_cmd(episodes=0))
    lis.wait_for(lambda: bool(stamps) and pub.get_subscription_count() > 0, 30, "the sim's first observation")
    joints = ["bthigh", "bshin", "bfoot"]

    def act(effort, names=joints, stamp=0, run=None):
        m = AgentAction(sim_run=runs[0] if run is None else run)
        lis.graph.ns_to_stamp(stamp, m.header.stamp)
        m.name, m.control = list(names), [float(e) for e in effort]
        pub.publish(m)

    for effort, names in (([0.1, 0.2], joints), ([float("nan"), 0, 0], joints), ([float("inf"), 0, 0], joints),
                          ([], []), ([0, 0, 0], ["fthigh", "fshin", "ffoot"])):
        act(effort, names)
    act([1e9, -1e9, 0.0], stamp=0)          # huge: accepted, clipped to [-1, 1] (validate_action)
    act([0.0, 0.0, 0.0], stamp=123456789)    # a stamp the sim is not waiting for: stale
    act([0.0, 0.0, 0.0], run="another-sim")  # an answer to another sim process: stale
    lis.wait_for(lambda: diag_of(lis, "sim/agent_0").get("rejected_actions") == "5"
                 and diag_of(lis, "sim/agent_0").get("stale_actions") == "2", 30, "counted rejections")
    for _ in range(10_000):  # a burst of 10k stale actions
        act([0.0, 0.0, 0.0], stamp=1)
    lis.wait_for(lambda: int(diag_of(lis, "sim/agent_0").get("stale_actions", 0)) > 10, 30, "the flood counted")
    assert procs.procs["sim"].poll() is None


# --- 2. dead and restarted nodes ----------------------------------------------------------------
def test_policy_nodes_serve_a_restarted_sim(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000))
    lis.wait_for(lambda: len(lis.actions[1]) > 20, 60, "first sim stepping")
    os.killpg(procs.procs["sim"].pid, signal.SIGKILL)
    procs.procs["sim"].wait(timeout=5)
    sim2 = procs.start("sim2", sim_cmd(episodes=1, max_episode_steps=60, seed=3))
    assert sim2.wait(timeout=60) == 0  # a lockstep episode needs both agents' answers
    assert "in 60 steps" in procs.log("sim2")
    assert all(procs.procs[f"agent_{i}"].poll() is None for i in range(2))


def test_ctrl_c_mid_stepping_exits_cleanly(ros, actor_and_bundle):
    """SIGINT while the lockstep stack steps flat out: every node exits 0 without a traceback. rclpy's own
    handler shut the context down under a running callback, and the sim exited 1 with a FATAL traceback
    (4 of 6 tries by hand); the nodes now stop between callbacks."""
    procs, lis = ros
    _, path = actor_and_bundle
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    for k in range(3):  # a race: more than one try
        seen = len(lis.actions[0])
        sim = procs.start(f"sim{k}", sim_cmd(episodes=0, max_episode_steps=100000, seed=k))
        lis.wait_for(lambda: len(lis.actions[0]) > seen + 100, 60, f"sim {k} stepping")
        os.killpg(sim.pid, signal.SIGINT)
        assert sim.wait(timeout=20) == 0, procs.log(f"sim{k}")
        assert "Traceback" not in procs.log(f"sim{k}") and "FATAL" not in procs.log(f"sim{k}"), procs.log(f"sim{k}")
    sim = procs.start("sim_last", sim_cmd(episodes=0, max_episode_steps=100000))
    seen = len(lis.actions[0])
    lis.wait_for(lambda: len(lis.actions[0]) > seen + 100, 60, "the last sim stepping")
    for i in range(2):  # the agents, mid-answering
        os.killpg(procs.procs[f"agent_{i}"].pid, signal.SIGINT)
    for i in range(2):
        assert procs.procs[f"agent_{i}"].wait(timeout=20) == 0, procs.log(f"agent_{i}")
        assert "Traceback" not in procs.log(f"agent_{i}"), procs.log(f"agent_{i}")


def test_stack_launcher_reports_which_process_died(actor_and_bundle, tmp_path):
    _, path = actor_and_bundle
    env = {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONUNBUFFERED": "1"}
    stack = subprocess.Popen([str(BIN / "moma-stack"), "up", "--task", "HalfCheetah-2x3", str(path)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines, victim = [], None
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and victim is None:
            line = stack.stdout.readline()
            lines.append(line)
            if line.startswith("[stack] started agent_1 (pid "):
                victim = int(line.split("pid ")[1].rstrip(")\n"))
        assert victim, lines
        # the stack runs where ROS puts it and says so (ROS's defaults: test_user_path, in a namespace of its own)
        assert f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in lines[0], lines[0]
        time.sleep(2.0)  # let it run a moment (not a synchronisation: any time would do)
        os.kill(victim, signal.SIGKILL)
        rest, _ = stack.communicate(timeout=60)
        assert stack.returncode == 11, rest
        assert f"agent_1 (pid {victim}) exited with code -9" in rest
    finally:
        if stack.poll() is None:  # SIGINT first: the stack stops its nodes; then make sure, by pid
            os.killpg(stack.pid, signal.SIGINT)
            try:
                stack.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(stack.pid, signal.SIGKILL)
                stack.wait()
        for line in lines:  # the nodes run in their own sessions: reap each one the stack started
            if line.startswith("[stack] started "):
                try:
                    os.killpg(int(line.split("pid ")[1].rstrip(")\n")), signal.SIGKILL)
                except ProcessLookupError:
                    pass


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stack_launcher_stops_every_node_when_signalled(actor_and_bundle, sig):
    _, path = actor_and_bundle
    env = {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id()), "PYTHONUNBUFFERED": "1"}
    stack = subprocess.Popen([str(BIN / "moma-stack"), "up", "--task", "HalfCheetah-2x3", str(path)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    pids = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(pids) < 3:
            line = stack.stdout.readline()
            if line.startswith("[stack] started "):
                pids.append(int(line.split("pid ")[1].rstrip(")\n")))
        assert len(pids) == 3, pids  # sim + 2 agents, each in its own session
        while time.monotonic() < deadline and "agent 1 (" not in line:  # the last agent is up (it logs its joints)
            line = stack.stdout.readline()
        os.kill(stack.pid, sig)
        rest, _ = stack.communicate(timeout=30)
        assert stack.returncode == 128 + sig and f"interrupted by {signal.Signals(sig).name}; stopping" in rest, rest
        for pid in pids:  # reaped by the launcher: no such process any more
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)
    finally:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGKILL)
            stack.wait()


def _gone(pid: int) -> bool:
    """Exited (a zombie counts: an orphan's reaper is whoever PID 1 is here)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_a_killed_stack_takes_its_nodes_with_it(actor_and_bundle):
    """The nodes run in sessions of their own, so a launcher that dies without stopping them (SIGKILL, the OOM
    killer) used to leave them running: a test run found a sim orphaned that way. Each node is now
    interrupted when its launcher dies, however it dies."""
    _, path = actor_and_bundle
    env = {**os.environ, "ROS_DOMAIN_ID": str(fresh_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONUNBUFFERED": "1"}
    stack = subprocess.Popen([str(BIN / "moma-stack"), "up", str(path), "--max-episode-steps", "100000"],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines, pids = [], []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (lines and "configured and active" in lines[-1]):
            lines.append(stack.stdout.readline())
            if lines[-1].startswith("[stack] started "):
                pids.append(int(lines[-1].split("pid ")[1].rstrip(")\n")))
        assert len(pids) == 3 and "configured and active" in lines[-1], lines
        os.kill(stack.pid, signal.SIGKILL)  # the launcher only: no chance to stop anything itself
        stack.wait(timeout=10)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(_gone(pid) for pid in pids):
            time.sleep(0.05)  # polling /proc: no event tells this process that another's orphan exited
        assert all(_gone(pid) for pid in pids), [pid for pid in pids if not _gone(pid)]
    finally:
        if stack.poll() is None:
            os.killpg(stack.pid, signal.SIGKILL)
            stack.wait()
        for pid in pids:  # by pid, whatever happened above
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


# --- 4. interrupted training --------------------------------------------------------------------
TRAIN = ["--task", "Hopper-3x1", "--steps", "2000", "--max-episode-steps", "50", "--eval-every-episodes", "3",
         "--coverage-omegas", "3", "--eval-episodes", "1", "--checkpoint-every", "100", "--learning-starts", "100",
         "--batch-size", "32", "--hidden", "32", "32", "--seed", "4", "--no-progress"]


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT, signal.SIGTERM])
def test_interrupted_training_resumes_without_lost_or_duplicated_rows(tmp_path, sig):
    out = tmp_path / "run"
    proc = subprocess.Popen([str(BIN / "moma-train"), *TRAIN, "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "checkpoint" / "state.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(random.uniform(0.0, 2.0))  # a random point after the first checkpoint
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    # ~1900 steps (~15 s here) of training remain after the first checkpoint, the signal comes within 2 s:
    # finishing means it was lost
    assert proc.returncode != 0, "the run finished: the signal was not handled"
    if sig in (signal.SIGINT, signal.SIGTERM):  # unwinds cleanly, checkpoint written: exit 130 / 143
        assert proc.returncode == 128 + sig and "interrupted" in err and "Traceback" not in err
    done = run_cli("moma-train", *TRAIN, "--out", out, "--resume")
    assert done.returncode == 0, done.stderr
    rows = json.loads((out / "metrics.json").read_text())
    steps = [r["step"] for r in rows]
    assert steps == sorted(set(steps)) and steps[-1] == 2000
    assert [r["episode"] for r in rows][:-1] == list(range(3, 3 * len(rows) - 2, 3))
    assert len((out / "metrics.csv").read_text().strip().splitlines()) == len(rows) + 1
    assert not list(out.glob(".*.tmp")) and not list(out.glob("checkpoint*.tmp"))
