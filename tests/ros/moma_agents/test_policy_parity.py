"""One policy function (issue 38 item 4): a bundle's agent called from Python (`load_agent(b, i)(obs, omega)`), the
policy node's own callbacks (on_preference, then on_observation publishing its answer; both backends) and the ONNX
graph in onnxruntime (OnnxAgent) apply the same observation clip and the same omega rule (deploy.omega.validate): on
random observations with velocities up to +-100 and omegas on and off the simplex they give the same actions to
1e-5, and refuse the same omegas with the same MomaError message (the node logs it as the reason it kept its omega).

Before: the Python call skipped the manifest's clip (actions off by up to 2.0 once a velocity passed +-10), took
[2, -1] and acted with [0.8, 0.8] as given while the node normalised it, and OnnxAgent checked nothing."""
import shutil

import numpy as np
import pytest
import torch

from ros_graph import fresh_domain_id

from moma_ac.deploy import bundle
from moma_ac.deploy.onnx_agent import OnnxAgent

TOL = 1e-5  # float32 round-off between numpy's GEMM, its GEMV and onnxruntime's (measured <= 3.3e-6 here)


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    """Randomly initialised bundles with ONNX files: Hopper-3x1 (MaMuJoCo clips its velocities to +-10),
    HalfCheetah-2x3 (no clip) and Hopper-3x1-3obj (3 objectives)."""
    from moma_ac.core import onnx_export, testbed
    from moma_ac.core.networks import MultiHeadActor
    out = {}
    for k, task in enumerate(["Hopper-3x1", "HalfCheetah-2x3", "Hopper-3x1-3obj"]):
        spec = testbed.task_spec(task)
        torch.manual_seed(k)
        actor = MultiHeadActor(spec.obs_dim, spec.act_dims, spec.n_objectives, (64, 64))
        path = bundle.export(actor, spec, tmp_path_factory.mktemp(task) / "b", algorithm="moma-td3", steps=0, seed=k)
        onnx_export.export_bundle(path)
        out[task] = path
    return out


class Captured:
    """Stands in for the node's action publisher and logger: what it published, what it warned."""

    def __init__(self):
        self.controls, self.warnings = [], []

    def publish(self, msg):
        self.controls.append(np.array(msg.control, dtype=np.float64))

    def warn(self, text, **kw):
        self.warnings.append(text)

    warning = warn

    def info(self, text, **kw):
        pass

    error = info


class InProcessNode:
    """A real PolicyNode (its own rclpy context, a fresh domain) whose callbacks the test calls directly."""

    def __init__(self, path, agent: int, backend: str):
        import rclpy
        from moma_agents.policy_node import PolicyNode
        self.rclpy = rclpy
        rclpy.init(args=["--ros-args", "-p", f"bundle:={path}", "-p", f"agent:={agent}", "-p", f"backend:={backend}"],
                   domain_id=fresh_domain_id())
        self.node = PolicyNode()
        self.seen = Captured()
        self.node.pub = self.seen  # on_observation publishes its answer here
        self.node.get_logger = lambda: self.seen
        self.spec, self.stamp = self.node.policy.spec, 0

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown()

    def set_omega(self, omega) -> str | None:
        """on_preference, as the sim's active_preference delivers omega: None if taken, else the reason it refuses
        with (a MomaError, which the node's input door, moma_common.inputs, counts and logs)."""
        from std_msgs.msg import Float32MultiArray

        from moma_ac.util.errors import MomaError
        try:
            self.node.on_preference(Float32MultiArray(data=[float(x) for x in omega]))
        except MomaError as e:
            return str(e)
        return None

    def message(self, obs: np.ndarray):
        """One observation in the spec's order as the sim encodes it (NaN where a joint's field is unobserved)."""
        from moma_interfaces.msg import AgentObservation
        names = list(self.spec.observed_joints)
        pos, vel = np.full(len(names), np.nan), np.full(len(names), np.nan)
        for value, (joint, f) in zip(obs, self.spec.observation):
            (pos if f == "position" else vel)[names.index(joint)] = value
        msg = AgentObservation(name=names, position=pos.tolist(), velocity=vel.tolist(), sim_run="test")
        self.stamp += 1
        msg.header.stamp.nanosec = self.stamp
        return msg

    def act(self, obs: np.ndarray) -> np.ndarray:
        """on_observation: the answer it publishes."""
        n = len(self.seen.controls)
        self.node.on_observation(self.message(obs))
        assert len(self.seen.controls) == n + 1, self.seen.warnings[-1:]
        return self.seen.controls[-1]


def outcome(fn):
    """('ok', actions float64) or (exception type name, message): a refusal is a MomaError on every path, and any
    other exception (onnxruntime's own, for an omega it was handed unchecked) shows as what it is."""
    try:
        return "ok", np.asarray(fn(), dtype=np.float64)
    except Exception as e:
        return type(e).__name__, str(e)


