"""announce_bundle BUNDLE: verify a bundle and announce it on policy_bundle (running agents hot-swap).

--send-weights sends each agent its own weights instead, over the graph (agent_<i>/policy_weights): for policy
nodes on hosts that do not share this filesystem. Exit codes: 0 = every subscriber acknowledged; 1 = too few
subscribers or acknowledgements; 2 = a bad bundle; 130 / 143 = stopped by SIGINT / SIGTERM."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from std_msgs.msg import String

from moma_ac.deploy import bundle as bundles
from moma_ac.util import stop
from moma_ac.util.cli_args import add_option
from moma_ac.util.errors import MomaError
from moma_common import graph


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-announce", description=__doc__)
    p.add_argument("bundle", metavar="BUNDLE", help="the bundle to switch the team to (moma-export --out)")
    p.add_argument("--namespace", default=graph.DEFAULT_NAMESPACE, help="ROS namespace of the stack (moma-stack up --namespace)")
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for subscribers to acknowledge")
    p.add_argument("--expect", type=int, default=1, help="wait until this many subscribers are matched "
                   "(--send-weights: on each agent's topic; default 1, the agent)")
    add_option(p, "--send-weights", "--weights", action="store_true", help="send each agent its manifest + safetensors file over "
                   "the graph instead of the bundle's path")
    args = p.parse_args(argv)
    try:
        m = bundles.read_manifest(args.bundle)
        for i in range(len(m["agents"])):
            bundles.load_agent(args.bundle, i)
    except MomaError as e:
        print(f"moma-announce: error: {e}", file=sys.stderr)
        return 2
    path = Path(args.bundle).resolve()
    stop.install()  # SIGINT and SIGTERM alike: one line, exit 130 / 143 (nothing announced is half sent)
    try:
        return send_weights(args, path) if args.send_weights else announce(args, path)
    except KeyboardInterrupt as e:
        e = stop.as_interrupted(e)
        print(f"moma-announce: interrupted by {stop.signal_name(e.signum)}", file=sys.stderr)
        return e.exit_code


def announce(args, path: Path) -> int:
    topic = graph.bundle_topic(args.namespace)
    count, acked = graph.publish_latched(String, topic, String(data=str(path)), args.expect, args.wait)
    if count < args.expect:
        print(graph.no_subscriber_message("moma-announce", topic, args.expect, count, args.wait), file=sys.stderr)
        return 1
    print(f"announced {path} to {count} subscriber(s){'' if acked else ' (not all acknowledged)'}")
    return 0 if acked and count >= args.expect else 1

def send_weights(args, path: Path) -> int:
    from moma_common import weights
    from moma_interfaces.msg import PolicyWeights

    msgs = weights.messages(path)
    topics = [graph.weights_topic(args.namespace, m.agent) for m in msgs]
    results = graph.publish_latched_each(PolicyWeights, list(zip(topics, msgs)), args.expect, args.wait)
    missing = [(t, c) for t, (c, _) in zip(topics, results) if c < args.expect]
    for t, c in missing:
        print(graph.no_subscriber_message("moma-announce", t, args.expect, c, args.wait), file=sys.stderr)
    acked = all(a for _, a in results)
    print(f"sent {len(msgs)} agents' weights from {path}{'' if acked else ' (not all acknowledged)'}")
    return 0 if acked and not missing else 1


if __name__ == "__main__":
    raise SystemExit(main())
