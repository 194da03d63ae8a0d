"""Ed25519 signatures of policy bundles (the `cryptography` package).

A bundle is signed in its manifest: manifest["signature"] = {"scheme": "ed25519", "key_id": ..., "value": base64}
over `signed_bytes(manifest)`: a fixed prefix and the canonical JSON (sorted keys, no spaces, UTF-8) of the manifest
without its signature and without the evaluation records `metrics` and `front` (moma-eval rewrites those; they
change nothing a node runs). What it covers: format and version, task, algorithm, objectives, network, and per
agent its index, joints, observation spec and clip and the sha256 of each of its files (safetensors, ONNX). So a
signature binds every weights file to its agent index and task, and the manifest travels with its signature inside
manifest.json, over the graph too (PolicyWeights.manifest_json).

Keys: a private key is a PKCS#8 PEM file of mode 0600 (refused if its group or others may read it); a public key
a SubjectPublicKeyInfo PEM file `<name>.pub`; trusted keys are such files or directories of them. key_id: the
first 16 hex digits of the sha256 of the raw 32-byte public key. The shipped bundles are signed by the key whose
public half is SHIPPED_KEY (its private half is not in the repository).
"""
from __future__ import annotations

import base64
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from moma_ac.deploy.files import FileRefused, read_bounded
from moma_ac.util.errors import MomaError

SIGNATURE = "signature"
UNSIGNED_FIELDS = (SIGNATURE, "metrics", "front")  # evaluation records: rewritten by moma-eval, run by nothing
SCHEME = "ed25519"
PREFIX = b"moma-policy-bundle signature v1\n"
SHIPPED_KEY = Path(__file__).resolve().parent / "keys" / "moma-shipped.pub"  # package data: every install has it
KEY_FILE_MAX_BYTES = 16 << 10


class SignatureError(MomaError):
    pass


def canonical_json(obj) -> bytes:
    """The one byte encoding of a JSON value that is signed: sorted keys, no whitespace, UTF-8 (Python's float
    repr round-trips, so parsing and re-encoding a manifest gives the same bytes)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode("utf-8")


def signed_bytes(manifest: dict) -> bytes:
    """What a bundle's signature signs: PREFIX + canonical_json(manifest less UNSIGNED_FIELDS)."""
    return PREFIX + canonical_json({k: v for k, v in manifest.items() if k not in UNSIGNED_FIELDS})


def key_id(public_key) -> str:
    from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

    return hashlib.sha256(public_key.public_bytes(Encoding.Raw, PublicFormat.Raw)).hexdigest()[:16]


@dataclass(frozen=True)
class TrustedKeys:
    """Public keys a node accepts signatures from: {key_id: Ed25519PublicKey}, and where they came from (logs).
    required: an unsigned manifest is refused (what naming keys means); False only for default_trust(), where an
    unsigned bundle passes and a signed one must still verify."""
    keys: dict
    sources: tuple[str, ...]
    required: bool = True

    def describe(self) -> str:
        return f"{len(self.keys)} key(s) ({', '.join(sorted(self.keys))}) from {', '.join(self.sources)}"


def load_trusted_keys(paths) -> TrustedKeys:
    """The public keys in `paths` (a .pub file, a directory of them, or a list of either; a comma-separated string
    too, as a ROS parameter gives it). MomaError when a path is missing, a file is not an Ed25519 public key, or
    no key is found."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey
    from cryptography.hazmat.primitives.serialization import load_pem_public_key

    if isinstance(paths, (str, os.PathLike)):
        paths = [p for p in str(paths).split(",") if p.strip()]
    keys, sources = {}, []
    for p in map(Path, (str(p).strip() for p in paths)):
        if p.is_dir():
            files = sorted(p.glob("*.pub"))
        elif p.exists():
            files = [p]
        else:
            raise SignatureError(f"trusted keys: {str(p)!r} does not exist")
        for f in files:
            try:
                key = load_pem_public_key(read_bounded(f, KEY_FILE_MAX_BYTES, "trusted key"))
            except ValueError as e:
                raise SignatureError(f"trusted key {str(f)!r}: not a PEM public key ({e})") from None
            if not isinstance(key, Ed25519PublicKey):
                raise SignatureError(f"trusted key {str(f)!r}: not an Ed25519 key")
            keys[key_id(key)] = key
        sources.append(str(p))
    if not keys:
        raise SignatureError(f"trusted keys: no public key (*.pub) in {', '.join(sources) or 'an empty list'}")
    return TrustedKeys(keys, tuple(sources))


def shipped_keys() -> TrustedKeys:
    """The key that signed the shipped bundles."""
    return load_trusted_keys([SHIPPED_KEY])


def default_trust() -> TrustedKeys:
    """What a node trusts when told nothing: the shipped key, signatures not required. A signed bundle (the shipped
    ones) must verify against it, so a changed shipped manifest or file is refused; an unsigned bundle (one you
    exported without --sign) is accepted, so the README's commands run as written."""
    return TrustedKeys(shipped_keys().keys, (str(SHIPPED_KEY),), required=False)


