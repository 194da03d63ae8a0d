"""Training checkpoints: tensors in safetensors, replay buffer in .npz (allow_pickle=False), the rest JSON.

Written to a temp directory and renamed into place, so a kill mid-write leaves the previous one intact.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from moma_ac.util.errors import MomaError
from moma_ac.util.io import atomic_write_json, new_temp_dir, replace_dir


def _optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict, dict]:
    sd = opt.state_dict()
    tensors = {}
    for idx, st in sd["state"].items():
        for k, v in st.items():
            tensors[f"{prefix}.{idx}.{k}"] = v.cpu() if torch.is_tensor(v) else torch.tensor(v)
    return tensors, {"param_groups": sd["param_groups"]}


def _optimizer_state(prefix: str, tensors: dict, meta: dict) -> dict:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith(prefix + "."):
            idx, name = key[len(prefix) + 1:].split(".", 1)
            state.setdefault(int(idx), {})[name] = v
    return {"state": state, "param_groups": meta["param_groups"]}


def save(path: Path, algo, buffer, state: dict, torch_generator: torch.Generator) -> None:
    tmp = new_temp_dir(path)
    tensors, opt_meta = {}, {}
    for name, module in algo.modules().items():
        tensors.update({f"{name}.{k}": v.cpu().contiguous() for k, v in module.state_dict().items()})
    for name, opt in algo.optimizers().items():
        t, meta = _optimizer_tensors(name, opt)
        tensors.update(t)
        opt_meta[name] = meta
    tensors["torch_generator"] = torch_generator.get_state()
    save_file(tensors, str(tmp / "model.safetensors"))
    np.savez(tmp / "buffer.npz", **buffer.state_dict())
    atomic_write_json(tmp / "state.json", {**state, "optimizers": opt_meta})
    replace_dir(tmp, path)


def load(path: Path, algo, buffer, torch_generator: torch.Generator) -> dict:
    try:
        state = json.loads((path / "state.json").read_text())
        tensors = load_file(str(path / "model.safetensors"))
        with np.load(path / "buffer.npz", allow_pickle=False) as z:
            buffer.load_state_dict({k: z[k] for k in z.files})
    except (OSError, ValueError, KeyError) as e:
        raise MomaError(f"checkpoint {str(path)!r} is unreadable: {e}") from None
    for name, module in algo.modules().items():
        module.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
    for name, opt in algo.optimizers().items():
        opt.load_state_dict(_optimizer_state(name, tensors, state["optimizers"][name]))
    torch_generator.set_state(tensors["torch_generator"])
    return state


def load_weights(path: Path, algo) -> dict:
    """The networks (no optimiser or buffer) and the run state, for export/eval of a run."""
    if not (path / "model.safetensors").is_file():
        raise MomaError(f"no checkpoint in {str(path.parent)!r} (expected {path.name}/model.safetensors)")
    tensors = load_file(str(path / "model.safetensors"))
    for name, module in algo.modules().items():
        module.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
    return json.loads((path / "state.json").read_text())
