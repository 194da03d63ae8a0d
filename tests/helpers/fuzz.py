"""Seeded malformed messages for the nodes' fuzz tests (issue 37 item 2). Every message has at least one defect
its receiver must refuse (wrong names or lengths, empty arrays, NaN/inf, bad JSON, wrong types, paths that are not
bundles); the other fields are random too."""
from __future__ import annotations

import json
import math
import random

SPECIAL = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 1.0, -1.0, 3.4e38)


def floats(rng: random.Random, n: int | None = None, finite: bool = False) -> list[float]:
    n = rng.randint(0, 12) if n is None else n
    pick = lambda: rng.uniform(-1e3, 1e3) if rng.random() < 0.5 else rng.choice(SPECIAL)
    values = [pick() for _ in range(n)]
    return [v if math.isfinite(v) else 0.5 for v in values] if finite else values


def text(rng: random.Random, limit: int = 40) -> str:
    kind = rng.randrange(4)
    if kind == 0:
        return "".join(chr(rng.randint(1, 0x2FF)) for _ in range(rng.randint(1, limit)))
    if kind == 1:
        return bytes(rng.randrange(1, 256) for _ in range(rng.randint(1, limit))).decode("latin-1")
    if kind == 2:
        return json.dumps({"agents": [0, 1], "x": rng.random()})[: rng.randint(1, 30)]  # JSON, often cut short
    return rng.choice(["x" * 100_000, "{", "null", "[]", "\u202e", "../../etc/passwd", "nan"])


def stamp(rng: random.Random, msg) -> None:
    msg.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
    msg.header.stamp.nanosec = rng.randint(0, 2**32 - 1)


def action(rng: random.Random, joints: tuple[str, ...]):
    """An AgentAction for an agent driving `joints`: wrong names, wrong length, NaN/inf or empty."""
    from moma_interfaces.msg import AgentAction

    m = AgentAction(sim_run=text(rng), preference=floats(rng, finite=True))
    stamp(rng, m)
    defect = rng.randrange(4)
    m.name = [text(rng) for _ in range(len(joints))] if defect == 0 else ([] if defect == 3 else list(joints))
    n = len(joints) + rng.choice([-1, 1, 2, 5]) if defect == 1 else len(joints)
    m.control = floats(rng, 0 if defect == 3 else max(n, 0))
    if defect == 2 or (defect == 0 and rng.random() < 0.5):
        m.control[rng.randrange(len(m.control))] = rng.choice([math.nan, math.inf, -math.inf])
    return m


def preference(rng: random.Random, d: int):
    """A Float32MultiArray on `preference` that is no point of the simplex; random layout (request id) too."""
    from std_msgs.msg import Float32MultiArray, MultiArrayDimension

    defect = rng.randrange(5)
    if defect == 0:
        data = floats(rng, rng.choice([0, 1, d + 1, d + 5]), finite=True)
    elif defect == 1:
        data = [rng.random() for _ in range(d)]
        data[rng.randrange(d)] = rng.choice([math.nan, math.inf, -math.inf])
    elif defect == 2:
        data = [rng.random() for _ in range(d)]
        data[rng.randrange(d)] = -rng.uniform(0.01, 10)
    elif defect == 3:
        data = [rng.uniform(1.1, 100) for _ in range(d)]  # sums far from 1
    else:
        data = []
    dims = [MultiArrayDimension(label=text(rng, 20), size=rng.randint(0, 2**32 - 1), stride=rng.randint(0, 2**32 - 1))
            for _ in range(rng.randint(0, 3))]
    m = Float32MultiArray(data=[max(min(x, 3.4e38), -3.4e38) if math.isfinite(x) else x for x in data])
    m.layout.dim, m.layout.data_offset = dims, rng.randint(0, 2**32 - 1)
    return m


def bundle_path(rng: random.Random, bad_bundles: list[str]) -> str:
    """A policy_bundle announcement that is no usable bundle: relative, missing, a file, malformed, random text."""
    kind = rng.randrange(4)
    if kind == 0:
        return rng.choice(["bundles/evil", "relative/path", ".", "..", "~/b"])
    if kind == 1:
        return f"/nonexistent/{rng.randrange(10**6)}"
    if kind == 2:
        return rng.choice(bad_bundles)
    return "/" + text(rng).replace("\x00", "")


