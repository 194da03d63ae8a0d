"""moma-pref W1 W2 ...: publish a preference omega on the preference topic (latched).

Exits once every matched policy node acknowledged it; --hold keeps publishing for late joiners.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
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
    msg = Float32MultiArray(data=[float(x) for x in w])
    if args.hold:  # stay up as the latched publisher, so nodes that join later get this omega
        import rclpy
        rclpy.init()
        node = rclpy.create_node("moma_pref")
        node.create_publisher(Float32MultiArray, graph.preference_topic(args.namespace), graph.LATCHED).publish(msg)
        print(f"preference {w.tolist()} published; holding (Ctrl-C to stop)")
        try:
            rclpy.spin(node)
        except KeyboardInterrupt:
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
        return 0
    topic = graph.preference_topic(args.namespace)
    count, acked = graph.publish_latched(Float32MultiArray, topic, msg, args.expect, args.wait)
    if count < args.expect:
        print(graph.no_subscriber_message("moma-pref", topic, args.expect, count, args.wait), file=sys.stderr)
        return 1
    print(f"preference {w.tolist()} -> {count} subscriber(s){'' if acked else ' (not all acknowledged)'}")
    return 0 if acked else 1

if __name__ == "__main__":
    raise SystemExit(main())