def random_observations(rng, spec, n):
    """Velocities uniform in +-100 (far beyond MaMuJoCo's +-10 clips), positions in +-3."""
    vel = np.array([f == "velocity" for _, f in spec.observation])
    return np.where(vel, rng.uniform(-100, 100, (n, spec.obs_dim)), rng.uniform(-3, 3, (n, spec.obs_dim)))


def random_omegas(rng, d):
    """On the simplex (Dirichlet, corners, float32 round-off, within the 1e-5 tolerance) and off it (scaled,
    negative, non-finite, zero, the wrong length, just beyond the tolerance)."""
    on = [rng.dirichlet(np.ones(d)) for _ in range(6)] + [np.eye(d)[0], np.eye(d)[-1],
                                                          rng.dirichlet(np.ones(d)).astype(np.float32),
                                                          np.eye(d)[0] * (1 + 5e-6)]
    off = [rng.dirichlet(np.ones(d)) * rng.choice([0.5, 1.6, 3.0]) for _ in range(4)]
    off += [np.full(d, 0.8), np.r_[2.0, -1.0, np.zeros(d - 2)], np.r_[np.nan, np.ones(d - 1) / (d - 1)],
            np.r_[np.inf, np.zeros(d - 1)], np.zeros(d), np.eye(d)[0] * (1 + 3e-5), np.ones(d + 1) / (d + 1),
            np.ones(d - 1) / (d - 1) if d > 2 else np.array([1.0]), np.r_[-1e-3, 1.001, np.zeros(d - 2)]]
    return on, off


@pytest.mark.parametrize("task", ["Hopper-3x1", "HalfCheetah-2x3", "Hopper-3x1-3obj"])
def test_python_call_node_and_onnxruntime_are_one_policy(bundles, task):
    path = bundles[task]
    manifest = bundle.read_manifest(path)
    rng = np.random.default_rng(38)
    worst = 0.0
    for i, entry in enumerate(manifest["agents"]):
        agent = bundle.load_agent(path, i)
        onnx = OnnxAgent(path / entry["onnx"]["file"], entry["onnx"]["sha256"])
        obs = random_observations(rng, agent.spec, 40)
        on, off = random_omegas(rng, agent.omega_dim)
        cases = []
        for omega in on + off:
            omega = np.asarray(omega, dtype=np.float32)  # what the node gets on the wire, given to every path
            cases.append((omega, {"python": outcome(lambda: agent(obs, omega)),
                                  "python, one at a time": outcome(lambda: np.stack([agent(o, omega) for o in obs])),
                                  "onnxruntime": outcome(lambda: onnx(obs.astype(np.float32), omega)),
                                  # [B, d] rows: the same, a refusal naming the row
                                  "onnxruntime, rows": outcome(lambda: onnx(obs.astype(np.float32),
                                                                            np.tile(omega, (len(obs), 1))))}))
        bad = obs[:1].copy()  # a non-finite observation
        bad[0, 0] = np.nan
        nonfinite = [outcome(lambda: agent(bad, on[0])), outcome(lambda: onnx(bad.astype(np.float32), on[0]))]
        for backend in ("numpy", "onnxruntime"):  # one rclpy context at a time
            node = InProcessNode(path, i, backend)
            try:
                for omega, results in cases:
                    refused = node.set_omega(omega)
                    results[f"node ({backend})"] = ("MomaError", refused) if refused else \
                        outcome(lambda: np.stack([node.act(o) for o in obs]))
                    if not refused:
                        assert np.array_equal(node.node.omega_f32, omega)  # as given: never normalised
                nonfinite.append(outcome(lambda: node.node.act(node.message(bad[0]))))
            finally:
                node.close()
        for omega, results in cases:
            kinds = {k: r[0] for k, r in results.items()}
            assert set(kinds.values()) in ({"ok"}, {"MomaError"}), (omega, kinds, results)
            if results["python"][0] != "ok":  # refused by every path, with the same message
                message = results["python"][1]
                assert results.pop("onnxruntime, rows")[1] == "row 0: " + message
                assert all(r[1] == message for k, r in results.items() if not k.startswith("node")), results
                # the node logs the same message as the reason it keeps its omega
                assert all(r[1].startswith(message + "; keeping") for k, r in results.items()
                           if k.startswith("node")), results
                continue
            actions = [r[1] for r in results.values()]
            gap = max(np.abs(a - b).max() for a in actions for b in actions)
            worst = max(worst, gap)
            assert gap <= TOL, (omega, {k: np.abs(r[1] - actions[0]).max() for k, r in results.items()})
        assert sum(r["python"][0] == "ok" for _, r in cases) == len(on)  # every omega on the simplex taken, no other
        # a non-finite observation: refused the same way by the Python call, OnnxAgent and the node's decoder
        assert all(r[:2] == ("MomaError", "observation has NaN/inf in an observed field") for r in nonfinite), nonfinite
    print(f"{task}: max disagreement between the paths {worst:.2e}")


