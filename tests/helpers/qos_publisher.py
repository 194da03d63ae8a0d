"""A preference publisher of a given QoS, as other tools would be (test tool): waits for a subscriber of
`preference`, sends one request with an id --sends times (0.5 s apart, stopping once answered; as moma-pref does,
for a best-effort reader may lose a sample), waits for the sim's verdict on preference_verdict and prints it as
JSON. Exit 0 when a verdict came, 1 when no subscriber or no verdict within --wait.

    python tests/helpers/qos_publisher.py --reliability best_effort --durability volatile --id X 0.3 0.7
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32MultiArray, String

from moma_common import graph


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("omega", type=float, nargs="+")
    p.add_argument("--reliability", choices=["reliable", "best_effort"], required=True)
    p.add_argument("--durability", choices=["volatile", "transient_local"], required=True)
    p.add_argument("--id", required=True)
    p.add_argument("--sends", type=int, default=1, help="send the request at least this often (the sim judges an id once)")
    p.add_argument("--wait", type=float, default=30.0)
    a = p.parse_args()
    rclpy.init()
    node = rclpy.create_node("qos_preference_publisher")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=getattr(ReliabilityPolicy, a.reliability.upper()),
                     durability=getattr(DurabilityPolicy, a.durability.upper()))
    pub = node.create_publisher(Float32MultiArray, graph.preference_topic(graph.DEFAULT_NAMESPACE), qos)
    verdicts = []
    node.create_subscription(String, graph.preference_verdict_topic(graph.DEFAULT_NAMESPACE),
                             lambda m: verdicts.append(json.loads(m.data)), graph.VERDICTS)
    mine = lambda: [v for v in verdicts if v["id"] == a.id]
    deadline = time.monotonic() + a.wait
    try:
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        if pub.get_subscription_count() < 1:
            print(f"no subscriber of preference with {a.reliability}, {a.durability}", file=sys.stderr)
            return 1
        sent, next_send = 0, time.monotonic()
        while time.monotonic() < deadline and (sent < a.sends or not mine()):
            if time.monotonic() >= next_send:
                pub.publish(graph.preference_request(a.omega, a.id))
                sent, next_send = sent + 1, time.monotonic() + 0.5
            rclpy.spin_once(node, timeout_sec=0.05)
        if not mine():
            print(f"no verdict on {a.id} after {sent} sends", file=sys.stderr)
            return 1
        print(json.dumps({"sends": sent, "verdict": mine()[0]}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