def trust_from_parameter(value: str) -> TrustedKeys | None:
    """A node's `trusted_keys` parameter: '' -> default_trust(); 'none' -> None (no signature checked); otherwise
    .pub files or directories, comma-separated -> those keys, signatures required."""
    value = (value or "").strip()
    if value == "":
        return default_trust()
    if value.lower() == "none":
        return None
    return load_trusted_keys(value)


def load_private_key(path: str | Path):
    """An Ed25519 private key from a PKCS#8 PEM file of mode 0600 (or stricter)."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from cryptography.hazmat.primitives.serialization import load_pem_private_key

    data = read_bounded(path, KEY_FILE_MAX_BYTES, "signing key", private=True)
    try:
        key = load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as e:
        raise SignatureError(f"signing key {str(path)!r}: not an unencrypted PEM private key ({e})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise SignatureError(f"signing key {str(path)!r}: not an Ed25519 key")
    return key


def write_key_pair(out_dir: str | Path, name: str) -> tuple[Path, Path]:
    """A new Ed25519 key pair: out_dir/<name>.key (PKCS#8 PEM, mode 0600) and out_dir/<name>.pub. Refuses to
    replace an existing key (a lost private key cannot be remade)."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    from cryptography.hazmat.primitives.serialization import (Encoding, NoEncryption, PrivateFormat,
                                                              PublicFormat)

    out = Path(out_dir)
    private, public = out / f"{name}.key", out / f"{name}.pub"
    for p in (private, public):
        if p.exists() or p.is_symlink():
            raise SignatureError(f"{str(p)!r} exists: will not replace a key (choose another --name or directory)")
    out.mkdir(parents=True, exist_ok=True)
    key = Ed25519PrivateKey.generate()
    write_private(private, key.private_bytes(Encoding.PEM, PrivateFormat.PKCS8, NoEncryption()))
    public.write_bytes(key.public_key().public_bytes(Encoding.PEM, PublicFormat.SubjectPublicKeyInfo))
    return private, public


def write_private(path: Path, data: bytes) -> None:
    """Write a secret to a new file created with mode 0600 (never readable by others, not even for a moment)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def sign_manifest(manifest: dict, private_key) -> dict:
    """`manifest` with its signature by `private_key` (a copy; any previous signature replaced)."""
    sig = private_key.sign(signed_bytes(manifest))
    return {**{k: v for k, v in manifest.items() if k != SIGNATURE},
            SIGNATURE: {"scheme": SCHEME, "key_id": key_id(private_key.public_key()),
                        "value": base64.b64encode(sig).decode("ascii")}}


def verify_manifest(manifest: dict, trusted: TrustedKeys | None, where: str) -> str | None:
    """The key_id that signed `manifest`, checked against `trusted`. trusted None: nothing is checked (returns
    None). Otherwise SignatureError when the manifest is unsigned (unless trusted.required is False), signed by a key not in `trusted`, or its
    signature does not verify (anything signed changed since)."""
    if trusted is None:
        return None
    from cryptography.exceptions import InvalidSignature

    sig = manifest.get(SIGNATURE)
    if sig is None and not trusted.required:
        return None
    if sig is None:
        raise SignatureError(f"{where}: unsigned, and this node accepts only bundles signed by {trusted.describe()}")
    if not (isinstance(sig, dict) and sig.get("scheme") == SCHEME and isinstance(sig.get("key_id"), str)
            and isinstance(sig.get("value"), str)):
        raise SignatureError(f"{where}: field signature must be {{scheme: {SCHEME}, key_id, value}}")
    key = trusted.keys.get(sig["key_id"])
    if key is None:
        raise SignatureError(f"{where}: signed by key {sig['key_id'][:16]!r}, not one of the trusted "
                             f"{trusted.describe()}")
    try:
        key.verify(base64.b64decode(sig["value"], validate=True), signed_bytes(manifest))
    except (InvalidSignature, ValueError):
        raise SignatureError(f"{where}: bad signature by key {sig['key_id']!r}: the manifest changed after it was "
                             "signed (or the signature is corrupt)") from None
    return sig["key_id"]


__all__ = ["SignatureError", "TrustedKeys", "FileRefused", "load_trusted_keys", "shipped_keys", "default_trust",
           "trust_from_parameter", "load_private_key",
           "write_key_pair", "sign_manifest", "verify_manifest", "signed_bytes", "SHIPPED_KEY"]
