"""Lockstep steps/s of the real stack (sim + one policy process per agent, real bundle) vs the bare rclpy
echo of ../shared/bench/reference_ros_echo.py with the same agent count; observation-to-last-action
latency; realtime Hopper-3x1 (125 Hz) deadline-miss rate.

    python bench/ros.py BUNDLE_2x3 BUNDLE_6x1 BUNDLE_HOPPER_3x1 [--seconds 10] [--realtime-seconds 60] [--repeats 3]
Bundles may be untrained (moma-export of any run, or the test fixtures): speed does not depend on weights.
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
    stack = Stack(["--task", task, "--bundle", bundle, "--mode", mode, "--max-episode-steps", "1000000"], "moma_bench")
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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("bundle_2x3")
    p.add_argument("bundle_6x1")
    p.add_argument("bundle_hopper")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--realtime-seconds", type=float, default=60.0)
    p.add_argument("--repeats", type=int, default=3, help="alternating runs of ours and the echo per task (medians)")
    a = p.parse_args()
    for task, bundle, n in (("HalfCheetah-2x3", a.bundle_2x3, 2), ("HalfCheetah-6x1", a.bundle_6x1, 6)):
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
    rt = run_stack(a.bundle_hopper, "Hopper-3x1", "realtime", a.realtime_seconds, 3)
    print(f"realtime_deadline_miss_rate={rt['misses'] / max(1, rt['steps'] * 3):.4%} (Hopper-3x1 at 125 Hz, "
          f"{rt['steps']} steps x 3 agents over {a.realtime_seconds:.0f} s, {rt['rate']:.1f} steps/s)", flush=True)


if __name__ == "__main__":
    main()
