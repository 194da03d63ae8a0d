"""Resume capsules: a training checkpoint small enough to commit, so a run survives a fresh checkout.

A checkpoint's replay buffer (~12 MB per 50k steps) is most of its size, and it is a function of the
simulation: each episode's reset seed and the actions taken. A capsule keeps those actions, the episodes'
omegas, the networks, optimisers and run state (as the checkpoint has them) and a sha256 of every buffer
field. `unpack` replays the actions through the task's env to rebuild the buffer, and refuses when any field
differs by a bit (a different MuJoCo build could), so the resumed run is the one that was interrupted.
"""
from __future__ import annotations

import hashlib
import io
import json
import re
import shutil
import warnings
from pathlib import Path

import numpy as np

from moma_ac.core import checkpoint, testbed
from moma_ac.core.buffer import ReplayBuffer
from moma_ac.util.errors import MomaError, MomaWarning
from moma_ac.util.io import atomic_write_json, new_temp_dir, replace_dir
from moma_ac.util.run_lock import RunLock
from moma_ac.core.training import buffer_reward

FORMAT = 1


def digests(fields: dict[str, np.ndarray]) -> dict[str, str]:
    return {k: hashlib.sha256(np.ascontiguousarray(fields[k]).tobytes()).hexdigest() for k in ReplayBuffer.FIELDS}


def _outer_member_omega(run_dir: Path) -> list[float] | None:
    """An outer-loop member (DIR/omega_k) stores omega_k . r, a scalar: its omega from the parent's grid."""
    m = re.fullmatch(r"omega_(\d+)", run_dir.name)
    parent = run_dir.parent / "config.json"
    if not m or not parent.is_file():
        return None
    grid = json.loads(parent.read_text()).get("grid")
    return None if grid is None else [float(x) for x in grid[int(m.group(1))]]


def _read_checkpoint(ckpt: Path) -> tuple[bytes, bytes, dict[str, np.ndarray]]:
    """(state.json, model.safetensors, buffer fields) of one checkpoint, read while its run may still write the
    next one: a checkpoint is replaced by renaming a new directory into place, so a read that saw the same
    directory from start to end is of one checkpoint. Checked against its checksums (where it has them): a
    damaged checkpoint never becomes a capsule."""
    for _ in range(5):
        before = ckpt.stat().st_ino
        state, model = (ckpt / checkpoint.STATE).read_bytes(), (ckpt / checkpoint.MODEL).read_bytes()
        buffer = (ckpt / checkpoint.BUFFER).read_bytes()
        with np.load(io.BytesIO(buffer), allow_pickle=False) as z:
            fields = {k: z[k] for k in z.files}
        if ckpt.stat().st_ino == before:
            checkpoint.verify(ckpt, json.loads(state), blobs={checkpoint.MODEL: model, checkpoint.BUFFER: buffer})
            return state, model, fields
    raise MomaError(f"{str(ckpt)!r} changed during each of 5 reads")


def pack(run_dir: Path, capsule_dir: Path, verify: bool = True) -> dict:
    """Write the capsule of run_dir's checkpoint to capsule_dir (replaced atomically). Returns its manifest.
    The run may be running: the capsule is of one whole checkpoint."""
    try:
        state_bytes, model_bytes, fields = _read_checkpoint(run_dir / "checkpoint")
        state = json.loads(state_bytes)
        cfg = json.loads((run_dir / "config.json").read_text())
    except checkpoint.UNREADABLE as e:
        raise MomaError(f"{str(run_dir)!r}: no readable checkpoint to pack ({e})") from None
    size = int(fields.pop("meta")[0])
    seeds = state.get("reset_seeds")
    if seeds is None or len(seeds) != state["episode"]:
        raise MomaError(f"{str(run_dir)!r}: its checkpoint does not record every episode's reset seed "
                        "(runs started before they were recorded cannot be packed)")
    if state["step"] != size:
        raise MomaError(f"{str(run_dir)!r}: the replay buffer has wrapped around; a capsule cannot rebuild it")
    task = cfg["run"]["task"]
    fixed = None
    if fields["reward"].shape[1] != len(testbed.check_task_id(task).objectives):
        fixed = _outer_member_omega(run_dir)
        if fixed is None:
            raise MomaError(f"{str(run_dir)!r}: scalar rewards but no outer-loop grid omega for this member")
    manifest = {"format": FORMAT, "task": task, "max_episode_steps": cfg["run"]["max_episode_steps"],
                "capacity": int(min(cfg["algo_config"]["buffer_size"], cfg["run"]["steps"])), "size": size,
                "shapes": {k: list(fields[k].shape[1:]) for k in ReplayBuffer.FIELDS},
                "fixed_omega": fixed, "step": state["step"], "episodes": state["episode"], "sha256": digests(fields)}
    tmp = new_temp_dir(capsule_dir)
    try:
        (tmp / "state.json").write_bytes(state_bytes)
        (tmp / "model.safetensors").write_bytes(model_bytes)
        shutil.copyfile(run_dir / "config.json", tmp / "config.json")
        # actions and omegas: what the replay cannot recompute (an omega is constant within an episode: compresses)
        np.savez_compressed(tmp / "replay.npz", actions=fields["actions"], w=fields["w"])
        atomic_write_json(tmp / "manifest.json", manifest)
        if verify:
            rebuild(tmp, progress=False)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_dir(tmp, capsule_dir)
    return manifest


class ReplayMismatch(MomaError):
    def __init__(self, message: str, fields: dict[str, np.ndarray], differing: list[str]):
        super().__init__(message)
        self.fields, self.differing = fields, differing


