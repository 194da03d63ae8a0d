"""Policy bundles: the only thing training hands to deployment.

A directory: manifest.json + agent_<i>.safetensors (trunk + head i only). `load_agent(bundle, i)`
reads the manifest and agent i's file and nothing else, verifies all of it, and returns a policy
callable (obs_i, omega) -> action_i. Every failure is a BundleError naming the problem.

Reads are bounded and confined (deploy.files): every file is a plain name in the bundle directory, a symbolic link
only when it points inside it, a regular file no larger than MAX_FILE_BYTES (MAX_MANIFEST_BYTES for the manifest),
checked before it is read. With `trusted_keys` (deploy.signing.load_trusted_keys) the loaders accept only a manifest
signed by one of them (deploy.signing: the signature covers every file's sha256 and agent index).

Loading and running need numpy and safetensors, not torch: a host that only runs policy nodes (numpy or
onnxruntime backend) does without it. Torch is imported only to write a bundle (`export`); core builds torch
modules of a loaded agent where it wants them (core.networks.agent_modules: evaluation, the ONNX export).
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from safetensors.numpy import load as st_load

from moma_ac.util.errors import MomaError
from moma_ac.util.io import atomic_write_json, new_temp_dir, replace_dir
from moma_ac.deploy.files import FileRefused, confined_path, read_bounded
from moma_ac.deploy.omega import validate as validate_omega
from moma_ac.deploy.taskspec import AgentSpec, TaskSpec, check_observation, clip_bounds, clip_observation

FORMAT = "moma-policy-bundle"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
# Caps on what a loader reads, checked before reading. The shipped bundles' largest weights file is 282,116 bytes
# and largest manifest 9,125 (256-256 networks; an ONNX file is about the same size as its safetensors): the caps
# leave ~100x for larger networks (32 MiB holds a 2048-2048 actor) and stop a link to a huge file at once.
MAX_FILE_BYTES = 32 << 20
MAX_MANIFEST_BYTES = 1 << 20


class BundleError(MomaError):
    pass


def _clip_to_json(clip):
    return [[None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi] for lo, hi in clip]


def _clip_from_json(clip):
    return tuple((-np.inf if lo is None else float(lo), np.inf if hi is None else float(hi)) for lo, hi in clip)


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def is_bundle(path: str | Path) -> bool:
    """Whether `path` is a directory whose manifest.json says it is a bundle (its format is FORMAT)."""
    try:
        m = json.loads(read_bounded(confined_path(path, MANIFEST, "bundle"), MAX_MANIFEST_BYTES, "bundle"))
    except (OSError, ValueError, MomaError):
        return False
    return isinstance(m, dict) and m.get("format") == FORMAT


def replaceable(out: str | Path) -> str | None:
    """Why writing a bundle at `out` would replace what no bundle writer wrote (a file, a directory with files
    that is not a bundle), or None: `out` is absent, an empty directory or a bundle."""
    out = Path(out)
    if out.is_symlink():
        return f"{str(out)!r} is a symbolic link (name the directory it points to)"
    if out.exists() and not out.is_dir():
        return f"{str(out)!r} is a file, not a bundle directory"
    if out.is_dir() and any(out.iterdir()) and not is_bundle(out):
        return f"{str(out)!r} holds files and is not a bundle (no {FORMAT} {MANIFEST})"
    if out.is_dir() and (extra := foreign_entries(out)):
        shown = ", ".join(extra[:5]) + (f" (+{len(extra) - 5} more)" if len(extra) > 5 else "")
        return f"{str(out)!r} holds what no bundle writer writes ({shown}: move them out first)"
    return None


# what the bundle writers write into a bundle: export (manifest, weights), the ONNX export, moma-export/moma-eval's
# evaluation (metrics.json, front.png, per_omega.png, TRAINING.md), moma-distill (distillation.json), and the
# `.<name>.<random>.tmp` file an atomic write leaves when killed
BUNDLE_FILES = ("manifest.json", "agent_*.safetensors", "agent_*.onnx", "metrics.json", "front.png", "per_omega.png",
                "TRAINING.md", "distillation.json", ".*.tmp")


def foreign_entries(bundle: str | Path) -> list[str]:
    """The entries of a bundle directory that no bundle writer writes (directories, links, other files): replacing
    the bundle would delete them."""
    import fnmatch

    extra = []
    for p in sorted(Path(bundle).iterdir()):
        if p.is_symlink() or not p.is_file():
            extra.append(p.name + ("/" if p.is_dir() and not p.is_symlink() else ""))
        elif not any(fnmatch.fnmatchcase(p.name, pat) for pat in BUNDLE_FILES):
            extra.append(p.name)
    return extra


def export(actor, spec: TaskSpec, out: str | Path, *, algorithm: str, steps: int, seed: int,
           config: dict | None = None, metrics: dict | None = None, front: list | None = None) -> Path:
    """Write a bundle atomically (temp dir + rename). `actor`: anything with `agent_modules(i)` and
    `hidden` (MultiHeadActor, IND's IndependentActors). Returns its path. It replaces a previous bundle at
    `out`, never anything else (BundleError: `replaceable`)."""
    from safetensors.torch import save as st_save

    out = Path(out)
    if (problem := replaceable(out)) is not None:
        raise BundleError(f"will not write the bundle there: {problem}")
    tmp = new_temp_dir(out)
    agents = []
    for i, a in enumerate(spec.agents):
        trunk_i, head_i = actor.agent_modules(i)
        trunk = {f"trunk.{k}": v.detach().cpu().clone().contiguous() for k, v in trunk_i.state_dict().items()}
        head = {f"head.{k}": v.detach().cpu().clone().contiguous() for k, v in head_i.state_dict().items()}
        data = st_save({**trunk, **head}, metadata={"agent": str(i), "task_id": spec.task_id})
        fname = f"agent_{i}.safetensors"
        (tmp / fname).write_bytes(data)
        agents.append({
            "index": i, "name": a.name, "actuated_joints": list(a.actuated_joints),
            "observation": [list(p) for p in a.observation], "observation_clip": _clip_to_json(a.clip),
            "obs_dim": a.obs_dim, "act_dim": a.act_dim, "weights": fname, "sha256": sha256(data),
        })
    manifest = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "task_id": spec.task_id, "algorithm": algorithm,
        "objectives": list(spec.objectives), "omega_dim": spec.n_objectives, "control_dt": spec.control_dt,
        "network": {"input_obs_dim": spec.obs_dim, "hidden": list(actor.hidden), "activation": "relu",
                    "output": "tanh"},
        "agents": agents,
        "training": {"steps": int(steps), "seed": int(seed), "config": config or {}},
        "metrics": metrics or {}, "front": front or [],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    atomic_write_json(tmp / MANIFEST, manifest)
    replace_dir(tmp, out)
    return out


def record_metrics(bundle: str | Path, metrics: dict, front: list) -> None:
    """Replace the metrics and front recorded in a bundle's manifest (atomically; the weights and their
    sha256 are untouched)."""
    m = read_manifest(bundle)
    m.update(metrics=metrics, front=front)
    atomic_write_json(Path(bundle) / MANIFEST, m)


def read_manifest(bundle: str | Path, trusted_keys=None, max_bytes: int = MAX_MANIFEST_BYTES) -> dict:
    """The bundle's manifest, checked (parse_manifest), read bounded and confined; with `trusted_keys` (a
    signing.TrustedKeys) refused unless signed by one of them (signing.SignatureError)."""
    path = Path(bundle) / MANIFEST
    if not Path(bundle).is_dir():
        raise BundleError(f"bundle {str(bundle)!r} is not a directory")
    if not path.exists() and not path.is_symlink():
        raise BundleError(f"bundle {str(bundle)!r} has no {MANIFEST}")
    m = parse_manifest(_read_file(bundle, MANIFEST, max_bytes, f"bundle {str(bundle)!r}"), str(path))
    _verify_signature(m, trusted_keys, str(path))
    return m


def _read_file(bundle: str | Path, name: str, max_bytes: int, what: str) -> bytes:
    """A file of the bundle by its manifest name: a plain name, inside the bundle directory, a regular file of at
    most max_bytes (BundleError otherwise, before a byte is read)."""
    try:
        return read_bounded(confined_path(bundle, name, what), max_bytes, what)
    except FileRefused as e:
        raise BundleError(str(e)) from None


def _verify_signature(m: dict, trusted_keys, where: str) -> None:
    if trusted_keys is not None:
        from moma_ac.deploy.signing import verify_manifest
        verify_manifest(m, trusted_keys, where)


def verify_weights_message(manifest_json: str | bytes, data: bytes, agent: int, task_id: str | None = None,
                           trusted_keys=None, max_bytes: int = MAX_FILE_BYTES, where: str = "policy_weights"):
    """What a policy node does with a PolicyWeights message (moma_common.weights sends a bundle's manifest.json,
    signature included, and one agent's file): sizes capped before anything is parsed, the manifest checked, its
    signature verified against `trusted_keys` (when given), the file checked against the entry of `agent` (sha256,
    format, shapes) and the task. Returns (manifest, AgentPolicy); BundleError / signing.SignatureError naming
    the problem otherwise. The signature binds each file to its agent index: agent 1's file sent as agent 0's
    fails on the sha256 of entry 0, and a manifest relabelled to match fails on the signature."""
    if len(manifest_json) > MAX_MANIFEST_BYTES:
        raise BundleError(f"{where}: manifest of {len(manifest_json)} bytes, more than the cap of {MAX_MANIFEST_BYTES}")
    if len(data) > max_bytes:
        raise BundleError(f"{where}: weights of {len(data)} bytes, more than the cap of {max_bytes}")
    m = parse_manifest(manifest_json, where)
    _verify_signature(m, trusted_keys, where)
    agent_entry(m, agent, task_id)
    return m, agent_from_bytes(m, agent, bytes(data), f"{where} agent_{agent}")


def weights_files(bundle: str | Path, max_file_bytes: int = MAX_FILE_BYTES) -> tuple[str, list[bytes]]:
    """(manifest.json's text, [agent i's safetensors bytes]) of a bundle, read bounded and confined: what a
    PolicyWeights message per agent carries (moma_common.weights)."""
    where = f"bundle {str(bundle)!r}"
    text = _read_file(bundle, MANIFEST, MAX_MANIFEST_BYTES, where)
    m = parse_manifest(text, str(Path(bundle) / MANIFEST))
    files = [_read_file(bundle, agent_entry(m, i)["weights"], max_file_bytes, f"{where} agent {i}")
             for i in range(len(m["agents"]))]
    return text.decode("utf-8"), files


def onnx_file(bundle: str | Path, manifest: dict, index: int, max_bytes: int = MAX_FILE_BYTES) -> Path:
    """The path of agent `index`'s ONNX file as its manifest entry names it, confined to the bundle directory and
    checked for size (BundleError: no ONNX entry, a name like ../x, a link out, too large)."""
    entry = agent_entry(manifest, index).get("onnx")
    if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
        raise BundleError(f"bundle {str(bundle)!r} has no ONNX file for agent {index} (moma-export --onnx)")
    where = f"bundle {str(bundle)!r} agents[{index}].onnx"
    try:
        path = confined_path(bundle, entry["file"], where)
        size = path.stat().st_size if path.is_file() else None
    except (FileRefused, OSError) as e:
        raise BundleError(str(e)) from None
    if size is None:
        raise BundleError(f"{where}: {entry['file']!r} is not a regular file in the bundle")
    if size > max_bytes:
        raise BundleError(f"{where}: {entry['file']!r} is {size} bytes, more than the cap of {max_bytes}")
    return path


def sign(bundle: str | Path, private_key_path: str | Path) -> str:
    """Sign a bundle in place with the Ed25519 key at `private_key_path` (mode 0600): every agent's weights are
    verified first (and its ONNX file's sha256 where it has one), then the manifest gains its signature (atomic
    write). Returns the key_id."""
    from moma_ac.deploy import signing

    key = signing.load_private_key(private_key_path)
    m = read_manifest(bundle)
    for i in range(len(m["agents"])):
        load_agent(bundle, i)
        if (entry := m["agents"][i].get("onnx")) is not None:
            data = _read_file(bundle, onnx_file(bundle, m, i).name, MAX_FILE_BYTES, f"bundle {str(bundle)!r}")
            if sha256(data) != entry.get("sha256"):
                raise BundleError(f"{entry['file']}: sha256 does not match the manifest (file changed or corrupt)")
    signed = signing.sign_manifest(m, key)
    atomic_write_json(Path(bundle) / MANIFEST, signed)
    return signed[signing.SIGNATURE]["key_id"]


def parse_manifest(text: bytes | str, where: str) -> dict:
    """A manifest's JSON checked (format, version, fields); `where` names it in errors (a path, a topic)."""
    try:
        m = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BundleError(f"{where}: not valid JSON ({e})") from None
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise BundleError(f"{where}: not a {FORMAT} manifest")
    if m.get("format_version") != FORMAT_VERSION:
        raise BundleError(f"{where}: format_version {m.get('format_version')!r} is not supported (expected {FORMAT_VERSION})")
    need = ("task_id", "algorithm", "objectives", "omega_dim", "network", "agents")
    missing = [k for k in need if k not in m]
    if missing:
        raise BundleError(f"{where}: missing fields {', '.join(missing)}")
    for key, check in _MANIFEST_FIELDS:
        _check_field(m, key, check, where)
    for key, check in _NETWORK_FIELDS:
        _check_field(m["network"], key, check, where, "network.")
    if len(m["objectives"]) != m["omega_dim"]:
        raise BundleError(f"{where}: inconsistent agents/objectives/omega_dim ({len(m['objectives'])} objectives, "
                          f"omega_dim {m['omega_dim']})")
    for i, entry in enumerate(m["agents"]):
        if not isinstance(entry, dict):
            raise BundleError(f"{where}: agents[{i}] is {type(entry).__name__}, not an object")
    return m


