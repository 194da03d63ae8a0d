"""Policy weights over the graph: a bundle's manifest and one agent's safetensors file in one
moma_interfaces/PolicyWeights message, published latched on that agent's own `agent_<i>/policy_weights`, so a
policy node on a host without the bundle's files verifies and loads them as it would the files."""
from __future__ import annotations

from pathlib import Path

from moma_ac.deploy import bundle as bundles


def messages(bundle: str | Path) -> list:
    """One PolicyWeights per agent of `bundle`, each verified first (sha256, format, shapes: load_agent)."""
    from moma_interfaces.msg import PolicyWeights

    m = bundles.read_manifest(bundle)
    manifest_json = (Path(bundle) / bundles.MANIFEST).read_text()
    out = []
    for i, entry in enumerate(m["agents"]):
        bundles.load_agent(bundle, i)
        data = (Path(bundle) / entry["weights"]).read_bytes()
        out.append(PolicyWeights(source=str(Path(bundle).resolve()), agent=i, manifest_json=manifest_json,
                                 sha256=entry["sha256"], safetensors=data))
    return out
