"""moma-pref W1 W2 ...: ask the sim (omega's owner) to act with preference omega, and report its verdict.

omega must be a point of the simplex (finite values >= 0 summing to 1, one per objective; moma_ac.deploy.omega's
rule, on every path: nothing is normalised). moma-pref checks what it can alone (all but the number of objectives),
publishes the request on the preference topic (latched), and waits for the sim's verdict on preference_verdict:
accepted, once the latched active_preference equals the request (exit 0), or refused with the sim's reason
(exit 2, as for a request it refuses itself); no sim or no verdict within --wait: exit 1. The sim applies
the newest request once per control tick: one that another publisher's newer request replaced before that tick is
"superseded by <id>" (exit 2, with the reason; it is not sent again, which would fight the other publisher).
--hold then stays up as the latched publisher; --ramp S moves omega there in a straight line from the sim's
current (active) omega over S seconds, one step per 1/--rate s (default 20 Hz: at most one change per control
period of every task here), each step a whole omega that the sim switches all agents to on one control step.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import uuid

import numpy as np
from std_msgs.msg import Float32MultiArray, String

from moma_ac.deploy.omega import validate
from moma_ac.util.cli_args import add_omega
from moma_ac.util.errors import MomaError
from moma_common import graph

REFUSED, UNREACHED = 2, 1
RESEND_S = 0.5  # the request is sent again (same id) this often until its verdict comes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="moma-pref", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_omega(p, "the omega to act with", flag="omega", positional=True)
    p.add_argument("--namespace", default=graph.DEFAULT_NAMESPACE, help="ROS namespace of the stack (moma-stack up --namespace)")
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the sim, then for its verdict")
    p.add_argument("--expect", type=int, default=1, help="wait until this many subscribers are matched")
    p.add_argument("--hold", action="store_true", help="once accepted, stay up (Ctrl-C to stop) so late joiners get it")
    p.add_argument("--ramp", type=float, metavar="SECONDS", help="move there linearly from the active omega")
    p.add_argument("--rate", type=float, default=20.0, help="--ramp: omega steps per second (default 20)")
    args = p.parse_args(argv)
    w = np.asarray(args.omega, dtype=np.float64)
    try:
        validate(w, w.size)  # the rule but for the number of objectives, which the sim's task decides
    except MomaError as e:
        print(f"moma-pref: error: {e}", file=sys.stderr)
        return REFUSED
    if args.ramp is not None and not (np.isfinite(args.ramp) and args.ramp > 0 and np.isfinite(args.rate)
                                      and args.rate > 0):
        print("moma-pref: error: --ramp and --rate must be > 0", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from moma_ac.util import stop

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # rclpy's shut the context down under the waits
    stop.install()  # SIGINT and SIGTERM alike: waiting, one line and exit 130 / 143; --hold: its normal end, exit 0
    node = rclpy.create_node("moma_pref")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        return Request(node, ex, args).run(w)
    except KeyboardInterrupt as e:
        e = stop.as_interrupted(e)
        print(f"moma-pref: interrupted by {stop.signal_name(e.signum)}", file=sys.stderr)
        return e.exit_code
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


class Request:
    """One moma-pref run on its node: the sim's active omega and verdicts followed, the request published."""

    def __init__(self, node, ex, args):
        self.node, self.ex, self.args = node, ex, args
        ns = args.namespace
        self.topic, self.verdict_topic = graph.preference_topic(ns), graph.preference_verdict_topic(ns)
        self.active_topic = graph.active_preference_topic(ns)
        self.active, self.verdicts = [], {}
        node.create_subscription(Float32MultiArray, self.active_topic,
                                 lambda m: self.active.append(np.asarray(m.data, dtype=np.float32)), graph.LATCHED)
        node.create_subscription(String, self.verdict_topic, self.on_verdict, graph.VERDICTS)
        self.pub = node.create_publisher(Float32MultiArray, self.topic, graph.LATCHED)

    def on_verdict(self, msg: String) -> None:
        v = json.loads(msg.data)
        self.verdicts[v.get("id", "")] = v

    def spin_until(self, done, deadline: float) -> bool:
        while not done() and time.monotonic() < deadline:
            self.ex.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))
        return done()

    def run(self, w: np.ndarray) -> int:
        args = self.args
        need_active = args.ramp is not None
        if not self.spin_until(lambda: self.pub.get_subscription_count() >= args.expect and
                               (self.active or not need_active), time.monotonic() + args.wait):
            if need_active and not self.active:
                print(f"moma-pref: error: no active omega on {self.active_topic} within {args.wait:g} s (is the sim "
                      f"running? {graph.ros_environment()})", file=sys.stderr)
            else:
                print(graph.no_subscriber_message("moma-pref", self.topic, args.expect,
                                                  self.pub.get_subscription_count(), args.wait), file=sys.stderr)
            return UNREACHED
        if need_active:
            start = self.active[-1].astype(np.float64)
            try:
                validate(w, start.size)  # the sim's number of objectives is the active omega's
            except MomaError as e:
                print(f"moma-pref: error: {e}", file=sys.stderr)
                return REFUSED
            t0 = time.monotonic()
            steps = self.ramp(start, w)
            what = (f"ramp {np.round(start, 4).tolist()} -> {np.round(w, 4).tolist()} in {len(steps)} steps over "
                    f"{time.monotonic() - t0:.2f} s")
        else:
            what = f"preference {w.tolist()}"
        rid = f"moma-pref/{uuid.uuid4().hex}"
        request = graph.preference_request(w, rid)  # the last (or only) omega: its verdict is awaited
        want = w.astype(np.float32)
        deadline = time.monotonic() + args.wait
        # the sim reads `preference` best effort, so that publishers of every QoS match: a sample can be lost (one
        # sent before the sim's reader matched this writer is). Sent again with its id until the verdict comes;
        # the sim judges an id once
        self.pub.publish(request)
        while not self.spin_until(lambda: rid in self.verdicts, min(deadline, time.monotonic() + RESEND_S)) \
                and time.monotonic() < deadline:
            self.pub.publish(request)
        if rid not in self.verdicts:
            print(f"moma-pref: error: {what} published to {self.pub.get_subscription_count()} subscriber(s), but "
                  f"no verdict from the sim on {self.verdict_topic} within {args.wait:g} s ({graph.ros_environment()})",
                  file=sys.stderr)
            return UNREACHED
        verdict = self.verdicts[rid]
        if not verdict["accepted"] and verdict["reason"].startswith("superseded"):
            print(f"moma-pref: error: {what} was not applied: {verdict['reason']} (another publisher's newer request "
                  f"came first; active omega now {verdict.get('active')})", file=sys.stderr)
            return REFUSED
        if not verdict["accepted"]:
            print(f"moma-pref: error: the sim refused {what}: {verdict['reason']}", file=sys.stderr)
            return REFUSED
        if not self.spin_until(lambda: self.active and np.array_equal(self.active[-1], want), deadline):
            print(f"moma-pref: error: the sim accepted {what}, but {self.active_topic} did not show it within "
                  f"{args.wait:g} s (now {self.active[-1].tolist() if self.active else None})", file=sys.stderr)
            return UNREACHED
        print(f"{what} -> {self.pub.get_subscription_count()} subscriber(s): accepted by the sim, active_preference "
              f"now {[round(float(x), 6) for x in want]}", flush=True)
        if args.hold:  # stay up as the latched publisher, so that a sim restarted later gets this omega
            from rclpy.executors import ExternalShutdownException
            print("holding (Ctrl-C to stop)", flush=True)
            try:
                while True:
                    self.ex.spin_once(timeout_sec=1.0)
            except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C: rclpy's handler may shut the context
                pass
        return 0

    def ramp(self, start: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Publish the ramp's omegas but the last at --rate (paced by the wall clock: step k at t0 + k / rate, not by
        sleeps adding up); the last is run()'s request, whose verdict it waits for."""
        from moma_ac.deploy.omega import ramp

        steps = ramp(start, target, self.args.ramp, self.args.rate)
        t0 = time.monotonic()
        for k, omega in enumerate(steps):
            while time.monotonic() < t0 + k / self.args.rate:
                self.ex.spin_once(timeout_sec=t0 + k / self.args.rate - time.monotonic())
            if k < len(steps) - 1:
                self.pub.publish(Float32MultiArray(data=[float(x) for x in omega]))
        return steps


if __name__ == "__main__":
    raise SystemExit(main())