def malformed_bundles(tmp_path, good) -> list[str]:
    """Directories that look like bundles and are not: manifest 'agents': [0, 1], bad JSON, truncated weights,
    a manifest for another task; and a plain file."""
    import shutil

    out = []
    for name, edit in (("agents_ints", lambda m: {**m, "agents": [0, 1]}), ("no_agents", lambda m: {**m, "agents": None}),
                       ("other_task", lambda m: {**m, "task_id": "Hopper-3x1"}), ("not_a_dict", lambda m: [m])):
        d = tmp_path / f"bad_{name}"
        shutil.copytree(good, d)
        manifest = json.loads((d / "manifest.json").read_text())
        (d / "manifest.json").write_text(json.dumps(edit(manifest)))
        out.append(str(d))
    d = tmp_path / "bad_json"
    shutil.copytree(good, d)
    (d / "manifest.json").write_text("{not json")
    d2 = tmp_path / "bad_truncated"
    shutil.copytree(good, d2)
    (d2 / "agent_0.safetensors").write_bytes((d2 / "agent_0.safetensors").read_bytes()[:50])
    (d2 / "agent_1.safetensors").write_bytes(b"")
    f = tmp_path / "bad_file"
    f.write_text("not a directory")
    return out + [str(d), str(d2), str(f)]


def weights(rng: random.Random, agent: int, manifest_json: str, data: bytes):
    """A PolicyWeights for `agent` that must be refused: bad JSON, a manifest with 'agents': [0, 1], another
    agent's index, a sha256 that is not the file's, random bytes."""
    import hashlib

    from moma_interfaces.msg import PolicyWeights

    m = json.loads(manifest_json)
    defect = rng.randrange(5)
    if defect == 0:
        mj = text(rng)
    elif defect == 1:
        mj = json.dumps({**m, "agents": [0, 1]})
    else:
        mj = manifest_json
    blob = bytes(rng.randrange(256) for _ in range(rng.randint(0, 2048))) if defect in (3, 4) else data
    sha = rng.choice([m["agents"][agent]["sha256"], hashlib.sha256(blob).hexdigest(), text(rng)])
    if defect == 4:  # random bytes under the manifest's own sha256
        sha = m["agents"][agent]["sha256"]
    index = agent if defect != 2 else rng.choice([agent + 1, agent + 2, 2**31 - 1, 2**32 - 1])
    return PolicyWeights(source=text(rng), agent=index, manifest_json=mj, sha256=sha, safetensors=blob)


def observation(rng: random.Random, names: tuple[str, ...]):
    """An AgentObservation for an agent observing `names`: random names, wrong lengths, every value NaN/inf, or
    empty."""
    from moma_interfaces.msg import AgentObservation

    m = AgentObservation(sim_run=text(rng))
    stamp(rng, m)
    defect = rng.randrange(4)
    m.name = [text(rng) for _ in names] if defect == 0 else ([] if defect == 3 else list(names))
    n = len(names) + rng.choice([-1, 1, 3]) if defect == 1 else len(names)
    n = 0 if defect == 3 else max(n, 0)
    if defect == 2:
        m.position = [rng.choice([math.nan, math.inf, -math.inf]) for _ in range(n)]
        m.velocity = [rng.choice([math.nan, math.inf, -math.inf]) for _ in range(n)]
    else:
        m.position, m.velocity = floats(rng, n), floats(rng, n)
    return m


def publish_all(lis, pub, messages, what: str) -> None:
    """Every message on `pub`, as fast as rclpy publishes, once the receiver has matched."""
    lis.wait_for(lambda: pub.get_subscription_count() > 0, 60, f"a subscriber of {what}")
    for m in messages:
        pub.publish(m)


def settled(lis, prefix: str, keys: dict[str, list[str]], timeout: float = 120.0) -> dict:
    """Wait until the counters `keys` ({status name: [key, ...]}, names under `prefix`) are the same in two
    diagnostics rounds in a row of each status (one a second: everything delivered has been handled); returns
    those statuses' values."""
    import threading

    from diagnostic_msgs.msg import DiagnosticArray

    rounds, lock = {n: [] for n in keys}, threading.Lock()

    def on_diag(m):
        with lock:
            for st in m.status:
                name = st.name[len(prefix):]
                if st.name.startswith(prefix) and name in keys:
                    rounds[name].append({kv.key: kv.value for kv in st.values})

    sub = lis.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)

    def still():
        with lock:
            return all(len(r) >= 2 and all(r[-1].get(k) == r[-2].get(k) is not None for k in keys[n])
                       for n, r in rounds.items())
    try:
        lis.wait_for(still, timeout, f"settled counters {keys}")
        with lock:
            return {n: dict(r[-1]) for n, r in rounds.items()}
    finally:
        lis.node.destroy_subscription(sub)
