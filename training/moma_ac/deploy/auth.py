"""Authenticated messages: an HMAC-SHA256 tag (stdlib hmac) over (topic, stamp, sender, payload), so a node accepts a
message that changes what the robot does (action, omega, bundle announcement, weights) only from the participant
that owns that role. rclpy in Jazzy gives a subscriber no publisher identity and the PyPI Fast DDS has no
DDS-Security plugins (docs/ros.md, *Security*), so the proof travels in the message.

Keys: a Keystore directory holds one 32-byte key per node (`<node>.key`, 64 hex digits, mode 0600: a key file its
group or others may read is refused); a host gets its share (its nodes' keys and the keys of the senders they check,
`share_nodes`). Without a keystore, moma-stack hands the nodes it starts one fresh random key through their
environment (RUN_KEY_ENV), never over the graph: then every process of that run may speak for every role, and
nothing else may.

A tag travels as a token string "v1:<sender>:<stamp_ns>:<tag>": the sender's node name, its wall clock in ns when
it tagged (strictly increasing per Tagger), the HMAC in url-safe base64. Verifier refuses, with one AuthError each:
a malformed token, an unknown sender, a sender that does not own the topic, a tag that does not match (constant-time
comparison), a stamp outside `window_s` of the receiver's clock, and a stamp not newer than the last accepted from
that sender on that topic (a replay). The payload functions below give the bytes to tag for each message kind the
stack sends, from plain Python values (what the ROS message fields hold), in one canonical encoding:
length-prefixed UTF-8 strings, big-endian integers, float arrays in their wire type (float32[] as >f4, float64[]
as >f8: the receiver sees the values the message carries, not the sender's Python floats).
"""
from __future__ import annotations

import base64
import fnmatch
import hashlib
import hmac
import os
import re
import secrets
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np

from moma_ac.deploy.files import FileRefused, read_bounded
from moma_ac.util.errors import MomaError

KEY_BYTES = 32
RUN_KEY_ENV = "MOMA_RUN_KEY"
DEFAULT_WINDOW_S = 10.0  # a stamp more than this away from the receiver's clock is refused (hosts keep NTP time)
TOKEN_VERSION = "v1"
_DOMAIN = b"moma-auth v1\n"
_NODE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,127}$")

# who checks whose tags (what a host's share holds besides its own keys): the sim checks every sender (actions,
# preference requests, bundle announcements); a policy node the sim (active_preference, policy_bundle), the trainer
# and moma-announce (policy_weights); the tools only tag
CHECKS = {"sim": ("*",), "agent_*_policy": ("sim", "trainer", "moma_cli_publisher")}
TOOLS = ("trainer", "dashboard", "moma_pref", "moma_cli_publisher")


class AuthError(MomaError):
    pass


# --- the bytes each message kind tags (field order as in the .msg files) ---
def _text(s: str) -> bytes:
    b = str(s).encode("utf-8")
    return struct.pack(">I", len(b)) + b


def _texts(xs) -> bytes:
    xs = list(xs)
    return struct.pack(">I", len(xs)) + b"".join(_text(x) for x in xs)


def _floats(values, dtype: str) -> bytes:
    a = np.asarray(values, dtype=dtype).ravel()  # float32 values of a float32[] field encode as they arrived
    return struct.pack(">I", a.size) + a.tobytes()


def _blob(data: bytes) -> bytes:
    return struct.pack(">Q", len(data)) + bytes(data)


def action_payload(control, name, preference, stamp_ns: int, sim_run: str) -> bytes:
    """moma_interfaces/AgentAction: control (float64[]), name (string[]), preference (float32[]), header.stamp
    (ns), sim_run."""
    return (b"AgentAction" + _floats(control, ">f8") + _texts(name) + _floats(preference, ">f4")
            + struct.pack(">q", int(stamp_ns)) + _text(sim_run))


def preference_payload(omega, request_id: str = "") -> bytes:
    """A preference request (std_msgs/Float32MultiArray): its values (float32) and its request id (the layout's
    one dim label, '' without)."""
    return b"Preference" + _floats(omega, ">f4") + _text(request_id)


def bundle_announcement_payload(path: str) -> bytes:
    """A policy_bundle announcement (std_msgs/String): the bundle path."""
    return b"PolicyBundle" + _text(path)


def weights_payload(manifest_json: str | bytes, safetensors: bytes, agent: int) -> bytes:
    """moma_interfaces/PolicyWeights: agent, manifest_json and the file (its sha256 stands for it: the tag input
    stays small, and the message's sha256 field is checked against the file by the loader anyway)."""
    manifest = manifest_json.encode("utf-8") if isinstance(manifest_json, str) else bytes(manifest_json)
    return (b"PolicyWeights" + struct.pack(">I", int(agent)) + _blob(manifest)
            + hashlib.sha256(bytes(safetensors)).digest())


