"""A policy node's start-up work (import the node, load and verify its agent from a shipped bundle, one step)
in a fresh process, as the node does it (no torch) and with torch imported as well (the node before session
12, whose bundle loading built torch modules), side by side.

    python bench/node_startup.py [BUNDLE] [--runs 7]
prints `startup_s_no_torch=... startup_s_torch=... startup_speedup=...` (medians) and each one's peak RSS in MB.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = """
import resource, sys
{extra}
import numpy as np
import moma_agents.policy_node
from moma_ac.deploy import bundle
agent = bundle.load_agent(sys.argv[1], 0)
agent.step(np.zeros(agent.input_obs_dim, np.float32), np.full(agent.omega_dim, 0.5, np.float32))
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def run(bundle: str, extra: str) -> tuple[float, float]:
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD.format(extra=extra), bundle], check=True, capture_output=True,
                         text=True).stdout
    return time.perf_counter() - t, float(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundle", nargs="?", default=str(REPO / "bundles" / "HalfCheetah-2x3"))
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    times, rss = {"no_torch": [], "torch": []}, {}
    for _ in range(args.runs):  # alternated, so that both see the same machine
        for name, extra in (("no_torch", ""), ("torch", "import torch")):
            s, mb = run(args.bundle, extra)
            times[name].append(s)
            rss[name] = mb
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"startup_s_no_torch={med['no_torch']:.3f} startup_s_torch={med['torch']:.3f} "
          f"startup_speedup={med['torch'] / med['no_torch']:.2f}")
    print(f"peak_rss_mb_no_torch={rss['no_torch']:.0f} peak_rss_mb_torch={rss['torch']:.0f}")


if __name__ == "__main__":
    main()
