"""moma-pref W1 W2 ...: publish a preference omega on the preference topic (latched).

Exits once every matched policy node acknowledged it; --hold keeps publishing for late joiners.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import rclpy
from rclpy.duration import Duration
from std_msgs.msg import Float32MultiArray

from moma_common import graph


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-pref", description=__doc__)
    p.add_argument("weights", type=float, nargs="+")
    p.add_argument("--namespace", default=graph.DEFAULT_NAMESPACE)
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for policy nodes")
    p.add_argument("--expect", type=int, default=1, help="wait until this many subscribers are matched")
    p.add_argument("--hold", action="store_true", help="stay up (Ctrl-C to stop) so late joiners get it")
    args = p.parse_args(argv)
    w = np.asarray(args.weights)
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
        print("moma-pref: error: weights must be finite, >= 0 and not all zero", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node("moma_pref")
    try:
        pub = node.create_publisher(Float32MultiArray, graph.preference_topic(args.namespace), graph.LATCHED)
        deadline = time.monotonic() + args.wait
        while pub.get_subscription_count() < args.expect and time.monotonic() < deadline:
            time.sleep(0.05)
        pub.publish(Float32MultiArray(data=[float(x) for x in w]))
        acked = pub.wait_for_all_acked(Duration(seconds=max(0.1, deadline - time.monotonic())))
        print(f"preference {w.tolist()} -> {pub.get_subscription_count()} subscriber(s)"
              f"{'' if acked else ' (not all acknowledged)'}")
        if args.hold:
            try:
                while True:
                    time.sleep(1.0)
            except KeyboardInterrupt:
                pass
        return 0 if acked else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