def tag_input(topic: str, stamp_ns: int, sender: str, payload: bytes) -> bytes:
    """The bytes the HMAC covers: a domain prefix, then topic, sender, stamp and payload, each length-prefixed."""
    return _DOMAIN + _text(topic) + _text(sender) + struct.pack(">q", int(stamp_ns)) + _blob(payload)


def tag(key: bytes, topic: str, stamp_ns: int, sender: str, payload: bytes) -> bytes:
    return hmac.digest(key, tag_input(topic, stamp_ns, sender, payload), "sha256")  # one-shot: OpenSSL's fast path


def _b64(b: bytes) -> str:
    return base64.urlsafe_b64encode(b).rstrip(b"=").decode("ascii")


@dataclass(frozen=True)
class Token:
    sender: str
    stamp_ns: int
    tag: bytes

    def __str__(self) -> str:
        return f"{TOKEN_VERSION}:{self.sender}:{self.stamp_ns}:{_b64(self.tag)}"

    @classmethod
    def parse(cls, text: str) -> "Token":
        parts = text.split(":") if isinstance(text, str) else []
        if len(parts) != 4 or parts[0] != TOKEN_VERSION or not _NODE.match(parts[1]) or not parts[2].isdigit():
            raise AuthError("no valid authentication token (unsigned, or not 'v1:<sender>:<stamp_ns>:<tag>')")
        try:
            raw = base64.urlsafe_b64decode(parts[3] + "=" * (-len(parts[3]) % 4))
        except ValueError:
            raw = b""
        if len(raw) != hashlib.sha256().digest_size:
            raise AuthError(f"token from {parts[1]!r}: its tag is not an HMAC-SHA256")
        return cls(parts[1], int(parts[2]), raw)


class Tagger:
    """One sender's tags: token(topic, payload) -> the token string to put in the message."""

    def __init__(self, key: bytes, sender: str, clock: Callable[[], int] = time.time_ns):
        if not _NODE.match(sender):
            raise AuthError(f"sender {sender!r} is not a node name")
        self.key, self.sender, self.clock, self._last = _check_key(key, sender), sender, clock, 0

    def token(self, topic: str, payload: bytes) -> str:
        stamp = max(self.clock(), self._last + 1)  # strictly increasing: two messages in one ns stay distinct
        self._last = stamp
        return str(Token(self.sender, stamp, tag(self.key, topic, stamp, self.sender, payload)))


@dataclass
class Verifier:
    """Checks tokens. `key_for(sender)` gives a sender's key (None: unknown sender): a Keystore's, or one run key
    for every sender. verify(topic, payload, token, owners) -> the sender; AuthError otherwise. State: the last
    stamp accepted per (sender, topic), updated only when a message is accepted (a forged token changes nothing)."""
    key_for: Callable[[str], bytes | None]
    window_s: float = DEFAULT_WINDOW_S
    clock: Callable[[], int] = time.time_ns
    last: dict = field(default_factory=dict)

    def verify(self, topic: str, payload: bytes, token: str, owners: Iterable[str] | None = None) -> str:
        t = Token.parse(token)
        if owners is not None and not any(fnmatch.fnmatchcase(t.sender, o) for o in owners):
            raise AuthError(f"{topic}: sent as {t.sender!r}, which does not own it (owners: {', '.join(owners)})")
        key = self.key_for(t.sender)
        if key is None:
            raise AuthError(f"{topic}: sender {t.sender!r} has no key here")
        if not hmac.compare_digest(t.tag, tag(key, topic, t.stamp_ns, t.sender, payload)):
            raise AuthError(f"{topic}: tag from {t.sender!r} does not match (forged, altered, or another key)")
        age_s = (self.clock() - t.stamp_ns) / 1e9
        if abs(age_s) > self.window_s:
            raise AuthError(f"{topic}: tag from {t.sender!r} stamped {age_s:+.1f} s from now, outside the "
                            f"{self.window_s:g} s window")
        previous = self.last.get((t.sender, topic))
        if previous is not None and t.stamp_ns <= previous:
            raise AuthError(f"{topic}: tag from {t.sender!r} is not newer than the last accepted (a replay)")
        self.last[(t.sender, topic)] = t.stamp_ns
        return t.sender


def _check_key(key: bytes, who: str) -> bytes:
    if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
        raise AuthError(f"key of {who!r} must be {KEY_BYTES} bytes")
    return bytes(key)


