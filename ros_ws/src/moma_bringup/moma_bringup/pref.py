"""moma-pref W1 W2 ...: publish a preference omega on the preference topic (latched).

Exits once every matched subscriber acknowledged it; --hold keeps publishing for late joiners; --ramp S moves
omega there in a straight line from the sim's current (active) omega over S seconds, one step per 1/--rate s
(default 20 Hz: at most one change per control period of every task here), each step a whole omega that the sim
switches all agents to on one control step.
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
    p.add_argument("--ramp", type=float, metavar="SECONDS", help="move there linearly from the active omega")
    p.add_argument("--rate", type=float, default=20.0, help="--ramp: omega steps per second (default 20)")
    args = p.parse_args(argv)
    w = np.asarray(args.weights)
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
        print("moma-pref: error: weights must be finite, >= 0 and not all zero", file=sys.stderr)
        return 2
    msg = Float32MultiArray(data=[float(x) for x in w])
    if args.ramp is not None:
        if not (np.isfinite(args.ramp) and args.ramp > 0 and np.isfinite(args.rate) and args.rate > 0):
            print("moma-pref: error: --ramp and --rate must be > 0", file=sys.stderr)
            return 2
        return run_ramp(args, w / w.sum())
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

def run_ramp(args, target: np.ndarray) -> int:
    """Read the owner's active omega (latched), then publish the ramp's omegas at --rate on the preference topic."""
    import time

    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor

    from moma_ac.deploy.omega import ramp

    rclpy.init()
    node = rclpy.create_node("moma_pref")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        active = []
        node.create_subscription(Float32MultiArray, graph.active_preference_topic(args.namespace),
                                 lambda m: active.append(np.asarray(m.data, dtype=np.float64)), graph.LATCHED)
        topic = graph.preference_topic(args.namespace)
        pub = node.create_publisher(Float32MultiArray, topic, graph.LATCHED)
        deadline = time.monotonic() + args.wait
        while (not active or pub.get_subscription_count() < args.expect) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if not active:
            print(f"moma-pref: error: no active omega on {graph.active_preference_topic(args.namespace)} within "
                  f"{args.wait:g} s (is the sim running? {graph.ros_environment()})", file=sys.stderr)
            return 1
        if pub.get_subscription_count() < args.expect:
            print(graph.no_subscriber_message("moma-pref", topic, args.expect, pub.get_subscription_count(), args.wait),
                  file=sys.stderr)
            return 1
        start = active[-1]
        if start.shape != target.shape:
            print(f"moma-pref: error: the active omega has {start.size} values, not {target.size}", file=sys.stderr)
            return 2
        steps = ramp(start, target, args.ramp, args.rate)
        t0 = time.monotonic()
        for k, omega in enumerate(steps):  # paced by the wall clock (step k at t0 + k / rate), not by sleeps adding up
            while time.monotonic() < t0 + k / args.rate:
                ex.spin_once(timeout_sec=t0 + k / args.rate - time.monotonic())
            pub.publish(Float32MultiArray(data=[float(x) for x in omega]))
        acked = pub.wait_for_all_acked(Duration(seconds=args.wait))
        print(f"ramp {np.round(start, 4).tolist()} -> {np.round(target, 4).tolist()} in {len(steps)} steps over "
              f"{time.monotonic() - t0:.2f} s{'' if acked else ' (not all acknowledged)'}")
        return 0 if acked else 1
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