# What the loaders read of a manifest, each with its check: (field, (predicate, what it must be)). A missing or
# ill-typed one is a BundleError naming it (not a KeyError or TypeError where it is first used).
def _positive_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def _strings(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) and x for x in v)


def _bound(v) -> bool:
    return v is None or _number(v)


_STRING = (lambda v: isinstance(v, str) and v != "", "a non-empty string")
_MANIFEST_FIELDS = (
    ("task_id", _STRING), ("algorithm", _STRING),
    ("objectives", (lambda v: _strings(v) and len(v) >= 1, "a non-empty list of strings")),
    ("omega_dim", (_positive_int, "a positive integer")),
    ("control_dt", (lambda v: _number(v) and v > 0, "a positive number")),
    ("network", (lambda v: isinstance(v, dict), "an object")),
    ("agents", (lambda v: isinstance(v, list) and len(v) >= 1, "a non-empty list")),
)
_NETWORK_FIELDS = (
    ("input_obs_dim", (_positive_int, "a positive integer")),
    ("hidden", (lambda v: isinstance(v, list) and all(_positive_int(h) for h in v), "a list of positive integers")),
)
# what an observation entry reads: a MuJoCo joint's position or velocity, or entry k of an external env's
# observation vector (core.external_env, which the ROS sim does not run)
OBSERVATION_FIELDS = ("position", "velocity", "value")
_AGENT_FIELDS = (
    ("index", (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer")),
    ("name", _STRING),
    ("actuated_joints", (lambda v: _strings(v) and len(v) >= 1, "a non-empty list of joint names")),
    ("observation", (lambda v: isinstance(v, list) and len(v) >= 1 and all(
        isinstance(p, list) and len(p) == 2 and _strings(p) and p[1] in OBSERVATION_FIELDS for p in v),
        'a non-empty list of [joint, "position" | "velocity"] (or [name, "value"] of an external env)')),
    ("observation_clip", (lambda v: isinstance(v, list) and all(
        isinstance(c, list) and len(c) == 2 and all(_bound(b) for b in c) for c in v),
        "a list of [low, high] (numbers or null)")),
    ("act_dim", (_positive_int, "a positive integer")),
    ("weights", (lambda v: isinstance(v, str) and v not in ("", ".", "..") and Path(v).name == v,
                 "a file name in the bundle")),
    ("sha256", (lambda v: isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v),
                "a sha256 hex digest")),
)


def _check_field(d: dict, key: str, check, where: str, prefix: str = "") -> None:
    ok, what = check
    if key not in d:
        raise BundleError(f"{where}: field {prefix}{key} is missing")
    if not ok(d[key]):
        raise BundleError(f"{where}: field {prefix}{key} must be {what}, not {json.dumps(d[key])[:60]}")


@dataclass
class AgentPolicy:
    """Agent i's decentralised policy: its observation and omega in, its torques out, in numpy only (the layers
    are float32 arrays; deploy never imports torch). `policy(obs_i, omega)` is the Python user's call; `step` the
    policy node's per-message hot path; core.networks.agent_modules(policy) builds torch modules of the same layers
    (evaluation, ONNX export). Every path prepares its inputs by the same rules (`inputs`): the manifest's
    observation clip, and omega refused unless it is a point of the simplex (deploy.omega.validate)."""

    manifest: dict
    index: int
    spec: AgentSpec
    layers: tuple = field(repr=False, compare=False)  # ((W [out, in], b [out]) float32): the trunk's Linears, the head
    _step_inputs: tuple | None = field(default=None, repr=False, compare=False)  # built by the first step()
    _batch_plan: tuple | None = field(default=None, repr=False, compare=False)  # [(W^T, b)], built by the first call
    _clip: tuple | None = field(default=None, repr=False, compare=False)  # taskspec.clip_bounds(spec), on first use

    @property
    def input_obs_dim(self) -> int:
        return int(self.manifest["network"]["input_obs_dim"])

    @property
    def omega_dim(self) -> int:
        return int(self.manifest["omega_dim"])

    def inputs(self, obs_i, omega) -> tuple[np.ndarray, np.ndarray, bool]:
        """The one preparation of this agent's inputs, whatever runs it (__call__, core's torch evaluation; the
        policy node does the same per message: ObservationDecoder clips and pads, omega.validate checks each omega
        as it arrives; the ONNX graph clips with the same constants and OnnxAgent checks omega before running it).

        obs_i [obs_dim] or [B, obs_dim] (the agent's own observation, or padded to input_obs_dim: the padding is
        ignored), any float dtype, finite; omega [d] or [B, d] (one row is used for every observation), checked by
        deploy.omega.validate (a point of the simplex, never normalised). Returns (x [B, input_obs_dim] float32:
        the observation clipped to the manifest's observation_clip, zero padded; w [B, d] float32; single: obs_i
        was one observation). Raises MomaError naming the problem."""
        obs = np.asarray(obs_i)
        single = obs.ndim == 1
        if obs.ndim not in (1, 2) or obs.shape[-1] not in (self.spec.obs_dim, self.input_obs_dim):
            raise MomaError(f"agent {self.index} observation has shape {list(obs.shape)}, expected [{self.spec.obs_dim}] "
                            f"or [B, {self.spec.obs_dim}] (or padded to {self.input_obs_dim})")
        obs = check_observation(np.atleast_2d(obs)[:, : self.spec.obs_dim])  # the padding is ignored
        w = np.atleast_2d(validate_omega(omega, self.omega_dim))
        if w.shape[0] != obs.shape[0]:
            if w.shape[0] != 1:
                raise MomaError(f"omega has {w.shape[0]} rows for {obs.shape[0]} observations")
            w = np.broadcast_to(w, (obs.shape[0], w.shape[1]))
        if self._clip is None:
            self._clip = clip_bounds(self.spec)
        x = np.zeros((obs.shape[0], self.input_obs_dim), dtype=np.float32)
        x[:, : self.spec.obs_dim] = clip_observation(obs, self._clip)
        return x, np.ascontiguousarray(w, dtype=np.float32), single

    def forward(self, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """x [B, input_obs_dim], w [B, d] float32 as `inputs` returns them -> actions [B, act_dim] float32: the
        layers of networks.agent_action (x W^T + b, ReLU, ..., tanh) as batched float32 matmuls."""
        if self._batch_plan is None:
            self._batch_plan = tuple((np.ascontiguousarray(wt.T), b.copy()) for wt, b in self.layers)
        h = np.concatenate([x, w], axis=1)
        *hidden, (head_weight_t, head_bias) = self._batch_plan
        for weight_t, bias in hidden:
            h = h @ weight_t
            h += bias
            np.maximum(h, 0.0, out=h)
        h = h @ head_weight_t
        h += head_bias
        return np.tanh(h, out=h)

    def __call__(self, obs_i, omega) -> np.ndarray:
        """obs_i [obs_dim] or [B, obs_dim] (own size or padded), omega [d] or [B, d] -> action [act_dim] or
        [B, act_dim] float32, in numpy. The observation is clipped to the manifest's observation_clip, as the policy
        node and the ONNX graph clip it; omega must be a point of the simplex (d finite values >= 0 summing to 1):
        anything else, [0.8, 0.8] included, raises MomaError, as the node and the sim refuse it (`inputs`)."""
        x, w, single = self.inputs(obs_i, omega)
        a = self.forward(x, w)
        return a[0] if single else a

    def step(self, obs_padded: np.ndarray, omega_f32: np.ndarray) -> np.ndarray:
        """The node's per-message hot path: one padded float32 observation [input_obs_dim] and omega [d]
        already checked (ObservationDecoder, deploy.omega.validate) -> action [act_dim] float32.

        The same layers as __call__ on preallocated float32 buffers, one row: equal to it up to float32
        round-off (tested), not bit for bit (a matrix-vector product instead of a matrix product). Why not
        torch: between two messages the other processes evict this one's caches, and torch's per-op dispatch is
        costly cold: with the caches flushed between calls the torch module path takes ~250 us and this one
        ~50 us (warm ~70 / ~20 us; bench/policy_step.py)."""
        if self._step_inputs is None:
            self._step_inputs = self._step_plan()
        x, hidden, (head_weight_t, head_bias, head_buf) = self._step_inputs
        x[: self.input_obs_dim] = obs_padded
        x[self.input_obs_dim:] = omega_f32
        h = x
        for weight_t, bias, buf in hidden:
            np.matmul(h, weight_t, out=buf)
            buf += bias
            np.maximum(buf, 0.0, out=buf)
            h = buf
        np.matmul(h, head_weight_t, out=head_buf)
        head_buf += head_bias
        return np.tanh(head_buf)  # a new array: an answer is not overwritten by the next step

    def _step_plan(self):
        """(input row, [(W^T, b, out buffer)] of the trunk's Linear layers, the same for the head), float32."""
        def layer(w, b):
            return np.ascontiguousarray(w.T), b.copy(), np.zeros(w.shape[0], dtype=np.float32)
        hidden = [layer(w, b) for w, b in self.layers[:-1]]
        return np.zeros(self.input_obs_dim + self.omega_dim, dtype=np.float32), hidden, layer(*self.layers[-1])


def load_agent(bundle: str | Path, index: int, task_id: str | None = None, *, trusted_keys=None,
               max_file_bytes: int = MAX_FILE_BYTES, manifest: dict | None = None) -> AgentPolicy:
    """Verify and load agent `index` of a bundle (reads manifest.json and agent_<index>.safetensors only, each
    bounded and confined; with `trusted_keys`, only a manifest signed by one of them). `manifest`: one
    read_manifest already read and verified (load_team reads it once)."""
    m = manifest if manifest is not None else read_manifest(bundle, trusted_keys)
    entry = agent_entry(m, index, task_id)
    path = Path(bundle) / entry["weights"]
    if not path.exists() and not path.is_symlink():
        raise BundleError(f"bundle is missing weights file {path.name!r} for agent {index}")
    data = _read_file(bundle, entry["weights"], max_file_bytes, f"bundle {str(bundle)!r} agent {index}")
    return agent_from_bytes(m, index, data, path.name)


def agent_entry(m: dict, index: int, task_id: str | None = None) -> dict:
    """The manifest's entry of agent `index` (of a manifest parse_manifest checked), checked against the task and
    the index, every field the loader reads checked too."""
    if task_id is not None and m["task_id"] != task_id:
        raise BundleError(f"bundle was trained for task {m['task_id']!r}, not {task_id!r}")
    if not isinstance(index, int) or not 0 <= index < len(m["agents"]):
        raise BundleError(f"bundle has agents 0..{len(m['agents']) - 1}; agent index {index!r} does not exist")
    entry = m["agents"][index]
    where = f"manifest agents[{index}]"
    _check_field(entry, "index", _AGENT_FIELDS[0][1], where)
    if entry["index"] != index:
        raise BundleError(f"manifest entry {index} is labelled agent {entry.get('index')!r}: mismatched agent index")
    for key, check in _AGENT_FIELDS[1:]:
        _check_field(entry, key, check, where)
    if len(entry["observation_clip"]) != len(entry["observation"]):
        raise BundleError(f"{where}: field observation_clip has {len(entry['observation_clip'])} entries, observation "
                          f"{len(entry['observation'])}")
    return entry


def agent_from_bytes(m: dict, index: int, data: bytes, name: str) -> AgentPolicy:
    """Agent `index` of manifest `m` from its safetensors bytes (a file's, or a message's): sha256, format and
    every shape checked; `name` labels errors."""
    entry = agent_entry(m, index)
    if sha256(data) != entry["sha256"]:
        raise BundleError(f"{name}: sha256 does not match the manifest (file changed or corrupt)")
    try:
        tensors = st_load(data)
    except Exception as e:  # safetensors raises several error types for bad headers/data
        raise BundleError(f"{name}: not a valid safetensors file ({e})") from None
    net = m["network"]
    hidden = tuple(int(h) for h in net["hidden"])
    obs_in, d = int(net["input_obs_dim"]), int(m["omega_dim"])
    spec = AgentSpec(entry["name"], tuple(entry["actuated_joints"]), tuple(tuple(p) for p in entry["observation"]),
                     _clip_from_json(entry["observation_clip"]))
    layers = _network_layers(tensors, (obs_in + d, *hidden, int(entry["act_dim"])), name)
    if spec.obs_dim > obs_in or spec.act_dim != len(spec.actuated_joints):
        raise BundleError(f"manifest agent {index}: observation/action sizes are inconsistent")
    return AgentPolicy(m, index, spec, layers)


def _network_layers(tensors: dict, dims: tuple[int, ...], name: str) -> tuple:
    """((W, b) float32 per Linear layer: trunk.0, trunk.2, ..., head) of an agent file, checked against the
    manifest's network dims (input, hidden..., actions) as strictly as torch's load_state_dict(strict=True)."""
    layer_names = [f"trunk.{2 * k}" for k in range(len(dims) - 2)] + ["head"]  # networks.mlp_trunk's indices
    shapes = {}
    for k, layer in enumerate(layer_names):
        shapes[f"{layer}.weight"], shapes[f"{layer}.bias"] = (dims[k + 1], dims[k]), (dims[k + 1],)
    missing, unexpected = sorted(shapes.keys() - tensors.keys()), sorted(tensors.keys() - shapes.keys())
    wrong = [f"{key} has shape {list(tensors[key].shape)}, the network needs {list(shape)}"
             for key, shape in shapes.items() if key in tensors and tensors[key].shape != shape]
    problem = (f"missing {', '.join(missing)}" if missing else f"unexpected {', '.join(unexpected)}" if unexpected
               else wrong[0] if wrong else "")
    if problem:
        raise BundleError(f"{name}: weights do not match the manifest's network ({problem})")
    return tuple((np.ascontiguousarray(tensors[f"{layer}.weight"], dtype=np.float32),
                  np.ascontiguousarray(tensors[f"{layer}.bias"], dtype=np.float32)) for layer in layer_names)


def load_team(bundle: str | Path, *, trusted_keys=None, max_file_bytes: int = MAX_FILE_BYTES) -> list[AgentPolicy]:
    """Verify and load every agent of a bundle: [agent 0, agent 1, ...], each `policy(obs_i, omega) -> action`.
    All or nothing: a bundle one agent cannot load is refused for the whole team (what the sim checks before it
    announces a bundle, so a team never splits between two bundles)."""
    m = read_manifest(bundle, trusted_keys)
    return [load_agent(bundle, i, manifest=m, max_file_bytes=max_file_bytes) for i in range(len(m["agents"]))]


def team_policy(agents: list[AgentPolicy], per_message: bool = False):
    """Policy of a whole team built from decentralised agents: obs [B, n, o], w [B, d], in numpy.

    per_message: each row through AgentPolicy.step, one agent at a time: exactly what the policy nodes
    compute (the ROS parity test's offline side), instead of one batched call per agent (AgentPolicy.__call__).
    moma-eval's figures come from core.evaluation.bundle_team_policy (torch, bit-identical to the training actor)."""
    act_dim = max(a.spec.act_dim for a in agents)

    def policy(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        out = np.zeros((obs.shape[0], len(agents), act_dim), dtype=np.float32)
        w32 = np.asarray(w, dtype=np.float32)
        for i, agent in enumerate(agents):
            if per_message:
                for b in range(obs.shape[0]):
                    out[b, i, : agent.spec.act_dim] = agent.step(obs[b, i, : agent.input_obs_dim], w32[b])
            else:
                out[:, i, : agent.spec.act_dim] = agent(obs[:, i], w)
        return out
    return policy
