"""ONNX files of a bundle's agents, for consumers outside Python (onnxruntime in C++, ros2_control
controllers, Isaac-style deployers): `agent_<i>.onnx` with inputs `obs` [B, obs_dim] (the agent's own
observation in its spec's order, unclipped) and `omega` [B, d], output `action` [B, act_dim] in [-1, 1];
the batch dimension is dynamic. The graph holds the whole per-agent path: the spec's observation clip, the
zero padding to the shared trunk's input, trunk, head, tanh (moma_ac.core.networks.agent_action)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from moma_ac.deploy import bundle as bundles
from moma_ac.util.io import atomic_write_bytes, atomic_write_json
from moma_ac.core.networks import agent_action, agent_modules
from moma_ac.deploy.onnx_agent import INPUTS, OUTPUT
from moma_ac.deploy.taskspec import clip_bounds

OPSET = 17


class AgentGraph(torch.nn.Module):
    """The per-agent path of AgentPolicy.inputs + forward as one graph: clip (the constants of
    taskspec.clip_bounds, the manifest's clip, as every path takes them), zero padding, trunk, head, tanh. Omega is
    not checked in the graph: OnnxAgent checks it before onnxruntime runs (deploy.omega.validate)."""

    def __init__(self, policy: bundles.AgentPolicy):
        super().__init__()
        self.trunk, self.head = agent_modules(policy)
        low, high = clip_bounds(policy.spec)
        self.register_buffer("low", torch.from_numpy(low.astype(np.float32)))
        self.register_buffer("high", torch.from_numpy(high.astype(np.float32)))
        self.pad = policy.input_obs_dim - policy.spec.obs_dim

    def forward(self, obs: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
        x = torch.minimum(torch.maximum(obs, self.low), self.high)
        x = torch.nn.functional.pad(x, (0, self.pad))
        return agent_action(self.trunk, self.head, x, omega)


def export_agent(policy: bundles.AgentPolicy, path: Path) -> bytes:
    """agent_<i>.onnx of one loaded agent; returns the file's bytes (written atomically)."""
    import io
    import warnings

    graph = AgentGraph(policy).eval()
    obs = torch.zeros(2, policy.spec.obs_dim)
    omega = torch.full((2, policy.omega_dim), 1.0 / policy.omega_dim)
    buf = io.BytesIO()
    # the exporter warns that it cannot fold the obs padding's Slice: harmless (onnxruntime runs it), and a
    # three-line traceback-like warning per agent read as a failure
    with torch.no_grad(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Constant folding", category=UserWarning)
        torch.onnx.export(graph, (obs, omega), buf, input_names=list(INPUTS), output_names=[OUTPUT],
                          dynamic_axes={"obs": {0: "batch"}, "omega": {0: "batch"}, "action": {0: "batch"}},
                          opset_version=OPSET, dynamo=False)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return data


def export_bundle(bundle: str | Path) -> list[dict]:
    """agent_<i>.onnx for every agent of a verified bundle, each listed in the manifest (`onnx`: file, sha256,
    inputs, output, opset). Returns those entries."""
    bundle = Path(bundle)
    manifest = bundles.read_manifest(bundle)
    entries = []
    for i in range(len(manifest["agents"])):
        policy = bundles.load_agent(bundle, i)
        name = f"agent_{i}.onnx"
        data = export_agent(policy, bundle / name)
        entries.append({"file": name, "sha256": bundles.sha256(data), "inputs": {
            "obs": [None, policy.spec.obs_dim], "omega": [None, policy.omega_dim]},
            "output": {OUTPUT: [None, policy.spec.act_dim]}, "opset": OPSET})
    manifest = bundles.read_manifest(bundle)  # again: the weights' entries stay as they are
    for agent, entry in zip(manifest["agents"], entries):
        agent["onnx"] = entry
    atomic_write_json(bundle / bundles.MANIFEST, manifest)
    return entries