def _parse_key(text: bytes, where: str) -> bytes:
    try:
        key = bytes.fromhex(text.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise AuthError(f"{where}: not a key ({2 * KEY_BYTES} hex digits)")
    return key


# --- keystores ---
@dataclass(frozen=True)
class Keystore:
    """One key per node, loaded from a directory of `<node>.key` files (each mode 0600 or stricter)."""
    directory: str
    keys: Mapping[str, bytes] = field(repr=False)  # secrets: never in a log line or a traceback

    @classmethod
    def load(cls, directory: str | Path) -> "Keystore":
        d = Path(directory)
        if not d.is_dir():
            raise AuthError(f"keystore {str(d)!r} is not a directory")
        keys = {}
        for f in sorted(d.glob("*.key")):
            try:
                keys[f.stem] = _parse_key(read_bounded(f, 1024, "keystore", private=True), str(f))
            except FileRefused as e:
                raise AuthError(str(e)) from None
        if not keys:
            raise AuthError(f"keystore {str(d)!r} holds no <node>.key file")
        return cls(str(d), keys)

    def key(self, node: str) -> bytes:
        if node not in self.keys:
            raise AuthError(f"keystore {self.directory!r} has no key for node {node!r}")
        return self.keys[node]

    def tagger(self, node: str) -> Tagger:
        return Tagger(self.key(node), node)

    def verifier(self, window_s: float = DEFAULT_WINDOW_S) -> Verifier:
        return Verifier(self.keys.get, window_s)


def keystore_nodes(n_agents: int) -> list[str]:
    """The nodes of a stack with n_agents agents: the sim, each policy node, and the tools that publish."""
    return ["sim", *(f"agent_{i}_policy" for i in range(n_agents)), *TOOLS]


def checked_senders(node: str, all_nodes: Iterable[str]) -> list[str]:
    """The senders whose tags `node` checks (CHECKS), among all_nodes."""
    patterns = next((v for k, v in CHECKS.items() if fnmatch.fnmatchcase(node, k)), ())
    return [n for n in all_nodes if n != node and any(fnmatch.fnmatchcase(n, p) for p in patterns)]


def share_nodes(nodes: Iterable[str], all_nodes: Iterable[str]) -> list[str]:
    """The keys a host running `nodes` needs: theirs (to tag) and those of every sender they check."""
    all_nodes, nodes = list(all_nodes), list(nodes)
    need = set(nodes) | {s for n in nodes for s in checked_senders(n, all_nodes)}
    return [n for n in all_nodes if n in need]


def write_keystore(out: str | Path, nodes: Iterable[str], keys: Mapping[str, bytes] | None = None) -> list[Path]:
    """One key file per node in `out` (created mode 0700), each mode 0600: fresh random keys, or `keys`' (a
    share). Refuses to replace an existing key file (a node's peers hold it)."""
    from moma_ac.deploy.signing import write_private

    out = Path(out)
    nodes = list(nodes)
    bad = [n for n in nodes if not _NODE.match(n)]
    if bad or not nodes:
        raise AuthError(f"node names must be letters, digits and _: {', '.join(map(repr, bad)) or 'none given'}")
    exists = [str(out / f"{n}.key") for n in nodes if (out / f"{n}.key").exists()]
    if exists:
        raise AuthError(f"will not replace existing keys: {', '.join(exists)}")
    out.mkdir(mode=0o700, parents=True, exist_ok=True)
    written = []
    for n in nodes:
        key = keys[n] if keys is not None else secrets.token_bytes(KEY_BYTES)
        write_private(out / f"{n}.key", key.hex().encode("ascii") + b"\n")
        written.append(out / f"{n}.key")
    return written


def write_share(keystore: str | Path, nodes: Iterable[str], out: str | Path) -> list[Path]:
    """The share of a host running `nodes`, copied from a keystore into `out`."""
    ks = Keystore.load(keystore)
    missing = [n for n in nodes if n not in ks.keys]
    if missing:
        raise AuthError(f"keystore {str(keystore)!r} has no key for {', '.join(missing)}")
    return write_keystore(out, share_nodes(nodes, ks.keys), ks.keys)


# --- the per-run key moma-stack hands the nodes it starts ---
def new_run_key() -> str:
    """A fresh random run key, as the hex string put in RUN_KEY_ENV of each child's environment."""
    return secrets.token_bytes(KEY_BYTES).hex()


def run_key_from_env(environ: Mapping[str, str] | None = None) -> bytes | None:
    """The run key in RUN_KEY_ENV, None when it is not set; AuthError when it is set but not a key."""
    text = (os.environ if environ is None else environ).get(RUN_KEY_ENV)
    if not text:
        return None
    return _parse_key(text.encode("ascii", "replace"), f"${RUN_KEY_ENV}")


def run_key_verifier(key: bytes, window_s: float = DEFAULT_WINDOW_S) -> Verifier:
    """A Verifier for a run key: every sender of the run holds it."""
    key = _check_key(key, RUN_KEY_ENV)
    return Verifier(lambda sender: key, window_s)


def node_auth(node: str, keystore: str | Path | None = None, environ: Mapping[str, str] | None = None,
              window_s: float = DEFAULT_WINDOW_S) -> tuple[Tagger, Verifier] | None:
    """What a node uses: (its Tagger, a Verifier) from `keystore` when given, else from the run key in its
    environment, else None (no authentication configured: the node must say so, once, in its log)."""
    if keystore:
        ks = Keystore.load(keystore)
        return ks.tagger(node), ks.verifier(window_s)
    key = run_key_from_env(environ)
    if key is None:
        return None
    return Tagger(key, node), run_key_verifier(key, window_s)
