"""Where one MOMA-TD3 update's time goes (torch.profiler): the share of matrix products, and the top ops.

    python bench/profile_update.py [--task HalfCheetah-2x3] [--precision bfloat16] [--updates 40] [--threads 1]
prints `matmul_share=... ops_per_update=...` and the ops with the most self CPU time. The profile behind the
README's "what bounds the update".
"""
from __future__ import annotations

import argparse

from common import SHAPES
from update import synthetic_update

MATMUL_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::matmul", "aten::linear")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="HalfCheetah-2x3", choices=sorted(SHAPES))
    p.add_argument("--precision", default="bfloat16", choices=["float32", "bfloat16"])
    p.add_argument("--updates", type=int, default=40)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    import torch
    from torch.profiler import ProfilerActivity, profile

    torch.set_num_threads(a.threads)
    algo, b = synthetic_update(*SHAPES[a.task], a.precision)
    for _ in range(20):  # warm-up
        algo.update(b)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(a.updates):
            algo.update(b)
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    # the leaf kernels of the products (mm/bmm and their add variants), not the wrappers that call them
    leaf = sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS)
    calls = sum(e.count for e in events)
    print(f"matmul_share={leaf / total:.2f} ops_per_update={calls / a.updates:.0f} self_cpu_ms_per_update="
          f"{total / 1e3 / a.updates:.2f} ({a.task} shapes, {a.precision}, {a.threads} thread)")
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[:12]:
        print(f"  {e.key:40s} {100 * e.self_cpu_time_total / total:5.1f}%  {e.count / a.updates:6.1f} calls/update")


if __name__ == "__main__":
    main()