def rebuild(capsule_dir: Path, progress: bool = True) -> dict[str, np.ndarray]:
    """The replay buffer's fields, replayed from the capsule and checked against its digests (ReplayMismatch,
    which carries the replayed fields, when they differ)."""
    from tqdm import tqdm

    m = json.loads((capsule_dir / "manifest.json").read_text())
    if m.get("format") != FORMAT:
        raise MomaError(f"{str(capsule_dir)!r}: capsule format {m.get('format')!r}, this version reads {FORMAT}")
    seeds = json.loads((capsule_dir / "state.json").read_text())["reset_seeds"]
    with np.load(capsule_dir / "replay.npz", allow_pickle=False) as z:
        actions, ws = z["actions"], z["w"]
    n = m["size"]
    out = {k: np.zeros((n, *m["shapes"][k]), np.float32) for k in ReplayBuffer.FIELDS}
    out["actions"][:], out["w"][:] = actions, ws
    fixed = None if m["fixed_omega"] is None else np.asarray(m["fixed_omega"], dtype=np.float64)
    env = testbed.make(m["task"], max_episode_steps=m["max_episode_steps"])
    i = 0
    with tqdm(total=n, disable=not progress, unit="step", desc=f"replaying {capsule_dir.name}", mininterval=1.0) as bar:
        for seed in seeds:  # the same calls, in the same order, as Trainer.run_episode
            obs = env.reset_arrays(seed=seed).astype(np.float32)
            while i < n:
                next_obs, reward, term, trunc = env.step_arrays(actions[i])
                out["obs"][i], out["next_obs"][i] = obs, next_obs.astype(np.float32)
                out["reward"][i] = buffer_reward(reward, fixed)
                out["terminated"][i] = float(term)
                obs, i = out["next_obs"][i], i + 1
                if term or trunc:
                    break
            bar.update(i - bar.n)
    env.close()
    got = digests(out)
    bad = [k for k in ReplayBuffer.FIELDS if got[k] != m["sha256"][k]]
    if i != n:
        raise MomaError(f"{str(capsule_dir)!r}: replaying the actions gave {i} of {n} steps: the capsule is damaged")
    if bad:
        raise ReplayMismatch(f"{str(capsule_dir)!r}: replaying the actions does not reproduce the replay buffer "
                             f"(fields {', '.join(bad)}): this machine's simulation differs from the one that packed "
                             "it, so the run cannot resume bit for bit here (--allow-inexact resumes it on the "
                             "replayed transitions)", out, bad)
    return out


def unpack(capsule_dir: Path, run_dir: Path, progress: bool = True, allow_inexact: bool = False) -> list[str]:
    """Recreate run_dir (config.json, checkpoint/) from a capsule; `moma-train ... --resume` continues it.
    allow_inexact: where the replay differs (another machine's MuJoCo), resume on the replayed transitions, valid
    off-policy data of the same actions, and record it in the run state (`inexact_resumes`). Returns the
    differing fields ([] when bit for bit)."""
    if has_checkpoint(run_dir):
        raise MomaError(f"{str(run_dir)!r} already has a checkpoint; unpack refuses to replace it")
    try:
        fields, differing = rebuild(capsule_dir, progress=progress), []
    except ReplayMismatch as e:
        if not allow_inexact:
            raise
        fields, differing = e.fields, e.differing
    m = json.loads((capsule_dir / "manifest.json").read_text())
    model = (capsule_dir / checkpoint.MODEL).read_bytes()
    state = checkpoint.read_state(capsule_dir)
    # the networks as packed: checked against the checkpoint's checksum (a capsule packed before checksums: warned)
    if not checkpoint.verify(capsule_dir, state, files=(checkpoint.MODEL,), blobs={checkpoint.MODEL: model}):
        warnings.warn(f"capsule {str(capsule_dir)!r} has no checksum of its networks (packed by a version before "
                      "they were recorded): unpacked unchecked; the resume checks its values are finite",
                      MomaWarning, stacklevel=2)
    if differing:
        state.setdefault("inexact_resumes", []).append({"step": m["step"], "fields": differing})
    run_dir.mkdir(parents=True, exist_ok=True)
    with RunLock(run_dir):  # a trainer that started this run meanwhile keeps it
        if has_checkpoint(run_dir):
            raise MomaError(f"{str(run_dir)!r} already has a checkpoint; unpack refuses to replace it")
        if not (run_dir / "config.json").exists():
            shutil.copyfile(capsule_dir / "config.json", run_dir / "config.json")
        meta = np.array([m["size"], m["size"] % m["capacity"]], dtype=np.int64)
        checkpoint.write(run_dir / "checkpoint", model, {**fields, "meta": meta}, state)  # with fresh checksums
    return differing


def has_checkpoint(run_dir: Path) -> bool:
    """checkpoint/, or a copy of it a kill left aside (`.checkpoint[.<random>].old`, which the resume moves back
    into place, and which may be newer than a capsule)."""
    return (run_dir / "checkpoint").exists() or any(p.is_dir() and any(p.iterdir())
                                                    for p in run_dir.glob(".checkpoint*.old"))


def capsules_under(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.rglob("manifest.json") if (p.parent / "replay.npz").is_file())


def checkpoints_under(root: Path) -> list[Path]:
    """Run directories under root whose checkpoint a resume still needs: not of a finished sweep run
    (done.json), nor of a finished plain run (an outer-loop member's is kept while its outer run goes on)."""
    runs = []
    for ckpt in sorted(root.rglob("checkpoint/state.json")):
        run_dir = ckpt.parent.parent
        if (run_dir / "done.json").exists() or (run_dir.parent / "done.json").exists():
            continue
        state, cfg = json.loads(ckpt.read_text()), json.loads((run_dir / "config.json").read_text())
        if state["step"] >= cfg["run"]["steps"] and _outer_member_omega(run_dir) is None:
            continue
        runs.append(run_dir)
    return runs
