"""ROS graph tests: real sim and policy processes, each test on its own ROS_DOMAIN_ID."""
import shutil
import subprocess
import time

import numpy as np
import pytest

from conftest import offline_returns
from ros_graph import PY, REPO, policy_cmd, sim_cmd

TASK = "HalfCheetah-2x3"




def test_nodes_start_from_colcon_install_and_python_m(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    exe = REPO / "ros_ws/install/moma_sim/lib/moma_sim/sim_node"
    assert exe.is_file(), "colcon build of ros_ws did not install sim_node"
    procs.start("sim", [str(exe), *sim_cmd(episodes=1, max_episode_steps=30)[3:]])
    # a 30-step episode ends within a second of the agents' start: the listener must have the sim's episode
    # topic first, or the one summary can go before it matched (the sim waits 2 s for matched readers only)
    lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim's episode topic")
    policy_exe = REPO / "ros_ws/install/moma_agents/lib/moma_agents/policy_node"
    procs.start("agent_0", [str(policy_exe), *policy_cmd(path, 0)[3:]])
    procs.start("agent_1", policy_cmd(path, 1))  # python -m
    lis.wait_for(lambda: len(lis.episodes) == 1, 60, "one episode")
    assert lis.episodes[0]["steps"] == 30 and procs.procs["sim"].wait(timeout=10) == 0


def without_torch(cmd: list[str]) -> list[str]:
    """[PY, -m, module, args...] run where `import torch` fails, as on a host without torch."""
    assert cmd[:2] == [PY, "-m"], cmd
    return [PY, str(REPO / "tests" / "helpers" / "without_torch.py"), *cmd[1:]]


def test_lockstep_parity_with_offline_evaluation(ros, actor_and_bundle):
    """The sim and the policy nodes run where torch cannot be imported (a robot's computer needs numpy, not
    torch) and give the offline evaluation's returns (torch's batched forward pass, in this process)."""
    procs, lis = ros
    _, path = actor_and_bundle
    omega, seed, steps, k = [0.7, 0.3], 5, 150, 2
    procs.start("sim", without_torch(sim_cmd(seed=seed, episodes=k, max_episode_steps=steps, preference=omega)))
    # 2 x 150 lockstep steps take well under a second once the agents answer: the listener must have the sim's
    # episode topic first, or the sim can be done (and gone) before discovery matched them
    lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim's episode topic")
    for i in range(2):
        procs.start(f"agent_{i}", without_torch(policy_cmd(path, i, initial_preference=omega)))
    lis.wait_for(lambda: len(lis.episodes) == k, 90, f"{k} episodes")
    ros_returns = np.array([e["return"] for e in lis.episodes])
    assert all(e["deadline_misses"] == [0, 0] for e in lis.episodes)
    # Same float32 actor inputs, same per-message computation, same float64 physics: equal up to float64 summation
    # round-off of the returns (the JSON round-trip is exact).
    np.testing.assert_allclose(ros_returns, offline_returns(path, omega, [seed, seed + 1], steps), rtol=0, atol=1e-9)


def test_runtime_preference_switches_all_agents_on_one_step(ros, actor_and_bundle):
    procs, lis = ros
    _, path = actor_and_bundle
    # one episode that lasts until the checks are done (the reset service ends it): no race with its length
    procs.start("sim", sim_cmd(episodes=1, max_episode_steps=1_000_000, preference=[1.0, 0.0]))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i, initial_preference=[1.0, 0.0]))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 100, 120, "100 steps")  # start-up incl. torch import
    lis.publish_preference([0.0, 1.0])
    lis.wait_for(lambda: all(lis.diag.get(f"agent_{i}_policy", {}).get("omega") == "[0.0, 1.0]"
                             for i in range(2)), 10, "omega (0, 1) in force on both agents")
    # off the simplex, [0, 2] included: refused, never normalised (moma_ac.deploy.omega's one rule)
    bads = ([1.0, 2.0, 3.0], [float("nan"), 1.0], [float("inf"), 1.0], [-1.0, 2.0], [0.0, 0.0], [0.0, 2.0])
    for k, bad in enumerate(bads, start=1):  # one at a time: the latched topic keeps depth 1
        lis.publish_preference(bad)
        lis.wait_for(lambda: lis.diag.get("sim", {}).get("rejected_preferences") == str(k), 10,
                     f"the owner (sim) rejected {k} preference(s), in /diagnostics")
    from std_srvs.srv import Trigger
    reset = lis.node.create_client(Trigger, "/moma/sim/reset")
    assert reset.wait_for_service(timeout_sec=20)
    reset.call_async(Trigger.Request())
    lis.wait_for(lambda: len(lis.episodes) == 1, 90, "the episode, ended by the reset service")
    switch = []
    for i in range(2):
        by_stamp = {}
        for stamp, tag, _ in lis.actions[i]:
            by_stamp[stamp] = tag  # re-asked steps: the last answer is the one the sim used
        tags = [by_stamp[s] for s in sorted(by_stamp)]
        assert tags[0] == (1.0, 0.0) and tags[-1] == (0.0, 1.0)
        first_new = tags.index((0.0, 1.0))
        assert set(tags[first_new:]) == {(0.0, 1.0)}  # invalid preferences never took over
        switch.append(sorted(by_stamp)[first_new])
    assert switch[0] == switch[1]  # both agents switched on the same step
    assert lis.episodes[0]["deadline_misses"] == [0, 0]


