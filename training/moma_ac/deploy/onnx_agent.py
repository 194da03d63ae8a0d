"""Running an agent's exported ONNX file (moma_ac.core.onnx_export writes them) in onnxruntime: what a policy node
with backend onnxruntime needs, without torch."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from moma_ac.deploy.bundle import sha256 as sha256_of
from moma_ac.util.errors import MomaError

INPUTS, OUTPUT = ("obs", "omega"), "action"


class OnnxAgent:
    """An agent's exported ONNX file in onnxruntime (one thread): step(obs [obs_dim], omega [d]) -> action."""

    def __init__(self, path: str | Path, sha256: str | None = None):
        import onnxruntime as ort

        try:
            data = Path(path).read_bytes()
        except OSError as e:
            raise MomaError(f"{path}: {e.strerror}") from None
        if sha256 is not None and sha256_of(data) != sha256:
            raise MomaError(f"{path}: sha256 does not match the manifest")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own error types for a file it cannot load
            raise MomaError(f"{path}: onnxruntime cannot load it ({e})") from None

    def __call__(self, obs: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """obs [B, obs_dim], omega [B, d] float32 -> action [B, act_dim]."""
        return self.session.run([OUTPUT], {"obs": obs, "omega": omega})[0]

    def step(self, obs: np.ndarray, omega: np.ndarray) -> np.ndarray:
        return self(obs[None].astype(np.float32, copy=False), omega[None].astype(np.float32, copy=False))[0]
