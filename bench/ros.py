"""Lockstep steps/s of the real stack (sim + one policy process per agent, real bundle) vs the bare rclpy
echo of ../shared/bench/reference_ros_echo.py with the same agent count; observation-to-last-action
latency; then the realtime deadline table: HalfCheetah-2x3 at 20 Hz and Hopper-3x1 at 125 Hz, each for
--realtime-seconds, with the sim's deadline misses and the answers' latency.

    python bench/ros.py BUNDLE_2x3 BUNDLE_6x1 BUNDLE_HOPPER_3x1 [--seconds 10] [--realtime-seconds 60] [--repeats 3]
    python bench/ros.py --realtime-only [--realtime-seconds 60] [--action-timeout S]   # the table, shipped bundles
Bundles may be untrained (moma-export of any run, or the test fixtures): speed does not depend on weights.

A miss is the sim's count (`deadline_misses` of /moma/sim/agent_<i>): an agent whose answer was not there at the
tick it was due. Answer latency is measured here, from the DDS sample times: an answer's reception at this process
minus its observation's publication by the sim (source timestamp), over every answer of the window.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from statistics import median


from common import Stack, cpu_seconds, proc_stat, reference


def children_cpu(parent: int) -> dict[str, float]:
    """CPU seconds (user + system) of every child process of `parent` (the stack's nodes), by role."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = proc_stat(d)
            if int(stat[1]) != parent:
                continue
            cmd = open(f"/proc/{d}/cmdline").read().split("\0")
        except (OSError, ValueError):
            continue
        role = "sim" if any("sim_node" in c for c in cmd) else "policy" if any("policy_node" in c for c in cmd) else "other"
        out[f"{role}:{d}"] = cpu_seconds(stat)
    return out


def cpu_per_step(before: dict, after: dict, steps: int) -> str:
    """CPU milliseconds per lockstep step of the sim and of each policy process, from two children_cpu snapshots."""
    used = {k: after[k] - before.get(k, 0.0) for k in after}
    sim = sum(v for k, v in used.items() if k.startswith("sim:"))
    pol = [v for k, v in used.items() if k.startswith("policy:")]
    ms = lambda x: 1e3 * x / max(steps, 1)
    return (f"CPU per step: sim {ms(sim):.3f} ms, policy {ms(sum(pol) / max(len(pol), 1)):.3f} ms each x {len(pol)}, "
            f"all {ms(sum(used.values())):.3f} ms")


def run_stack(bundle: str, task: str, mode: str, seconds: float, n_agents: int) -> dict:
    stack = Stack([bundle, "--task", task, "--mode", mode, "--max-episode-steps", "1000000"], "moma_bench")
    diag, executor = stack.diag, stack.executor
    try:
        first, candidate = None, None
        deadline = time.monotonic() + 60
        # the window starts once every agent answers: steps advance and, over two sim diagnostics (1 s
        # apart), no deadline miss was added (in realtime the sim steps before the agents have discovered
        # it, and those zero-torque steps are start-up, not misses)
        while time.monotonic() < deadline and first is None:
            executor.spin_once(timeout_sec=0.05)
            s = int(diag.get("sim", {}).get("steps", 0))
            agents_up = all(f"agent_{i}_policy" in diag for i in range(n_agents))
            if not (s > 200 and agents_up and int(diag.get("sim", {}).get("step_rate", "0").split(".")[0]) > 0):
                continue
            misses = {k: int(v.get("deadline_misses", 0)) for k, v in diag.items()}
            if candidate is None or misses != candidate[2]:
                candidate = (time.monotonic(), s, misses)
            elif time.monotonic() - candidate[0] > 1.2:
                first = (time.monotonic(), s, misses)
                cpu0 = children_cpu(stack.proc.pid)
        if first is None:
            raise SystemExit(f"{task}: the stack did not start stepping")
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        sim = diag["sim"]
        steps = int(sim["steps"]) - first[1]
        cpu = cpu_per_step(cpu0, children_cpu(stack.proc.pid), steps)
        misses = sum(int(v.get("deadline_misses", 0)) - first[2].get(k, 0) for k, v in diag.items() if k.startswith("sim/"))
        return {"rate": steps / (time.monotonic() - first[0]), "p50": sim.get("round_trip_p50_ms"),
                "p99": sim.get("round_trip_p99_ms"), "steps": steps, "misses": misses, "n": n_agents,
                "cpu": cpu}
    finally:
        stack.close()


class AnswerLatency:
    """Subscribes (best effort: matches a reliable or a best-effort writer) to every agent's observation and action
    and keeps, per answer, its reception time minus its observation's source timestamp (both DDS sample times)."""

    def __init__(self, node, n_agents: int):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from moma_common import graph
        from moma_interfaces.msg import AgentAction, AgentObservation
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.published = [{} for _ in range(n_agents)]  # stamp (ns) -> the sim's publication time (ns)
        self.seconds: list[float] = []
        self.recording = False
        for i in range(n_agents):
            node.create_subscription(AgentObservation, graph.observation_topic(graph.DEFAULT_NAMESPACE, i),
                                     lambda m, info, i=i: self.on_observation(i, m, info), qos)
            node.create_subscription(AgentAction, graph.action_topic(graph.DEFAULT_NAMESPACE, i),
                                     lambda m, info, i=i: self.on_action(i, m, info), qos)

    @staticmethod
    def stamp(msg) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def on_observation(self, i: int, msg, info) -> None:
        published = self.published[i]
        published[self.stamp(msg)] = info["source_timestamp"]
        if len(published) > 1000:
            del published[next(iter(published))]

    def on_action(self, i: int, msg, info) -> None:
        sent = self.published[i].get(self.stamp(msg))
        if self.recording and sent is not None:
            self.seconds.append((info["received_timestamp"] - sent) * 1e-9)

    def percentiles_ms(self) -> tuple[float, float]:
        import numpy as np
        if not self.seconds:
            return float("nan"), float("nan")
        p50, p99 = np.percentile(np.array(self.seconds) * 1e3, [50, 99])
        return float(p50), float(p99)


def run_realtime(bundle: str, task: str, seconds: float, n_agents: int, action_timeout: float | None) -> dict:
    """The realtime stack for `seconds` after a warm-up (every agent answering, then 3 s): steps, the sim's misses
    over that window, the answers' latency."""
    args = [bundle, "--task", task, "--mode", "realtime", "--max-episode-steps", "1000000"]
    if action_timeout is not None:
        args += ["--action-timeout", str(action_timeout)]
    stack = Stack(args, "moma_bench")
    latency = AnswerLatency(stack.node, n_agents)
    diag, executor = stack.diag, stack.executor

    def spin_for(s: float) -> None:
        end = time.monotonic() + s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    try:
        deadline = time.monotonic() + 90
        answering = lambda: all(int(diag.get(f"agent_{i}_policy", {}).get("last_stamp_ns", "-1")) > 0
                                for i in range(n_agents))
        while time.monotonic() < deadline and not (answering() and "sim" in diag):
            executor.spin_once(timeout_sec=0.05)
        if not answering():
            raise SystemExit(f"{task}: the agents did not start answering")
        spin_for(3.0)  # start-up misses (the sim steps before the agents have discovered it) stay out
        misses = lambda: [int(diag.get(f"sim/agent_{i}", {}).get("deadline_misses", 0)) for i in range(n_agents)]
        # the diagnostics come once a second: the window runs from one sim status to another
        first = dict(diag["sim"])
        while diag["sim"] == first:
            executor.spin_once(timeout_sec=0.05)
        t0, steps0, misses0 = time.monotonic(), int(diag["sim"]["steps"]), misses()
        latency.recording = True
        spin_for(seconds)
        last = diag["sim"]
        while diag["sim"] is last:
            executor.spin_once(timeout_sec=0.05)
        latency.recording = False
        steps, missed = int(diag["sim"]["steps"]) - steps0, [m - m0 for m, m0 in zip(misses(), misses0)]
        p50, p99 = latency.percentiles_ms()
        return {"task": task, "rate": steps / (time.monotonic() - t0), "steps": steps, "misses": missed,
                "p50": p50, "p99": p99, "answers": len(latency.seconds),
                "action_timeout": diag["sim"].get("action_timeout_s"), "requested": action_timeout}
    finally:
        stack.close()


def realtime_table(rows: list[dict]) -> str:
    from moma_ac import task_spec
    from moma_bringup import defaults
    lines = ["| task | rate | action_timeout | steps | misses (per agent) | miss % | answer latency p50 / p99 |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        hz = 1.0 / task_spec(r["task"]).control_dt
        # the sim's report of what it applies; a sim that does not report it runs the launcher's default
        timeout = r["action_timeout"] or r["requested"] or defaults.SIM["action_timeout"]
        shown = f"{float(timeout):g} s" + (" (default)" if r["requested"] is None else "")
        pct = 100.0 * sum(r["misses"]) / max(1, r["steps"] * len(r["misses"]))
        lines.append(f"| {r['task']} | {hz:g} Hz ({r['rate']:.1f} steps/s) | {shown} | {r['steps']} | "
                     f"{sum(r['misses'])} ({', '.join(map(str, r['misses']))}) | {pct:.2f}% | "
                     f"{r['p50']:.2f} / {r['p99']:.2f} ms ({r['answers']} answers) |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    shipped = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bundles")
    p.add_argument("bundle_2x3", nargs="?", default=os.path.join(shipped, "HalfCheetah-2x3"))
    p.add_argument("bundle_6x1", nargs="?")
    p.add_argument("bundle_hopper", nargs="?", default=os.path.join(shipped, "Hopper-3x1"))
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--realtime-seconds", type=float, default=60.0)
    p.add_argument("--realtime-only", action="store_true", help="only the realtime table")
    p.add_argument("--action-timeout", type=float, help="the realtime runs' --action-timeout (default: the stack's)")
    p.add_argument("--action-timeout-periods", type=float, help="or that many control periods of each task")
    p.add_argument("--repeats", type=int, default=3, help="alternating runs of ours and the echo per task (medians)")
    a = p.parse_args()
    if not a.realtime_only and a.bundle_6x1 is None:
        p.error("give the three bundles (2x3, 6x1, Hopper-3x1), or --realtime-only")
    lockstep = () if a.realtime_only else (("HalfCheetah-2x3", a.bundle_2x3, 2), ("HalfCheetah-6x1", a.bundle_6x1, 6))
    for task, bundle, n in lockstep:
        # alternate ours and the echo and report medians: on this shared 2-core machine one pair can be off
        # by 20-30% either way, and the ratio of medians is steadier than any single pair
        runs = []
        for _ in range(a.repeats):
            ours = run_stack(bundle, task, "lockstep", a.seconds, n)
            ref = reference("reference_ros_echo.py", "--agents", n, "--seconds", a.seconds)
            runs.append((ours, ref))
        rates = sorted(o["rate"] for o, _ in runs)
        refs = sorted(r["reference_lockstep_steps_per_s"] for _, r in runs)
        ratios = sorted(o["rate"] / r["reference_lockstep_steps_per_s"] for o, r in runs)
        ours, ref = sorted(runs, key=lambda pair: pair[0]["rate"])[len(runs) // 2]  # the median run's details
        print(f"ros_lockstep_ratio={median(rates) / median(refs):.2f} (ours {median(rates):.0f} steps/s, reference echo "
              f"{median(refs):.0f} steps/s, medians of {a.repeats}; per-pair ratios {', '.join(f'{x:.2f}' for x in ratios)}; "
              f"{task}, {n} agents; one run of ours: observation->last action p50 {ours['p50']} ms p99 {ours['p99']} ms, "
              f"{ours['cpu']}; echo p50 {ref['p50_ms']} p99 {ref['p99_ms']} ms)", flush=True)
    rows = []
    for task, bundle, n in (("HalfCheetah-2x3", a.bundle_2x3, 2), ("Hopper-3x1", a.bundle_hopper, 3)):
        from moma_ac import task_spec
        timeout = a.action_timeout if a.action_timeout_periods is None else \
            a.action_timeout_periods * task_spec(task).control_dt
        rows.append(run_realtime(bundle, task, a.realtime_seconds, n, timeout))
        r = rows[-1]
        print(f"realtime {task}: {r['steps']} steps in {a.realtime_seconds:.0f} s, misses {r['misses']}", flush=True)
    print(f"realtime, {a.realtime_seconds:.0f} s each:")
    print(realtime_table(rows), flush=True)


if __name__ == "__main__":
    main()