def test_each_agent_sees_only_its_own_inputs(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    # the sim first: it steps only once both agents answer, and a 50-step episode is over (and the sim gone)
    # sooner than the listener's discovery of a sim started after the agents
    procs.start("sim", sim_cmd(episodes=1, max_episode_steps=50))
    lis.wait_for(lambda: lis.node.count_publishers("/moma/episode") >= 1, 30, "the sim's episode topic")
    for i in range(2):  # a bundle copy holding only the manifest and this agent's weights
        own = tmp_path / f"only_{i}"
        own.mkdir()
        shutil.copy(path / "manifest.json", own)
        shutil.copy(path / f"agent_{i}.safetensors", own)
        procs.start(f"agent_{i}", policy_cmd(own, i))
    lis.wait_for(lambda: len(lis.episodes) == 1, 60, "one episode")
    node = lis.node
    for i in range(2):
        # node names travel on their own discovery topic and can lag the data path: wait (bounded) for them
        deadline = time.monotonic() + 20
        while (f"agent_{i}_policy", "/moma") not in node.get_node_names_and_namespaces() and time.monotonic() < deadline:
            time.sleep(0.05)
        subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(f"agent_{i}_policy", "/moma")}
        pubs = {t for t, _ in node.get_publisher_names_and_types_by_node(f"agent_{i}_policy", "/moma")}
        assert f"/moma/agent_{i}/observation" in subs
        assert not any("observation" in t and f"agent_{i}/" not in t for t in subs), subs
        assert subs <= {f"/moma/agent_{i}/observation", "/moma/active_preference", "/moma/policy_bundle",
                        f"/moma/agent_{i}/policy_weights", "/parameter_events"}, subs
        # what it sends on agent topics: its actions, and (a lifecycle node) its own transition events
        assert {t for t in pubs if "agent_" in t} == {f"/moma/agent_{i}/action",
                                                      f"/moma/agent_{i}_policy/transition_event"}, pubs


def test_hot_swap_under_load_without_missed_steps(ros, actor_and_bundle, second_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    from moma_ac.deploy import bundle
    from moma_ac.core import testbed
    from moma_ac.core.networks import MultiHeadActor
    hopper = testbed.task_spec("Hopper-3x1")
    wrong = bundle.export(MultiHeadActor(hopper.obs_dim, hopper.act_dims, 2, (64, 64)), hopper,
                          tmp_path / "hopper", algorithm="moma-td3", steps=0, seed=0)
    # one episode that lasts until the swaps are done (the reset service ends it): no race with its length
    procs.start("sim", sim_cmd(episodes=1, max_episode_steps=1_000_000))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 100, 120, "100 steps")  # start-up incl. torch import
    lis.publish_bundle(wrong)  # refused: other task; the old weights keep running
    lis.wait_for(lambda: all(lis.diag.get(f"agent_{i}_policy", {}).get("rejected_bundles") == "1"
                             for i in range(2)), 10, "the Hopper bundle refused")
    lis.publish_bundle(second_bundle)
    lis.wait_for(lambda: all(lis.diag.get(f"agent_{i}_policy", {}).get("bundle_swaps") == "1"
                             for i in range(2)), 10, "bundle_swaps == 1")
    n = len(lis.actions[0])
    lis.wait_for(lambda: len(lis.actions[0]) > n + 100, 30, "100 steps on the new weights")
    from std_srvs.srv import Trigger
    reset = lis.node.create_client(Trigger, "/moma/sim/reset")
    assert reset.wait_for_service(timeout_sec=20)
    reset.call_async(Trigger.Request())
    lis.wait_for(lambda: len(lis.episodes) == 1, 90, "the episode, ended by the reset service")
    assert lis.episodes[0]["deadline_misses"] == [0, 0] and lis.episodes[0]["steps"] > 200


