"""Floods (issue 37 item 4): the realtime HalfCheetah-2x3 stack (20 Hz) under a flood on `preference` or on an
agent's policy_weights, one window of --seconds per flood kind, on one stack:

    python bench/floods.py [BUNDLE] [--seconds 20]

For each flood: its achieved rate (the flooder process's own count), the sim's steps/s from /diagnostics (its
step_rate at the window's end, and its steps counter over the window) and from counting agent 0's observations
here, agent 0's answers/s and answer latency (bench/ros.py's AnswerLatency), the sim's log lines/s (lines of
[moma.sim] in the stack's log) and the verdicts seen on preference_verdict. The preference floods carry a request id
each (the worst case: each one gets a verdict); the weights flood sends agent 0's file with one byte changed (each
message is hashed before its refusal: the full verification cost) as fast as one rclpy publisher loop goes.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from common import REPO, Stack
from ros import AnswerLatency

KINDS = ("none", "same omega 1 kHz", "alternating omegas 1 kHz", "policy_weights at max rate")


def flooder(kind: str, seconds: float, bundle: str) -> None:
    """The flood, from its own process (on the inherited ROS_DOMAIN_ID): prints its achieved rate at the end."""
    import rclpy

    from moma_ac.deploy import bundle as bundles
    from moma_common import graph
    from moma_interfaces.msg import PolicyWeights
    from std_msgs.msg import Float32MultiArray
    rclpy.init()
    node = rclpy.create_node("moma_flooder")
    if kind.startswith("policy_weights"):
        manifest_json, files = bundles.weights_files(bundle)
        sha = json.loads(manifest_json)["agents"][0]["sha256"]
        data = bytearray(files[0])
        data[-1] ^= 0xFF  # its sha256 no longer matches: refused after hashing it
        pub = node.create_publisher(PolicyWeights, graph.weights_topic(graph.DEFAULT_NAMESPACE, 0), graph.LATCHED)
        make = lambda k: PolicyWeights(source="flood", agent=0, sha256=sha, manifest_json=manifest_json,
                                       safetensors=bytes(data))
        period = 0.0
    else:
        pub = node.create_publisher(Float32MultiArray, graph.preference_topic(graph.DEFAULT_NAMESPACE), 10)
        omegas = ([0.5, 0.5], [0.5, 0.5]) if kind.startswith("same") else ([0.25, 0.75], [0.75, 0.25])
        make = lambda k: graph.preference_request(omegas[k % 2], f"flood/{k}")
        period = 1e-3
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("flooding", flush=True)
    t0, k = time.monotonic(), 0
    while (now := time.monotonic()) < t0 + seconds:
        if period and now < t0 + k * period:
            time.sleep(min(t0 + k * period - now, 5e-4))
            continue
        pub.publish(make(k))
        k += 1
    print(f"achieved={k / (time.monotonic() - t0):.0f}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def window(stack: Stack, log_path: str, seconds: float, latency: AnswerLatency, counts: dict) -> dict:
    """One window of `seconds` from one sim diagnostics status to another."""
    diag, ex = stack.diag, stack.executor
    drain = time.monotonic() + 2.0  # the statuses queued while the flooder started are old: read them first
    while time.monotonic() < drain:
        ex.spin_once(timeout_sec=0.05)
    first = diag["sim"]
    while diag["sim"] is first:
        ex.spin_once(timeout_sec=0.05)
    t0, steps0 = time.monotonic(), int(diag["sim"]["steps"])
    lines0 = open(log_path).read().count("[moma.sim]")
    latency.seconds.clear()
    latency.recording = True
    for key in counts:
        counts[key] = 0
    while time.monotonic() < t0 + seconds:
        ex.spin_once(timeout_sec=0.05)
    last = diag["sim"]
    while diag["sim"] is last:
        ex.spin_once(timeout_sec=0.05)
    latency.recording = False
    dt = time.monotonic() - t0
    p50, p99 = latency.percentiles_ms()
    return {"diag_rate": float(diag["sim"]["step_rate"]), "steps_rate": (int(diag["sim"]["steps"]) - steps0) / dt,
            "obs_rate": counts["observations"] / dt, "answer_rate": counts["answers"] / dt, "p50": p50, "p99": p99,
            "lines": (open(log_path).read().count("[moma.sim]") - lines0) / dt,
            "verdicts": {k: v for k, v in counts.items() if k.startswith("verdict")},
            "dropped_weights": diag.get("agent_0_policy", {}).get("dropped_weights", "0")}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bundle", nargs="?", default=str(REPO / "bundles" / "HalfCheetah-2x3"))
    p.add_argument("--seconds", type=float, default=20.0, help="each window's length")
    p.add_argument("--flooder", choices=KINDS, help=argparse.SUPPRESS)  # the flood process itself
    a = p.parse_args()
    if a.flooder:
        return flooder(a.flooder, a.seconds, a.bundle)
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import String

    from moma_common import graph
    from moma_interfaces.msg import AgentAction, AgentObservation
    log = tempfile.NamedTemporaryFile("w", prefix="floods_", suffix=".log", delete=False)
    stack = Stack([a.bundle, "--mode", "realtime", "--max-episode-steps", "1000000"], "moma_floods", log=log)
    counts = {"observations": 0, "answers": 0}
    ns = graph.DEFAULT_NAMESPACE

    def count(key):
        def on(_):
            counts[key] = counts.get(key, 0) + 1
        return on

    def on_verdict(m):
        v = json.loads(m.data)
        key = "verdict accepted" if v["accepted"] else "verdict superseded" if v["reason"].startswith("superseded") \
            else "verdict refused"
        counts[key] = counts.get(key, 0) + 1
    stack.node.create_subscription(AgentObservation, graph.observation_topic(ns, 0), count("observations"),
                                   qos_profile_sensor_data)
    stack.node.create_subscription(AgentAction, graph.action_topic(ns, 0), count("answers"), qos_profile_sensor_data)
    stack.node.create_subscription(String, graph.preference_verdict_topic(ns), on_verdict, 1000)
    latency = AnswerLatency(stack.node, 2)
    rows = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and float(stack.diag.get("sim", {}).get("step_rate", 0)) < 15:
            stack.executor.spin_once(timeout_sec=0.05)
        if float(stack.diag.get("sim", {}).get("step_rate", 0)) < 15:
            raise SystemExit("the realtime stack did not start stepping")
        for kind in KINDS:
            flood = None
            if kind != "none":
                flood = subprocess.Popen([sys.executable, __file__, a.bundle, "--flooder", kind, "--seconds",
                                          str(a.seconds + 4)], env=stack.env, stdout=subprocess.PIPE, text=True)
                assert flood.stdout.readline().strip() == "flooding", f"{kind}: the flooder did not start"
            row = window(stack, log.name, a.seconds, latency, counts)
            row["kind"], row["achieved"] = kind, "-"
            if flood is not None:
                out = flood.communicate(timeout=60)[0]
                row["achieved"] = out.split("achieved=")[-1].strip() + " msg/s"
            rows.append(row)
            print(f"{kind}: {row}", flush=True)
    finally:
        stack.close()
    print(f"\nrealtime HalfCheetah-2x3 (20 Hz), {a.seconds:g} s per flood; stack log {log.name}")
    print("| flood | achieved | sim steps/s (diagnostics step_rate / steps counter / observations) | agent 0 answers/s, "
          "latency p50 / p99 | sim log lines/s | verdicts |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        verdicts = ", ".join(f"{k.removeprefix('verdict ')} {v}" for k, v in sorted(r["verdicts"].items())) or "-"
        if r["kind"].startswith("policy_weights"):
            verdicts = f"(agent 0 dropped_weights {r['dropped_weights']})"
        print(f"| {r['kind']} | {r['achieved']} | {r['diag_rate']:.1f} / {r['steps_rate']:.1f} / {r['obs_rate']:.1f} | "
              f"{r['answer_rate']:.1f}, {r['p50']:.2f} / {r['p99']:.2f} ms | {r['lines']:.2f} | {verdicts} |")


if __name__ == "__main__":
    main()
