"""The trainer's host in the netns weights test (run inside the sim's network namespace): read a bundle's
weights messages, delete the bundle's files, then send each agent its weights; wait until every agent's
/diagnostics says it runs them, unpause the sim, and write the episode it then runs as JSON to --out.

    python tests/helpers/netns_trainer_host.py --bundle DIR --agents 2 --out result.json
"""
from __future__ import annotations

import argparse
import json
import shutil
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String
from std_srvs.srv import SetBool

from moma_common import graph
from moma_common.weights import messages
from moma_interfaces.msg import PolicyWeights


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--bundle", required=True)
    p.add_argument("--agents", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--timeout", type=float, default=90.0)
    a = p.parse_args()
    msgs = messages(a.bundle)
    shutil.rmtree(a.bundle)  # no file of the new bundle exists anywhere from here on
    rclpy.init()
    node = rclpy.create_node("trainer_host")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    running, episodes = {}, []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: running.update(
        {s.name: dict((k.key, k.value) for k in s.values).get("bundle", "") for s in m.status}), 10)
    node.create_subscription(String, "/moma/episode", lambda m: episodes.append(json.loads(m.data)), graph.EPISODES)
    pubs = [node.create_publisher(PolicyWeights, graph.weights_topic(graph.DEFAULT_NAMESPACE, i), graph.LATCHED)
            for i in range(a.agents)]
    for pub, msg in zip(pubs, msgs):
        pub.publish(msg)  # latched: delivered to each agent whenever it matches

    def spin_until(predicate, what):
        deadline = time.monotonic() + a.timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise SystemExit(f"timed out waiting for {what}")
            ex.spin_once(timeout_sec=0.05)

    on_new = lambda: all(running.get(f"/moma/agent_{i}_policy", "").startswith(f"weights {msgs[i].sha256[:12]}")
                         for i in range(a.agents))
    spin_until(on_new, "every agent on the new weights")
    pause = node.create_client(SetBool, "/moma/sim/pause")
    spin_until(lambda: pause.service_is_ready(), "the sim's pause service")
    for _ in range(4):  # asked again if the answer is lost (Fast DDS, right after discovery): unpausing is idempotent
        fut = pause.call_async(SetBool.Request(data=False))
        deadline = time.monotonic() + 5
        while not fut.done() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if fut.done():
            break
        pause.remove_pending_request(fut)
    spin_until(lambda: episodes, "the episode")
    with open(a.out, "w") as f:
        json.dump({"episode": episodes[0], "running": running}, f)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
