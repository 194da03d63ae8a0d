"""One agent's forward pass as the policy node runs it (AgentPolicy.step, numpy) vs the torch module path
(AgentPolicy.__call__) and the node's onnxruntime backend (the bundle's agent_0.onnx, exported to a temp copy),
with warm caches and with the caches flushed between calls.

    python bench/policy_step.py [BUNDLE] [--calls 3000]
prints `policy_step_speedup_cold=... policy_step_speedup_warm=...` (numpy step vs torch) and
`onnxruntime_over_numpy_cold=... _warm=...` (the onnxruntime backend's cost per message / the numpy step's). Why cold:
in the running stack the other processes share the cores and evict a node's caches between two messages.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def per_call_us(fn, obs, w, calls: int, flush: np.ndarray | None) -> float:
    total = 0.0
    for _ in range(calls):
        if flush is not None:
            flush += 1  # write 8 MB: evicts this process's L1/L2 and much of L3
        t = time.perf_counter()
        fn(obs, w)
        total += time.perf_counter() - t
    return 1e6 * total / calls


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bundle", nargs="?", default=str(REPO / "bundles" / "HalfCheetah-2x3"))
    p.add_argument("--calls", type=int, default=3000)
    a = p.parse_args()
    import torch

    from moma_ac.deploy import bundle
    torch.set_num_threads(1)  # as in the policy node
    agent = bundle.load_agent(a.bundle, 0)
    obs = np.random.default_rng(0).normal(size=agent.input_obs_dim).astype(np.float32)
    w = np.full(agent.omega_dim, 1.0 / agent.omega_dim, dtype=np.float32)
    flush = np.zeros(8 << 20, dtype=np.uint8)
    import shutil
    import tempfile

    from moma_ac.deploy.onnx_agent import OnnxAgent
    from moma_ac.core.onnx_export import export_bundle
    tmp = Path(tempfile.mkdtemp()) / "bundle"
    shutil.copytree(a.bundle, tmp)
    entry = export_bundle(tmp)[0]
    session, n = OnnxAgent(tmp / entry["file"], entry["sha256"]), agent.spec.obs_dim
    onnx_step = lambda o, w_: session.run(o[None, :n], w_[None])[0]  # what the node's onnxruntime backend calls
    from moma_ac.core.networks import agent_action, agent_modules
    trunk, head = agent_modules(agent)  # the torch modules of the same layers (AgentPolicy itself is numpy only)

    def torch_path(o, w_):
        with torch.no_grad():
            return agent_action(trunk, head, torch.from_numpy(o[None]), torch.from_numpy(w_[None])).numpy()[0]
    out = {}
    for name, fn in (("torch", torch_path), ("step", agent.step), ("onnx", onnx_step)):
        per_call_us(fn, obs, w, 500, None)  # warm-up
        out[name] = (per_call_us(fn, obs, w, a.calls, None), per_call_us(fn, obs, w, a.calls, flush))
    (tw, tc), (sw, sc), (ow, oc) = out["torch"], out["step"], out["onnx"]
    print(f"policy_step_speedup_cold={tc / sc:.2f} policy_step_speedup_warm={tw / sw:.2f} (step {sc:.1f} us cold, "
          f"{sw:.1f} warm; torch module path {tc:.1f} cold, {tw:.1f} warm; agent 0 of {Path(a.bundle).name})")
    print(f"onnxruntime_over_numpy_cold={oc / sc:.2f} onnxruntime_over_numpy_warm={ow / sw:.2f} (onnxruntime backend "
          f"{oc:.1f} us cold, {ow:.1f} warm, 1 thread)")
    shutil.rmtree(tmp.parent)


if __name__ == "__main__":
    main()
