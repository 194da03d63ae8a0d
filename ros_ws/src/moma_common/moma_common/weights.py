"""Policy weights over the graph: a bundle's manifest and one agent's safetensors file in one
moma_interfaces/PolicyWeights message, published latched on that agent's own `agent_<i>/policy_weights`, so a
policy node on a host without the bundle's files verifies and loads them as it would the files."""
from __future__ import annotations

from pathlib import Path

from moma_ac.deploy import bundle as bundles


def messages(bundle: str | Path, trusted_keys=None) -> list:
    """One PolicyWeights per agent of `bundle`, each verified first as its receiver will verify it
    (bundles.verify_weights_message: caps, sha256, format, shapes; the signature against `trusted_keys` when given).
    manifest_json is manifest.json byte for byte, its signature included: a receiver checks it the same way."""
    from moma_interfaces.msg import PolicyWeights

    manifest_json, files = bundles.weights_files(bundle)
    out = []
    for i, data in enumerate(files):
        m, _ = bundles.verify_weights_message(manifest_json, data, i, trusted_keys=trusted_keys, where=str(bundle))
        out.append(PolicyWeights(source=str(Path(bundle).resolve()), agent=i, manifest_json=manifest_json,
                                 sha256=m["agents"][i]["sha256"], safetensors=data))
    return out
