"""Running an agent's exported ONNX file (moma_ac.core.onnx_export writes them) in onnxruntime: what a policy node
with backend onnxruntime needs, without torch."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from moma_ac.deploy.bundle import sha256 as sha256_of
from moma_ac.deploy.omega import validate as validate_omega
from moma_ac.deploy.taskspec import check_observation
from moma_ac.util.errors import MomaError

INPUTS, OUTPUT = ("obs", "omega"), "action"


class OnnxAgent:
    """An agent's exported ONNX file in onnxruntime (one thread): step(obs [obs_dim], omega [d]) -> action.

    The graph clips the observation with the manifest's clip (its constants come from taskspec.clip_bounds, as
    the policy node's and AgentPolicy's clip); omega is checked here, before onnxruntime runs, by the same rule
    and with the same MomaError as AgentPolicy.__call__ (deploy.omega.validate: a point of the simplex, never
    normalised), and so is a non-finite observation."""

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
        shapes = {i.name: i.shape for i in self.session.get_inputs()}
        self.obs_dim, self.omega_dim = int(shapes["obs"][1]), int(shapes["omega"][1])

    def __call__(self, obs: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """obs [B, obs_dim], omega [B, d] (or [d]: every row) -> action [B, act_dim] float32; MomaError for an
        invalid omega or observation, before onnxruntime runs."""
        obs = check_observation(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise MomaError(f"observation has shape {list(obs.shape)}, expected [B, {self.obs_dim}]")
        w = np.atleast_2d(validate_omega(omega, self.omega_dim))
        if w.shape[0] != obs.shape[0]:
            if w.shape[0] != 1:
                raise MomaError(f"omega has {w.shape[0]} rows for {obs.shape[0]} observations")
            w = np.broadcast_to(w, (obs.shape[0], self.omega_dim))
        return self.run(obs.astype(np.float32, copy=False), np.ascontiguousarray(w, dtype=np.float32))

    def step(self, obs: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """One observation [obs_dim] and omega [d] -> action [act_dim], checked as __call__ checks them."""
        return self(np.asarray(obs)[None], omega)[0]

    def run(self, obs: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """The graph alone, unchecked: obs [B, obs_dim], omega [B, d] float32 (the policy node's hot path, whose
        omega was checked when it arrived, as AgentPolicy.step's)."""
        return self.session.run([OUTPUT], {"obs": obs, "omega": omega})[0]
