"""announce_bundle BUNDLE: verify a bundle and announce it on policy_bundle (running agents hot-swap)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from std_msgs.msg import String

from moma_ac import bundle as bundles
from moma_ac.errors import MomaError
from moma_common import graph


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-announce", description=__doc__)
    p.add_argument("bundle")
    p.add_argument("--namespace", default=graph.DEFAULT_NAMESPACE)
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for subscribers to acknowledge")
    p.add_argument("--expect", type=int, default=1, help="wait until this many subscribers are matched")
    args = p.parse_args(argv)
    try:
        m = bundles.read_manifest(args.bundle)
        for i in range(len(m["agents"])):
            bundles.load_agent(args.bundle, i)
    except MomaError as e:
        print(f"moma-announce: error: {e}", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node("moma_announce")
    try:
        pub = node.create_publisher(String, graph.bundle_topic(args.namespace), graph.LATCHED)
        deadline = time.monotonic() + args.wait
        while pub.get_subscription_count() < args.expect and time.monotonic() < deadline:
            time.sleep(0.05)  # a CLI waiting for discovery: no executor to block
        pub.publish(String(data=str(Path(args.bundle).resolve())))
        acked = pub.wait_for_all_acked(Duration(seconds=max(0.1, deadline - time.monotonic())))
        print(f"announced {Path(args.bundle).resolve()} to {pub.get_subscription_count()} subscriber(s)"
              f"{'' if acked else ' (not all acknowledged)'}")
        return 0 if acked and pub.get_subscription_count() >= args.expect else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