def test_pref_and_announce_tools_reach_running_agents(ros, actor_and_bundle, second_bundle):
    import subprocess
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("agent_0", policy_cmd(path, 0))
    procs.start("sim", sim_cmd(task="HalfCheetah-2x3", episodes=0, max_episode_steps=100000))  # omega's owner
    env = procs.env
    bin_ = REPO / ".venv/bin"
    out = subprocess.run([str(bin_ / "moma-pref"), "0.2", "0.8", "--wait", "20"], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lis.wait_for(lambda: lis.diag.get("agent_0_policy", {}).get("omega") == "[0.2, 0.8]", 10, "omega set")
    out = subprocess.run([str(bin_ / "moma-announce"), str(second_bundle), "--wait", "20"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lis.wait_for(lambda: lis.diag.get("agent_0_policy", {}).get("bundle") == str(second_bundle.resolve()),
                 10, "bundle swapped")
    bad = subprocess.run([str(bin_ / "moma-pref"), "-1", "2"], env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "preference [-1.0, 2.0] has negative values" in bad.stderr


def test_reset_and_pause_services(ros, actor_and_bundle):
    from std_srvs.srv import SetBool, Trigger
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: len(lis.actions[0]) > 20, 60, "stepping")
    reset = lis.node.create_client(Trigger, "/moma/sim/reset")
    assert reset.wait_for_service(timeout_sec=20)
    answer = reset.call_async(Trigger.Request())  # not idempotent: asked once
    lis.wait_for(lambda: answer.done(), 20, "the reset answer")
    assert answer.result().success
    lis.wait_for(lambda: any(e.get("reason") == "reset service" for e in lis.episodes), 20, "the reset episode summary")
    pause = lambda data: lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=data)).message
    assert pause(True) == "paused"
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("paused") == "True", 10, "paused in /diagnostics")
    steps = lis.diag["sim"]["steps"]
    # Lockstep runs as fast as the agents answer and this listener can lag it by hundreds of actions (CI saw
    # 52 arrive during the wait below): catch up to the paused step's own answer (its observation went out
    # before the pause, agents answer it once) before counting, then nothing may come after it.
    from moma_ac.core import testbed
    paused_stamp = int(round(int(steps) * testbed.task_spec(TASK).control_dt * 1e9))
    lis.wait_for(lambda: any(a[0] == paused_stamp for a in list(lis.actions[0])), 20, "the paused step's answer")
    n, seen = len(lis.actions[0]), len(lis.episodes)
    lis.diag.pop("sim")  # wait for a fresh diagnostics message taken while paused
    lis.wait_for(lambda: "sim" in lis.diag, 10, "diagnostics while paused")
    assert lis.diag["sim"]["steps"] == steps and len(lis.actions[0]) == n and len(lis.episodes) == seen
    assert max(a[0] for a in lis.actions[0]) == paused_stamp
    assert pause(False) == "running"
    lis.wait_for(lambda: len(lis.actions[0]) > n + 20, 20, "stepping again after resume")


def test_the_sim_starts_paused_and_the_parameter_unpauses_it(ros, actor_and_bundle):
    """`-p paused:=true` (moma-stack up --paused): agents answer the first observation but nothing steps;
    `ros2 param set /moma/sim paused false` (SetParameters) starts it, and the ~/pause service shows in the parameter."""
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter
    from std_srvs.srv import SetBool
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000, paused=True))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: all(lis.diag.get(f"agent_{i}_policy", {}).get("last_stamp_ns") == "0" for i in range(2)),
                 60, "both agents' answers to the first observation")
    for _ in range(2):  # two diagnostics messages taken after both answered: still no step
        lis.diag.pop("sim", None)
        lis.wait_for(lambda: lis.diag.get("sim", {}).get("paused") == "True", 10, "paused in /diagnostics")
        assert lis.diag["sim"]["steps"] == "0"
    paused = lambda: lis.call(GetParameters, "/moma/sim/get_parameters",
                              GetParameters.Request(names=["paused"])).values[0].bool_value
    assert paused()
    result = lis.call(SetParameters, "/moma/sim/set_parameters", SetParameters.Request(
        parameters=[Parameter("paused", value=False).to_parameter_msg()])).results[0]
    assert result.successful
    lis.wait_for(lambda: len({a[0] for a in lis.actions[0]}) > 20, 30, "stepping after the parameter set")
    assert lis.call(SetBool, "/moma/sim/pause", SetBool.Request(data=True)).message == "paused" and paused()