def test_the_clip_is_the_manifests_on_every_path(bundles):
    """Hopper's clipped velocities at +-100 act as +-10 on every path (before: the Python call took them as given)."""
    path = bundles["Hopper-3x1"]
    agent = bundle.load_agent(path, 0)
    onnx = OnnxAgent(path / "agent_0.onnx")
    clipped = np.array([np.isfinite(hi) for _, hi in agent.spec.clip])
    assert clipped.any()
    obs = np.random.default_rng(1).uniform(-3, 3, (8, agent.spec.obs_dim))
    far, at = obs.copy(), obs.copy()
    far[:, clipped] = 100.0
    at[:, clipped] = 10.0
    w = [0.3, 0.7]
    np.testing.assert_array_equal(agent(far, w), agent(at, w))
    np.testing.assert_array_equal(onnx(far.astype(np.float32), w), onnx(at.astype(np.float32), w))
    node = InProcessNode(path, 0, "numpy")
    try:
        assert node.set_omega(w) is None
        np.testing.assert_allclose(np.stack([node.act(o) for o in far]), agent(at, w), rtol=0, atol=TOL)
    finally:
        node.close()


def test_shipped_bundle_paths_agree_to_float32_round_off(tmp_path):
    """The trained Hopper-3x1 (256x256), velocities up to +-100 (clipped to +-10): the three paths agree within
    float32 round-off of different GEMM kernels, each within 1e-4 of the others (measured 5.8e-5: numpy's batched
    GEMM against its one-row product, the node's step; onnxruntime within 1.5e-5 of the batched one). Off the
    training distribution the trained nets' pre-activations are large: 1e-5 holds on the small nets above."""
    from moma_ac.core import onnx_export
    from conftest import REPO
    path = shutil.copytree(REPO / "bundles" / "Hopper-3x1", tmp_path / "b")
    entries = onnx_export.export_bundle(path)
    rng = np.random.default_rng(2)
    worst = 0.0
    for i, entry in enumerate(entries):
        agent, onnx = bundle.load_agent(path, i), OnnxAgent(path / entry["file"], entry["sha256"])
        obs = random_observations(rng, agent.spec, 200)
        w = rng.dirichlet([1, 1], size=200)
        x, w32, _ = agent.inputs(obs, w)
        paths = [agent(obs, w), np.stack([agent.step(a, b) for a, b in zip(x, w32)]),
                 onnx(obs.astype(np.float32), w)]
        gap = max(np.abs(a - b).max() for a in paths for b in paths)
        worst = max(worst, gap)
        assert gap < 1e-4, (i, gap)
    print(f"shipped Hopper-3x1: max disagreement between the paths {worst:.2e}")


@pytest.mark.parametrize("value", [3.5e38, -1e300])
def test_an_observation_float32_cannot_hold_is_refused_alike_on_every_path(bundles, value):
    """Before: 3.5e38 (finite in float64, inf in float32) in a field HalfCheetah does not clip passed the finiteness
    check and every path acted NaN. Now the same MomaError from the Python call, OnnxAgent and the node's decoder."""
    path = bundles["HalfCheetah-2x3"]
    agent = bundle.load_agent(path, 0)
    onnx = OnnxAgent(path / "agent_0.onnx")
    assert not np.isfinite(agent.spec.clip[-1][1])  # unclipped: nothing brings it back into range
    obs = np.zeros((1, agent.spec.obs_dim))
    obs[0, -1] = value
    omega = np.full(agent.omega_dim, 1 / agent.omega_dim, dtype=np.float32)
    results = {"python": outcome(lambda: agent(obs, omega)), "python, one": outcome(lambda: agent(obs[0], omega)),
               "onnxruntime": outcome(lambda: onnx(obs, omega))}
    for backend in ("numpy", "onnxruntime"):
        node = InProcessNode(path, 0, backend)
        try:
            results[f"node ({backend})"] = outcome(lambda: node.node.act(node.message(obs[0])))
        finally:
            node.close()
    message = results["python"][1]
    assert all(r == ("MomaError", message) for r in results.values()), results
    assert "float32" in message, message


def test_a_non_numeric_observation_is_refused_alike(bundles):
    """Before: a string-dtype observation raised TypeError from np.isfinite in the Python call and OnnxAgent."""
    path = bundles["HalfCheetah-2x3"]
    agent = bundle.load_agent(path, 0)
    onnx = OnnxAgent(path / "agent_0.onnx")
    omega = np.full(agent.omega_dim, 1 / agent.omega_dim, dtype=np.float32)
    for obs in (np.full((1, agent.spec.obs_dim), "1.0"), np.array([[object()] * agent.spec.obs_dim])):
        results = [outcome(lambda: agent(obs, omega)), outcome(lambda: agent(obs[0], omega)),
                   outcome(lambda: onnx(obs, omega))]
        assert all(r[0] == "MomaError" and r[1] == results[0][1] and "not numbers" in r[1] for r in results), results
