"""ROS 2 conventions other tools rely on: real namespaces (relative names, `-r __ns:=`), two stacks on one
domain, parameters with descriptors that refuse changes they cannot apply, and watchdogs on a steady clock
(the ROS clock is what the sim publishes)."""
import subprocess
import time

import pytest

from conftest import BIN
from ros_graph import PY, Listener, policy_cmd, sim_cmd
from moma_bringup.stack import ros_args
from moma_common import graph


def robot_cmds(bundle, namespace):
    """A stack started by hand, ROS-style: every node moved by `-r __ns:=`, nothing else."""
    sim = [PY, "-m", "moma_sim.sim_node", *ros_args({"max_episode_steps": 100000, "mode": "realtime"},
                                                       namespace=namespace)]
    agents = [[PY, "-m", "moma_agents.policy_node",
               *ros_args({"bundle": str(bundle), "agent": i}, graph.policy_node_name(i), namespace)] for i in range(2)]
    return sim, agents


def test_two_stacks_side_by_side_on_one_domain(ros, actor_and_bundle, tmp_path):
    """/robot1 from `moma-stack up --namespace`, /robot2 by `-r __ns:=`, same domain: each steps its own episode,
    its nodes and services live under its namespace, and omega sent to /robot2 changes only /robot2."""
    procs, _ = ros
    _, path = actor_and_bundle
    # best effort: the realtime stack's agents answer best effort (moma-stack passes the sim's control QoS)
    lis = {ns: Listener(int(procs.env["ROS_DOMAIN_ID"]), 2, ns, control_qos="best_effort") for ns in ("/robot1", "/robot2")}
    try:
        # realtime (20 Hz): two lockstep stacks stepping flat out beside this process's three listeners starved
        # them on 2 cores (a wait for 50 steps took 26 s of its 30), and nothing here is about lockstep
        procs.start("stack1", [str(BIN / "moma-stack"), "up", str(path), "--namespace", "/robot1",
                               "--max-episode-steps", "100000", "--mode", "realtime"])
        sim, agents = robot_cmds(path, "/robot2")
        procs.start("sim2", sim)
        for i, cmd in enumerate(agents):
            procs.start(f"robot2_agent_{i}", cmd)
        for ns, li in lis.items():
            li.wait_for(lambda li=li: min(len(li.actions[0]), len(li.actions[1])) > 20, 120, f"{ns} stepping")
            li.wait_for(lambda li=li: {"sim", "sim/agent_0", "agent_0_policy", "agent_1_policy"} <= set(li.diag), 20,
                        f"{ns} diagnostics")
        node = lis["/robot1"].node
        want = {(n, ns) for ns in ("/robot1", "/robot2") for n in ("sim", "agent_0_policy", "agent_1_policy")}
        deadline = time.monotonic() + 20  # node names travel on their own discovery topic and can lag the data
        while not want <= set(node.get_node_names_and_namespaces()) and time.monotonic() < deadline:
            time.sleep(0.05)  # polling a graph query (no event to wait on)
        assert want <= set(node.get_node_names_and_namespaces()), node.get_node_names_and_namespaces()
        services = {s for s, _ in node.get_service_names_and_types()}
        assert {"/robot1/sim/reset", "/robot2/sim/reset", "/robot2/sim/set_parameters"} <= services
        pref = subprocess.run([str(BIN / "moma-pref"), "0", "1", "--namespace", "/robot2", "--wait", "20"],
                              env=procs.env, capture_output=True, text=True, timeout=60)
        assert pref.returncode == 0, pref.stdout + pref.stderr
        r1, r2 = lis["/robot1"], lis["/robot2"]
        r2.wait_for(lambda: all(r2.diag.get(f"agent_{i}_policy", {}).get("omega") == "[0.0, 1.0]" for i in range(2)),
                    20, "/robot2's agents on (0, 1)")
        n1 = len(r1.actions[0])
        r1.wait_for(lambda: len(r1.actions[0]) > n1 + 50, 30, "/robot1 still stepping")
        assert {tag for _, tag, _ in r1.actions[0][n1:]} == {r1.actions[0][0][1]}  # /robot1 kept its omega
        assert all(r1.diag[f"agent_{i}_policy"]["omega"] == "[0.5, 0.5]" for i in range(2))
        r2.wait_for(lambda: r2.diag["sim"]["preference"] == "[0.0, 1.0]", 10, "/robot2's owner on (0, 1)")
        assert r1.diag["sim"]["preference"] == "[0.5, 0.5]"
    finally:
        for li in lis.values():
            li.close()


@pytest.mark.parametrize("node, name, value", [("/moma/sim", "task", "Hopper-3x1"), ("/moma/sim", "mode", "realtime"),
                                               ("/moma/sim", "action_timeout", 2.0),
                                               ("/moma/agent_0_policy", "bundle", "/elsewhere")])
def test_parameters_that_cannot_change_at_runtime_refuse_the_change(ros, actor_and_bundle, node, name, value):
    """`ros2 param set` on a start-up parameter is refused with a reason (it used to report success and do
    nothing); `ros2 param describe` shows a description and read_only."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
    from rclpy.parameter import Parameter
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("sim", sim_cmd(max_episode_steps=100000))
    for i in range(2):
        procs.start(f"agent_{i}", policy_cmd(path, i))
    desc = lis.call(DescribeParameters, f"{node}/describe_parameters",
                    DescribeParameters.Request(names=[name])).descriptors[0]
    assert desc.read_only and len(desc.description) > 10
    before = lis.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=[name])).values[0]
    result = lis.call(SetParameters, f"{node}/set_parameters",
                      SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])).results[0]
    assert not result.successful and "read-only" in result.reason
    after = lis.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=[name])).values[0]
    assert after == before


def test_the_sim_refuses_use_sim_time_and_a_value_out_of_range(tmp_path):
    for params, needle in [({"use_sim_time": True}, "use_sim_time is not allowed on the sim"),
                           ({"action_timeout": -1.0}, "out of range")]:
        r = subprocess.run(sim_cmd(**params), capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and needle in r.stderr, r.stdout + r.stderr
        assert len([ln for ln in r.stderr.splitlines() if "[ERROR]" in ln]) == 1


def test_agent_watchdogs_run_on_a_steady_clock_under_use_sim_time(ros, actor_and_bundle):
    """A consumer may set use_sim_time; with no /clock yet (the sim not started, or paused) its ROS clock
    stands still, and a ROS-clock timer would never fire: its diagnostics must still come every second."""
    procs, lis = ros
    _, path = actor_and_bundle
    procs.start("agent_0", policy_cmd(path, 0, use_sim_time=True))
    lis.wait_for(lambda: "agent_0_policy" in lis.diag, 30, "diagnostics from an agent with use_sim_time and no /clock")
