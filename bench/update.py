"""MOMA-TD3 update throughput vs ../shared/bench/reference_update.py on identical shapes.

    python bench/update.py [--seconds 10]
prints one line per (task shapes, threads, precision): update_speedup=<ours/reference> (...), plus the
fraction of this machine's measured GEMM peak (256x256 matmul, same dtype) that one of our updates reaches.
bfloat16 is moma-train's `--update-precision bfloat16` (its learning quality: results/bf16-study/).

    python bench/update.py --baseline REV [--rounds 3]
instead compares this checkout's update with git revision REV's (a temporary worktree), in alternating fresh
processes on the same shapes: update_ratio=<this checkout / REV> per case, the median of the rounds.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from common import SHAPES, reference


def synthetic_update(agents: int, obs: int, act: int, d: int, precision: str, **options):
    """MOMA-TD3 (DESIGN defaults, plus any TD3Config options) on the given shapes and one random batch of 256:
    (algo, batch)."""
    import torch
    from types import SimpleNamespace

    from moma_ac.core.algos import make_algo, make_config
    torch.manual_seed(0)
    algo = make_algo("moma-td3", SimpleNamespace(obs_dim=obs, act_dims=(act,) * agents, n_objectives=d),
                     make_config("moma-td3", update_precision=precision, **options),
                     generator=torch.Generator().manual_seed(0))
    B = 256
    w = torch.distributions.Dirichlet(torch.ones(d)).sample((B,))
    b = {"obs": torch.randn(B, agents, obs), "next_obs": torch.randn(B, agents, obs),
         "actions": torch.rand(B, agents, act) * 2 - 1, "reward": torch.randn(B, d), "terminated": torch.zeros(B), "w": w}
    return algo, b


def ours(agents: int, obs: int, act: int, d: int, threads: int, seconds: float, precision: str) -> dict:
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    torch.set_num_threads(threads)
    algo, b = synthetic_update(agents, obs, act, d, precision)
    with FlopCounterMode(display=False) as fc:  # one critic-only + one actor update = 2 updates
        algo.update(b)
        algo.update(b)
    flops_per_update = fc.get_total_flops() / 2
    for _ in range(30):
        algo.update(b)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        algo.update(b)
        n += 1
    a = torch.randn(256, 256, dtype=getattr(torch, precision))
    for _ in range(50):
        a @ a
    t, reps = time.perf_counter(), 2000
    for _ in range(reps):
        a @ a
    peak = 2 * 256 ** 3 * reps / (time.perf_counter() - t)
    rate = n / (time.perf_counter() - start)
    return {"rate": rate, "flops": flops_per_update, "peak": peak}


def measure(training_dir: str | None, case: list[str], seconds: float) -> float:
    """Updates/s of one case in a fresh process importing moma_ac from `training_dir` (None: this checkout)."""
    import os
    env = dict(os.environ)
    if training_dir:
        env["PYTHONPATH"] = training_dir + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, __file__, "--seconds", str(seconds), "--inner", *case], capture_output=True,
                         text=True, check=True, env=env).stdout
    return json.loads(out)["rate"]


def compare_with(rev: str, args) -> None:
    import statistics
    import tempfile
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "-q", str(tree), rev], check=True)
        try:
            for task, (n, o, a, d) in SHAPES.items():
                for threads in args.threads:
                    for precision in args.precisions:
                        case = [str(n), str(o), str(a), str(d), str(threads), precision]
                        pairs = [(measure(None, case, args.seconds), measure(str(tree / "training"), case, args.seconds))
                                 for _ in range(args.rounds)]  # alternating, so drift hits both alike
                        ratio = statistics.median(mine / base for mine, base in pairs)
                        print(f"update_ratio={ratio:.3f} (this checkout / {rev}: {task}, {threads} thread"
                              f"{'s' if threads > 1 else ''}, {precision}; rounds "
                              f"{', '.join(f'{m:.0f}/{b:.0f}' for m, b in pairs)} updates/s)", flush=True)
        finally:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(tree)], check=False)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--precisions", nargs="+", default=["float32", "bfloat16"], choices=["float32", "bfloat16"])
    p.add_argument("--baseline", metavar="REV", help="compare with this git revision's update instead")
    p.add_argument("--rounds", type=int, default=3, help="--baseline: alternating measurements per case")
    p.add_argument("--inner", nargs=6, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.baseline:
        compare_with(args.baseline, args)
        return
    if args.inner:  # measured in a fresh process so thread settings do not leak between cases
        print(json.dumps(ours(*map(int, args.inner[:4]), threads=int(args.inner[4]), seconds=args.seconds,
                              precision=args.inner[5])))
        return
    for task, (n, o, a, d) in SHAPES.items():
        for threads in args.threads:
            ref = reference("reference_update.py", "--agents", n, "--obs", o, "--act", a, "--objectives", d,
                            "--threads", threads, "--seconds", args.seconds)["reference_updates_per_s"]
            for precision in args.precisions:
                mine = json.loads(subprocess.run([sys.executable, __file__, "--seconds", str(args.seconds), "--inner",
                                                  str(n), str(o), str(a), str(d), str(threads), precision],
                                                 capture_output=True, text=True, check=True).stdout)
                frac = mine["rate"] * mine["flops"] / mine["peak"]  # peak measured at the same thread count and dtype
                print(f"update_speedup={mine['rate'] / ref:.2f} (ours {mine['rate']:.1f}/s {precision}, reference "
                      f"{ref:.1f}/s fp32, {task}, {threads} thread{'s' if threads > 1 else ''}; "
                      f"{mine['flops'] / 1e6:.0f} MFLOP/update, {frac:.0%} of the measured {precision} 256x256 GEMM "
                      f"peak, {mine['peak'] / 1e9:.0f} GFLOP/s)", flush=True)


if __name__ == "__main__":
    main()
