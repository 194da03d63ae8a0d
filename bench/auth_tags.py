"""The per-message cost of authenticated messages (moma_ac.deploy.auth), side by side with no tag: for each message
kind the stack sends, building its canonical payload from the message's fields, tagging it (Tagger.token) and
verifying it (Verifier.verify: parse, HMAC-SHA256, constant-time compare, window, replay state), against the
baseline of doing nothing (the message as it goes today). The weights message also against its sha256 check,
which the loader does anyway. And the signature check of a whole bundle (deploy.signing, Ed25519).

    python bench/auth_tags.py [--calls 20000]
prints one line per kind (best of 5 repeats): `<kind> payload_us=... tag_us=... verify_us=... (per message; no tag: 0)` and
`auth_us_per_action=...` (payload + tag on the agent, payload + verify on the sim: what one AgentAction costs in
all, to compare with the ~20-50 us policy step and the ~1 ms control period).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def per_call_us(fn, calls: int, repeats: int = 5) -> float:
    """The best of `repeats` means over calls // repeats calls (timeit's rule: on a shared machine the best is the
    code's cost, the rest is other processes' time)."""
    n, best = max(1, calls // repeats), float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return 1e6 * best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calls", type=int, default=20000)
    a = p.parse_args()
    from moma_ac.deploy import auth, bundle, signing

    key = bytes.fromhex(auth.new_run_key())
    tagger = auth.Tagger(key, "agent_0_policy")
    hc = REPO / "bundles" / "HalfCheetah-2x3"
    manifest_json, files = bundle.weights_files(hc)
    kinds = {
        "AgentAction": lambda: auth.action_payload(np.array([0.1, -0.5, 0.9]), ["bthigh", "bshin", "bfoot"],
                                                   np.array([0.8, 0.2], dtype=np.float32), 12_000_000, "run-1"),
        "Preference": lambda: auth.preference_payload(np.array([0.8, 0.2], dtype=np.float32), "req-17"),
        "PolicyBundle": lambda: auth.bundle_announcement_payload("/opt/moma/hc23"),
        "PolicyWeights": lambda: auth.weights_payload(manifest_json, files[0], 0),
    }
    total_action = None
    for kind, payload_fn in kinds.items():
        calls = a.calls if kind != "PolicyWeights" else max(200, a.calls // 100)
        topic = f"/moma/{kind}"
        payload = payload_fn()
        tokens = [tagger.token(topic, payload) for _ in range(calls)]
        verifier = auth.run_key_verifier(key)
        it = iter(tokens)
        baseline = per_call_us(lambda: None, calls)
        build = per_call_us(payload_fn, calls) - baseline
        tag = per_call_us(lambda: tagger.token(topic, payload), calls) - baseline
        check = per_call_us(lambda: verifier.verify(topic, payload, next(it)), calls) - baseline
        line = f"{kind} payload_us={build:.2f} tag_us={tag:.2f} verify_us={check:.2f}"
        if kind == "PolicyWeights":
            line += f" sha256_of_file_us={per_call_us(lambda: bundle.sha256(files[0]), calls) - baseline:.1f}"
        print(line + " (per message; no tag: 0)")
        if kind == "AgentAction":
            total_action = 2 * build + tag + check
    trusted = signing.shipped_keys()
    m = bundle.read_manifest(hc)
    verify_sig = per_call_us(lambda: signing.verify_manifest(m, trusted, "bench"), 200)
    load_plain = per_call_us(lambda: bundle.load_team(hc), 50)
    load_signed = per_call_us(lambda: bundle.load_team(hc, trusted_keys=trusted), 50)
    print(f"bundle signature verify_us={verify_sig:.0f}; load_team_ms unsigned-check={load_plain / 1e3:.2f} "
          f"signed-check={load_signed / 1e3:.2f}")
    print(f"auth_us_per_action={total_action:.2f}")


if __name__ == "__main__":
    main()