def test_trainer_node_exports_and_agents_hot_swap(ros, actor_and_bundle, tmp_path):
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("agent_0", policy_cmd(path, 0))
    lis.wait_for(lambda: "agent_0_policy" in lis.diag, 30, "agent up")
    out = tmp_path / "trainer_run"
    trainer = procs.start("trainer", [PY, "-m", "moma_trainer.trainer_node", "--ros-args", "-p", "task:=HalfCheetah-2x3",
                                      "-p", "steps:=200", "-p", f"out:={out}", "-p", "eval_every_episodes:=2",
                                      "-p", "eval_weights:=2", "-p", "eval_episodes:=1", "-p", "max_episode_steps:=50",
                                      "-p", "learning_starts:=100"])
    assert trainer.wait(timeout=180) == 0, procs.log("trainer")
    bundles = sorted((out / "bundles").iterdir())
    assert [b.name for b in bundles] == ["step_00000100", "step_00000200"]
    lis.wait_for(lambda: lis.diag.get("agent_0_policy", {}).get("bundle") == str(bundles[-1]), 20,
                 "agent 0 switched to the trainer's last bundle")
    # the trainer reports on /diagnostics too, under its node name
    lis.wait_for(lambda: lis.diag.get("trainer", {}).get("step") == "200", 20, "the trainer's final status")
    assert lis.diag["trainer"]["steps_total"] == "200" and "eum" in lis.diag["trainer"]


def test_launch_file_uses_the_launcher_defaults():
    """`launch` is not in the PyPI ROS set: check the file compiles and takes every sim default from the
    same module the stack launcher uses, so the two cannot drift."""
    import ast

    from moma_bringup import defaults, stack
    src = (REPO / "ros_ws/src/moma_bringup/launch/stack.launch.py").read_text()
    tree = ast.parse(src)
    compile(tree, "stack.launch.py", "exec")
    assert "defaults.SIM" in src and "defaults.NAMESPACE" in src
    assert {"task", "mode", "action_timeout", "episodes", "realtime_factor", "seed"} <= set(defaults.SIM)
    assert stack.defaults is defaults
    installed = REPO / "ros_ws/install/moma_bringup/share/moma_bringup/launch/stack.launch.py"
    assert installed.is_file()  # colcon installs it for `ros2 launch moma_bringup stack.launch.py`


def test_volatile_publishers_and_param_set_change_omega_and_the_owner_validates(ros, actor_and_bundle):
    """`ros2 topic pub` (volatile by default in Jazzy), rqt and Foxglove publish volatile: the owner (the sim)
    matches them. `ros2 param set /moma/sim preference ...` is the SetParameters service: a bad value is
    refused with a reason and changes nothing."""
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 20, 120, "stepping")
    on_both = lambda omega: all(lis.diag.get(f"agent_{i}_policy", {}).get("omega") == omega for i in range(2))
    lis.wait_for(lambda: lis.node.count_subscribers("/moma/preference") >= 1, 20, "the owner's subscription")
    lis.publish_volatile_preference([0.8, 0.2])
    lis.wait_for(lambda: on_both("[0.8, 0.2]"), 15, "omega (0.8, 0.2) from a volatile publisher on both agents")
    client = lis.node.create_client(SetParameters, "/moma/sim/set_parameters")
    assert client.wait_for_service(timeout_sec=20)

    def param_set(values):
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values)
        fut = client.call_async(SetParameters.Request(parameters=[ParameterMsg(name="preference", value=value)]))
        lis.wait_for(lambda: fut.done(), 20, "the SetParameters answer")
        return fut.result().results[0]

    bad = param_set([-1.0, 2.0])
    assert not bad.successful and "negative" in bad.reason
    off = param_set([1.0, 3.0])  # off the simplex: refused with the reason, not normalised to (0.25, 0.75)
    assert not off.successful and off.reason.startswith("preference [1.0, 3.0] sums to 4, not 1"), off.reason
    good = param_set([0.25, 0.75])
    assert good.successful, good.reason
    lis.wait_for(lambda: on_both("[0.25, 0.75]"), 15, "omega (0.25, 0.75) from ros2 param set on both agents")
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("preference") == "[0.25, 0.75]", 10, "the owner's omega")
    assert lis.diag["sim"]["rejected_preferences"] == "2"


