"""Soak: the whole stack for N minutes with an omega change every few seconds and a weights swap over the graph
every minute; prints every process's RSS growth, missed steps, swaps applied and rejected messages.

    python bench/soak.py [--bundle bundles/HalfCheetah-2x3] [--minutes 30] [--omega-every 5] [--swap-every 60]
                         [--mode realtime]

The swaps alternate between the bundle and a second bundle of the same task (a randomly initialised actor,
exported to a temporary directory), sent as PolicyWeights on each agent's own topic (moma-announce --send-weights).
RSS is sampled every 10 s from /proc; growth is measured from the first sample after the warm-up (the first
swap of each direction loads torch modules once) to the last. Not a test: it reports, it does not judge.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from std_msgs.msg import Float32MultiArray
from tqdm import tqdm

from moma_ac.deploy import bundle as bundles
from moma_ac.core import testbed
from moma_ac.core.networks import MultiHeadActor
from moma_common import graph
from moma_common.weights import messages
from moma_interfaces.msg import PolicyWeights

from common import Stack

REPO = Path(__file__).resolve().parents[1]
RSS_EVERY_S = 10.0


def second_bundle(task: str, out: Path) -> Path:
    """Another bundle for `task`: same spec, other (random) weights."""
    torch.manual_seed(11)
    s = testbed.task_spec(task)
    return bundles.export(MultiHeadActor(s.obs_dim, s.act_dims, s.n_objectives, (64, 64)), s, out,
                          algorithm="moma-td3", steps=1, seed=11)


def stack_processes(launcher: int) -> dict[int, str]:
    """pid -> role of the launcher and every node it started."""
    out = {launcher: "moma-stack"}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = open(f"/proc/{d}/stat").read()
            if int(stat[stat.rindex(")") + 2:].split()[1]) != launcher:
                continue
            cmd = open(f"/proc/{d}/cmdline").read().split("\0")
        except (OSError, ValueError):
            continue
        agent = next((c.split(":=")[1] for c in cmd if c.startswith("agent:=")), None)
        out[int(d)] = "sim" if any("sim_node" in c for c in cmd) else f"agent_{agent}" if agent else "other"
    return out


def rss_mib(pid: int) -> float | None:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bundle", default=str(REPO / "bundles" / "HalfCheetah-2x3"))
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--omega-every", type=float, default=5.0, help="seconds between omega changes")
    p.add_argument("--swap-every", type=float, default=60.0, help="seconds between weights swaps")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="realtime")
    p.add_argument("--warmup", type=float, default=130.0, help="seconds before the RSS baseline (two swaps)")
    a = p.parse_args()
    task = bundles.read_manifest(a.bundle)["task_id"]
    n = len(bundles.read_manifest(a.bundle)["agents"])
    tmp = Path(tempfile.mkdtemp(prefix="moma-soak-"))
    sources = [messages(a.bundle), messages(second_bundle(task, tmp / "bundle_b"))]
    stack = Stack([a.bundle, "--mode", a.mode, "--episodes", "0"], "moma_soak",
                  log=open(tmp / "stack.log", "w"))
    node, executor, diag = stack.node, stack.executor, stack.diag
    pref_pub = node.create_publisher(Float32MultiArray, graph.preference_topic(graph.DEFAULT_NAMESPACE), graph.LATCHED)
    weight_pubs = [node.create_publisher(PolicyWeights, graph.weights_topic(graph.DEFAULT_NAMESPACE, i), graph.LATCHED)
                   for i in range(n)]
    rng = np.random.default_rng(0)
    rss: dict[int, list[tuple[float, float]]] = {}
    roles: dict[int, str] = {}
    omegas = swaps_sent = 0
    try:
        deadline = time.monotonic() + 60
        while not all(f"agent_{i}_policy" in diag for i in range(n)) or "sim" not in diag:
            executor.spin_once(timeout_sec=0.1)
            if time.monotonic() > deadline or stack.proc.poll() is not None:
                sys.exit(f"the stack did not come up (log: {tmp / 'stack.log'})")
        t0 = time.monotonic()
        end = t0 + 60 * a.minutes
        next_omega, next_swap, next_rss = t0 + a.omega_every, t0 + a.swap_every, t0
        steps0 = int(diag["sim"].get("steps", 0))
        misses0 = {i: int(diag.get(f"sim/agent_{i}", {}).get("deadline_misses", 0)) for i in range(n)}  # start-up
        bar = tqdm(total=int(60 * a.minutes), unit="s", desc="soak", mininterval=30)
        while (now := time.monotonic()) < end:
            executor.spin_once(timeout_sec=0.05)
            if stack.proc.poll() is not None:
                sys.exit(f"the stack exited with {stack.proc.returncode} after {now - t0:.0f} s (log: {tmp / 'stack.log'})")
            if now >= next_omega:
                pref_pub.publish(Float32MultiArray(data=rng.dirichlet(np.ones(2)).astype(np.float32).tolist()))
                omegas, next_omega = omegas + 1, next_omega + a.omega_every
            if now >= next_swap:
                swaps_sent += 1
                for pub, msg in zip(weight_pubs, sources[swaps_sent % 2]):
                    pub.publish(msg)
                next_swap += a.swap_every
            if now >= next_rss:
                roles.update(stack_processes(stack.proc.pid))
                for pid in roles:
                    if (r := rss_mib(pid)) is not None:
                        rss.setdefault(pid, []).append((now - t0, r))
                next_rss += RSS_EVERY_S
            bar.update(int(now - t0) - bar.n)
        bar.close()
        for _ in range(30):  # the last diagnostics (published once a second)
            executor.spin_once(timeout_sec=0.1)
        report(a, task, n, diag, rss, roles, omegas, swaps_sent, int(diag["sim"].get("steps", 0)) - steps0, misses0)
    finally:
        stack.close()


def report(a, task, n, diag, rss, roles, omegas, swaps_sent, steps, misses0) -> None:
    print(f"soak: {task}, {n} agents, {a.mode}, {a.minutes:g} min, omega every {a.omega_every:g} s, weights swap "
          f"every {a.swap_every:g} s; sim steps {steps}")
    print(f"{'process':<12} {'pid':>7} {'RSS after warm-up MiB':>22} {'RSS end MiB':>12} {'growth MiB':>11} {'max MiB':>8}")
    for pid, samples in sorted(rss.items(), key=lambda kv: roles[kv[0]]):
        after = [r for t, r in samples if t >= a.warmup] or [samples[-1][1]]
        print(f"{roles[pid]:<12} {pid:>7} {after[0]:>22.1f} {after[-1]:>12.1f} {after[-1] - after[0]:>+11.1f} "
              f"{max(r for _, r in samples):>8.1f}")
    sim = diag.get("sim", {})
    print(f"omega changes sent {omegas}; sim: rejected_preferences {sim.get('rejected_preferences', '0')}, "
          f"preference_resyncs {sim.get('preference_resyncs', '0')}")
    print(f"weights swaps sent {swaps_sent} (x {n} agents)")
    for i in range(n):
        ag, link = diag.get(f"agent_{i}_policy", {}), diag.get(f"sim/agent_{i}", {})
        missed = int(link.get("deadline_misses", 0)) - misses0[i]
        print(f"agent_{i}: weights_swaps {ag.get('weights_swaps', '0')}, rejected_weights {ag.get('rejected_weights', '0')}, "
              f"rejected_preferences {ag.get('rejected_preferences', '0')}; missed steps (sim/agent_{i} deadline_misses) "
              f"{missed} of {steps} ({missed / max(steps, 1):.3%}; {misses0[i]} more at start-up), "
              f"stale_actions {link.get('stale_actions', '0')}, preference_disagreements "
              f"{link.get('preference_disagreements', '0')}"
              + (f", round trip p50 {link['round_trip_p50_ms']} ms p99 {link['round_trip_p99_ms']} ms"
                 if "round_trip_p50_ms" in link else ""))


if __name__ == "__main__":
    main()
