"""Fault-injection relay for tests (issue 17 section 5; not part of the production nodes): sits between the sim
and the agents and drops or delays a fraction of the observation and action messages, as a lossy, slow link
would.

The sim keeps its topics; each agent is remapped onto the relay's side (`relay_remaps(i)`):
  sim --/moma/agent_i/observation--> relay --/relay/agent_i/observation--> agent i
  sim <--/moma/agent_i/action------- relay <--/relay/agent_i/action------- agent i
Every message is dropped with probability --loss (seeded), else forwarded after --delay-ms. Counts per agent and
direction (forwarded, dropped, and the stamps of each) are written atomically to --stats every second and at exit.

    python tests/helpers/fault_relay.py --agents 2 --loss 0.05 --delay-ms 2 --seed 0 --stats relay.json
"""
from __future__ import annotations

import argparse
import heapq
import itertools
import json
import os
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from moma_common import graph
from moma_interfaces.msg import AgentAction, AgentObservation

SIM_NS, RELAY_NS = "/moma", "/relay"


def relay_remaps(agent: int) -> list[str]:
    """ros-args that put agent `agent`'s observation and action topics on the relay's side."""
    return ["-r", f"{graph.observation_topic(SIM_NS, agent)}:={graph.observation_topic(RELAY_NS, agent)}",
            "-r", f"{graph.action_topic(SIM_NS, agent)}:={graph.action_topic(RELAY_NS, agent)}"]


class DelayLine:
    """Publishes each message `delay` seconds after it was handed in, from its own thread (in order)."""

    def __init__(self, delay: float):
        self.delay, self.queue, self.seq = delay, [], itertools.count()
        self.cond = threading.Condition()
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def put(self, pub, msg) -> None:
        if self.delay <= 0:
            pub.publish(msg)
            return
        with self.cond:
            heapq.heappush(self.queue, (time.monotonic() + self.delay, next(self.seq), pub, msg))
            self.cond.notify()

    def _run(self) -> None:
        while self.running:
            with self.cond:
                while self.running and (not self.queue or self.queue[0][0] > time.monotonic()):
                    self.cond.wait(timeout=self.queue[0][0] - time.monotonic() if self.queue else 0.1)
                if not self.running:
                    return
                _, _, pub, msg = heapq.heappop(self.queue)
            pub.publish(msg)

    def close(self) -> None:
        with self.cond:
            self.running = False
            self.cond.notify()
        self.thread.join(timeout=2)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=int, required=True)
    p.add_argument("--loss", type=float, default=0.0, help="probability of dropping each message")
    p.add_argument("--delay-ms", type=float, default=0.0, help="added delay of every forwarded message")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spare-start", action="store_true", help="never drop stamp 0 (the start-up handshake, and the "
                   "step a lockstep sim asks again when unpaused): every dropped message is then a running step's")
    p.add_argument("--stats", required=True, help="JSON file of the counts")
    p.add_argument("--control-qos", choices=graph.CONTROL_QOS, default="reliable",
                   help="the sim's control_qos (best_effort in realtime)")
    a = p.parse_args()
    rclpy.init()
    node = rclpy.create_node("fault_relay")
    rng = np.random.default_rng(a.seed)
    line = DelayLine(a.delay_ms / 1e3)
    stats = {f"agent_{i}": {d: {"forwarded": 0, "dropped": 0, "forwarded_stamps": [], "dropped_stamps": []}
                            for d in ("observation", "action")} for i in range(a.agents)}

    def forward(i: int, direction: str, pub, msg) -> None:
        s = stats[f"agent_{i}"][direction]
        stamp = graph.stamp_to_ns(msg.header.stamp)
        if rng.random() < a.loss and not (a.spare_start and stamp == 0):
            s["dropped"] += 1
            s["dropped_stamps"].append(stamp)
            return
        s["forwarded"] += 1
        s["forwarded_stamps"].append(stamp)
        line.put(pub, msg)

    # the sim's control QoS on both sides (a reliable link loses nothing but what the relay drops)
    qos = graph.control_profile(a.control_qos, graph.LOCKSTEP.depth if a.control_qos == "reliable" else 1)
    for i in range(a.agents):
        to_agent = node.create_publisher(AgentObservation, graph.observation_topic(RELAY_NS, i), qos)
        to_sim = node.create_publisher(AgentAction, graph.action_topic(SIM_NS, i), qos)
        node.create_subscription(AgentObservation, graph.observation_topic(SIM_NS, i),
                                 lambda m, i=i, pub=to_agent: forward(i, "observation", pub, m), qos)
        node.create_subscription(AgentAction, graph.action_topic(RELAY_NS, i),
                                 lambda m, i=i, pub=to_sim: forward(i, "action", pub, m), qos)

    def write_stats() -> None:
        tmp = f"{a.stats}.tmp"
        with open(tmp, "w") as f:
            json.dump(stats, f)
        os.replace(tmp, a.stats)

    node.create_timer(1.0, write_stats)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        line.close()
        write_stats()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