def test_an_agent_that_never_gets_the_owners_omega_gets_zero_torque_and_error(ros, actor_and_bundle):
    """No mixed omegas: agent 1 cannot hear the owner (its active_preference remapped away) and keeps its
    initial omega; after the re-ask window the sim zeroes its torque every step and /diagnostics says ERROR."""
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000, action_timeout=0.1))
    procs.start("agent_0", policy_cmd(path, 0))
    deaf = policy_cmd(path, 1, initial_preference=[1.0, 0.0]) + ["-r", "/moma/active_preference:=/elsewhere"]
    procs.start("agent_1", deaf)
    lis.wait_for(lambda: int(lis.diag.get("sim/agent_1", {}).get("preference_disagreements", 0)) >= 5, 60,
                 "the sim zeroing agent 1's torque")
    lis.wait_for(lambda: lis.levels.get("sim/agent_1") == 2, 10, "ERROR for agent 1 in /diagnostics")
    # agent 0 is never blamed for omega (under load it may miss a 0.1 s deadline: a WARN, not this)
    assert "preference_disagreements" not in lis.diag["sim/agent_0"]


def test_the_sim_owns_the_active_bundle(ros, actor_and_bundle, second_bundle):
    """The active bundle is a parameter of omega's owner: it follows announcements (moma-announce), an agent
    restarted mid-run loads it (not its start-up bundle), `ros2 param set` swaps every agent, and a bad value is
    refused with its reason."""
    import os
    import signal
    import subprocess

    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter
    from conftest import BIN
    procs, lis = ros
    _, first = actor_and_bundle
    first, second = str(first.resolve()), str(second_bundle.resolve())
    procs.start("sim", sim_cmd(episodes=0, max_episode_steps=100000))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(first, i))
    lis.wait_for(lambda: min(len(lis.actions[0]), len(lis.actions[1])) > 20, 120, "stepping")
    bundle_of = lambda i: lis.diag.get(f"agent_{i}_policy", {}).get("bundle")

    call = lambda srv, name, request: lis.call(srv, f"/moma/sim/{name}", request)
    param = lambda: call(GetParameters, "get_parameters", GetParameters.Request(names=["policy_bundle"])).values[0].string_value
    set_bundle = lambda v: call(SetParameters, "set_parameters", SetParameters.Request(
        parameters=[Parameter("policy_bundle", value=v).to_parameter_msg()])).results[0]
    announce = subprocess.run([str(BIN / "moma-announce"), second, "--expect", "3", "--wait", "20"], env=procs.env,
                              capture_output=True, text=True, timeout=90)
    assert announce.returncode == 0, announce.stdout + announce.stderr
    lis.wait_for(lambda: bundle_of(0) == bundle_of(1) == second, 20, "both agents on the announced bundle")
    lis.wait_for(lambda: param() == second, 20, "the owner's parameter following the announcement")
    os.kill(procs.procs["agent_1"].pid, signal.SIGKILL)
    procs.procs["agent_1"].wait(timeout=5)
    lis.diag.pop("agent_1_policy", None)
    procs.start("agent_1_restarted", policy_cmd(first, 1))  # its start-up bundle is the first one
    lis.wait_for(lambda: bundle_of(1) == second, 30, "the restarted agent on the current bundle")
    assert set_bundle(first).successful
    lis.wait_for(lambda: bundle_of(0) == bundle_of(1) == first, 20, "both agents swapped by ros2 param set")
    relative, missing = set_bundle("bundles/x"), set_bundle("/nonexistent")
    assert not relative.successful and "absolute path" in relative.reason
    assert not missing.successful and "/nonexistent" in missing.reason
    assert param() == first
    lis.wait_for(lambda: lis.diag.get("sim", {}).get("rejected_bundles") == "2", 10, "both refusals counted")


def test_without_torch_really_has_no_torch():
    r = subprocess.run(without_torch([PY, "-m", "moma_trainer.trainer_node"]), capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "this host has no torch" in r.stderr, r.stdout + r.stderr
