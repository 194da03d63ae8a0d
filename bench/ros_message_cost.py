"""CPU per answered message of one agent process, by executor and message type, beside our policy_node.

What bounds the lockstep rate on a 2-core machine is the CPU each process spends per message (sim and
agents share the cores). A driver publishes one observation, waits for the answer, repeats; the agent's
CPU time (from /proc) over N round trips gives its cost per message:

    python bench/ros_message_cost.py [--messages 5000]
prints one line per agent variant: `agent_cpu_ms_per_message=... round_trips_per_s=... (variant)`.
Variants: the reference echo's loop (rclpy.spin, default executor, Float32MultiArray), the same with
rclpy's EventsExecutor, an EventsExecutor echo of the stack's own messages (moma_interfaces AgentObservation -> AgentAction), and our
policy_node (bundle HalfCheetah-2x3, agent 0).
"""
from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from pathlib import Path

from common import cpu_seconds, proc_stat

REPO = Path(__file__).resolve().parents[1]
NAMES = ["bthigh", "bshin", "bfoot", "fthigh", "rootx", "rootz", "rooty"]  # agent 0 of HalfCheetah-2x3


def echo_agent(executor: str, joint_state: bool) -> None:
    import rclpy
    from rclpy.node import Node
    from moma_common import graph
    rclpy.init()
    node = Node("echo_agent")
    if joint_state:  # the stack's own messages (moma_interfaces), as our policy node sends them
        from array import array
        from moma_interfaces.msg import AgentAction as Out, AgentObservation as In
        out = Out(name=["bthigh", "bshin", "bfoot"], preference=array("f", [0.5, 0.5]))

        def answer(m):
            out.header.stamp, out.sim_run = m.header.stamp, m.sim_run
            out.control = array("d", [0.1, 0.2, 0.3])
            pub.publish(out)
    else:
        from std_msgs.msg import Float32MultiArray as In, Float32MultiArray as Out
        out = Out()

        def answer(m):
            out.data = list(m.data[:3])  # what the reference echo does
            pub.publish(out)
    pub = node.create_publisher(Out, graph.action_topic(graph.DEFAULT_NAMESPACE, 0), graph.LOCKSTEP)
    node.create_subscription(In, graph.observation_topic(graph.DEFAULT_NAMESPACE, 0), answer, graph.LOCKSTEP)
    try:
        if executor == "default":
            rclpy.spin(node)
        else:
            from rclpy.experimental import EventsExecutor
            ex = EventsExecutor()
            ex.add_node(node)
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
    except Exception:  # interrupted
        pass


def drive(agent_pid: int, domain_id: int, joint_state: bool, messages: int) -> tuple[float, float]:
    """Round trips against the agent process; returns (agent CPU ms per message, round trips per s)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from moma_common import graph
    if joint_state:
        from moma_interfaces.msg import AgentAction as Out, AgentObservation as Msg
        msg = Msg(name=NAMES, sim_run="bench")
        msg.position, msg.velocity = [0.1] * len(NAMES), [0.1] * len(NAMES)
        msg.position[NAMES.index("rootx")] = msg.velocity[NAMES.index("fthigh")] = float("nan")  # not observed
    else:
        from std_msgs.msg import Float32MultiArray as Msg, Float32MultiArray as Out
        msg = Msg(data=[0.0] * 12)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node("driver", context=ctx)
    pub = node.create_publisher(Msg, graph.observation_topic(graph.DEFAULT_NAMESPACE, 0), graph.LOCKSTEP)
    got = [0]
    node.create_subscription(Out, graph.action_topic(graph.DEFAULT_NAMESPACE, 0),
                             lambda _m: got.__setitem__(0, got[0] + 1), graph.LOCKSTEP)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    step = [0]

    def round_trip(timeout: float) -> bool:
        want = got[0] + 1
        if joint_state:
            graph.ns_to_stamp(step[0] * 10_000_000, msg.header.stamp)
        pub.publish(msg)
        end = time.monotonic() + timeout
        while got[0] < want and time.monotonic() < end:
            ex.spin_once(timeout_sec=timeout)
        return got[0] >= want

    deadline = time.monotonic() + 60  # discovery, and the policy node loading its bundle
    while not round_trip(0.2):
        if time.monotonic() > deadline:
            sys.exit("the agent never answered")
    for step[0] in range(1, 501):  # warm-up
        round_trip(5.0)
    c0, t0 = cpu_seconds(proc_stat(agent_pid)), time.perf_counter()
    for step[0] in range(501, 501 + messages):
        if not round_trip(5.0):
            sys.exit("an answer was lost")
    dt = time.perf_counter() - t0
    cpu_ms = 1e3 * (cpu_seconds(proc_stat(agent_pid)) - c0) / messages
    ex.shutdown()
    node.destroy_node()
    ctx.try_shutdown()
    return cpu_ms, messages / dt


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--messages", type=int, default=5000)
    p.add_argument("--role", default="main", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.role != "main":
        executor, kind = a.role.split(":")
        return echo_agent(executor, kind == "joint_state")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the driver's context, like the agents'
    bundle = REPO / "bundles" / "HalfCheetah-2x3"
    variants = [
        ("reference echo loop: rclpy.spin, default executor, Float32MultiArray", False,
         [sys.executable, __file__, "--role", "default:float32"]),
        ("EventsExecutor spin_once, Float32MultiArray", False, [sys.executable, __file__, "--role", "events:float32"]),
        ("EventsExecutor spin_once, AgentObservation -> AgentAction (ours)", True, [sys.executable, __file__, "--role", "events:joint_state"]),
        ("our policy_node (HalfCheetah-2x3 bundle, agent 0)", True,
         [sys.executable, "-m", "moma_agents.policy_node", "--ros-args", "-p", f"bundle:={bundle}", "-p", "agent:=0"]),
    ]
    for label, joint_state, cmd in variants:
        dom = random.randint(101, 200)
        env = {**os.environ, "ROS_DOMAIN_ID": str(dom), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        agent = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            cpu_ms, rate = drive(agent.pid, dom, joint_state, a.messages)
            print(f"agent_cpu_ms_per_message={cpu_ms:.3f} round_trips_per_s={rate:.0f} ({label})", flush=True)
        finally:
            agent.kill()  # the echo variants have no signal handling of their own; SIGKILL always ends them
            agent.wait()


if __name__ == "__main__":
    main()
