"""Training checkpoints: tensors in safetensors, replay buffer in .npz (allow_pickle=False), the rest JSON.

Written to a temp directory (every file fsynced) and renamed into place (`moma_ac.util.io.replace_dir`: the
previous checkpoint waits aside as `.checkpoint.<random>.old` until the new one is in place), so a kill at any
moment leaves one complete checkpoint: `recover` finds it. `state.json` carries the sha256 of every file and of its
own content (`sha256`, tagged with the step it was written at) and `format_version`; `load` checks them, and that
the networks, the Adam moments and the buffer's rows are finite (and the rows plausible: ReplayBuffer.implausible),
so a damaged checkpoint is refused with one line instead of training on to NaN. A checkpoint written before the
checksums existed (no `sha256`, no `format_version`, no map under another key) loads with one MomaWarning, checked
finite only; any other state.json without a valid map (missing, renamed, of another step) is Damaged.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save as dump_safetensors

from moma_ac.core.buffer import ReplayBuffer
from moma_ac.util.errors import MomaError, MomaWarning
from moma_ac.util.io import (aside_dirs, atomic_write_json, file_sha256, fsync_dir, new_temp_dir, replace_dir,
                             write_error)

MODEL, BUFFER, STATE = "model.safetensors", "buffer.npz", "state.json"
DIGESTS = "sha256"  # state.json's key: {"step": N, MODEL: hex, BUFFER: hex, STATE: hex of the rest of state.json}
VERSION, FORMAT_VERSION = "format_version", 2  # state.json's key, written with the map: its absence is no legacy
UNREADABLE = (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, SafetensorError)


def fault_point(name: str) -> None:
    """Called after each step of `write` (tests/core/test_checkpoint_faults.py kills the process here)."""


class Damaged(MomaError):
    """A checkpoint that is not what was written (a checksum or a value is wrong, a file is missing or cut)."""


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


def state_digest(state: dict) -> str:
    """sha256 of a state.json's content without its `sha256` entry (canonical JSON: the same for any key order)."""
    rest = {k: v for k, v in state.items() if k != DIGESTS}
    return hashlib.sha256(json.dumps(rest, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def non_finite_tensors(tensors: dict) -> list[str]:
    return [k for k, v in tensors.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]


def bad_fields(fields: dict) -> list[str]:
    """The replay buffer's fields that cannot be transitions (ReplayBuffer.implausible), or are missing."""
    missing = [f"buffer {k} (missing)" for k in (*ReplayBuffer.FIELDS, "meta") if k not in fields]
    return missing or [f"buffer {k}" for k in ReplayBuffer.implausible(fields)]


def _some(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" (+{len(names) - 3} more)" if len(names) > 3 else "")


def save(path: Path, algo, buffer, state: dict, torch_generator: torch.Generator) -> None:
    tensors, opt_meta = {}, {}
    for name, module in algo.modules().items():
        tensors.update({f"{name}.{k}": v.cpu().contiguous() for k, v in module.state_dict().items()})
    for name, opt in algo.optimizers().items():
        t, meta = _optimizer_tensors(name, opt)
        tensors.update(t)
        opt_meta[name] = meta
    fields = buffer.state_dict()
    # a diverged run must not replace its last good checkpoint with NaN
    bad = [f"{k} (not finite)" for k in non_finite_tensors(tensors)] + bad_fields(fields)
    if bad:
        raise MomaError(f"step {state['step']}: {_some(bad)}: training diverged; the last checkpoint "
                        f"({str(path)!r}) is kept as it was")
    tensors["torch_generator"] = torch_generator.get_state()
    write(path, dump_safetensors(tensors), fields, {**state, "optimizers": opt_meta})


def write(path: Path, model: bytes, fields: dict[str, np.ndarray], state: dict) -> None:
    """Write a checkpoint directory (model.safetensors bytes, the buffer's fields with `meta`, the run state) in
    place of `path`, atomically, with the sha256 map in its state.json. A failed write (ENOSPC) removes the
    temp directory and raises a MomaError naming the file; the previous checkpoint stays in place."""
    tmp = new_temp_dir(path)
    current = tmp
    try:
        current = tmp / MODEL
        _write_file(current, model)
        fault_point(MODEL)
        current = tmp / BUFFER
        with open(current, "wb") as f:
            np.savez(f, **fields)
            f.flush()
            os.fsync(f.fileno())
        fault_point(BUFFER)
        digests = {"step": state["step"], MODEL: hashlib.sha256(model).hexdigest(), BUFFER: file_sha256(current)}
        state = {**{k: v for k, v in state.items() if k != DIGESTS}, VERSION: FORMAT_VERSION}
        digests[STATE] = state_digest(state)
        current = tmp / STATE
        atomic_write_json(current, {**state, DIGESTS: digests})
        fsync_dir(tmp)
        fault_point(STATE)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise write_error(current, e) from None
        raise
    replace_dir(tmp, path, on_step=fault_point)


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        half = len(data) // 2
        f.write(data[:half])
        fault_point(f"{path.name}:half")
        f.write(data[half:])
        f.flush()
        os.fsync(f.fileno())


def verify(path: Path, state: dict, files=(MODEL, BUFFER), blobs: dict[str, bytes] | None = None) -> bool:
    """Check `files` (their bytes in `blobs` where given, else on disk) and the state against state.json's sha256
    map (popped from `state`, with its format_version). True when checked, False for a legacy checkpoint: no map,
    no format_version, no map under another key. Damaged when anything differs, and for a state.json of this
    format whose map is missing, renamed, malformed or of another step."""
    digests = state.pop(DIGESTS, None)
    renamed = [k for k, v in state.items() if isinstance(v, dict) and MODEL in v]  # a map under another key
    if digests is None and VERSION not in state and not renamed:
        return False
    if not isinstance(digests, dict) or digests.get("step") != state.get("step"):
        what = (f"has its sha256 map under {renamed[0]!r}" if digests is None and renamed
                else "has no sha256 map" if digests is None else "has a malformed sha256 map" if not isinstance(digests, dict)
                else f"says step {state.get('step')!r} but its sha256 map step {digests.get('step')!r}")
        raise Damaged(f"checkpoint {str(path)!r}: {STATE} {what} (changed after it was written; a checkpoint the "
                      f"version before checksums rewrote: delete its {DIGESTS!r} and {VERSION!r} to resume it unchecked)")
    if digests.get(STATE) != state_digest(state):
        raise Damaged(f"checkpoint {str(path)!r}: {STATE} does not match its sha256 (changed after it was written)")
    for name in files:
        try:
            got = hashlib.sha256(blobs[name]).hexdigest() if blobs and name in blobs else file_sha256(path / name)
        except OSError as e:
            raise Damaged(f"checkpoint {str(path)!r}: {name}: {e.strerror or e}") from None
        if got != digests.get(name):
            raise Damaged(f"checkpoint {str(path)!r}: {name} does not match its sha256 in {STATE} "
                          "(damaged or cut short after it was written)")
    state.pop(VERSION, None)
    return True


def read_state(path: Path) -> dict:
    try:
        state = json.loads((path / STATE).read_text())
    except (OSError, ValueError) as e:
        raise Damaged(f"checkpoint {str(path)!r}: {STATE} is unreadable: {getattr(e, 'strerror', None) or e}") from None
    if not isinstance(state, dict) or not isinstance(state.get("step"), int):
        raise Damaged(f"checkpoint {str(path)!r}: {STATE} is not a checkpoint's state")
    for key, (check, what) in STATE_FIELDS.items():
        if key in state and not check(state[key]):
            raise Damaged(f"checkpoint {str(path)!r}: {STATE} field {key} is {type(state[key]).__name__} "
                          f"{json.dumps(state[key])[:40]}, not {what}")
    return state


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


STATE_FIELDS = {  # the fields of state.json the loaders read: (check, what it must be)
    "step": (lambda v: _int(v) and v >= 0, "an integer >= 0"),
    "episode": (lambda v: _int(v) and v >= 0, "an integer >= 0"),
    "n_updates": (lambda v: _int(v) and v >= 0, "an integer >= 0"),
    "last_ckpt_step": (lambda v: _int(v) and v >= 0, "an integer >= 0"),
    "wall_s": (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0, "a number >= 0"),
    "rows": (lambda v: isinstance(v, list) and all(isinstance(r, dict) for r in v), "a list of metrics rows"),
    "np_rng": (lambda v: isinstance(v, dict), "a generator state"),
    "optimizers": (lambda v: isinstance(v, dict), "the optimisers' state"),
    "reset_seeds": (lambda v: isinstance(v, list) and all(_int(x) for x in v), "a list of integers"),
}


def legacy_warning(path: Path) -> None:
    warnings.warn(f"checkpoint {str(path)!r} has no checksums (written by a version before they were recorded): "
                  "resumed after checking that its values are finite; its next checkpoint has them", MomaWarning,
                  stacklevel=3)


def load(path: Path, algo, buffer, torch_generator: torch.Generator, legacy_ok: bool = True) -> dict:
    """Load a checkpoint into algo, buffer and generator; its run state. Damaged (one line) when a checksum, a
    shape or a value is wrong; legacy_ok=False refuses a checkpoint without checksums."""
    state = read_state(path)
    checked = verify(path, state)
    if not checked and not legacy_ok:
        raise Damaged(f"checkpoint {str(path)!r} has no checksums")
    try:
        tensors = load_file(str(path / MODEL))
    except UNREADABLE as e:
        raise Damaged(f"checkpoint {str(path)!r}: {MODEL} is unreadable: {e}") from None
    try:
        with np.load(path / BUFFER, allow_pickle=False) as z:
            fields = {k: z[k] for k in z.files}
    except UNREADABLE as e:
        raise Damaged(f"checkpoint {str(path)!r}: {BUFFER} is unreadable: {e}") from None
    bad = [f"{k} (not finite)" for k in non_finite_tensors(tensors)] + bad_fields(fields)
    if bad:
        raise Damaged(f"checkpoint {str(path)!r} holds values no run writes: {_some(bad)}")
    try:
        for name, module in algo.modules().items():
            module.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
        for name, opt in algo.optimizers().items():
            opt.load_state_dict(_optimizer_state(name, tensors, state["optimizers"][name]))
        torch_generator.set_state(tensors["torch_generator"])
        size, pos = (int(v) for v in fields["meta"])
        if not (0 <= pos <= size <= buffer.capacity) or any(len(fields[k]) != size for k in buffer.FIELDS):
            raise ValueError(f"a buffer of {size} rows (at {pos}) does not fit this run's {buffer.capacity}")
        buffer.load_state_dict(fields)
        missing = [k for k in ("np_rng", "n_updates", "rows", "episode", "wall_s") if k not in state]
        if missing:
            raise KeyError(f"{STATE} lacks {', '.join(missing)}")
    except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as e:
        raise Damaged(f"checkpoint {str(path)!r} does not fit this run: {' '.join(str(e).split())[:300]}") from None
    if not checked:  # said once it is known to load: a refusal stays one line
        legacy_warning(path)
    return state


def recover(run_dir: Path, algo, buffer, torch_generator: torch.Generator, name: str = "checkpoint") -> dict | None:
    """Load the run's checkpoint from wherever a kill during `write` left it; None when the run has none.

    `checkpoint/` when it is there (Damaged when it is damaged); else the previous one, left aside as
    `.checkpoint.<random>.old` (`.checkpoint.old` by a previous version) by a kill between its two renames; else a temp directory written in full (with checksums)
    but not yet moved into place (a kill during the first checkpoint's renames). A checkpoint found aside is
    moved back into place, and a MomaWarning says so."""
    final = run_dir / name
    asides = aside_dirs(final)
    if final.exists():
        state = load(final, algo, buffer, torch_generator)
        for old in asides:  # a kill while replace_dir deleted it: `final` is the newer one
            shutil.rmtree(old, ignore_errors=True)
        return state
    candidates = [(old, True, "the previous checkpoint, left aside by a kill while it was being replaced")
                  for old in asides if any(old.iterdir())]
    temps = sorted(run_dir.glob(f".{name}.*.tmp"), key=lambda p: p.stat().st_mtime, reverse=True)
    candidates += [(t, False, "a checkpoint written in full before a kill stopped its move into place")
                   for t in temps if (t / STATE).is_file()]
    for path, legacy_ok, what in candidates:
        if not path.is_dir():
            continue
        state = load(path, algo, buffer, torch_generator, legacy_ok=legacy_ok)
        try:
            os.replace(path, final)
            fsync_dir(run_dir)
        except OSError as e:
            raise write_error(final, e) from None
        for other in asides:  # an empty one a kill left before its rename
            if other != path:
                try:
                    other.rmdir()
                except OSError:
                    pass
        warnings.warn(f"{str(run_dir)!r} had no {name}/: resumed from {what} (step {state['step']}), now {name}/ "
                      "again", MomaWarning, stacklevel=2)
        return state
    return None


def load_weights(path: Path, algo) -> dict:
    """The networks (no optimiser or buffer) and the run state, for export/eval of a run (checked like `load`:
    its checksums where it has them, finite values). A run whose checkpoint a kill left aside is read there."""
    if not (path / MODEL).is_file():
        path = next((old for old in aside_dirs(path) if (old / MODEL).is_file()), path)
    if not (path / MODEL).is_file():
        raise MomaError(f"no checkpoint in {str(path.parent)!r} (expected {path.name}/{MODEL})")
    state = read_state(path)
    verify(path, state, files=(MODEL,))
    try:
        tensors = load_file(str(path / MODEL))
    except UNREADABLE as e:
        raise Damaged(f"checkpoint {str(path)!r}: {MODEL} is unreadable: {e}") from None
    bad = non_finite_tensors(tensors)
    if bad:
        raise Damaged(f"checkpoint {str(path)!r} holds values no run writes: {_some(bad)} (not finite)")
    try:
        for name, module in algo.modules().items():
            module.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
    except RuntimeError as e:
        raise Damaged(f"checkpoint {str(path)!r} does not fit this run: {' '.join(str(e).split())[:300]}") from None
    return state
