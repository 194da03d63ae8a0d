"""moma-stack estop [--release]: call the sim's ~/estop service (std_srvs/SetBool) and print its answer.

Exit 0: the sim answered success; 1: no sim's service (or no answer) within --wait; 2: the sim refused.
"""
from __future__ import annotations

import sys
import time

from moma_common import graph

NO_SIM, REFUSED = 1, 2


def estop_service(namespace: str) -> str:
    return f"{graph.topic(namespace, graph.SIM_NODE)}/estop"


def call_estop(engage: bool, namespace: str, wait: float) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool

    what = "estop" if engage else "estop --release"
    name = estop_service(namespace)
    rclpy.init()
    node = rclpy.create_node("moma_estop")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        client = node.create_client(SetBool, name)
        if not client.wait_for_service(timeout_sec=wait):
            print(f"moma-stack {what}: error: no sim found: service {name} not available after {wait:g} s; looked on "
                  f"{graph.ros_environment()}. Is the stack running with another ROS_DOMAIN_ID / discovery range, "
                  "or another --namespace?", file=sys.stderr)
            return NO_SIM
        future = client.call_async(SetBool.Request(data=engage))
        deadline = time.monotonic() + wait
        while not future.done() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if not future.done():
            print(f"moma-stack {what}: error: {name} did not answer within {wait:g} s", file=sys.stderr)
            return NO_SIM
        answer = future.result()
        if not answer.success:
            print(f"moma-stack {what}: error: the sim refused: {answer.message}", file=sys.stderr)
            return REFUSED
        print(f"{name}: {answer.message}", flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
