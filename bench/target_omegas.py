"""Cost of the envelope TD target: MOMA-TD3 updates per second with --target-omegas K against K = 1, side by side.

    python bench/target_omegas.py [--seconds 3] [--rounds 3] [--threads 1]
Walker2d-2x3 shapes (2 agents, 17 padded observations, 3 actions, 2 objectives), the shipped options
(relabel 0.5, reward-std), batch 256; prints per K the median rate and target_omegas_ratio=<K / K=1>.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from update import synthetic_update


def algo_and_batch(k: int):
    # Walker2d-2x3: 2 agents, 17 padded observations, 3 actions each, 2 objectives
    return synthetic_update(2, 17, 3, 2, "float32", target_omegas=k, preference_relabel=0.5, objective_norm="reward-std")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--k", type=int, nargs="+", default=[1, 2, 4])
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    cases = {k: algo_and_batch(k) for k in sorted(set([1, *a.k]))}
    rates: dict[int, list[float]] = {k: [] for k in cases}
    for _ in range(a.rounds):  # interleaved, so drift in the machine's load hits every K alike
        for k, (algo, b) in cases.items():
            n, t = 0, time.perf_counter()
            while time.perf_counter() - t < a.seconds:
                algo.update(b)
                n += 1
            rates[k].append(n / (time.perf_counter() - t))
    base = statistics.median(rates[1])
    for k, r in rates.items():
        print(f"target_omegas={k}: {statistics.median(r):.1f} updates/s, target_omegas_ratio={statistics.median(r) / base:.3f}")


if __name__ == "__main__":
    main()
