"""A test agent (not a production node): answers agent --agent's observations with zero control, by a script of
ticks. Observation n (its stamp / control_dt) is, by n % --modulus: in --absent, never answered; in --late,
answered one tick late (when observation n + 1 arrives, i.e. after the tick that applied it ran); else answered
at once. So the sim's misses of this agent are known by ticks, whatever the timing. --control C answers observation n
with (-1)^n C on every joint instead of zero (so a held command shows), --die-after N SIGKILLs the process right
after it answered observation N (an agent killed mid-run, at a known tick).

    python tests/helpers/scripted_agent.py --task HalfCheetah-2x3 --agent 1 --modulus 3 --absent 0 --late 1
"""
from __future__ import annotations

import argparse
import os
import signal

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from moma_ac import task_spec
from moma_ac.deploy.deadline import observation_of
from moma_common import graph
from moma_interfaces.msg import AgentAction, AgentObservation


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--task", required=True)
    p.add_argument("--agent", type=int, required=True)
    p.add_argument("--modulus", type=int, default=3)
    p.add_argument("--absent", type=int, nargs="*", default=[], help="residues never answered")
    p.add_argument("--late", type=int, nargs="*", default=[], help="residues answered one tick late")
    p.add_argument("--omega", type=float, nargs="+", default=[0.5, 0.5])
    p.add_argument("--control-qos", choices=graph.CONTROL_QOS, default="best_effort")
    p.add_argument("--control", type=float, default=0.0, help="answer observation n with (-1)^n x this")
    p.add_argument("--die-after", type=int, default=-1, help="SIGKILL itself after answering this observation")
    a = p.parse_args()
    spec = task_spec(a.task)
    joints = list(spec.agents[a.agent].actuated_joints)
    rclpy.init()
    node = rclpy.create_node(f"scripted_agent_{a.agent}", namespace=graph.DEFAULT_NAMESPACE)
    qos = graph.control_profile(a.control_qos, 1)
    pub = node.create_publisher(AgentAction, graph.action_topic(graph.RELATIVE, a.agent), qos)
    pending = []  # the late answer, sent when the next observation comes

    def answer(obs: AgentObservation) -> AgentAction:
        n = observation_of(graph.stamp_to_ns(obs.header.stamp), spec.control_dt)
        return AgentAction(header=obs.header, sim_run=obs.sim_run, name=joints, preference=a.omega,
                           control=[a.control * (-1) ** n] * len(joints))

    def on_observation(obs: AgentObservation) -> None:
        n = observation_of(graph.stamp_to_ns(obs.header.stamp), spec.control_dt)
        while pending:
            pub.publish(pending.pop())
        if n % a.modulus in a.absent:
            return
        if n % a.modulus in a.late:
            pending.append(answer(obs))
            return
        pub.publish(answer(obs))
        if n == a.die_after:
            print(f"answered observation {n}: killing myself", flush=True)
            os.kill(os.getpid(), signal.SIGKILL)

    node.create_subscription(AgentObservation, graph.observation_topic(graph.RELATIVE, a.agent), on_observation, qos)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
